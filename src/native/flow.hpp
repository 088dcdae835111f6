// The flow controller (Kronander & Billard; SPEC 10): the native twin of
// dsguide.control.baselines.FlowController, on the native LMDS (or its linear base).
#pragma once

#include "common.hpp"
#include "lmds.hpp"

namespace dsguide {

class FlowCore : public ControllerCore {
  public:
    // beta, x_r0, x_m0: the mapping (eq. 6); gains along / perpendicular to v_d [N s/m].
    FlowCore(const LMDSCore& ds, double beta, const double* x_r0, const double* x_m0, double g_along, double g_perp, double max_force)
        : ds_(ds), beta_(beta), g_along_(g_along), g_perp_(g_perp), max_force_(max_force) {
        for (int j = 0; j < ds_.dim(); ++j) {
            x_r0_[j] = x_r0[j];
            x_m0_[j] = x_m0[j];
        }
        reset();
    }

    int dim() const override { return ds_.dim(); }
    ControllerCore* clone() const override { return new FlowCore(*this); }
    void reset() override {
        for (int j = 0; j < kMaxDim; ++j) u_[j] = j == 0 ? 1.0 : 0.0;  // the previous basis, until v_d is defined
        reset_last();
    }
    const double* desired_velocity() const { return vd_; }

    void tick(double t, const double* x, const double* v, Command& cmd) override {
        const int n = dim();
        if (input_fault(t, x, v, n, cmd)) return;
        double xr[kMaxDim];
        for (int j = 0; j < n; ++j) xr[j] = (x[j] - x_m0_[j]) / beta_ + x_r0_[j];
        ds_.velocity(xr, vd_);
        for (int j = 0; j < n; ++j) vd_[j] *= beta_;
        double speed = std::sqrt(dot(vd_, vd_, n));
        if (speed > 1e-9) {
            for (int j = 0; j < n; ++j) u_[j] = vd_[j] / speed;
        }
        double err[kMaxDim];
        for (int j = 0; j < n; ++j) err[j] = v[j] - vd_[j];
        double ue = (g_along_ - g_perp_) * dot(u_, err, n);
        for (int j = 0; j < n; ++j) cmd.force[j] = err[j] * -g_perp_ - ue * u_[j];
        cmd.active = true;
        cmd.closeness = 0.0;
        cmd.k_perp = 0.0;
        saturate(cmd, n, max_force_);
    }

  private:
    LMDSCore ds_;
    double beta_, g_along_, g_perp_, max_force_;
    double x_r0_[kMaxDim] = {0, 0, 0}, x_m0_[kMaxDim] = {0, 0, 0};
    double u_[kMaxDim] = {1, 0, 0};
    double vd_[kMaxDim] = {0, 0, 0};
};

}  // namespace dsguide
