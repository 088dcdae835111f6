// The authors' per-tick VSDS code (eq. 10 as their haptic loop runs it: MyDS::PosCheck for the tunnel,
// then MyDS::GetControlForce_vsds) beside dsguide's VSDSCore, on the same attractors, in one process.
//
// Built by benchmarks/_peer.py from a checkout the user gives (--peer-src): this file includes the
// peer's MotionGeneration.h and links its MotionGeneration.cpp and utility.cpp; the Force Dimension
// SDK calls those files make elsewhere (never in a tick) resolve to stubs the driver writes. The peer's
// members are private, so the driver compiles against a copy of the header with them public, and the harness sets the members
// the tick reads (K, M, sigmascale, x_len, x_cen, x_rec, A, x0, th_begin) to dsguide's arrays instead
// of running the constructor (which learns a model and drives a device).
//
// Input (whitespace-separated, written by the driver): n N; centers (N x n); widths (N); attractors
// (N x n); K (N x n x n); k_perp (N); start (n); start_radius start_floor d_along d_perp blend_force
// max_force; S; S states x (n) v (n).
// Output, one line each: "check max_force_diff max_closeness_diff compared"; then per batch
// "batch peer_cpu_s dsguide_cpu_s" (thread CPU time per tick, the two interleaved batch by batch).
#include <cmath>
#include <cstdio>
#include <fstream>
#include <new>
#include <string>
#include <vector>

#include "simple_actions/MotionGeneration.h"
#include "thread_cpu.hpp"
#include "vsds.hpp"

