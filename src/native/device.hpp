// The simulated master device (eq. 7): the native twin of dsguide.teleop.device.MasterDevice.
// Gravity-compensated point mass, semi-implicit Euler, controller force saturated, position held
// at the workspace limits, non-finite forces replaced by zero (and counted).
#pragma once

#include "common.hpp"

namespace dsguide {

class DeviceCore {
  public:
    DeviceCore(int dim, double mass, double friction, double max_force, double rate, const double* lower, const double* upper)
        : dim_(dim), mass_(mass), friction_(friction), max_force_(max_force), dt_(1.0 / rate) {
        for (int j = 0; j < dim; ++j) {
            lo_[j] = lower[j];
            hi_[j] = upper[j];
        }
    }

    void reset(const double* x0, const double* v0, double t0) {
        for (int j = 0; j < dim_; ++j) {
            x_[j] = x0[j];
            v_[j] = v0[j];
        }
        t_ = t0;
    }

    // Advance one step under the controller force fc and the human force fh (either may be null).
    void step(const double* fc_in, const double* fh_in) {
        double fc[kMaxDim] = {0, 0, 0};
        if (fc_in) {
            double n2 = 0.0;
            for (int j = 0; j < dim_; ++j) {
                fc[j] = fc_in[j];
                n2 += fc[j] * fc[j];
            }
            if (!std::isfinite(n2)) {
                for (int j = 0; j < dim_; ++j) fc[j] = 0.0;
                n2 = 0.0;
                ++faults_;
            }
            if (n2 > max_force_ * max_force_) {
                double s = max_force_ / std::sqrt(n2);
                for (int j = 0; j < dim_; ++j) fc[j] *= s;
            }
        }
        if (fh_in) {
            double h2 = 0.0;
            for (int j = 0; j < dim_; ++j) h2 += fh_in[j] * fh_in[j];
            if (std::isfinite(h2)) {
                for (int j = 0; j < dim_; ++j) fc[j] = fc[j] + fh_in[j];
            } else {
                ++faults_;
            }
        }
        const double k = dt_ / mass_, c = friction_, dt = dt_;
        for (int j = 0; j < dim_; ++j) {
            double vj = v_[j] + k * (fc[j] - c * v_[j]);
            double xj = x_[j] + dt * vj;
            if (xj < lo_[j]) {
                xj = lo_[j];
                if (vj < 0.0) vj = 0.0;
            } else if (xj > hi_[j]) {
                xj = hi_[j];
                if (vj > 0.0) vj = 0.0;
            }
            v_[j] = vj;
            x_[j] = xj;
        }
        t_ += dt_;
    }

    int dim() const { return dim_; }
    double t() const { return t_; }
    double dt() const { return dt_; }
    const double* x() const { return x_; }
    const double* v() const { return v_; }
    long faults() const { return faults_; }

  private:
    int dim_;
    double mass_, friction_, max_force_, dt_;
    double lo_[kMaxDim] = {0, 0, 0}, hi_[kMaxDim] = {0, 0, 0};
    double x_[kMaxDim] = {0, 0, 0}, v_[kMaxDim] = {0, 0, 0};
    double t_ = 0.0;
    long faults_ = 0;
};

}  // namespace dsguide
