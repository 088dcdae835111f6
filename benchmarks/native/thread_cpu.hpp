// The calling thread's CPU time [s], for the benchmarks' C++ harnesses (tick_bench.cpp, authors_tick.cpp).
#pragma once
#include <time.h>

inline double thread_cpu_now() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
