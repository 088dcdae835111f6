// Bindings: the real-time loop (its named configuration and its thread-safe interface).
#include "bind.hpp"
#include "device.hpp"
#include "dhd.hpp"
#include "loop.hpp"

using namespace nb::literals;
using dsguide::kMaxDim;

namespace dsguide::bind {

void loop(nb::module_& m) {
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

}  // namespace dsguide::bind
