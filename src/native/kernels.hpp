// Dense kernels of the native core whose cost is memory traffic, not arithmetic: the GP weight
// accumulation w += sum_a c_a P[row_a, :] of the LMDS query (lmds.hpp). Rows are taken eight at a
// time so that w is read and written once per eight rows of P instead of once per row. On x86-64
// CPUs with AVX2 and FMA an explicitly vectorised version is chosen at run time (the package is
// built for the baseline ISA and may run on older CPUs); elsewhere the portable loop, which the
// compiler vectorises for the baseline ISA.
//
// The two versions round differently (fused multiply-add, another order of the eight-row sum):
// their weights agree to a few units in the last place, far inside the 1e-9 to which the core is
// tested equal to the Python reference (whose BLAS has its own order too).
#pragma once

#include <cstddef>
#include <cstdlib>
#include <cstring>

#if (defined(__x86_64__) || defined(_M_X64)) && (defined(__GNUC__) || defined(__clang__))
#define DSGUIDE_X86_DISPATCH 1
#include <immintrin.h>
#endif

namespace dsguide {

namespace detail {

// Eight rows at once, portable: w[i] += sum_b c[b] r[b][i].
inline void rows8_generic(double* __restrict w, const double* const* r, const double* c, int n) {
    const double *r0 = r[0], *r1 = r[1], *r2 = r[2], *r3 = r[3], *r4 = r[4], *r5 = r[5], *r6 = r[6], *r7 = r[7];
    const double c0 = c[0], c1 = c[1], c2 = c[2], c3 = c[3], c4 = c[4], c5 = c[5], c6 = c[6], c7 = c[7];
    for (int i = 0; i < n; ++i)
        w[i] += ((c0 * r0[i] + c1 * r1[i]) + (c2 * r2[i] + c3 * r3[i])) + ((c4 * r4[i] + c5 * r5[i]) + (c6 * r6[i] + c7 * r7[i]));
}

inline void row1_generic(double* __restrict w, const double* __restrict r, double c, int n) {
    for (int i = 0; i < n; ++i) w[i] += c * r[i];
}

#ifdef DSGUIDE_X86_DISPATCH
__attribute__((target("avx2,fma"))) inline void rows8_avx2(double* w, const double* const* r, const double* c, int n) {
    __m256d cv[8];
    for (int b = 0; b < 8; ++b) cv[b] = _mm256_set1_pd(c[b]);
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        __m256d lo = _mm256_loadu_pd(w + i);
        __m256d hi = _mm256_mul_pd(cv[4], _mm256_loadu_pd(r[4] + i));
        lo = _mm256_fmadd_pd(cv[0], _mm256_loadu_pd(r[0] + i), lo);
        hi = _mm256_fmadd_pd(cv[5], _mm256_loadu_pd(r[5] + i), hi);
        lo = _mm256_fmadd_pd(cv[1], _mm256_loadu_pd(r[1] + i), lo);
        hi = _mm256_fmadd_pd(cv[6], _mm256_loadu_pd(r[6] + i), hi);
        lo = _mm256_fmadd_pd(cv[2], _mm256_loadu_pd(r[2] + i), lo);
        hi = _mm256_fmadd_pd(cv[7], _mm256_loadu_pd(r[7] + i), hi);
        lo = _mm256_fmadd_pd(cv[3], _mm256_loadu_pd(r[3] + i), lo);
        _mm256_storeu_pd(w + i, _mm256_add_pd(lo, hi));
    }
    for (; i < n; ++i) {
        double s = w[i];
        for (int b = 0; b < 8; ++b) s += c[b] * r[b][i];
        w[i] = s;
    }
}

// DSGUIDE_KERNELS=baseline (read once, at the first query) keeps the portable loop on every CPU:
// the same rounding everywhere, and the baseline for benchmarks.
inline bool cpu_has_avx2_fma() {
    static const bool has = [] {
        const char* forced = std::getenv("DSGUIDE_KERNELS");
        if (forced != nullptr && std::strcmp(forced, "baseline") == 0) return false;
        __builtin_cpu_init();
        return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    }();
    return has;
}
#endif

}  // namespace detail

// The instruction set the dense kernels use on this CPU ("avx2+fma" or "baseline").
inline const char* kernel_isa() {
#ifdef DSGUIDE_X86_DISPATCH
    if (detail::cpu_has_avx2_fma()) return "avx2+fma";
#endif
    return "baseline";
}

// w[0:n) += sum_{a < m} coef[a] * P[rows[a] * stride + (0:n)]: no allocation.
inline void accumulate_rows(double* w, const double* P, std::size_t stride, const int* rows, const double* coef, int m, int n) {
    const double* r[8];
    int a = 0;
#ifdef DSGUIDE_X86_DISPATCH
    const bool avx2 = detail::cpu_has_avx2_fma();
#endif
    for (; a + 8 <= m; a += 8) {
        for (int b = 0; b < 8; ++b) r[b] = P + static_cast<std::size_t>(rows[a + b]) * stride;
#ifdef DSGUIDE_X86_DISPATCH
        if (avx2) {
            detail::rows8_avx2(w, r, coef + a, n);
            continue;
        }
#endif
        detail::rows8_generic(w, r, coef + a, n);
    }
    for (; a < m; ++a) detail::row1_generic(w, P + static_cast<std::size_t>(rows[a]) * stride, coef[a], n);
}

}  // namespace dsguide
