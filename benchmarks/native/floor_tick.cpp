// The floor of the VSDS tick: a minimal correct loop of eq. 10 written for the benchmark, beside
// dsguide's VSDSCore on the same attractors, in one process, with the core's own compiler flags.
//
// The minimal loop is eq. 10 and nothing else, in one pass: per attractor the kernel exp(-|x - c_i|^2 /
// (2 eps_i^2)) evaluated directly (no log space: it is 0/0 far from the path, where the tick must stay
// finite), the running maximum (the tunnel's closeness) and the weighted sums of K_i (x_i - x); then the
// start activation and the damping aligned with the spring force. It has no input guard, no saturation,
// no terminal blend and no tunnel latch: what a tick that pushes on a hand adds to eq. 10 is what the
// comparison measures.
//
// Input: the task of bench_task.hpp (benchmarks/_peer.py writes it).
// Output, one line each: "check max_force_diff max_closeness_diff compared"; then per batch
// "batch floor_cpu_s dsguide_cpu_s" (thread CPU time per tick, the two interleaved batch by batch).
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "bench_task.hpp"
#include "thread_cpu.hpp"
#include "vsds.hpp"

namespace {

struct Floor {
    int N;
    std::vector<double> centers, nh, attractors, K;  // (N, 2), (N,), (N, 2), (N, 2, 2)
    double start[2], start_radius, start_floor, asin_term, d_along, d_perp, blend_force;

    // eq. 10 for a 2-D task; returns the closeness max_i omega_i
    double tick(const double* x, const double* v, double* force) const {
        double sw = 0.0, wmax = 0.0, f0 = 0.0, f1 = 0.0;
        for (int i = 0; i < N; ++i) {
            const double d0 = centers[2 * i] - x[0], d1 = centers[2 * i + 1] - x[1];
            const double w = std::exp((d0 * d0 + d1 * d1) * nh[i]);
            wmax = w > wmax ? w : wmax;
            sw += w;
            const double e0 = attractors[2 * i] - x[0], e1 = attractors[2 * i + 1] - x[1];
            const double* k = &K[4 * i];
            f0 += w * (k[0] * e0 + k[1] * e1);
            f1 += w * (k[2] * e0 + k[3] * e1);
        }
        f0 /= sw;
        f1 /= sw;
        const double dist = std::hypot(x[0] - start[0], x[1] - start[1]);
        if (dist < start_radius) {
            const double a = start_floor + std::sin(asin_term * dist / start_radius);
            f0 *= a;
            f1 *= a;
        }
        const double fs2 = f0 * f0 + f1 * f1;
        double coef = 0.0;
        if (fs2 > 0.0) coef = std::fmin(std::sqrt(fs2) / blend_force, 1.0) * (d_along - d_perp) * (f0 * v[0] + f1 * v[1]) / fs2;
        force[0] = f0 - d_perp * v[0] - coef * f0;
        force[1] = f1 - d_perp * v[1] - coef * f1;
        return wmax;
    }
};

}  // namespace

int main(int argc, char** argv) {
    if (argc < 4) {
        std::fprintf(stderr, "usage: floor_tick CONFIG REPEATS BATCHES\n");
        return 2;
    }
    BenchTask t;
    if (!read_bench_task(argv[1], t)) {
        std::fprintf(stderr, "floor_tick: cannot read %s (a 2-D task is needed)\n", argv[1]);
        return 2;
    }
    const int n = t.n, N = t.N, S = t.S;
    const std::vector<double>& states = t.states;
    Floor fl;
    fl.N = N;
    fl.centers = t.centers;
    fl.attractors = t.attractors;
    fl.K = t.K;
    for (int j = 0; j < 2; ++j) fl.start[j] = t.start[j];
    fl.start_radius = t.start_radius;
    fl.start_floor = t.start_floor;
    fl.d_along = t.d_along;
    fl.d_perp = t.d_perp;
    fl.blend_force = t.blend_force;
    fl.asin_term = std::asin(1.0 - fl.start_floor);
    fl.nh.resize(N);
    for (int i = 0; i < N; ++i) fl.nh[i] = -0.5 / (t.widths[i] * t.widths[i]);

    const dsguide::VSDSConfig c = bench_dsguide_config(t);  // the same springs (bench_task.hpp)
    dsguide::VSDSCore ours(c);
    ours.reset();

    dsguide::Command cmd;
    double max_df = 0.0, max_dw = 0.0, f[2];
    for (int s = 0; s < S; ++s) {
        const double* xs = &states[static_cast<size_t>(s) * 2 * n];
        ours.tick(0.0, xs, xs + n, cmd);
        const double w = fl.tick(xs, xs + n, f);
        for (int j = 0; j < n; ++j) max_df = std::fmax(max_df, std::fabs(f[j] - cmd.force[j]));
        max_dw = std::fmax(max_dw, std::fabs(w - cmd.closeness));
    }
    std::printf("check %.6e %.6e %d\n", max_df, max_dw, S);

    const long repeats = std::stol(argv[2]);
    const int batches = std::stoi(argv[3]);
    volatile double sink = 0.0;
    for (int b = 0; b < batches; ++b) {
        double acc = 0.0;
        double c0 = thread_cpu_now();
        for (long r = 0; r < repeats; ++r) {
            const double* xs = &states[static_cast<size_t>(r % S) * 2 * n];
            acc += fl.tick(xs, xs + n, f) + f[0];
        }
        const double floor_cpu = (thread_cpu_now() - c0) / static_cast<double>(repeats);
        c0 = thread_cpu_now();
        for (long r = 0; r < repeats; ++r) {
            const double* xs = &states[static_cast<size_t>(r % S) * 2 * n];
            ours.tick(1e-3 * static_cast<double>(r), xs, xs + n, cmd);
            acc += cmd.closeness + cmd.force[0];
        }
        const double ours_cpu = (thread_cpu_now() - c0) / static_cast<double>(repeats);
        sink = sink + acc;
        std::printf("batch %.6e %.6e\n", floor_cpu, ours_cpu);
    }
    std::fprintf(stderr, "checksum %.17g\n", static_cast<double>(sink));
    return 0;
}
