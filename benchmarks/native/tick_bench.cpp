// The VSDS tick of one revision of src/native, timed in the thread's CPU time (bench_tick_revisions.py
// builds it once per revision's headers and alternates the runs). Reads a VSDS configuration written
// by the driver (whitespace-separated numbers, see bench_tick_revisions.py), ticks it `repeats`
// times per batch near the middle of the path, and prints one line per batch: "cpu_s wall_s".
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "thread_cpu.hpp"
#include "vsds.hpp"

int main(int argc, char** argv) {
    if (argc < 4) {
        std::fprintf(stderr, "usage: tick_bench CONFIG REPEATS BATCHES\n");
        return 2;
    }
    std::ifstream in(argv[1]);
    int n = 0, N = 0;
    in >> n >> N;
    dsguide::VSDSConfig c;
    c.dim = n;
    c.n_attractors = N;
    const int W = n + n * n + 2;
    c.centers.resize(static_cast<size_t>(N) * n);
    c.neg_half_inv_w2.resize(N);
    c.G.resize(static_cast<size_t>(N) * W);
    for (auto& v : c.centers) in >> v;
    for (auto& v : c.neg_half_inv_w2) in >> v;
    for (auto& v : c.G) in >> v;
    for (int j = 0; j < n; ++j) in >> c.start[j];
    for (int j = 0; j < n; ++j) in >> c.goal[j];
    for (int j = 0; j < n * n; ++j) in >> c.terminal_K[j];
    int terminal_on = 0, tunnel_on = 0;
    in >> c.start_radius >> c.start_floor >> c.asin_term >> c.neg_half_inv_t2 >> terminal_on >> c.d_along >> c.d_perp >> c.blend_force >>
        tunnel_on >> c.threshold >> c.max_force;
    c.terminal_on = terminal_on;
    c.tunnel_on = tunnel_on;
    double x[3] = {0, 0, 0}, v[3] = {0, 0, 0};
    for (int j = 0; j < n; ++j) in >> x[j];
    for (int j = 0; j < n; ++j) in >> v[j];
    if (!in) {
        std::fprintf(stderr, "tick_bench: cannot read %s\n", argv[1]);
        return 2;
    }
#if DSGUIDE_CONFIG_SHAPES  // the revisions whose config records its arrays' shapes (and checks them)
    c.g_rows = N;
    c.g_cols = W;
    c.start_len = c.goal_len = c.terminal_rows = c.terminal_cols = n;
#endif
    dsguide::VSDSCore core(c);
    core.reset();
    const long repeats = std::stol(argv[2]);
    const int batches = std::stoi(argv[3]);
    dsguide::Command cmd;
    volatile double sink = 0.0;
    double xs[3];
    for (int b = 0; b < batches; ++b) {
        double c0 = thread_cpu_now();
        auto w0 = std::chrono::steady_clock::now();
        double acc = 0.0;
        for (long r = 0; r < repeats; ++r) {
            for (int j = 0; j < n; ++j) xs[j] = x[j] + 1e-9 * static_cast<double>(r & 7);
            core.tick(1e-3 * static_cast<double>(r), xs, v, cmd);
            acc += cmd.force[0];
        }
        double cpu = (thread_cpu_now() - c0) / static_cast<double>(repeats);
        double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count() / static_cast<double>(repeats);
        sink = sink + acc;
        std::printf("%.6e %.6e\n", cpu, wall);
    }
    std::fprintf(stderr, "checksum %.17g\n", static_cast<double>(sink));
    return 0;
}
