// The task both eq. 10 benchmarks read (floor_tick.cpp, authors_tick.cpp) and dsguide's VSDSCore built
// for it: the same springs, terminal blend and tunnel off (eq. 10 has neither), saturation far away.
//
// Input (whitespace-separated, written by the Python driver): n N; centers (N x n); widths (N);
// attractors (N x n); K (N x n x n); k_perp (N); start (n); start_radius start_floor d_along d_perp
// blend_force max_force; S; S states x (n) v (n).
#pragma once

#include <cmath>
#include <fstream>
#include <vector>

#include "vsds.hpp"

struct BenchTask {
    int n = 0, N = 0, S = 0;
    std::vector<double> centers, widths, attractors, K, k_perp, states;
    double start[3] = {0, 0, 0};
    double start_radius = 0, start_floor = 0, d_along = 0, d_perp = 0, blend_force = 0, max_force = 0;
};

// Reads the task at path; false if it cannot be read or is not 2-D (both benchmarks' peers are 2-D).
inline bool read_bench_task(const char* path, BenchTask& t) {
    std::ifstream in(path);
    in >> t.n >> t.N;
    if (!in || t.n < 1 || t.n > 3 || t.N < 1) return false;
    const size_t n = static_cast<size_t>(t.n), N = static_cast<size_t>(t.N);
    t.centers.resize(N * n);
    t.widths.resize(N);
    t.attractors.resize(N * n);
    t.K.resize(N * n * n);
    t.k_perp.resize(N);
    for (auto& v : t.centers) in >> v;
    for (auto& v : t.widths) in >> v;
    for (auto& v : t.attractors) in >> v;
    for (auto& v : t.K) in >> v;
    for (auto& v : t.k_perp) in >> v;
    for (int j = 0; j < t.n; ++j) in >> t.start[j];
    in >> t.start_radius >> t.start_floor >> t.d_along >> t.d_perp >> t.blend_force >> t.max_force;
    in >> t.S;
    if (!in || t.S < 1) return false;
    t.states.resize(static_cast<size_t>(t.S) * 2 * n);
    for (auto& v : t.states) in >> v;
    return static_cast<bool>(in) && t.n == 2;
}

// dsguide's tick of the task's springs: G rows (K_i x_i, K_i, k_perp_i, 1), terminal blend and tunnel off.
inline dsguide::VSDSConfig bench_dsguide_config(const BenchTask& t) {
    const int n = t.n, N = t.N, W = n + n * n + 2;
    dsguide::VSDSConfig c;
    c.dim = n;
    c.n_attractors = N;
    c.centers = t.centers;
    c.neg_half_inv_w2.resize(N);
    c.G.resize(static_cast<size_t>(N) * W);
    for (int i = 0; i < N; ++i) {
        c.neg_half_inv_w2[i] = -0.5 / (t.widths[i] * t.widths[i]);
        const double* Ki = &t.K[static_cast<size_t>(i) * n * n];
        double* g = &c.G[static_cast<size_t>(i) * W];
        for (int r = 0; r < n; ++r) {
            g[r] = 0.0;
            for (int k = 0; k < n; ++k) g[r] += Ki[r * n + k] * t.attractors[static_cast<size_t>(i) * n + k];
        }
        for (int k = 0; k < n * n; ++k) g[n + k] = Ki[k];
        g[n + n * n] = t.k_perp[i];
        g[n + n * n + 1] = 1.0;
    }
    c.g_rows = N;
    c.g_cols = W;
    c.start_len = c.goal_len = c.terminal_rows = c.terminal_cols = n;
    for (int j = 0; j < n; ++j) {
        c.start[j] = t.start[j];
        c.goal[j] = t.attractors[static_cast<size_t>(N - 1) * n + j];
    }
    for (int k = 0; k < n * n; ++k) c.terminal_K[k] = t.K[static_cast<size_t>(N - 1) * n * n + k];
    c.start_radius = t.start_radius;
    c.start_floor = t.start_floor;
    c.asin_term = std::asin(1.0 - t.start_floor);
    c.neg_half_inv_t2 = -1.0;
    c.terminal_on = 0;
    c.d_along = t.d_along;
    c.d_perp = t.d_perp;
    c.blend_force = t.blend_force;
    c.tunnel_on = 0;
    c.threshold = 0.0;
    c.max_force = t.max_force;
    return c;
}
