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
// Input: the task of bench_task.hpp (written by the driver).
// Output, one line each: "check max_force_diff max_closeness_diff compared"; then per batch
// "batch peer_cpu_s dsguide_cpu_s" (thread CPU time per tick, the two interleaved batch by batch).
#include <cmath>
#include <cstdio>
#include <new>
#include <string>
#include <vector>

#include "simple_actions/MotionGeneration.h"
#include "bench_task.hpp"
#include "thread_cpu.hpp"
#include "vsds.hpp"

int main(int argc, char** argv) {
    if (argc < 4) {
        std::fprintf(stderr, "usage: authors_tick CONFIG REPEATS BATCHES\n");
        return 2;
    }
    BenchTask t;
    if (!read_bench_task(argv[1], t)) {
        std::fprintf(stderr, "authors_tick: cannot read %s (a 2-D task is needed: the peer's code is 2-D)\n", argv[1]);
        return 2;
    }
    const int n = t.n, N = t.N, S = t.S;
    const std::vector<double>&centers = t.centers, &widths = t.widths, &attractors = t.attractors, &K = t.K, &states = t.states;
    const double* start = t.start;
    const double start_radius = t.start_radius, d_along = t.d_along, d_perp = t.d_perp, blend_force = t.blend_force;

    // dsguide: the tick of the same springs, terminal blend and tunnel off (the peer's loop has neither)
    const dsguide::VSDSConfig c = bench_dsguide_config(t);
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
