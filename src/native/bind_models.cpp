// Bindings: the LMDS query (the motion model) and the simulated operator's hand.
#include "bind.hpp"
#include "lmds.hpp"
#include "operator.hpp"

using namespace nb::literals;
using dsguide::kMaxDim;

namespace dsguide::bind {

void models(nb::module_& m) {
    using dsguide::LMDSConfig;
    nb::class_<LMDSConfig> lmds_config(m, "LMDSConfig", "The LMDS query's configuration, set field by field (ModulatedDS.native_core builds it).");
    lmds_config.def(nb::init<>())
        .def_prop_rw(
            "X", [](const LMDSConfig& c) { return array_copy(c.X.data(), {size_t(std::max(c.n_points, 0)), size_t(c.dim)}); },
            [](LMDSConfig& c, In2 a) {
                c.X = flat(a);
                c.n_points = static_cast<int>(a.shape(0));
                c.dim = static_cast<int>(a.shape(1));
            })
        .def_prop_rw(
            "P", [](const LMDSConfig& c) { return array_copy(c.P.data(), {size_t(c.p_rows), size_t(c.p_cols)}); },
            [](LMDSConfig& c, In2 a) {
                c.P = flat(a);
                c.p_rows = static_cast<int>(a.shape(0));
                c.p_cols = static_cast<int>(a.shape(1));
            })
        .def_prop_rw(
            "Y", [](const LMDSConfig& c) { return array_copy(c.Y.data(), {c.n_out ? c.Y.size() / size_t(c.n_out) : 0, size_t(c.n_out)}); },
            [](LMDSConfig& c, In2 a) {
                c.Y = flat(a);
                c.n_out = static_cast<int>(a.shape(1));
            })
        .def_prop_rw(
            "unit", [](const LMDSConfig& c) { return c.unit == 1; }, [](LMDSConfig& c, bool on) { c.unit = on; })
        .def_prop_rw(
            "cap_base", [](const LMDSConfig& c) { return c.cap_base == 1; }, [](LMDSConfig& c, bool on) { c.cap_base = on; })
        .def_rw("base_cap", &LMDSConfig::base_cap)
        .def_rw("sf", &LMDSConfig::sf)
        .def_rw("half_inv_l", &LMDSConfig::half_inv_l)
        .def_rw("cut", &LMDSConfig::cut)
        .def_rw("ramp", &LMDSConfig::ramp)
        .def_rw("scale_min", &LMDSConfig::scale_min)
        .def_rw("scale_max", &LMDSConfig::scale_max)
        .def_rw("max_speed", &LMDSConfig::max_speed)
        .def_rw("linear_r2", &LMDSConfig::linear_r2)
        .def_rw("min_angle", &LMDSConfig::min_angle)
        .def_rw("kernel_d2_cut", &LMDSConfig::kernel_d2_cut)
        .def("check", &dsguide::check_lmds_config, "Raise ValueError naming the first unset or inconsistent field.");
    fixed_vector(lmds_config, "attractor", &LMDSConfig::attractor, &LMDSConfig::attractor_len);
    fixed_matrix(lmds_config, "neg_AT", &LMDSConfig::neg_AT, &LMDSConfig::neg_at_rows, &LMDSConfig::neg_at_cols);

    nb::class_<dsguide::LMDSCore>(m, "LMDSCore")
        .def(nb::init<LMDSConfig>(), "config"_a, "The query of a checked configuration (ValueError names an unset field).")
        .def_prop_ro("dim", &dsguide::LMDSCore::dim)
        .def_prop_ro("n_points", &dsguide::LMDSCore::n_points)
        .def(
            "velocity",
            [](dsguide::LMDSCore& c, In1 x) {
                need(x.shape(0) == static_cast<size_t>(c.dim()), "x must have the model's dimension");
                double out[kMaxDim];
                c.velocity(x.data(), out);
                return std::vector<double>(out, out + c.dim());
            },
            "x"_a, "f_r(x) [m/s] for one point.")
        .def(
            "open_loop",
            [](dsguide::LMDSCore& c, In1 x0, double dt, long max_steps, In1 target, double tol) {
                const size_t n = static_cast<size_t>(c.dim());
                need(x0.shape(0) == n && target.shape(0) == n, "x0 and target must have the model's dimension");
                need(dt > 0 && max_steps >= 0 && tol >= 0, "dt positive, max_steps and tol non-negative");
                std::vector<double> out(x0.data(), x0.data() + n);
                double x[kMaxDim], f[kMaxDim];
                for (size_t j = 0; j < n; ++j) x[j] = x0.data()[j];
                for (long k = 0; k < max_steps; ++k) {  // control.path.open_loop_reference's loop, step for step
                    double e2 = 0.0;
                    for (size_t j = 0; j < n; ++j) e2 += (x[j] - target.data()[j]) * (x[j] - target.data()[j]);
                    if (e2 <= tol * tol) break;
                    c.velocity(x, f);
                    for (size_t j = 0; j < n; ++j) out.push_back(x[j] = x[j] + dt * f[j]);
                }
                return owned_array(std::move(out), {out.size() / n, n});
            },
            "x0"_a, "dt"_a, "max_steps"_a, "target"_a, "tol"_a,
            "Euler steps of f_r from x0 until within tol of target or max_steps: the states, shape (K, n).")
        .def(
            "variance",
            [](dsguide::LMDSCore& c, In1 x) {
                need(x.shape(0) == static_cast<size_t>(c.dim()), "x must have the model's dimension");
                return c.variance(x.data());
            },
            "x"_a, "GP predictive variance at one point.")
        .def(
            "query",
            [](dsguide::LMDSCore& c, In1 x) {
                need(x.shape(0) == static_cast<size_t>(c.dim()), "x must have the model's dimension");
                double out[kMaxDim];
                double var = c.query(x.data(), out);
                return nb::make_tuple(std::vector<double>(out, out + c.dim()), var);
            },
            "x"_a, "(f_r(x), variance) of one point, sharing one pass over the near training points.")
        .def(
            "near_count",
            [](dsguide::LMDSCore& c, In1 x) {
                need(x.shape(0) == static_cast<size_t>(c.dim()), "x must have the model's dimension");
                return c.near_count(x.data());
            },
            "x"_a, "How many training points a query at x visits (their rows of P are what it reads).")
        .def(
            "time_query",
            [](dsguide::LMDSCore& c, In1 x, int repeats, int batches) {
                // median seconds of one velocity + variance query, measured in C++
                need(x.shape(0) == static_cast<size_t>(c.dim()), "x must have the model's dimension");
                double xs[kMaxDim], out[kMaxDim];
                return median_seconds(repeats, batches, [&](int r) {
                    for (int j = 0; j < c.dim(); ++j) xs[j] = x.data()[j] + 1e-9 * (r & 7);
                    return c.query(xs, out) + out[0];
                });
            },
            "x"_a, "repeats"_a = 2000, "batches"_a = 15, "Median seconds of one query measured in C++: (wall, thread CPU).");

    nb::class_<dsguide::OperatorCore>(m, "OperatorCore")
        .def(
            "__init__",
            [](dsguide::OperatorCore* self, In2 plan, In1 s, In2 noise, In1 pace, double stiffness, double damping, double speed,
               double lead, double dt, int delay_ticks, double yield, double adapt_time, double yield_force, double cocontraction,
               double cocontraction_time, double cocontraction_max, double stop_radius, double stop_dwell, double noise_at_rest,
               double carry, double rescan_radius, double homing_radius, double homing_speed) {
                const size_t K = plan.shape(0), n = plan.shape(1);
                need(n >= 1 && n <= kMaxDim && K >= 1, "plan must have shape (K, n), K >= 1, n <= 3");
                need_len(s, K, "s");
                need(noise.shape(1) == n && noise.shape(0) >= 1, "noise must have shape (T, n)");
                need(stiffness > 0 && dt > 0 && delay_ticks >= 0 && yield_force > 0, "stiffness, dt and yield_force positive");
                for (size_t i = 1; i < K; ++i) need(s.data()[i] >= s.data()[i - 1], "s must not decrease");
                need(pace.shape(0) == noise.shape(0), "pace must have one entry per row of noise");
                need(cocontraction >= 0 && cocontraction_time > 0 && cocontraction_max >= 1,
                     "cocontraction >= 0, cocontraction_time > 0, cocontraction_max >= 1");
                need(stop_radius >= 0 && stop_dwell > 0, "stop_radius >= 0 and stop_dwell > 0 (inf: never)");
                need(noise_at_rest >= 0 && noise_at_rest <= 1, "noise_at_rest in [0, 1]");
                need(carry >= 0 && carry <= 1, "carry (per tick) in [0, 1]");
                need(rescan_radius >= 0, "rescan_radius >= 0");
                need(homing_radius >= 0 && std::isfinite(homing_radius) && homing_speed >= 0 && std::isfinite(homing_speed),
                     "homing_radius and homing_speed finite, >= 0");
                dsguide::HandConfig c;
                c.dim = static_cast<int>(n);
                c.plan.assign(plan.data(), plan.data() + K * n);
                c.s.assign(s.data(), s.data() + K);
                c.noise.assign(noise.data(), noise.data() + noise.shape(0) * n);
                c.pace.assign(pace.data(), pace.data() + pace.shape(0));
                c.cocontraction = cocontraction;
                c.cocontraction_time = cocontraction_time;
                c.cocontraction_max = cocontraction_max;
                c.stop_radius = stop_radius;
                c.stop_dwell = stop_dwell;
                c.noise_at_rest = noise_at_rest;
                c.carry = carry;
                c.rescan2 = rescan_radius * rescan_radius;
                c.homing2 = homing_radius * homing_radius;
                c.homing_speed = homing_speed;
                c.stiffness = stiffness;
                c.damping = damping;
                c.speed = speed;
                c.lead = lead;
                c.dt = dt;
                c.delay_ticks = delay_ticks;
                c.yield = yield;
                c.adapt_time = adapt_time;
                c.yield_force = yield_force;
                new (self) dsguide::OperatorCore(std::move(c));
            },
            "plan"_a, "s"_a, "noise"_a, "pace"_a, "stiffness"_a, "damping"_a, "speed"_a, "lead"_a, "dt"_a, "delay_ticks"_a,
            "yield_"_a, "adapt_time"_a, "yield_force"_a, "cocontraction"_a, "cocontraction_time"_a, "cocontraction_max"_a,
            "stop_radius"_a, "stop_dwell"_a, "noise_at_rest"_a, "carry"_a, "rescan_radius"_a, "homing_radius"_a = 0.0,
            "homing_speed"_a = 0.0)
        .def_prop_ro("dim", &dsguide::OperatorCore::dim)
        .def_prop_ro("stopped", &dsguide::OperatorCore::stopped)
        .def_prop_ro("ticks", &dsguide::OperatorCore::ticks)
        .def(
            "force",
            [](dsguide::OperatorCore& o, In1 x, In1 v, In1 u_c) {
                const size_t n = static_cast<size_t>(o.dim());
                need(x.shape(0) == n && v.shape(0) == n && u_c.shape(0) == n, "x, v and u_c must have the operator's dimension");
                double out[kMaxDim];
                need(o.force(x.data(), v.data(), u_c.data(), out), "the operator's motor noise is used up (a longer trial)");
                return std::vector<double>(out, out + n);
            },
            "x"_a, "v"_a, "u_c"_a, "The human force this tick [N] (u_c: the controller's force of the previous tick).")
        .def(
            "force_seen",
            [](dsguide::OperatorCore& o, In1 x, In1 v, In1 u_c, In1 seen) {
                const size_t n = static_cast<size_t>(o.dim());
                need(x.shape(0) == n && v.shape(0) == n && u_c.shape(0) == n && seen.shape(0) == n,
                     "x, v, u_c and seen must have the operator's dimension");
                double out[kMaxDim];
                need(o.force(x.data(), v.data(), u_c.data(), out, seen.data()), "the operator's motor noise is used up (a longer trial)");
                return std::vector<double>(out, out + n);
            },
            "x"_a, "v"_a, "u_c"_a, "seen"_a, "force, with the robot seen at seen (master frame; Operator.force's seen).");
}

}  // namespace dsguide::bind
