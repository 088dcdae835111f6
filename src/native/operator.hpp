// A simulated operator's hand (teleop.operators.Operator.force / _hand_force): the native twin.
// Python makes the plan, the motor noise and the random draws at the trial's reset and hands them
// over; this class only steps the hand, tick by tick, with the same floating-point operations.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "common.hpp"

namespace dsguide {

struct HandConfig {
    int dim = 2;
    std::vector<double> plan;   // (K, n) master-frame plan
    std::vector<double> s;      // (K,) arc length along the plan
    std::vector<double> noise;  // (T, n) motor noise per tick [N]
    std::vector<double> pace;   // (T,) the intention's relative speed per tick: 0 before the start and in pauses
    double stiffness = 0, damping = 0, speed = 0, lead = 0, dt = 0;
    int delay_ticks = 0;
    double yield = 0, adapt_time = INFINITY, yield_force = 1.0;
    double cocontraction = 0, cocontraction_time = 0.25, cocontraction_max = 4.0;  // co-contraction
    double stop_radius = 0, stop_dwell = INFINITY;                                  // the stop rule (master side)
    double noise_at_rest = 1.0;  // the noise's share when the intention does not move (signal-dependent noise)
    double carry = 0.0;          // carry dt / CARRY_TIME: the share per tick of the device's lead that the intention takes
    double rescan2 = INFINITY;   // (RESCAN_RADIUS beta)^2: off the plan by more, the plan ahead is searched too
    double homing2 = 0.0;        // (homing_distance beta)^2: the robot seen closer to the plan's end starts the homing phase
    double homing_speed = 0.0;   // the intention's speed in the homing phase (master side)
};

class OperatorCore {
  public:
    explicit OperatorCore(HandConfig c) : c_(std::move(c)), K_(static_cast<int>(c_.s.size())), T_(c_.noise.size() / c_.dim) {
        length_ = c_.s.back();
        hist_x_.assign(T_ * c_.dim, 0.0);
        hist_u_.assign(T_ * c_.dim, 0.0);
    }

    int dim() const { return c_.dim; }
    bool stopped() const { return stopped_; }  // the operator has pressed stop (the stop rule)
    long capacity() const { return static_cast<long>(T_); }  // ticks the noise covers
    long ticks() const { return k_; }

    // The human force this tick [N] (Operator.force): x, v the device state, u_c the controller's
    // force of the previous tick (felt with the reaction delay), seen where the operator sees the robot
    // (master frame; nullptr: at x). Returns false past the noise's length.
    bool force(const double* x, const double* v, const double* u_c, double* out, const double* seen = nullptr) {
        const int n = c_.dim;
        if (static_cast<size_t>(k_) >= T_) return false;
        double* hx = &hist_x_[static_cast<size_t>(k_) * n];
        double* hu = &hist_u_[static_cast<size_t>(k_) * n];
        const double* looked = seen ? seen : x;
        for (int m = 0; m < n; ++m) {
            hx[m] = looked[m];
            hu[m] = u_c[m];
        }
        const long kd = std::max(k_ - static_cast<long>(c_.delay_ticks), 0L);
        const double* seen_x = &hist_x_[static_cast<size_t>(kd) * n];
        const double* felt_u = &hist_u_[static_cast<size_t>(kd) * n];
        const long k = k_++;

        const double s_seen = project(seen_x);
        if (!homing_ && c_.homing2 > 0.0) {  // the robot seen close to the plan's end: the homing phase, to the end
            const double* end = &c_.plan[static_cast<size_t>(K_ - 1) * n];
            double e2 = 0.0;
            for (int m = 0; m < n; ++m) e2 += (seen_x[m] - end[m]) * (seen_x[m] - end[m]);
            homing_ = e2 < c_.homing2;
        }
        double step;
        if (homing_) {
            step = c_.pace[static_cast<size_t>(k)] * c_.homing_speed * c_.dt;
        } else {
            const double ramp = std::min(1.0, 0.2 + (length_ - s_int_) / (4 * c_.lead + 1e-12));
            step = c_.pace[static_cast<size_t>(k)] * ramp * c_.speed * c_.dt;
        }
        const double before = s_int_;
        s_int_ = std::min(std::min(s_int_ + step, s_seen + c_.lead), length_);
        if (c_.carry != 0.0 && !homing_) {  // carried along by the device the hand holds: first order
            const double s_held = project(x, 1);
            if (s_held > s_int_) s_int_ += c_.carry * (std::min(s_held, length_) - s_int_);
        }
        const double full = c_.speed * c_.dt;
        const double motion = full > 0.0 ? std::min(1.0, (s_int_ - before) / full) : 0.0;
        double target[kMaxDim];
        point(s_int_, target);
        const double felt = std::sqrt(dot(felt_u, felt_u, n));
        activation_ += c_.dt / c_.cocontraction_time * (felt - activation_);
        const double g = std::min(1.0 + c_.cocontraction * activation_, c_.cocontraction_max);
        const double stiffness = c_.stiffness * g, damping = c_.damping * g;
        double push = 0.0;
        for (int m = 0; m < n; ++m) push += felt_u[m] * (target[m] - x[m]);
        if (push < 0.0) opposed_ += c_.dt;
        double y = c_.yield;
        if (std::isfinite(c_.adapt_time) && opposed_ > 0.0) y = 1.0 - (1.0 - y) * std::exp(-opposed_ / c_.adapt_time);
        if (homing_) y = 0.0;  // the final approach is the person's own
        if (y != 0.0) {  // give way: the pull toward the intention drops to (1 - y), with the low-passed felt force
            y *= std::min(1.0, activation_ / c_.yield_force);
            for (int m = 0; m < n; ++m) target[m] = (1.0 - y) * target[m] + y * x[m];
        }
        if (s_int_ >= length_) {  // the stop rule: the device seen to stay put for stop_dwell
            double e2 = 0.0;
            for (int m = 0; m < n; ++m) e2 += (seen_x[m] - anchor_[m]) * (seen_x[m] - anchor_[m]);
            if (anchored_ && e2 < c_.stop_radius * c_.stop_radius) {
                still_ += c_.dt;
                if (still_ >= c_.stop_dwell) stopped_ = true;
            } else {
                for (int m = 0; m < n; ++m) anchor_[m] = seen_x[m];
                anchored_ = true;
                still_ = 0.0;
            }
        } else {
            anchored_ = false;
            still_ = 0.0;
        }
        const double* noise = &c_.noise[static_cast<size_t>(k) * n];
        const double scale = c_.noise_at_rest + (1.0 - c_.noise_at_rest) * motion;
        for (int m = 0; m < n; ++m) out[m] = stiffness * (target[m] - x[m]) - damping * v[m] + noise[m] * scale;
        return true;
    }

