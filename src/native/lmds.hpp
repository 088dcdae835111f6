// The locally modulated DS (LMDS, eqs. 2-5) for one point: the native twin of
// dsguide.ds.modulated.ModulatedDS._one (with its cached precision matrix) and of the GP's one-point
// variance. A query touches only the training points whose kernel value is not negligible
// (k_j >= kernel_eps * sf): the distance to every point is one cheap pass, the exponentials and the
// weight products are taken over the near points only.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "common.hpp"
#include "kernels.hpp"

namespace dsguide {

// Every field is set by the caller (dsguide.ds.ModulatedDS.native_core builds it by name); NaN and
// -1 mean "not set" and check_lmds_config() refuses them.
struct LMDSConfig {
    int dim = 0;
    int n_points = -1;
    int n_out = 0;                     // rotation outputs + kappa
    int unit = -1;                     // 2-D (cos phi - 1, sin phi) encoding
    int attractor_len = 0, neg_at_rows = 0, neg_at_cols = 0, p_rows = 0, p_cols = 0;
    double attractor[kMaxDim] = {NAN, NAN, NAN};
    double neg_AT[kMaxDim * kMaxDim] = {NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN};  // -A^T of the linear base DS
    double base_cap = NAN;             // the base DS's own speed cap [m/s] (inf: none)
    std::vector<double> X;             // (M, n) training inputs
    std::vector<double> P;             // (M, M) precision (K + sn2 I)^-1
    std::vector<double> Y;             // (M, n_out) training targets
    double sf = NAN, half_inv_l = NAN;
    double cut = NAN, ramp = NAN;      // weight truncation
    double scale_min = NAN, scale_max = NAN;
    double max_speed = NAN;            // inf: none
    int cap_base = -1;                 // the model's cap is tighter than the base's
    double linear_r2 = NAN;            // squared radius of the proven linear region
    double min_angle = NAN;            // 3-D rotations below this are the identity
    double kernel_d2_cut = NAN;        // |x - X_j|^2 beyond which k_j is negligible
};

inline void check_lmds_config(const LMDSConfig& c) {
    auto need = [](bool ok, const std::string& what) {
        if (!ok) throw std::invalid_argument("dsguide._core.LMDSConfig: " + what);
    };
    const int n = c.dim, M = c.n_points;
    need(n >= 2 && n <= kMaxDim && M >= 0, "X must be set, shape (M, n) with n 2 or 3");
    need(c.p_rows == M && c.p_cols == M, "P must be set, shape (M, M)");
    need(c.unit == 0 || c.unit == 1, "unit must be set (True or False)");
    need(c.cap_base == 0 || c.cap_base == 1, "cap_base must be set (True or False)");
    need(c.n_out == (n == 2 ? (c.unit ? 3 : 2) : 4) && static_cast<int>(c.Y.size()) == M * c.n_out,
         "Y must be set, with M rows and the LMDS's target columns");
    need(c.attractor_len == n && c.neg_at_rows == n && c.neg_at_cols == n, "attractor and neg_AT must be set, dimension n");
    const struct {
        const char* name;
        double value;
        bool inf_ok;
    } scalars[] = {{"base_cap", c.base_cap, true},   {"sf", c.sf, false},           {"half_inv_l", c.half_inv_l, false},
                   {"cut", c.cut, false},             {"ramp", c.ramp, false},       {"scale_min", c.scale_min, false},
                   {"scale_max", c.scale_max, false}, {"max_speed", c.max_speed, true}, {"linear_r2", c.linear_r2, false},
                   {"min_angle", c.min_angle, false}, {"kernel_d2_cut", c.kernel_d2_cut, true}};
    for (const auto& f : scalars)
        need(!std::isnan(f.value) && (f.inf_ok || std::isfinite(f.value)), std::string(f.name) + " must be set (a number)");
    need(c.sf > 0 && c.half_inv_l > 0 && c.ramp > 0 && c.kernel_d2_cut > 0, "sf, half_inv_l, ramp and kernel_d2_cut must be positive");
}

class LMDSCore {
  public:
    explicit LMDSCore(LMDSConfig c)
        : c_(checked(std::move(c))), near_(c_.n_points), k_(c_.n_points), w_(c_.n_points) {}

    int dim() const { return c_.dim; }
    int n_points() const { return c_.n_points; }

