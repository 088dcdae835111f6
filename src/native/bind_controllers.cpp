// Bindings: the controllers the loop ticks (VSDS and its timer, flow, open-loop impedance, energy tank, free mode).
#include "bind.hpp"
#include "flow.hpp"
#include "free.hpp"
#include "impedance.hpp"
#include "lmds.hpp"
#include "tank.hpp"
#include "vsds.hpp"

using namespace nb::literals;
using dsguide::kMaxDim;

namespace dsguide::bind {

void controllers(nb::module_& m) {
    nb::class_<dsguide::ControllerCore>(m, "ControllerCore", "A controller the real-time loop can tick.")
        .def_prop_ro("dim", &dsguide::ControllerCore::dim)
        .def("reset", &dsguide::ControllerCore::reset);

    using dsguide::VSDSConfig;
    nb::class_<VSDSConfig> vsds_config(m, "VSDSConfig", "The VSDS tick's configuration, set field by field (dsguide.control.VSDS builds it).");
    vsds_config.def(nb::init<>())
        .def_prop_rw(
            "centers", [](const VSDSConfig& c) { return array_copy(c.centers.data(), {size_t(c.n_attractors), size_t(c.dim)}); },
            [](VSDSConfig& c, In2 a) {
                c.centers = flat(a);
                c.n_attractors = static_cast<int>(a.shape(0));
                c.dim = static_cast<int>(a.shape(1));
            })
        .def_prop_rw(
            "neg_half_inv_w2", [](const VSDSConfig& c) { return array_copy(c.neg_half_inv_w2.data(), {c.neg_half_inv_w2.size()}); },
            [](VSDSConfig& c, In1 a) { c.neg_half_inv_w2 = flat(a); })
        .def_prop_rw(
            "G", [](const VSDSConfig& c) { return array_copy(c.G.data(), {size_t(c.g_rows), size_t(c.g_cols)}); },
            [](VSDSConfig& c, In2 a) {
                c.G = flat(a);
                c.g_rows = static_cast<int>(a.shape(0));
                c.g_cols = static_cast<int>(a.shape(1));
            })
        .def_rw("start_radius", &VSDSConfig::start_radius)
        .def_rw("start_floor", &VSDSConfig::start_floor)
        .def_rw("asin_term", &VSDSConfig::asin_term)
        .def_rw("neg_half_inv_t2", &VSDSConfig::neg_half_inv_t2)
        .def_prop_rw(
            "terminal_on", [](const VSDSConfig& c) { return c.terminal_on == 1; }, [](VSDSConfig& c, bool on) { c.terminal_on = on; })
        .def_rw("d_along", &VSDSConfig::d_along)
        .def_rw("d_perp", &VSDSConfig::d_perp)
        .def_rw("blend_force", &VSDSConfig::blend_force)
        .def_prop_rw(
            "tunnel_on", [](const VSDSConfig& c) { return c.tunnel_on == 1; }, [](VSDSConfig& c, bool on) { c.tunnel_on = on; })
        .def_rw("threshold", &VSDSConfig::threshold)
        .def_rw("max_force", &VSDSConfig::max_force)
        .def("check", &dsguide::check_vsds_config, "Raise ValueError naming the first unset or inconsistent field.");
    fixed_vector(vsds_config, "start", &VSDSConfig::start, &VSDSConfig::start_len);
    fixed_vector(vsds_config, "goal", &VSDSConfig::goal, &VSDSConfig::goal_len);
    fixed_matrix(vsds_config, "terminal_K", &VSDSConfig::terminal_K, &VSDSConfig::terminal_rows, &VSDSConfig::terminal_cols);

    nb::class_<dsguide::VSDSCore, dsguide::ControllerCore>(m, "VSDSCore")
        .def(nb::init<VSDSConfig>(), "config"_a, "The tick of a checked configuration (ValueError names an unset field).")
        .def_prop_rw("latched", &dsguide::VSDSCore::latched, &dsguide::VSDSCore::set_latched)
        .def(
            "tick",
            [](dsguide::VSDSCore& c, double t, In1 x, In1 v, Out1 force, Out1 spring, Out1 damp) {
                nb::tuple out = tick_into(c, t, x, v, force);
                copy_out(c.spring(), spring, static_cast<size_t>(c.dim()), "spring");
                copy_out(c.damping(), damp, static_cast<size_t>(c.dim()), "damping");
                return out;
            },
            "t"_a, "x"_a, "v"_a, "force"_a, "spring"_a, "damping"_a,
            "One tick: writes force, spring and damping [N]; returns (active, closeness, k_perp, fault, saturated).");

    m.def(
        "time_vsds_tick",
        [](dsguide::VSDSCore core, In1 x, In1 v, int repeats, int batches) {
            // median seconds per tick, all in C++ (the loop's cost); a copy of the core is ticked
            need(x.shape(0) == static_cast<size_t>(core.dim()) && v.shape(0) == x.shape(0), "x and v must match the controller");
            double xs[kMaxDim], vs[kMaxDim];
            dsguide::Command cmd;
            return median_seconds(repeats, batches, [&](int r) {
                for (int j = 0; j < core.dim(); ++j) {
                    xs[j] = x.data()[j] + 1e-9 * (r & 7);  // not the same input every time
                    vs[j] = v.data()[j];
                }
                core.tick(1e-3 * r, xs, vs, cmd);
                return cmd.force[0];
            });
        },
        "core"_a, "x"_a, "v"_a, "repeats"_a = 20000, "batches"_a = 15,
        "Median seconds per VSDS tick measured in C++, (wall, thread CPU) (a copy of the core is ticked).");

    nb::class_<dsguide::FlowCore, dsguide::ControllerCore>(m, "FlowCore")
        .def(
            "__init__",
            [](dsguide::FlowCore* self, const dsguide::LMDSCore& ds, double beta, In1 x_r0, In1 x_m0, double g_along, double g_perp,
               double max_force) {
                need_len(x_r0, static_cast<size_t>(ds.dim()), "x_r0");
                need_len(x_m0, static_cast<size_t>(ds.dim()), "x_m0");
                need(beta > 0 && max_force > 0 && g_along >= 0 && g_perp >= 0, "beta and max_force positive, gains non-negative");
                new (self) dsguide::FlowCore(ds, beta, x_r0.data(), x_m0.data(), g_along, g_perp, max_force);
            },
            "ds"_a, "beta"_a, "x_r0"_a, "x_m0"_a, "g_along"_a, "g_perp"_a, "max_force"_a)
        .def(
            "tick",
            [](dsguide::FlowCore& c, double t, In1 x, In1 v, Out1 force, Out1 desired) {
                nb::tuple out = tick_into(c, t, x, v, force);
                copy_out(c.desired_velocity(), desired, static_cast<size_t>(c.dim()), "desired_velocity");
                return out;
            },
            "t"_a, "x"_a, "v"_a, "force"_a, "desired_velocity"_a,
            "One tick: writes the force and v_d [N, m/s]; returns (active, closeness, k_perp, fault, saturated).");

    nb::class_<dsguide::ImpedanceCore, dsguide::ControllerCore>(m, "ImpedanceCore")
        .def(
            "__init__",
            [](dsguide::ImpedanceCore* self, In2 reference, In2 directions, double rate, double t0, double k_along, double k_perp,
               double d_along, double d_perp, double max_force) {
                const size_t K = reference.shape(0), n = reference.shape(1);
                need(n >= 1 && n <= kMaxDim && K >= 1, "reference must have shape (K, n), K >= 1, n <= 3");
                need(directions.shape(0) == K && directions.shape(1) == n, "directions must have the shape of reference");
                need(rate > 0 && max_force > 0, "rate and max_force must be positive");
                new (self) dsguide::ImpedanceCore(static_cast<int>(n), std::vector<double>(reference.data(), reference.data() + K * n),
                                                  std::vector<double>(directions.data(), directions.data() + K * n), rate, t0,
                                                  k_along, k_perp, d_along, d_perp, max_force);
            },
            "reference"_a, "directions"_a, "rate"_a, "t0"_a, "k_along"_a, "k_perp"_a, "d_along"_a, "d_perp"_a, "max_force"_a)
        .def(
            "tick",
            [](dsguide::ImpedanceCore& c, double t, In1 x, In1 v, Out1 force) { return tick_into(c, t, x, v, force); },
            "t"_a, "x"_a, "v"_a, "force"_a, "One tick: writes the force [N]; returns (active, closeness, k_perp, fault, saturated).");

    nb::class_<dsguide::TankCore, dsguide::ControllerCore>(m, "TankCore")
        .def(
            "__init__",
            [](dsguide::TankCore* self, const dsguide::VSDSCore& vsds, double initial, double maximum, double low, double mass,
               double rate, double max_force, In1 x_m0, double t0) {
                need_len(x_m0, static_cast<size_t>(vsds.dim()), "x_m0");
                need(low > 0 && 2 * low <= maximum && initial >= 0 && initial <= maximum && mass > 0 && rate > 0,
                     "need 0 < low, 2 low <= maximum, 0 <= initial <= maximum, positive mass and rate");
                new (self) dsguide::TankCore(vsds, initial, maximum, low, mass, rate, max_force, x_m0.data(), t0);
            },
            "vsds"_a, "initial"_a, "maximum"_a, "low"_a, "mass"_a, "rate"_a, "max_force"_a, "x_m0"_a, "t0"_a)
        .def_prop_ro("level", &dsguide::TankCore::level)
        .def_prop_ro("injected", &dsguide::TankCore::injected)
        .def_prop_ro("gamma", &dsguide::TankCore::gamma)
        .def(
            "tick",
            [](dsguide::TankCore& c, double t, In1 x, In1 v, Out1 force) { return tick_into(c, t, x, v, force); },
            "t"_a, "x"_a, "v"_a, "force"_a, "One tick: writes the force [N]; returns (active, closeness, k_perp, fault, saturated).");

    nb::class_<dsguide::FreeCore, dsguide::ControllerCore>(m, "FreeCore")
        .def(nb::init<int>(), "dim"_a)
        .def(
            "tick",
            [](dsguide::FreeCore& c, double t, In1 x, In1 v, Out1 force) { return tick_into(c, t, x, v, force); },
            "t"_a, "x"_a, "v"_a, "force"_a, "One tick: zero force; returns (active, closeness, k_perp, fault, saturated).");
}

}  // namespace dsguide::bind