  private:
    double d2(int i, const double* x) const {
        const double* p = &c_.plan[static_cast<size_t>(i) * c_.dim];
        double s = 0.0;
        for (int m = 0; m < c_.dim; ++m) s += (p[m] - x[m]) * (p[m] - x[m]);
        return s;
    }

    // Arc length of the plan point nearest to x: a local search from the last one found with the same
    // cursor (0: the robot seen, 1: the device held; Operator._project); off the plan by more than the
    // rescan radius, the nearest of the points ahead if nearer (RESCAN_RADIUS).
    double project(const double* x, int cursor = 0) {
        int j = seg_[cursor];
        const int last = K_ - 1;
        double best = d2(j, x);
        while (j < last && d2(j + 1, x) <= best) best = d2(++j, x);
        while (j > 0 && d2(j - 1, x) < best) best = d2(--j, x);
        if (best > c_.rescan2 && j < last) {  // off the plan: the nearest of the points ahead, if nearer
            int k_best = j + 1;
            double ahead = d2(k_best, x);
            for (int k = j + 2; k <= last; ++k) {
                const double d = d2(k, x);
                if (d < ahead) {
                    ahead = d;
                    k_best = k;
                }
            }
            if (ahead < best) j = k_best;
        }
        seg_[cursor] = j;
        return c_.s[static_cast<size_t>(j)];
    }

    // The plan's point at arc length s (Operator._point: bisect_left, then linear interpolation).
    void point(double s, double* out) const {
        const int n = c_.dim;
        const int j = static_cast<int>(std::lower_bound(c_.s.begin(), c_.s.end(), s) - c_.s.begin());
        const double* P = c_.plan.data();
        if (j <= 0 || j >= K_) {
            const double* q = P + static_cast<size_t>(j <= 0 ? 0 : K_ - 1) * n;
            for (int m = 0; m < n; ++m) out[m] = q[m];
            return;
        }
        const double a = (s - c_.s[j - 1]) / std::max(c_.s[j] - c_.s[j - 1], 1e-15);
        const double* p = P + static_cast<size_t>(j - 1) * n;
        const double* q = p + n;
        for (int m = 0; m < n; ++m) out[m] = (1 - a) * p[m] + a * q[m];
    }

    HandConfig c_;
    int K_;
    size_t T_;
    double length_ = 0.0;
    std::vector<double> hist_x_, hist_u_;
    long k_ = 0;
    double opposed_ = 0.0, s_int_ = 0.0, activation_ = 0.0, still_ = 0.0;
    bool stopped_ = false, anchored_ = false, homing_ = false;
    double anchor_[kMaxDim] = {0, 0, 0};
    int seg_[2] = {0, 0};
};

}  // namespace dsguide
