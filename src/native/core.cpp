// Python bindings of the native core (nanobind). Plain data in and out; the real-time paths
// (HapticLoop's thread) never touch Python objects.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <stdexcept>
#include <string>

#include "common.hpp"
#include "device.hpp"
#include "dhd.hpp"
#include "flow.hpp"
#include "free.hpp"
#include "impedance.hpp"
#include "tank.hpp"
#include "lmds.hpp"
#include "loop.hpp"
#include "operator.hpp"
#include "scene.hpp"
#include "trial.hpp"
#include "vsds.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using dsguide::kMaxDim;

using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using In2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Out1 = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

namespace {

void need(bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("dsguide._core: " + what);
}

void need_len(const In1& a, size_t n, const char* name) {
    need(a.shape(0) == n, std::string(name) + " must have " + std::to_string(n) + " entries");
}

// Config structs cross the boundary by name: each array field has a property whose setter copies an
// ndarray and records its shape (checked when the core is built), each scalar a plain attribute.
template <class A>
std::vector<double> flat(const A& a) {
    return std::vector<double>(a.data(), a.data() + a.size());
}

nb::object array_copy(const double* data, std::initializer_list<size_t> shape);

template <size_t K>
void copy_fixed(double (&dst)[K], const double* src, size_t n) {
    for (size_t j = 0; j < K; ++j) dst[j] = j < n ? src[j] : NAN;
}

nb::tuple flags(const dsguide::Command& cmd) {
    return nb::make_tuple(cmd.active, cmd.closeness, cmd.k_perp, cmd.fault, cmd.saturated);
}

// Tick a controller on its own command, write the force; return (active, closeness, k_perp, fault, saturated).
nb::tuple tick_into(dsguide::ControllerCore& c, double t, const In1& x, const In1& v, Out1& force) {
    const size_t n = static_cast<size_t>(c.dim());
    need(x.shape(0) == n && v.shape(0) == n && force.shape(0) == n, "x, v and force must have the controller's dimension");
    c.tick_last(t, x.data(), v.data());
    const dsguide::Command& cmd = c.last();
    for (size_t j = 0; j < n; ++j) force.data()[j] = cmd.force[j];
    return flags(cmd);
}

// Copy an n-vector the controller computed into an output array of the same length.
void copy_out(const double* src, Out1& out, size_t n, const char* name) {
    need(out.shape(0) == n, std::string(name) + " must have the controller's dimension");
    for (size_t j = 0; j < n; ++j) out.data()[j] = src[j];
}

// The calling thread's CPU time [s] (CLOCK_THREAD_CPUTIME_ID): unlike wall time, it does not count
// the time the thread waited for a CPU on a loaded machine.
double thread_cpu_seconds() {
#ifdef CLOCK_THREAD_CPUTIME_ID
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
#else
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
#endif
}

// Median seconds per call of step(r) over `batches` runs of `repeats` calls, all in C++, in wall
// time and in the thread's CPU time: (wall, cpu). The values step returns are summed so that the
// compiler cannot drop the work.
template <class Step>
nb::tuple median_seconds(int repeats, int batches, Step&& step) {
    need(repeats > 0 && batches > 0, "repeats and batches must be positive");
    std::vector<double> wall(static_cast<size_t>(batches)), cpu(static_cast<size_t>(batches));
    volatile double sink = 0.0;
    for (int b = 0; b < batches; ++b) {
        auto t0 = std::chrono::steady_clock::now();
        double c0 = thread_cpu_seconds();
        double acc = 0.0;
        for (int r = 0; r < repeats; ++r) acc += step(r);
        cpu[static_cast<size_t>(b)] = (thread_cpu_seconds() - c0) / repeats;
        wall[static_cast<size_t>(b)] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / repeats;
        sink = sink + acc;
    }
    std::sort(wall.begin(), wall.end());
    std::sort(cpu.begin(), cpu.end());
    return nb::make_tuple(wall[wall.size() / 2], cpu[cpu.size() / 2]);
}

// HapticLoop(device, ...) for each device the loop drives: Device is built from its Python-side description Spec.
template <class Device, class Spec>
void init_loop(dsguide::HapticLoop* self, const Spec& device, const dsguide::LoopConfig& config) {
    new (self) dsguide::HapticLoop(std::make_unique<Device>(device), config);
}

nb::dict snapshot_dict(const dsguide::Snapshot& s, int n) {
    nb::dict d;
    nb::list x, v, f;
    for (int j = 0; j < n; ++j) {
        x.append(s.x[j]);
        v.append(s.v[j]);
        f.append(s.force[j]);
    }
    d["t"] = s.t;
    d["x"] = x;
    d["v"] = v;
    d["force"] = f;
    d["active"] = s.active != 0.0;
    d["closeness"] = s.closeness;
    d["k_perp"] = s.k_perp;
    d["fault"] = static_cast<int>(s.fault);
    d["tank"] = s.tank;
    d["lateness"] = s.lateness;
    d["ticks"] = static_cast<long>(s.ticks);
    return d;
}

template <class T>
nb::ndarray<nb::numpy, double> owned_array(std::vector<T>&& data, std::initializer_list<size_t> shape) {
    auto* heap = new std::vector<T>(std::move(data));
    nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
    return nb::ndarray<nb::numpy, double>(heap->data(), shape, owner);
}

// A numpy copy, as a plain object (a property getter's reference_internal policy does not apply to it).
nb::object array_copy(const double* data, std::initializer_list<size_t> shape) {
    size_t n = 1;
    for (size_t k : shape) n *= k;
    return nb::cast(owned_array(std::vector<double>(data, data + n), shape), nb::rv_policy::move);
}

}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "dsguide's native core: VSDS tick, simulated device, collision check and the real-time haptic loop";
    m.attr("MAX_DIM") = kMaxDim;
    m.attr("FAULT_OVERRUN") = dsguide::kFaultOverrun;
    m.attr("FAULT_DEVICE") = dsguide::kFaultDevice;

    nb::class_<dsguide::ControllerCore>(m, "ControllerCore", "A controller the real-time loop can tick.")
        .def_prop_ro("dim", &dsguide::ControllerCore::dim)
        .def("reset", &dsguide::ControllerCore::reset);

    using dsguide::VSDSConfig;
    nb::class_<VSDSConfig>(m, "VSDSConfig", "The VSDS tick's configuration, set field by field (dsguide.control.VSDS builds it).")
        .def(nb::init<>())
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
        .def_prop_rw(
            "start", [](const VSDSConfig& c) { return array_copy(c.start, {size_t(c.start_len)}); },
            [](VSDSConfig& c, In1 a) {
                need(a.shape(0) <= kMaxDim, "start has more than 3 entries");
                copy_fixed(c.start, a.data(), a.shape(0));
                c.start_len = static_cast<int>(a.shape(0));
            })
        .def_prop_rw(
            "goal", [](const VSDSConfig& c) { return array_copy(c.goal, {size_t(c.goal_len)}); },
            [](VSDSConfig& c, In1 a) {
                need(a.shape(0) <= kMaxDim, "goal has more than 3 entries");
                copy_fixed(c.goal, a.data(), a.shape(0));
                c.goal_len = static_cast<int>(a.shape(0));
            })
        .def_prop_rw(
            "terminal_K", [](const VSDSConfig& c) { return array_copy(c.terminal_K, {size_t(c.terminal_rows), size_t(c.terminal_cols)}); },
            [](VSDSConfig& c, In2 a) {
                need(a.shape(0) <= kMaxDim && a.shape(1) <= kMaxDim, "terminal_K is larger than 3 x 3");
                copy_fixed(c.terminal_K, a.data(), a.size());
                c.terminal_rows = static_cast<int>(a.shape(0));
                c.terminal_cols = static_cast<int>(a.shape(1));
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

    using dsguide::LMDSConfig;
    nb::class_<LMDSConfig>(m, "LMDSConfig", "The LMDS query's configuration, set field by field (ModulatedDS.native_core builds it).")
        .def(nb::init<>())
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
            "attractor", [](const LMDSConfig& c) { return array_copy(c.attractor, {size_t(c.attractor_len)}); },
            [](LMDSConfig& c, In1 a) {
                need(a.shape(0) <= kMaxDim, "attractor has more than 3 entries");
                copy_fixed(c.attractor, a.data(), a.shape(0));
                c.attractor_len = static_cast<int>(a.shape(0));
            })
        .def_prop_rw(
            "neg_AT", [](const LMDSConfig& c) { return array_copy(c.neg_AT, {size_t(c.neg_at_rows), size_t(c.neg_at_cols)}); },
            [](LMDSConfig& c, In2 a) {
                need(a.shape(0) <= kMaxDim && a.shape(1) <= kMaxDim, "neg_AT is larger than 3 x 3");
                copy_fixed(c.neg_AT, a.data(), a.size());
                c.neg_at_rows = static_cast<int>(a.shape(0));
                c.neg_at_cols = static_cast<int>(a.shape(1));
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

    nb::class_<dsguide::OperatorCore>(m, "OperatorCore")
        .def(
            "__init__",
            [](dsguide::OperatorCore* self, In2 plan, In1 s, In2 noise, double stiffness, double damping, double speed,
               double lead, double dt, int delay_ticks, double yield, double adapt_time, double yield_force) {
                const size_t K = plan.shape(0), n = plan.shape(1);
                need(n >= 1 && n <= kMaxDim && K >= 1, "plan must have shape (K, n), K >= 1, n <= 3");
                need_len(s, K, "s");
                need(noise.shape(1) == n && noise.shape(0) >= 1, "noise must have shape (T, n)");
                need(stiffness > 0 && dt > 0 && delay_ticks >= 0 && yield_force > 0, "stiffness, dt and yield_force positive");
                for (size_t i = 1; i < K; ++i) need(s.data()[i] >= s.data()[i - 1], "s must not decrease");
                dsguide::HandConfig c;
                c.dim = static_cast<int>(n);
                c.plan.assign(plan.data(), plan.data() + K * n);
                c.s.assign(s.data(), s.data() + K);
                c.noise.assign(noise.data(), noise.data() + noise.shape(0) * n);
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
            "plan"_a, "s"_a, "noise"_a, "stiffness"_a, "damping"_a, "speed"_a, "lead"_a, "dt"_a, "delay_ticks"_a, "yield_"_a,
            "adapt_time"_a, "yield_force"_a)
        .def_prop_ro("dim", &dsguide::OperatorCore::dim)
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
            "x"_a, "v"_a, "u_c"_a, "The human force this tick [N] (u_c: the controller's force of the previous tick).");

    m.def(
        "run_trial",
        [](dsguide::ControllerCore& ctrl, const dsguide::DeviceCore& device, const dsguide::OperatorCore& hand,
           const dsguide::SceneCore& scene, double beta, In1 x_r0, In1 x_m0, In1 goal, double goal_tolerance, double rate,
           long n_ticks) {
            const size_t n = static_cast<size_t>(device.dim());
            need(ctrl.dim() == device.dim() && hand.dim() == device.dim() && scene.dim() == device.dim(),
                 "controller, device, operator and scene dimensions differ");
            need_len(x_r0, n, "x_r0");
            need_len(x_m0, n, "x_m0");
            need_len(goal, n, "goal");
            need(beta > 0 && rate > 0 && n_ticks >= 0 && goal_tolerance >= 0, "beta, rate positive; n_ticks, goal_tolerance >= 0");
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
        "n_ticks"_a,
        "One simulated trial with the ideal follower: returns (rows, outcome, escaped_tick, peak_force); outcome 0 timeout, "
        "1 goal, 2 collision; the controller is ticked in place (reset it first), the device and operator are copied.");

    nb::class_<dsguide::DeviceCore>(m, "DeviceCore")
        .def(
            "__init__",
            [](dsguide::DeviceCore* self, int dim, double mass, double friction, double max_force, double rate, In1 lower, In1 upper) {
                need(dim >= 1 && dim <= kMaxDim, "the dimension must be 1 to 3");
                need(mass > 0 && rate > 0 && max_force > 0 && friction >= 0, "mass, rate and max_force must be positive");
                need_len(lower, static_cast<size_t>(dim), "lower");
                need_len(upper, static_cast<size_t>(dim), "upper");
                new (self) dsguide::DeviceCore(dim, mass, friction, max_force, rate, lower.data(), upper.data());
            },
            "dim"_a, "mass"_a, "friction"_a, "max_force"_a, "rate"_a, "lower"_a, "upper"_a)
        .def(
            "reset",
            [](dsguide::DeviceCore& d, In1 x0, In1 v0, double t0) {
                need_len(x0, static_cast<size_t>(d.dim()), "x0");
                need_len(v0, static_cast<size_t>(d.dim()), "v0");
                d.reset(x0.data(), v0.data(), t0);
            },
            "x0"_a, "v0"_a, "t0"_a = 0.0)
        .def(
            "step",
            [](dsguide::DeviceCore& d, In1 fc, In1 fh) {
                need_len(fc, static_cast<size_t>(d.dim()), "u_c");
                need_len(fh, static_cast<size_t>(d.dim()), "u_h");
                d.step(fc.data(), fh.data());
            },
            "u_c"_a, "u_h"_a)
        .def_prop_ro("x", [](const dsguide::DeviceCore& d) { return std::vector<double>(d.x(), d.x() + d.dim()); })
        .def_prop_ro("v", [](const dsguide::DeviceCore& d) { return std::vector<double>(d.v(), d.v() + d.dim()); })
        .def_prop_ro("t", &dsguide::DeviceCore::t)
        .def_prop_ro("faults", &dsguide::DeviceCore::faults);

    nb::class_<dsguide::SceneCore>(m, "SceneCore")
        .def(
            "__init__",
            [](dsguide::SceneCore* self, int dim, In2 boxes, double radius) {
                need(dim >= 1 && dim <= kMaxDim, "the dimension must be 1 to 3");
                need(boxes.shape(1) == static_cast<size_t>(2 * dim), "boxes must have shape (B, 2n): lower then upper corner");
                need(radius >= 0 && std::isfinite(radius), "radius must be finite and non-negative");
                new (self) dsguide::SceneCore(dim, flat(boxes), radius);
            },
            "dim"_a, "boxes"_a, "radius"_a)
        .def_prop_ro("dim", &dsguide::SceneCore::dim)
        .def(
            "touches",
            [](const dsguide::SceneCore& s, In1 p) {
                need_len(p, static_cast<size_t>(s.dim()), "p");
                return s.touches(p.data());
            },
            "p"_a);

    nb::class_<dsguide::DhdConfig>(m, "DhdConfig", "A Force Dimension device for the loop (dsguide.devices.ForceDimensionDevice's parameters).")
        .def(
            "__init__",
            [](dsguide::DhdConfig* self, const std::string& library, int device_id, const std::vector<int>& axes, double max_force,
               In1 lower, In1 upper, double guard_margin, double ramp_s, double hold_stiffness, double hold_damping, double watchdog_s) {
                const size_t n = axes.size();
                need(n >= 1 && n <= kMaxDim, "axes must name 1 to 3 device axes");
                need_len(lower, n, "lower");
                need_len(upper, n, "upper");
                need(max_force > 0 && std::isfinite(max_force), "max_force must be positive");
                dsguide::DhdConfig c;
                c.library = library;
                c.device_id = device_id;
                c.dim = static_cast<int>(n);
                for (size_t j = 0; j < n; ++j) {
                    need(axes[j] >= 0 && axes[j] <= 2, "axes must be device axes 0, 1 or 2");
                    c.axes[j] = axes[j];
                    c.lower[j] = lower.data()[j];
                    c.upper[j] = upper.data()[j];
                }
                c.max_force = max_force;
                c.guard_margin = guard_margin;
                c.ramp_s = ramp_s;
                c.hold_stiffness = hold_stiffness;
                c.hold_damping = hold_damping;
                c.watchdog_s = watchdog_s;
                new (self) dsguide::DhdConfig(c);
            },
            "library"_a, "device_id"_a, "axes"_a, "max_force"_a, "lower"_a, "upper"_a, "guard_margin"_a, "ramp_s"_a, "hold_stiffness"_a,
            "hold_damping"_a, "watchdog_s"_a)
        .def_prop_ro("dim", [](const dsguide::DhdConfig& c) { return c.dim; })
        .def_prop_ro("library", [](const dsguide::DhdConfig& c) { return c.library; });

    m.def(
        "dhd_force",
        [](const dsguide::DhdConfig& c, In1 hold, In1 p, In1 v, In1 f, double ramp) {
            need_len(hold, 3, "hold");
            need_len(p, 3, "p");
            need_len(v, 3, "v");
            need_len(f, static_cast<size_t>(c.dim), "f");
            std::vector<double> applied(static_cast<size_t>(c.dim)), full(3);
            int flags = dsguide::dhd_force(c, hold.data(), p.data(), v.data(), f.data(), ramp, applied.data(), full.data());
            size_t n = applied.size();
            return nb::make_tuple(owned_array(std::move(applied), {n}), owned_array(std::move(full), {3}), flags);
        },
        "config"_a, "hold"_a, "p"_a, "v"_a, "f"_a, "ramp"_a,
        "The force law of the native Force Dimension adapter: (task force commanded, 3-D device force, flags).");

    using dsguide::LoopConfig;
    nb::class_<LoopConfig>(m, "LoopConfig", "The real-time loop's parameters, set by name (dsguide.rt.HapticLoop builds it).")
        .def(nb::init<>())
        .def_rw("rate_hz", &LoopConfig::rate_hz)
        .def_rw("log_capacity", &LoopConfig::log_capacity)
        .def_rw("budget_s", &LoopConfig::budget_s)
        .def_rw("spin_s", &LoopConfig::spin_s)
        .def_rw("rt_spin_s", &LoopConfig::rt_spin_s)
        .def_rw("priority", &LoopConfig::priority)
        .def_rw("cpu", &LoopConfig::cpu)
        .def_prop_rw(
            "require_watchdog", [](const LoopConfig& c) { return c.require_watchdog == 1; },
            [](LoopConfig& c, bool on) { c.require_watchdog = on; })
        .def("check", &dsguide::check_loop_config, "Raise ValueError naming the first unset or invalid field.");

    nb::class_<dsguide::HapticLoop>(m, "HapticLoop")
        .def("__init__", &init_loop<dsguide::SimDevice, dsguide::DeviceCore>, "device"_a, "config"_a)
        .def("__init__", &init_loop<dsguide::DhdDevice, dsguide::DhdConfig>, "device"_a, "config"_a)
        .def("open",
             [](dsguide::HapticLoop& l) {
                 double t = 0.0, x[kMaxDim] = {0, 0, 0}, v[kMaxDim] = {0, 0, 0};
                 {
                     nb::gil_scoped_release release;
                     l.open(t, x, v);
                 }
                 const int n = l.dim();
                 return nb::make_tuple(t, std::vector<double>(x, x + n), std::vector<double>(v, v + n));
             })
        .def_prop_ro("dim", &dsguide::HapticLoop::dim)
        .def_prop_ro("ended", &dsguide::HapticLoop::ended)
        .def_prop_ro("error", &dsguide::HapticLoop::error)
        .def("device_info",
             [](const dsguide::HapticLoop& l) {
                 const dsguide::DeviceIO& d = l.device();
                 nb::dict out;
                 out["hardware"] = d.hardware();
                 out["faults"] = d.faults();
                 out["guarded"] = d.guarded();
                 if (auto* h = dynamic_cast<const dsguide::DhdDevice*>(&d)) {
                     out["system"] = nb::str(h->system());
                     out["has_gripper"] = h->has_gripper();
                     out["watchdog_active"] = h->watchdog_active();
                     out["open"] = h->is_open();
                 }
                 return out;
             })
        .def(
            "set_controller", [](dsguide::HapticLoop& l, const dsguide::ControllerCore* c) { l.set_controller(c); },
            "controller"_a.none())
        .def(
            "set_hand",
            [](dsguide::HapticLoop& l, In1 target, double k, double b) {
                need_len(target, static_cast<size_t>(l.dim()), "target");
                for (size_t j = 0; j < target.shape(0); ++j) need(std::isfinite(target.data()[j]), "target must be finite");
                need(std::isfinite(k) && std::isfinite(b) && k >= 0 && b >= 0, "stiffness and damping must be finite and non-negative");
                nb::gil_scoped_release release;  // it may wait for another writer (never for the loop)
                l.set_hand(target.data(), k, b);
            },
            "target"_a, "stiffness"_a, "damping"_a)
        .def("release_hand", &dsguide::HapticLoop::release_hand)
        .def(
            "set_operator", [](dsguide::HapticLoop& l, const dsguide::OperatorCore* op) { l.set_operator(op); }, "operator"_a.none())
        .def("start", &dsguide::HapticLoop::start, nb::call_guard<nb::gil_scoped_release>())
        .def("stop", &dsguide::HapticLoop::stop, nb::call_guard<nb::gil_scoped_release>())
        .def_prop_ro("running", &dsguide::HapticLoop::running)
        .def_prop_ro("width", &dsguide::HapticLoop::width)
        .def_prop_ro("period", &dsguide::HapticLoop::period)
        .def("snapshot", [](const dsguide::HapticLoop& l) { return snapshot_dict(l.snapshot(), l.dim()); })
        .def_prop_ro("available", &dsguide::HapticLoop::available, "Log rows written and not drained yet.")
        .def(
            "drain",
            [](dsguide::HapticLoop& l, size_t max_rows) {
                const size_t w = static_cast<size_t>(l.width());
                std::vector<double> rows(std::min(max_rows, l.available()) * w);  // sized by the rows there are
                size_t got = l.drain(rows.data(), rows.size() / w);
                rows.resize(got * w);
                return owned_array(std::move(rows), {got, w});
            },
            "max_rows"_a)
        .def("stats",
             [](const dsguide::HapticLoop& l) {
                 auto s = l.stats();
                 nb::dict d;
                 d["ticks"] = s.ticks;
                 d["overruns"] = s.overruns;
                 d["watchdog_trips"] = s.watchdog_trips;
                 d["dropped_rows"] = s.dropped_rows;
                 d["log_capacity"] = s.log_capacity;
                 d["priority"] = s.priority;
                 d["priority_error"] = nb::str(s.priority_error ? std::strerror(s.priority_error) : "");
                 d["cpu"] = s.cpu;
                 d["cpu_error"] = nb::str(s.cpu_error ? std::strerror(s.cpu_error) : "");
                 return d;
             })
        .def("lateness", [](const dsguide::HapticLoop& l) {
            auto v = l.lateness();
            size_t n = v.size();
            return owned_array(std::move(v), {n});
        });
}
