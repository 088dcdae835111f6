// Dense kernels of the native core whose cost is memory traffic, not arithmetic: the GP weight
// accumulation w += sum_a c_a P[row_a, :] of the LMDS query (lmds.hpp). Rows are taken eight at a
// time, so that w is read and written once per eight rows of P instead of once per row: 1.6-1.9x
// faster than one row per pass at M = 137..288 (measured interleaved in one process; an AVX2+FMA
// version of the same loop was tried and gained 3-6 %, not worth a CPU dispatch). The compiler
// vectorises the loop for the baseline instruction set.
#pragma once

#include <cstddef>

namespace dsguide {

namespace detail {

// Eight rows at once: w[i] += sum_b c[b] r[b][i].
inline void rows8(double* __restrict w, const double* const* r, const double* c, int n) {
    const double *r0 = r[0], *r1 = r[1], *r2 = r[2], *r3 = r[3], *r4 = r[4], *r5 = r[5], *r6 = r[6], *r7 = r[7];
    const double c0 = c[0], c1 = c[1], c2 = c[2], c3 = c[3], c4 = c[4], c5 = c[5], c6 = c[6], c7 = c[7];
    for (int i = 0; i < n; ++i)
        w[i] += ((c0 * r0[i] + c1 * r1[i]) + (c2 * r2[i] + c3 * r3[i])) + ((c4 * r4[i] + c5 * r5[i]) + (c6 * r6[i] + c7 * r7[i]));
}

inline void row1(double* __restrict w, const double* __restrict r, double c, int n) {
    for (int i = 0; i < n; ++i) w[i] += c * r[i];
}

}  // namespace detail

// w[0:n) += sum_{a < m} coef[a] * P[rows[a] * stride + (0:n)]: no allocation.
inline void accumulate_rows(double* w, const double* P, std::size_t stride, const int* rows, const double* coef, int m, int n) {
    const double* r[8];
    int a = 0;
    for (; a + 8 <= m; a += 8) {
        for (int b = 0; b < 8; ++b) r[b] = P + static_cast<std::size_t>(rows[a + b]) * stride;
        detail::rows8(w, r, coef + a, n);
    }
    for (; a < m; ++a) detail::row1(w, P + static_cast<std::size_t>(rows[a]) * stride, coef[a], n);
}

}  // namespace dsguide