    // f_r(x) [m/s] into out.
    void velocity(const double* x, double* out) {
        const int n = c_.dim;
        computed_ = false;
        double f[kMaxDim];
        base(x, f);
        double e2 = 0.0;
        for (int j = 0; j < n; ++j) e2 += (x[j] - c_.attractor[j]) * (x[j] - c_.attractor[j]);
        if (c_.n_points == 0 || e2 < c_.linear_r2 || !weights(x)) {
            copy_capped(f, out, c_.cap_base);
            return;
        }
        // truncated weights (half-sine ramp), then params = w . Y
        double params[kMaxDim + 1] = {0, 0, 0, 0};
        const int p = c_.n_out, M = c_.n_points;
        for (int i = 0; i < M; ++i) {
            double w = w_[i];
            double t = (std::fabs(w) - c_.cut) / c_.ramp;
            if (t <= 0.0) continue;
            if (t > 1.0) t = 1.0;
            w *= 0.5 - 0.5 * std::cos(t * M_PI);
            const double* y = &c_.Y[static_cast<size_t>(i) * p];
            for (int q = 0; q < p; ++q) params[q] += w * y[q];
        }
        double scale = 1.0 + params[p - 1];
        scale = scale < c_.scale_min ? c_.scale_min : (scale > c_.scale_max ? c_.scale_max : scale);
        double v[kMaxDim];
        if (n == 2) {
            double phi = c_.unit ? std::atan2(params[1], 1.0 + params[0]) : params[0];
            double cs = std::cos(phi), sn = std::sin(phi);
            v[0] = cs * f[0] - sn * f[1];
            v[1] = sn * f[0] + cs * f[1];
        } else {
            double angle = std::sqrt(params[0] * params[0] + params[1] * params[1] + params[2] * params[2]);
            if (angle >= c_.min_angle) {  // Rodrigues' formula
                double k[3] = {params[0] / angle, params[1] / angle, params[2] / angle};
                double cs = std::cos(angle), sn = std::sin(angle);
                double kf = k[0] * f[0] + k[1] * f[1] + k[2] * f[2];
                double cr[3] = {k[1] * f[2] - k[2] * f[1], k[2] * f[0] - k[0] * f[2], k[0] * f[1] - k[1] * f[0]};
                for (int j = 0; j < 3; ++j) v[j] = f[j] * cs + cr[j] * sn + k[j] * kf * (1.0 - cs);
            } else {
                for (int j = 0; j < 3; ++j) v[j] = f[j];
            }
        }
        for (int j = 0; j < n; ++j) v[j] *= scale;
        copy_capped(v, out, true);
    }

    // GP predictive variance sf - k^T P k in [0, sf].
    double variance(const double* x) {
        if (c_.n_points == 0) return c_.sf;
        weights(x);
        return last_variance();
    }

    // How many training points a query at x visits (kernel above kernel_eps sf); for benchmarks.
    int near_count(const double* x) { return c_.n_points ? near(x) : 0; }

    // Velocity and variance of one point with one pass over the near points.
    double query(const double* x, double* out) {
        velocity(x, out);
        if (c_.n_points == 0) return c_.sf;
        if (!computed_) weights(x);
        return last_variance();
    }

  private:
    static LMDSConfig checked(LMDSConfig c) {
        check_lmds_config(c);
        return c;
    }

    void base(const double* x, double* f) const {
        const int n = c_.dim;
        for (int j = 0; j < n; ++j) {
            double s = 0.0;
            for (int k = 0; k < n; ++k) s += (x[k] - c_.attractor[k]) * c_.neg_AT[k * n + j];
            f[j] = s;
        }
        double sp = std::sqrt(dot(f, f, n));
        if (sp > c_.base_cap) {
            double r = c_.base_cap / sp;
            for (int j = 0; j < n; ++j) f[j] *= r;
        }
    }

    void copy_capped(const double* v, double* out, bool cap) const {
        const int n = c_.dim;
        double r = 1.0;
        if (cap) {
            double sp = std::sqrt(dot(v, v, n));
            if (sp > c_.max_speed) r = c_.max_speed / sp;
        }
        for (int j = 0; j < n; ++j) out[j] = r == 1.0 ? v[j] : v[j] * r;
    }

    // sf - k^T w with w = P k from the last weights() (P symmetric: k^T P k = sum_a k_a w_near(a)).
    double last_variance() const {
        double q = 0.0;
        for (int a = 0; a < m_; ++a) q += k_[a] * w_[near_[a]];
        double var = c_.sf - q;
        return var < 0.0 ? 0.0 : (var > c_.sf ? c_.sf : var);
    }

    // Indices and kernel values of the near training points; returns their count.
    int near(const double* x) {
        const int n = c_.dim, M = c_.n_points;
        int m = 0;
        for (int i = 0; i < M; ++i) {
            const double* xi = &c_.X[static_cast<size_t>(i) * n];
            double d2 = 0.0;
            for (int j = 0; j < n; ++j) d2 += (xi[j] - x[j]) * (xi[j] - x[j]);
            if (d2 < c_.kernel_d2_cut) {
                near_[m] = i;
                k_[m] = c_.sf * std::exp(-d2 * c_.half_inv_l);
                ++m;
            }
        }
        return m;
    }

    // w = P k over the near points (P is symmetric: one contiguous row per near point, eight rows per
    // pass over w, kernels.hpp);
    // false when every |w_i| is below the cut (the model is then exactly the base DS).
    bool weights(const double* x) {
        const int M = c_.n_points;
        int m = near(x);
        m_ = m;
        computed_ = true;
        double* w = w_.data();
        for (int i = 0; i < M; ++i) w[i] = 0.0;
        accumulate_rows(w, c_.P.data(), static_cast<size_t>(M), near_.data(), k_.data(), m, M);
        double wmax = 0.0;
        for (int i = 0; i < M; ++i) wmax = std::fabs(w[i]) > wmax ? std::fabs(w[i]) : wmax;
        return wmax >= c_.cut;
    }

    LMDSConfig c_;
    std::vector<int> near_;
    std::vector<double> k_, w_;
    int m_ = 0;
    bool computed_ = false;
};

}  // namespace dsguide
