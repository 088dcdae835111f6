// Bindings: the simulated master, the scene's collision check, the Force Dimension device's configuration and force law.
#include "bind.hpp"
#include "device.hpp"
#include "dhd.hpp"
#include "scene.hpp"

using namespace nb::literals;
using dsguide::kMaxDim;

namespace dsguide::bind {

void devices(nb::module_& m) {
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
}

}  // namespace dsguide::bind
