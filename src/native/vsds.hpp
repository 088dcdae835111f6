// VSDS guidance tick (eq. 10 with the start activation, damping, terminal blend and tunnel latch):
// the native twin of dsguide.control.vsds.VSDS._compute plus Controller.tick's guard and saturation.
// Configured once from the arrays the Python VSDS prepares in _map(); the tick allocates nothing.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "common.hpp"

namespace dsguide {

// Every field is set by the caller (dsguide.control.VSDS builds it by name); NaN and -1 mean
// "not set" and check_vsds_config() refuses them, so no default of dsguide.defaults lives here.
struct VSDSConfig {
    int dim = 0;
    int n_attractors = 0;
    std::vector<double> centers;          // (N, n) kernel centres, master frame [m]
    std::vector<double> neg_half_inv_w2;  // (N,) -1 / (2 eps_i^2)
    std::vector<double> G;                // (N, n + n*n + 2): [K_i x_i | K_i | k_perp_i | 1]
    int g_rows = 0, g_cols = 0;
    int start_len = 0, goal_len = 0, terminal_rows = 0, terminal_cols = 0;
    double start[kMaxDim] = {NAN, NAN, NAN};
    double start_radius = NAN;            // d_a [m]
    double start_floor = NAN;             // b
    double asin_term = NAN;               // asin(1 - b)
    double goal[kMaxDim] = {NAN, NAN, NAN};
    double terminal_K[kMaxDim * kMaxDim] = {NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN};
    double neg_half_inv_t2 = NAN;
    int terminal_on = -1;
    double d_along = NAN, d_perp = NAN, blend_force = NAN;
    int tunnel_on = -1;
    double threshold = NAN;
    double max_force = NAN;
};

// Refuse an unset or inconsistent configuration, naming the field.
inline void check_vsds_config(const VSDSConfig& c) {
    auto need = [](bool ok, const std::string& what) {
        if (!ok) throw std::invalid_argument("dsguide._core.VSDSConfig: " + what);
    };
    const int n = c.dim, N = c.n_attractors;
    need(n >= 1 && n <= kMaxDim && N >= 1, "centers must be set, shape (N >= 1, n in 1..3)");
    need(static_cast<int>(c.neg_half_inv_w2.size()) == N, "neg_half_inv_w2 must be set, with one entry per attractor");
    need(c.g_rows == N && c.g_cols == n + n * n + 2, "G must be set, shape (N, n + n*n + 2)");
    need(c.start_len == n && c.goal_len == n, "start and goal must be set, with the centres' dimension");
    need(c.terminal_rows == n && c.terminal_cols == n, "terminal_K must be set, shape (n, n)");
    auto finite = [](const double* a, size_t k) {
        for (size_t i = 0; i < k; ++i)
            if (!std::isfinite(a[i])) return false;
        return true;
    };
    need(finite(c.centers.data(), c.centers.size()) && finite(c.G.data(), c.G.size()), "centers and G must be finite");
    for (double w : c.neg_half_inv_w2) need(w < 0.0 && std::isfinite(w), "neg_half_inv_w2 must be negative and finite");
    need(finite(c.start, static_cast<size_t>(n)) && finite(c.goal, static_cast<size_t>(n)) &&
             finite(c.terminal_K, static_cast<size_t>(n * n)),
         "start, goal and terminal_K must be finite");
    const struct {
        const char* name;
        double value;
    } scalars[] = {{"start_radius", c.start_radius}, {"start_floor", c.start_floor},       {"asin_term", c.asin_term},
                   {"neg_half_inv_t2", c.neg_half_inv_t2}, {"d_along", c.d_along}, {"d_perp", c.d_perp},
                   {"blend_force", c.blend_force},   {"threshold", c.threshold},           {"max_force", c.max_force}};
    for (const auto& f : scalars) need(std::isfinite(f.value), std::string(f.name) + " must be set (a finite number)");
    need(c.terminal_on == 0 || c.terminal_on == 1, "terminal_on must be set (True or False)");
    need(c.tunnel_on == 0 || c.tunnel_on == 1, "tunnel_on must be set (True or False)");
    need(c.max_force > 0.0 && c.blend_force > 0.0 && c.start_radius >= 0.0, "max_force and blend_force positive, start_radius >= 0");
    need(c.d_along >= 0.0 && c.d_perp >= 0.0 && c.neg_half_inv_t2 <= 0.0, "damping non-negative, neg_half_inv_t2 <= 0");
}

class VSDSCore : public ControllerCore {
  public:
    explicit VSDSCore(VSDSConfig cfg) : c_(checked(std::move(cfg))), logk_(c_.n_attractors) {}

