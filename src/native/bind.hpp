// Shared by the binding files of the native core (bind_*.cpp, core.cpp): the array types, argument
// checks, result conversions and the core's own timers. Every binding checks its arguments here.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <stdexcept>
#include <string>
#include <vector>

#include "common.hpp"
#include "loop.hpp"

namespace nb = nanobind;

namespace dsguide::bind {

using dsguide::kMaxDim;

using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using In2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Out1 = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;


inline void need(bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("dsguide._core: " + what);
}

inline void need_len(const In1& a, size_t n, const char* name) {
    need(a.shape(0) == n, std::string(name) + " must have " + std::to_string(n) + " entries");
}

// Config structs cross the boundary by name: each array field has a property whose setter copies an
// ndarray and records its shape (checked when the core is built), each scalar a plain attribute.
template <class A>
std::vector<double> flat(const A& a) {
    return std::vector<double>(a.data(), a.data() + a.size());
}


template <size_t K>
void copy_fixed(double (&dst)[K], const double* src, size_t n) {
    for (size_t j = 0; j < K; ++j) dst[j] = j < n ? src[j] : NAN;
}

inline nb::tuple flags(const dsguide::Command& cmd) {
    return nb::make_tuple(cmd.active, cmd.closeness, cmd.k_perp, cmd.fault, cmd.saturated);
}

// Tick a controller on its own command, write the force; return (active, closeness, k_perp, fault, saturated).
inline nb::tuple tick_into(dsguide::ControllerCore& c, double t, const In1& x, const In1& v, Out1& force) {
    const size_t n = static_cast<size_t>(c.dim());
    need(x.shape(0) == n && v.shape(0) == n && force.shape(0) == n, "x, v and force must have the controller's dimension");
    c.tick_last(t, x.data(), v.data());
    const dsguide::Command& cmd = c.last();
    for (size_t j = 0; j < n; ++j) force.data()[j] = cmd.force[j];
    return flags(cmd);
}

// Copy an n-vector the controller computed into an output array of the same length.
inline void copy_out(const double* src, Out1& out, size_t n, const char* name) {
    need(out.shape(0) == n, std::string(name) + " must have the controller's dimension");
    for (size_t j = 0; j < n; ++j) out.data()[j] = src[j];
}

// The calling thread's CPU time [s] (CLOCK_THREAD_CPUTIME_ID): unlike wall time, it does not count
// the time the thread waited for a CPU on a loaded machine.
inline double thread_cpu_seconds() {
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

inline nb::dict snapshot_dict(const dsguide::Snapshot& s, int n) {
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
inline nb::object array_copy(const double* data, std::initializer_list<size_t> shape) {
    size_t n = 1;
    for (size_t k : shape) n *= k;
    return nb::cast(owned_array(std::vector<double>(data, data + n), shape), nb::rv_policy::move);
}


// A config struct's fixed-size vector field (at most kMaxDim values) and the length it records: a
// property whose setter copies an ndarray (the rest NaN) and whose getter returns a numpy copy.
template <class C>
void fixed_vector(nb::class_<C>& cls, const char* name, double (C::*field)[kMaxDim], int C::*len) {
    std::string what = std::string(name) + " has more than 3 entries";
    cls.def_prop_rw(
        name, [field, len](const C& c) { return array_copy(c.*field, {size_t(c.*len)}); },
        [field, len, what](C& c, In1 a) {
            need(a.shape(0) <= kMaxDim, what);
            copy_fixed(c.*field, a.data(), a.shape(0));
            c.*len = static_cast<int>(a.shape(0));
        });
}

// The same for a fixed-size matrix field (at most kMaxDim x kMaxDim) and its recorded rows and columns.
template <class C>
void fixed_matrix(nb::class_<C>& cls, const char* name, double (C::*field)[kMaxDim * kMaxDim], int C::*rows, int C::*cols) {
    std::string what = std::string(name) + " is larger than 3 x 3";
    cls.def_prop_rw(
        name, [field, rows, cols](const C& c) { return array_copy(c.*field, {size_t(c.*rows), size_t(c.*cols)}); },
        [field, rows, cols, what](C& c, In2 a) {
            need(a.shape(0) <= kMaxDim && a.shape(1) <= kMaxDim, what);
            copy_fixed(c.*field, a.data(), a.size());
            c.*rows = static_cast<int>(a.shape(0));
            c.*cols = static_cast<int>(a.shape(1));
        });
}

// One function per topic, called by NB_MODULE in core.cpp (the order registers base classes first).
void models(nb::module_& m);       // bind_models.cpp: LMDSConfig, LMDSCore, OperatorCore
void controllers(nb::module_& m);  // bind_controllers.cpp: the ControllerCore family and the VSDS timer
void devices(nb::module_& m);      // bind_devices.cpp: DeviceCore, SceneCore, DhdConfig, dhd_force
void loop(nb::module_& m);         // bind_loop.cpp: LoopConfig, HapticLoop
void trial(nb::module_& m);        // bind_trial.cpp: run_trial

}  // namespace dsguide::bind
