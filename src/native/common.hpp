// dsguide native core: shared definitions. The Python implementation is the reference;
// every function here mirrors one in src/dsguide and is tested equal to it.
#pragma once

#include <cmath>
#include <cstdint>

namespace dsguide {

constexpr int kMaxDim = 3;          // task dimensions supported by the core (2-D and 3-D)
constexpr int kFaultNone = 0;       // control.base.FAULT_NONE
constexpr int kFaultInput = 1;      // control.base.FAULT_INPUT: non-finite time, position or velocity
constexpr int kFaultOutput = 2;     // control.base.FAULT_OUTPUT: the computed force was non-finite
constexpr int kFaultOverrun = 4;    // rt: the tick overran its budget; the force was zeroed
constexpr int kFaultDevice = 8;     // rt: the device read was not finite; the force was zeroed
// A kernel weight below exp(-46) = 1.05e-20 of the largest one (which is 1 after the log-space shift) is
// negligible: 10,000 of them add less than half an ulp (1.1e-16) to the sum of weights, which is >= 1.
// The VSDS tick skips them (control.vsds.NEGLIGIBLE_LOG_WEIGHT, the same cut in the Python reference):
// along a path only the attractors within sqrt(92) ~ 9.6 kernel widths of the hand are summed.
constexpr double kNegligibleLogWeight = -46.0;

// What a controller tick returns (control.base.Command), plain data.
struct Command {
    double force[kMaxDim] = {0.0, 0.0, 0.0};
    bool active = false;
    double closeness = 0.0;
    double k_perp = 0.0;
    int fault = kFaultNone;
    bool saturated = false;
    double tank = NAN;
};

inline double dot(const double* a, const double* b, int n) {
    double s = 0.0;
    for (int j = 0; j < n; ++j) s += a[j] * b[j];
    return s;
}

// A controller the real-time loop can tick: configured once, then tick() every cycle (no allocation).
class ControllerCore {
  public:
    virtual ~ControllerCore() = default;
    virtual int dim() const = 0;
    virtual void reset() = 0;
    virtual void tick(double t, const double* x, const double* v, Command& cmd) = 0;
    virtual ControllerCore* clone() const = 0;  // the loop ticks its own copy

    // The controller's own command, reused between ticks like the Python Command (the bindings use it).
    Command& last() { return last_; }
    void tick_last(double t, const double* x, const double* v) { tick(t, x, v, last_); }

  protected:
    void reset_last() {
        last_ = Command();
        last_.active = true;
    }

  private:
    Command last_;
};

// The input guard of control.base.Controller.tick: a non-finite time, position or velocity gives zero
// force and FAULT_INPUT. Returns true when the tick must stop there.
inline bool input_fault(double t, const double* x, const double* v, int n, Command& cmd) {
    if (std::isfinite(t + dot(x, x, n) + dot(v, v, n))) {
        cmd.fault = kFaultNone;
        return false;
    }
    for (int j = 0; j < n; ++j) cmd.force[j] = 0.0;
    cmd.fault = kFaultInput;
    cmd.active = false;
    cmd.saturated = false;
    return true;
}

// Zero a non-finite force f (returns -1), or scale it down to max_force (returns 1; else 0).
inline int limit_force(double* f, int n, double max_force) {
    double n2 = dot(f, f, n);
    if (!std::isfinite(n2)) {
        for (int j = 0; j < n; ++j) f[j] = 0.0;
        return -1;
    }
    if (n2 > max_force * max_force) {
        double s = max_force / std::sqrt(n2);
        for (int j = 0; j < n; ++j) f[j] *= s;
        return 1;
    }
    return 0;
}

// A device's limit (dsguide.devices.Device.guard): as limit_force, but a finite force whose squared
// norm overflows (|f| > 1e154 N) is scaled down to max_force in its own direction, not zeroed.
inline int limit_device_force(double* f, int n, double max_force) {
    double n2 = dot(f, f, n);
    if (std::isfinite(n2)) return limit_force(f, n, max_force);
    double m = 0.0;
    for (int j = 0; j < n; ++j) {
        if (!std::isfinite(f[j])) return limit_force(f, n, max_force);  // NaN/inf: zeroed (-1)
        m = std::fabs(f[j]) > m ? std::fabs(f[j]) : m;
    }
    for (int j = 0; j < n; ++j) f[j] /= m;
    double s = max_force / std::sqrt(dot(f, f, n));
    for (int j = 0; j < n; ++j) f[j] *= s;
    return 1;
}

// Zero a non-finite force, saturate to max_force (control.base.Controller.tick, after _compute).
inline void saturate(Command& cmd, int n, double max_force) {
    int r = limit_force(cmd.force, n, max_force);
    if (r < 0) cmd.fault = kFaultOutput;
    cmd.saturated = r > 0;
}

}  // namespace dsguide