int main(int argc, char** argv) {
    if (argc < 4) {
        std::fprintf(stderr, "usage: authors_tick CONFIG REPEATS BATCHES\n");
        return 2;
    }
    std::ifstream in(argv[1]);
    int n = 0, N = 0;
    in >> n >> N;
    std::vector<double> centers(static_cast<size_t>(N) * n), widths(N), attractors(static_cast<size_t>(N) * n);
    std::vector<double> K(static_cast<size_t>(N) * n * n), k_perp(N);
    for (auto& v : centers) in >> v;
    for (auto& v : widths) in >> v;
    for (auto& v : attractors) in >> v;
    for (auto& v : K) in >> v;
    for (auto& v : k_perp) in >> v;
    double start[3] = {0, 0, 0};
    for (int j = 0; j < n; ++j) in >> start[j];
    double start_radius, start_floor, d_along, d_perp, blend_force, max_force;
    in >> start_radius >> start_floor >> d_along >> d_perp >> blend_force >> max_force;
    int S = 0;
    in >> S;
    std::vector<double> states(static_cast<size_t>(S) * 2 * n);
    for (auto& v : states) in >> v;
    if (!in || n != 2 || N < 1 || S < 1) {
        std::fprintf(stderr, "authors_tick: cannot read %s (a 2-D task is needed: the peer's code is 2-D)\n", argv[1]);
        return 2;
    }

    // dsguide: the tick of the same springs, terminal blend and tunnel off (the peer's loop has neither)
    dsguide::VSDSConfig c;
    c.dim = n;
    c.n_attractors = N;
    const int W = n + n * n + 2;
    c.centers = centers;
    c.neg_half_inv_w2.resize(N);
    c.G.resize(static_cast<size_t>(N) * W);
    for (int i = 0; i < N; ++i) {
        c.neg_half_inv_w2[i] = -0.5 / (widths[i] * widths[i]);
        const double* Ki = &K[static_cast<size_t>(i) * n * n];
        double* g = &c.G[static_cast<size_t>(i) * W];
        for (int r = 0; r < n; ++r) {
            g[r] = 0.0;
            for (int k = 0; k < n; ++k) g[r] += Ki[r * n + k] * attractors[static_cast<size_t>(i) * n + k];
        }
        for (int k = 0; k < n * n; ++k) g[n + k] = Ki[k];
        g[n + n * n] = k_perp[i];
        g[n + n * n + 1] = 1.0;
    }
    c.g_rows = N;
    c.g_cols = W;
    c.start_len = c.goal_len = c.terminal_rows = c.terminal_cols = n;
    for (int j = 0; j < n; ++j) {
        c.start[j] = start[j];
        c.goal[j] = attractors[static_cast<size_t>(N - 1) * n + j];
    }
    for (int k = 0; k < n * n; ++k) c.terminal_K[k] = K[static_cast<size_t>(N - 1) * n * n + k];
    c.start_radius = start_radius;
    c.start_floor = start_floor;
    c.asin_term = std::asin(1.0 - start_floor);
    c.neg_half_inv_t2 = -1.0;
    c.terminal_on = 0;
    c.d_along = d_along;
    c.d_perp = d_perp;
    c.blend_force = blend_force;
    c.tunnel_on = 0;
    c.threshold = 0.0;
    c.max_force = max_force;
    dsguide::VSDSCore ours(c);
    ours.reset();

    // the peer: its members as its constructor would leave them for these springs (see the header comment)
    void* raw = ::operator new(sizeof(MyDS));
    MyDS* peer = static_cast<MyDS*>(raw);
    peer->K = N;
    peer->M = n;
    peer->sigmascale = 1.0;  // sigma_i = sigmascale * x_len_i: the kernel widths
    new (&peer->x_len) Vec(N);
    new (&peer->x_cen) Mat(n, N);
    new (&peer->x_rec) Mat(n, N + 1);  // column i + 1 is attractor i (column 0, the path's start, is not read)
    new (&peer->A) Mat(n, n * N);      // A_i = -K_i
    new (&peer->x0) Vec(n);
    for (int j = 0; j < n; ++j) {
        peer->x0(j) = start[j];
        peer->x_rec(j, 0) = start[j];
    }
    peer->th_begin = start_radius;
    for (int i = 0; i < N; ++i) {
        peer->x_len(i) = widths[i];
        for (int r = 0; r < n; ++r) {
            peer->x_cen(r, i) = centers[static_cast<size_t>(i) * n + r];
            peer->x_rec(r, i + 1) = attractors[static_cast<size_t>(i) * n + r];
            for (int k = 0; k < n; ++k) peer->A(r, n * i + k) = -K[static_cast<size_t>(i) * n * n + r * n + k];
        }
    }
    Mat damping = Mat::Zero(n, n);
    damping(0, 0) = d_along;
    damping(1, 1) = d_perp;

    // the same numbers: force and closeness on every state where both compute eq. 10 unchanged (the
    // peer neither saturates nor blends its damping as the spring force vanishes)
    dsguide::Command cmd;
    double max_df = 0.0, max_dw = 0.0;
    int compared = 0;
    Vec x(n), v(n);
    for (int s = 0; s < S; ++s) {
        const double* xs = &states[static_cast<size_t>(s) * 2 * n];
        for (int j = 0; j < n; ++j) {
            x(j) = xs[j];
            v(j) = xs[n + j];
        }
        ours.tick(0.0, xs, xs + n, cmd);
        Vec spring = peer->VSDS(x);
        if (cmd.saturated || spring.norm() < blend_force) continue;
        double w = peer->PosCheck(x);
        Vec f = peer->GetControlForce_vsds(x, v, damping);
        for (int j = 0; j < n; ++j) max_df = std::fmax(max_df, std::fabs(f(j) - cmd.force[j]));
        max_dw = std::fmax(max_dw, std::fabs(w - cmd.closeness));
        ++compared;
    }
    std::printf("check %.6e %.6e %d\n", max_df, max_dw, compared);

    const long repeats = std::stol(argv[2]);
    const int batches = std::stoi(argv[3]);
    volatile double sink = 0.0;
    for (int b = 0; b < batches; ++b) {
        double acc = 0.0;
        double c0 = thread_cpu_now();
        for (long r = 0; r < repeats; ++r) {  // the peer's tick: the tunnel check, then the force
            const double* xs = &states[static_cast<size_t>(r % S) * 2 * n];
            for (int j = 0; j < n; ++j) {
                x(j) = xs[j];
                v(j) = xs[n + j];
            }
            acc += peer->PosCheck(x);
            Vec f = peer->GetControlForce_vsds(x, v, damping);
            acc += f(0);
        }
        double peer_cpu = (thread_cpu_now() - c0) / static_cast<double>(repeats);
        c0 = thread_cpu_now();
        for (long r = 0; r < repeats; ++r) {  // dsguide's tick: the closeness (tunnel) and the force in one
            const double* xs = &states[static_cast<size_t>(r % S) * 2 * n];
            ours.tick(1e-3 * static_cast<double>(r), xs, xs + n, cmd);
            acc += cmd.closeness + cmd.force[0];
        }
        double ours_cpu = (thread_cpu_now() - c0) / static_cast<double>(repeats);
        sink = sink + acc;
        std::printf("batch %.6e %.6e\n", peer_cpu, ours_cpu);
    }
    std::fprintf(stderr, "checksum %.17g\n", static_cast<double>(sink));
    return 0;
}
