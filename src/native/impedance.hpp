// Open-loop impedance control along a time-indexed reference (SPEC 10): the native twin of
// dsguide.control.baselines.ImpedanceController (reference mapped to the master when configured).
#pragma once

#include <vector>

#include "common.hpp"

namespace dsguide {

class ImpedanceCore : public ControllerCore {
  public:
    // reference, directions: (K, n) master positions and unit reference directions, sampled at rate [Hz]
    // from t0 [s]; stiffness / damping along and across the reference velocity [N/m, N s/m].
    ImpedanceCore(int dim, std::vector<double> reference, std::vector<double> directions, double rate, double t0, double k_along,
                  double k_perp, double d_along, double d_perp, double max_force)
        : n_(dim), ref_(std::move(reference)), dirs_(std::move(directions)), rate_(rate), t0_(t0), ka_(k_along), kp_(k_perp),
          da_(d_along), dp_(d_perp), max_force_(max_force), K_(static_cast<long>(ref_.size() / dim)) {
        reset();
    }

    int dim() const override { return n_; }
    ControllerCore* clone() const override { return new ImpedanceCore(*this); }
    void reset() override {
        reset_last();
    }

    // x_d(t): linear between samples, held at the ends (ImpedanceController.desired_position).
    void desired(double t, double* xd) const {
        double k = (t - t0_) * rate_;
        long last = K_ - 1;
        if (!(k > 0.0)) {
            for (int j = 0; j < n_; ++j) xd[j] = ref_[j];
            return;
        }
        if (k >= static_cast<double>(last)) {
            for (int j = 0; j < n_; ++j) xd[j] = ref_[static_cast<size_t>(last) * n_ + j];
            return;
        }
        long i = static_cast<long>(k);
        double a = k - static_cast<double>(i);
        for (int j = 0; j < n_; ++j)
            xd[j] = (1.0 - a) * ref_[static_cast<size_t>(i) * n_ + j] + a * ref_[static_cast<size_t>(i + 1) * n_ + j];
    }

    void tick(double t, const double* x, const double* v, Command& cmd) override {
        if (input_fault(t, x, v, n_, cmd)) return;
        double kk = (t - t0_) * rate_;
        kk = kk < 0.0 ? 0.0 : kk;
        kk = kk > static_cast<double>(K_ - 1) ? static_cast<double>(K_ - 1) : kk;
        const double* u = &dirs_[static_cast<size_t>(static_cast<long>(kk)) * n_];
        double xd[kMaxDim], e[kMaxDim];
        desired(t, xd);
        for (int j = 0; j < n_; ++j) e[j] = xd[j] - x[j];
        double ue = (ka_ - kp_) * dot(u, e, n_);
        double uv = (da_ - dp_) * dot(u, v, n_);
        for (int j = 0; j < n_; ++j) {
            double f = e[j] * kp_;
            f += ue * u[j];
            f -= dp_ * v[j];
            f -= uv * u[j];
            cmd.force[j] = f;
        }
        cmd.active = true;
        cmd.closeness = 0.0;
        cmd.k_perp = kp_;
        saturate(cmd, n_, max_force_);
    }

  private:
    int n_;
    std::vector<double> ref_, dirs_;
    double rate_, t0_, ka_, kp_, da_, dp_, max_force_;
    long K_;
};

}  // namespace dsguide
