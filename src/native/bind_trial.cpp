// Bindings: one simulated trial run in the core.
#include "bind.hpp"
#include "device.hpp"
#include "operator.hpp"
#include "scene.hpp"
#include "trial.hpp"

using namespace nb::literals;
using dsguide::kMaxDim;

namespace dsguide::bind {

void trial(nb::module_& m) {
    m.def(
        "run_trial",
        [](dsguide::ControllerCore& ctrl, const dsguide::DeviceCore& device, const dsguide::OperatorCore& hand,
           const dsguide::SceneCore& scene, double beta, In1 x_r0, In1 x_m0, In1 goal, double goal_tolerance, double rate,
           long n_ticks, double lag) {
            const size_t n = static_cast<size_t>(device.dim());
            need(ctrl.dim() == device.dim() && hand.dim() == device.dim() && scene.dim() == device.dim(),
                 "controller, device, operator and scene dimensions differ");
            need_len(x_r0, n, "x_r0");
            need_len(x_m0, n, "x_m0");
            need_len(goal, n, "goal");
            need(beta > 0 && rate > 0 && n_ticks >= 0 && goal_tolerance >= 0, "beta, rate positive; n_ticks, goal_tolerance >= 0");
            need(lag > 0 && lag <= 1, "lag (the robot's step toward its command per tick) in (0, 1]");
            need(hand.capacity() >= n_ticks + 1 && hand.ticks() == 0, "the operator must be fresh, with noise for n_ticks + 1 ticks");
            dsguide::TrialConfig c;
            c.inv_beta = 1.0 / beta;
            for (size_t j = 0; j < n; ++j) {
                c.x_r0[j] = x_r0.data()[j];
                c.x_m0[j] = x_m0.data()[j];
                c.goal[j] = goal.data()[j];
            }
            c.goal_tol2 = goal_tolerance * goal_tolerance;
            c.rate = rate;
            c.n_ticks = n_ticks;
            c.lag = lag;
            dsguide::DeviceCore dev(device);
            const double zero[kMaxDim] = {0, 0, 0};
            dev.reset(c.x_m0, zero, 0.0);
            dsguide::OperatorCore op(hand);
            const size_t w = static_cast<size_t>(dsguide::trial_width(device.dim()));
            std::vector<double> rows(static_cast<size_t>(n_ticks + 1) * w);
            dsguide::TrialOut out;
            {
                nb::gil_scoped_release unlocked;  // nothing below touches a Python object
                out = dsguide::run_trial(c, ctrl, dev, op, scene, rows.data());
            }
            rows.resize(static_cast<size_t>(out.rows) * w);
            return nb::make_tuple(owned_array(std::move(rows), {static_cast<size_t>(out.rows), w}), out.outcome, out.escaped_k,
                                  out.peak);
        },
        "controller"_a, "device"_a, "operator"_a, "scene"_a, "beta"_a, "x_r0"_a, "x_m0"_a, "goal"_a, "goal_tolerance"_a, "rate"_a,
        "n_ticks"_a, "lag"_a = 1.0,
        "One simulated trial (lag 1: the ideal follower; below: a first-order lagging robot the operator watches): returns (rows, outcome, escaped_tick, peak_force); outcome 0 timeout, "
        "1 goal, 2 collision, 3 stopped; the controller is ticked in place (reset it first), the device and operator are copied.");
}

}  // namespace dsguide::bind
