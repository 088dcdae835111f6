// The energy tank around a VSDS (SPEC 12): the native twin of dsguide.control.tank.EnergyTank.
// The stiffness term may only inject energy drawn from a bounded tank; the tank is debited by the
// work of the applied force over the measured displacement (exact in discrete time).
#pragma once

#include "common.hpp"
#include "vsds.hpp"

namespace dsguide {

class TankCore : public ControllerCore {
  public:
    TankCore(const VSDSCore& vsds, double initial, double maximum, double low, double mass, double rate, double max_force,
             const double* x_m0, double t0)
        : vsds_(vsds), initial_(initial), maximum_(maximum), low_(low), half_inv_mass_(0.5 / mass), default_dt_(1.0 / rate),
          max_force_(max_force), t0_(t0) {
        for (int j = 0; j < vsds_.dim(); ++j) x_m0_[j] = x_m0[j];
        reset();
    }

    int dim() const override { return vsds_.dim(); }
    ControllerCore* clone() const override { return new TankCore(*this); }
    void reset() override {
        vsds_.reset();
        level_ = initial_;
        injected_ = 0.0;
        gamma_ = 1.0;
        for (int j = 0; j < kMaxDim; ++j) {
            prev_x_[j] = j < dim() ? x_m0_[j] : 0.0;
            prev_f_[j] = 0.0;
        }
        prev_t_ = t0_;
        reset_last();
    }
    double level() const { return level_; }
    double injected() const { return injected_; }
    double gamma() const { return gamma_; }

    void tick(double t, const double* x, const double* v, Command& cmd) override {
        const int n = dim();
        if (input_fault(t, x, v, n, cmd)) return;
        double d[kMaxDim];
        for (int j = 0; j < n; ++j) d[j] = x[j] - prev_x_[j];
        double work = dot(prev_f_, d, n);  // what the last command did
        injected_ += work;
        double lv = level_ - work;
        lv = lv > 0.0 ? lv : 0.0;
        level_ = lv < maximum_ ? lv : maximum_;
        double dt = std::isfinite(prev_t_) ? t - prev_t_ : 0.0;
        if (!(dt > 0.0)) dt = default_dt_;
        for (int j = 0; j < n; ++j) prev_x_[j] = x[j];
        prev_t_ = t;
        Command inner;
        vsds_.tick(t, x, v, inner);
        cmd.active = inner.active;
        cmd.closeness = inner.closeness;
        cmd.k_perp = inner.k_perp;
        cmd.fault = inner.fault;
        const double* spring = vsds_.spring();
        const double* damp = vsds_.damping();
        double power = dot(spring, v, n);
        double gamma = 1.0;
        if (power > 0.0) {
            double ramp = (level_ - low_) / low_;
            ramp = ramp < 0.0 ? 0.0 : (ramp > 1.0 ? 1.0 : ramp);
            gamma = ramp * ramp * (3.0 - 2.0 * ramp);  // smoothstep: C1 switch-off
        }
        double planned = 2.0 * ((power > 0.0 ? power : 0.0) * dt + dot(spring, spring, n) * dt * dt * half_inv_mass_);
        if (planned > 0.0) {
            double avail = level_ - 0.5 * low_;
            avail = avail > 0.0 ? avail : 0.0;
            double cap = avail / planned;
            gamma = gamma < cap ? gamma : cap;
        }
        for (int j = 0; j < n; ++j) {
            cmd.force[j] = spring[j] * gamma;
            cmd.force[j] += damp[j];
        }
        double n2 = dot(cmd.force, cmd.force, n);
        if (n2 > max_force_ * max_force_) {  // saturate here, so that the bookkeeping sees the applied force
            double s = max_force_ / std::sqrt(n2);
            for (int j = 0; j < n; ++j) cmd.force[j] *= s;
        }
        for (int j = 0; j < n; ++j) prev_f_[j] = cmd.force[j];
        cmd.tank = level_;
        gamma_ = gamma;
        saturate(cmd, n, max_force_);
    }

  private:
    VSDSCore vsds_;
    double initial_, maximum_, low_, half_inv_mass_, default_dt_, max_force_, t0_;
    double x_m0_[kMaxDim] = {0, 0, 0};
    double level_ = 0.0, injected_ = 0.0, gamma_ = 1.0;
    double prev_x_[kMaxDim] = {0, 0, 0}, prev_f_[kMaxDim] = {0, 0, 0};
    double prev_t_ = 0.0;
};

}  // namespace dsguide
