// One simulated trial in the core (teleop.trial.run_trial's loop, ideal or lagging follower): the
// operator's hand, the controller, the master device, the mapping to the robot, the collision and
// goal checks, one log row per tick. The Python loop is the reference; the operations are the same.
#pragma once

#include <cmath>

#include "common.hpp"
#include "device.hpp"
#include "operator.hpp"
#include "scene.hpp"

namespace dsguide {

enum TrialOutcome { kTimeout = 0, kGoal = 1, kCollision = 2, kStopped = 3 };

struct TrialConfig {
    double inv_beta = 1.0;
    double x_r0[kMaxDim] = {0, 0, 0};   // robot start
    double x_m0[kMaxDim] = {0, 0, 0};   // master start
    double goal[kMaxDim] = {0, 0, 0};   // robot goal
    double goal_tol2 = 0.0;
    double rate = 1000.0;
    long n_ticks = 0;                   // the time limit in ticks (rows: n_ticks + 1 at most)
    double lag = 1.0;                   // the robot's first-order step toward its command per tick (1: ideal)
};

struct TrialOut {
    long rows = 0;
    int outcome = kTimeout;
    long escaped_k = -1;  // first tick with guidance off, or -1 (an escape for controllers with a tunnel)
    double peak = 0.0;    // largest operator force until then [N]
};

// Row layout (teleop.trial): t, xm(n), vm(n), xr(n), vr(n), uc(n), uh(n), active, closeness, k_perp, fault.
inline int trial_width(int n) { return 1 + 6 * n + 4; }

// rows: (n_ticks + 1) * trial_width(n) doubles. The device must be reset to x_m0, the controller reset.
inline TrialOut run_trial(const TrialConfig& c, ControllerCore& ctrl, DeviceCore& dev, OperatorCore& op, const SceneCore& scene,
                          double* rows) {
    const int n = dev.dim();
    const int w = trial_width(n);
    const double dt = 1.0 / c.rate;
    double x[kMaxDim], v[kMaxDim], u_h[kMaxDim], u_prev[kMaxDim] = {0, 0, 0}, x_r[kMaxDim], seen[kMaxDim];
    for (int j = 0; j < n; ++j) x_r[j] = c.x_r0[j];
    const bool ideal = c.lag == 1.0;
    const double beta = 1.0 / c.inv_beta;
    Command cmd;
    TrialOut out;
    long k = 0;
    for (k = 0; k <= c.n_ticks; ++k) {
        const double t = k * dt;
        for (int j = 0; j < n; ++j) {
            x[j] = dev.x()[j];
            v[j] = dev.v()[j];
        }
        if (!ideal)  // the operator watches the lagging robot (where it was last tick), in the master frame
            for (int j = 0; j < n; ++j) seen[j] = beta * (x_r[j] - c.x_r0[j]) + c.x_m0[j];
        if (!op.force(x, v, u_prev, u_h, ideal ? nullptr : seen)) break;  // cannot fail: the noise covers n_ticks + 1
        ctrl.tick(t, x, v, cmd);
        double* row = rows + static_cast<size_t>(k) * w;
        row[0] = t;
        for (int j = 0; j < n; ++j) {
            const double cmd_r = (x[j] - c.x_m0[j]) * c.inv_beta + c.x_r0[j];
            const double new_r = ideal ? cmd_r : x_r[j] + c.lag * (cmd_r - x_r[j]);
            row[1 + j] = x[j];
            row[1 + n + j] = v[j];
            row[1 + 2 * n + j] = new_r;
            row[1 + 3 * n + j] = k ? (new_r - x_r[j]) * c.rate : 0.0;
            row[1 + 4 * n + j] = cmd.force[j];
            row[1 + 5 * n + j] = u_h[j];
            x_r[j] = new_r;
        }
        row[w - 4] = cmd.active ? 1.0 : 0.0;
        row[w - 3] = cmd.closeness;
        row[w - 2] = cmd.k_perp;
        row[w - 1] = cmd.fault;
        if (out.escaped_k < 0) {
            out.peak = std::max(out.peak, std::sqrt(dot(u_h, u_h, n)));
            if (!cmd.active) out.escaped_k = k;
        }
        if (scene.touches(x_r)) {
            out.outcome = kCollision;
            break;
        }
        double e2 = 0.0;
        for (int j = 0; j < n; ++j) e2 += (x_r[j] - c.goal[j]) * (x_r[j] - c.goal[j]);
        if (e2 <= c.goal_tol2) {
            out.outcome = kGoal;
            break;
        }
        if (op.stopped()) {  // the operator pressed stop (the stop rule)
            out.outcome = kStopped;
            break;
        }
        for (int j = 0; j < n; ++j) u_prev[j] = cmd.force[j];
        dev.step(cmd.force, u_h);
    }
    out.rows = k > c.n_ticks ? c.n_ticks + 1 : k + 1;
    return out;
}

}  // namespace dsguide