    void reset() override {
        latched_ = false;
        reset_last();
    }
    bool latched() const { return latched_; }
    void set_latched(bool on) { latched_ = on; }
    int dim() const override { return c_.dim; }
    ControllerCore* clone() const override { return new VSDSCore(*this); }
    const double* spring() const { return spring_; }
    const double* damping() const { return damp_; }

    // One tick; writes cmd (force saturated, never NaN/inf).
    void tick(double t, const double* x, const double* v, Command& cmd) override {
        const int n = c_.dim;
        if (input_fault(t, x, v, n, cmd)) return;
        switch (n) {  // the dimension as a constant: the inner loops over n and W unroll
            case 1: compute<1>(x, v, cmd); break;
            case 2: compute<2>(x, v, cmd); break;
            default: compute<3>(x, v, cmd); break;
        }
        saturate(cmd, n, c_.max_force);
    }

  private:
    static VSDSConfig checked(VSDSConfig c) {
        check_vsds_config(c);
        return c;
    }

    template <int n>
    void compute(const double* x, const double* v, Command& cmd) {
        constexpr int W = n + n * n + 2;
        const int N = c_.n_attractors;
        double m = -INFINITY;
        for (int i = 0; i < N; ++i) {
            double s = 0.0;
            for (int j = 0; j < n; ++j) {
                double d = c_.centers[i * n + j] - x[j];
                s += d * d;
            }
            s *= c_.neg_half_inv_w2[i];
            logk_[i] = s;
            if (s > m) m = s;
        }
        cmd.closeness = std::exp(m);
        if (latched_ || (c_.tunnel_on && cmd.closeness < c_.threshold)) {
            latched_ = true;  // gravity compensation until reset (tunnel left)
            for (int j = 0; j < n; ++j) cmd.force[j] = spring_[j] = damp_[j] = 0.0;
            cmd.active = false;
            cmd.k_perp = 0.0;
            return;
        }
        double g[W] = {0};
        for (int i = 0; i < N; ++i) {
            double a = logk_[i] - m;
            if (a < kNegligibleLogWeight) continue;  // below 1e-20 of the largest weight (common.hpp)
            double w = std::exp(a);
            const double* row = &c_.G[static_cast<size_t>(i) * W];
            for (int k = 0; k < W; ++k) g[k] += w * row[k];
        }
        double inv = 1.0 / g[W - 1];
        double spring[n];
        for (int j = 0; j < n; ++j) {
            double s = 0.0;
            for (int k = 0; k < n; ++k) s += g[n + j * n + k] * x[k];
            spring[j] = (g[j] - s) * inv;
        }
        if (c_.terminal_on) {
            double eg[n], e2 = 0.0;
            for (int j = 0; j < n; ++j) {
                eg[j] = c_.goal[j] - x[j];
                e2 += eg[j] * eg[j];
            }
            double b = std::exp(c_.neg_half_inv_t2 * e2);
            if (b > 1e-12) {
                for (int j = 0; j < n; ++j) {
                    double ke = 0.0;
                    for (int k = 0; k < n; ++k) ke += c_.terminal_K[j * n + k] * eg[k];
                    spring[j] = (1.0 - b) * spring[j] + b * ke;
                }
            }
        }
        double d2 = 0.0;
        for (int j = 0; j < n; ++j) d2 += (x[j] - c_.start[j]) * (x[j] - c_.start[j]);
        double dist = std::sqrt(d2);
        if (dist < c_.start_radius) {
            double a = c_.start_floor + std::sin(c_.asin_term * dist / c_.start_radius);
            for (int j = 0; j < n; ++j) spring[j] *= a;
        }
        double fs2 = dot(spring, spring, n);
        double coef = 0.0;
        if (fs2 > 0.0) {
            double blend = std::sqrt(fs2) / c_.blend_force;
            if (blend > 1.0) blend = 1.0;
            coef = blend * (c_.d_along - c_.d_perp) * dot(spring, v, n) / fs2;
        }
        for (int j = 0; j < n; ++j) {
            spring_[j] = spring[j];
            damp_[j] = -c_.d_perp * v[j] - coef * spring[j];
            cmd.force[j] = spring_[j] + damp_[j];
        }
        cmd.active = true;
        cmd.k_perp = g[W - 2] * inv;
    }

    VSDSConfig c_;
    std::vector<double> logk_;  // scratch, sized at configuration
    bool latched_ = false;
    double spring_[kMaxDim] = {0, 0, 0};
    double damp_[kMaxDim] = {0, 0, 0};
};

}  // namespace dsguide
