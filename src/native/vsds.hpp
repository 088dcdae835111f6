// VSDS guidance tick (eq. 10 with the start activation, damping, terminal blend and tunnel latch):
// the native twin of dsguide.control.vsds.VSDS._compute plus Controller.tick's guard and saturation.
// Configured once from the arrays the Python VSDS prepares in _map(); the tick allocates nothing.
#pragma once

#include <vector>

#include "common.hpp"

namespace dsguide {

struct VSDSConfig {
    int dim = 2;
    int n_attractors = 0;
    std::vector<double> centers;          // (N, n) kernel centres, master frame [m]
    std::vector<double> neg_half_inv_w2;  // (N,) -1 / (2 eps_i^2)
    std::vector<double> G;                // (N, n + n*n + 2): [K_i x_i | K_i | k_perp_i | 1]
    double start[kMaxDim] = {0, 0, 0};
    double start_radius = 0.0;            // d_a [m]
    double start_floor = 1.0;             // b
    double asin_term = 0.0;               // asin(1 - b)
    double goal[kMaxDim] = {0, 0, 0};
    double terminal_K[kMaxDim * kMaxDim] = {0};
    double neg_half_inv_t2 = 0.0;
    bool terminal_on = true;
    double d_along = 20.0, d_perp = 30.0, blend_force = 0.1;
    bool tunnel_on = true;
    double threshold = 0.3;
    double max_force = 12.0;
};

class VSDSCore : public ControllerCore {
  public:
    explicit VSDSCore(VSDSConfig cfg) : c_(std::move(cfg)), logk_(c_.n_attractors), width_(c_.dim + c_.dim * c_.dim + 2) {}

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
        compute(x, v, cmd);
        saturate(cmd, n, c_.max_force);
    }

  private:
    void compute(const double* x, const double* v, Command& cmd) {
        const int n = c_.dim, N = c_.n_attractors, W = width_;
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
        double g[kMaxDim + kMaxDim * kMaxDim + 2] = {0};
        for (int i = 0; i < N; ++i) {
            double w = std::exp(logk_[i] - m);
            const double* row = &c_.G[static_cast<size_t>(i) * W];
            for (int k = 0; k < W; ++k) g[k] += w * row[k];
        }
        double inv = 1.0 / g[W - 1];
        double spring[kMaxDim];
        for (int j = 0; j < n; ++j) {
            double s = 0.0;
            for (int k = 0; k < n; ++k) s += g[n + j * n + k] * x[k];
            spring[j] = (g[j] - s) * inv;
        }
        if (c_.terminal_on) {
            double eg[kMaxDim], e2 = 0.0;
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
    int width_;
    bool latched_ = false;
    double spring_[kMaxDim] = {0, 0, 0};
    double damp_[kMaxDim] = {0, 0, 0};
};

}  // namespace dsguide
