// The devices the real-time loop drives: the simulated master (DeviceCore) and a Force Dimension
// device through the vendor's C SDK (libdhd, or libdrd which contains it), loaded with dlopen at
// open(), so the core neither links against nor needs the SDK. The DHD adapter is the native twin of
// dsguide.devices.ForceDimensionDevice (+ dsguide.devices.Device's guard) and is tested equal to it:
// the same saturation, workspace guard, spring on the unused axes, ramp and force limit.
// open() and close() run in the caller's thread; read() and write() in the loop's tick, where they
// call the SDK and nothing else (no allocation, no lock, no Python). A failed SDK call in a tick
// leaves zero force and forces disabled (emergency()) and the loop ends.
#pragma once

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>

#ifdef __unix__
#include <dlfcn.h>
#endif

#include "common.hpp"
#include "device.hpp"

namespace dsguide {

// What the loop needs of a device. dim() task dimensions; read() the state a tick computes from;
// write() the controller force (and, simulated, the hand's); logged() the state the log row records.
class DeviceIO {
  public:
    virtual ~DeviceIO() = default;
    virtual int dim() const = 0;
    virtual bool hardware() const = 0;
    virtual const char* name() const = 0;  // as the Python adapter names it (error messages)
    virtual void open() {}
    virtual void arm() {}  // just before the first tick (the firmware watchdog, the force ramp)
    virtual void close() {}
    virtual bool read(double& t, double* x, double* v) = 0;
    virtual bool write(const double* f, const double* uh, double* applied) = 0;
    virtual void logged(double& t, double* x, double* v) const = 0;
    virtual void zero() {}  // exactly zero force (the loop's last command)
    virtual void emergency() {}
    virtual const char* error() const { return ""; }
    virtual long faults() const { return 0; }
    virtual long guarded() const { return 0; }
    virtual bool watchdog_active() const { return false; }  // the device's own watchdog cuts forces if the loop stalls
};

// The simulated master: a tick computes from the state before the step and logs the state after it
// (as the simulated trial does).
class SimDevice final : public DeviceIO {
  public:
    explicit SimDevice(const DeviceCore& core) : core_(core) {}
    int dim() const override { return core_.dim(); }
    bool hardware() const override { return false; }
    const char* name() const override { return "simulated master"; }
    bool read(double& t, double* x, double* v) override {
        logged(t, x, v);
        return true;
    }
    bool write(const double* f, const double* uh, double* applied) override {
        core_.step(f, uh);
        for (int j = 0; j < core_.dim(); ++j) applied[j] = f[j];
        faults_.store(core_.faults(), std::memory_order_relaxed);
        return true;
    }
    void logged(double& t, double* x, double* v) const override {
        t = core_.t();
        for (int j = 0; j < core_.dim(); ++j) {
            x[j] = core_.x()[j];
            v[j] = core_.v()[j];
        }
    }
    long faults() const override { return faults_.load(std::memory_order_relaxed); }

  private:
    DeviceCore core_;
    std::atomic<long> faults_{0};  // read by other threads while the loop runs
};

// The parameters of a Force Dimension device: ForceDimensionDevice's, every one set from Python
// (ForceDimensionDevice.native_config; its defaults are the only ones).
struct DhdConfig {
    std::string library;  // the SDK's shared library
    int device_id = -1;   // dhdOpenID(device_id); -1: dhdOpen (the first device found)
    int dim = 0;
    int axes[kMaxDim] = {0, 0, 0};  // device axis of each task dimension
    double max_force = 0.0;
    double lower[kMaxDim] = {0, 0, 0}, upper[kMaxDim] = {0, 0, 0};  // the task axes' workspace [m]
    double guard_margin = 0.0;
    double ramp_s = 0.0, hold_stiffness = 0.0, hold_damping = 0.0, watchdog_s = 0.0;
};

// The pure force law (tested against the Python adapter): from the task force f and the device's
// 3-D position p and velocity v, the task force actually commanded (saturated and guarded, into
// applied) and the 3-D force sent to the device (the held axes' spring, the ramp, the limit).
// Returns the flags: 1 a non-finite force was zeroed, 2 the workspace guard changed it.
inline int dhd_force(const DhdConfig& c, const double* hold, const double* p, const double* v, const double* f, double ramp,
                     double* applied, double* full) {
    const int n = c.dim;
    for (int j = 0; j < n; ++j) applied[j] = f[j];
    int flags = limit_device_force(applied, n, c.max_force) < 0 ? 1 : 0;
    for (int j = 0; j < n; ++j) {
        double x = p[c.axes[j]];
        bool out_low = x < c.lower[j] - c.guard_margin, out_high = x > c.upper[j] + c.guard_margin;
        if ((out_low && applied[j] < 0.0) || (out_high && applied[j] > 0.0)) {
            applied[j] = 0.0;
            flags |= 2;
        }
    }
    for (int k = 0; k < 3; ++k) full[k] = -c.hold_stiffness * (p[k] - hold[k]) - c.hold_damping * v[k];
    for (int j = 0; j < n; ++j) full[c.axes[j]] = applied[j];
    if (c.ramp_s > 0.0) {
        double r = std::min(1.0, ramp);
        for (int k = 0; k < 3; ++k) full[k] *= r;
    }
    double m = std::sqrt(full[0] * full[0] + full[1] * full[1] + full[2] * full[2]);
    if (m > c.max_force) {
        double s = c.max_force / m;
        for (int k = 0; k < 3; ++k) full[k] *= s;
    }
    return flags;
}

class DhdDevice final : public DeviceIO {
  public:
    explicit DhdDevice(const DhdConfig& config) : c_(config) { std::snprintf(system_, sizeof system_, "%s", ""); }
    ~DhdDevice() override {
        close();
#ifdef __unix__
        if (lib_) dlclose(lib_);
#endif
    }
    DhdDevice(const DhdDevice&) = delete;
    DhdDevice& operator=(const DhdDevice&) = delete;

    int dim() const override { return c_.dim; }
    bool hardware() const override { return true; }
    const char* name() const override { return "Force Dimension device"; }

    void open() override {
        if (id_ >= 0) return;
        load();
        error_[0] = '\0';
        int id = c_.device_id >= 0 ? open_id_(static_cast<char>(c_.device_id)) : open_();
        if (id < 0) throw std::runtime_error(failure("opening the device (is it connected, powered and not in use?)"));
        id_ = id;
        const char* name = system_name_ ? system_name_(dev()) : nullptr;
        std::snprintf(system_, sizeof system_, "%s", name ? name : "");
        has_gripper_ = has_gripper_fn_ ? has_gripper_fn_(dev()) : false;
        const char* what = nullptr;
        if (gravity_(true, dev()) < 0) {
            what = "enabling gravity compensation";
        } else if (set_force_(0.0, 0.0, 0.0, dev()) < 0) {
            what = "writing zero force";
        } else if (enable_force_(true, dev()) < 0) {
            what = "enabling forces";
        } else if (get_position_(&p_[0], &p_[1], &p_[2], dev()) < 0 || get_velocity_(&v_[0], &v_[1], &v_[2], dev()) < 0) {
            what = "reading the position";
        }
        if (what) {
            std::string msg = failure(what);
            close_(dev());
            id_ = -1;
            throw std::runtime_error(msg);
        }
        for (int k = 0; k < 3; ++k) hold_[k] = p_[k];
        t0_ = clock::now();
        armed_at_ = t0_;
        watchdog_active_ = false;
    }

    // The firmware watchdog (without a new force for watchdog_s the device cuts its forces) and the
    // start of the force ramp, just before the loop's first tick.
    void arm() override {
        if (id_ < 0) return;
        if (c_.watchdog_s > 0.0 && set_watchdog_) {
            long units = std::min(255L, std::max(1L, std::lround(c_.watchdog_s / 125e-6)));  // forcedimension.watchdog_units
            watchdog_active_ = set_watchdog_(static_cast<unsigned char>(units), dev()) >= 0;
        }
        armed_at_ = clock::now();
    }

    // Zero force, forces off, device released (idempotent; failures are kept in error()).
    void close() override {
        if (id_ < 0) return;
        if (set_force_(0.0, 0.0, 0.0, dev()) < 0 && error_[0] == '\0') set_failure("writing zero force on close");
        enable_force_(false, dev());
        close_(dev());
        id_ = -1;
    }

    bool read(double& t, double* x, double* v) override {
        if (get_position_(&p_[0], &p_[1], &p_[2], dev()) < 0) return fail_in_tick("reading the position");
        if (get_velocity_(&v_[0], &v_[1], &v_[2], dev()) < 0) return fail_in_tick("reading the velocity");
        t = std::chrono::duration<double>(clock::now() - t0_).count();
        for (int j = 0; j < c_.dim; ++j) {
            x[j] = p_[c_.axes[j]];
            v[j] = v_[c_.axes[j]];
        }
        t_ = t;
        return true;
    }

    bool write(const double* f, const double*, double* applied) override {
        double ramp = c_.ramp_s > 0.0 ? std::chrono::duration<double>(clock::now() - armed_at_).count() / c_.ramp_s : 1.0;
        double full[3];
        int flags = dhd_force(c_, hold_, p_, v_, f, ramp, applied, full);
        if (flags & 1) faults_.fetch_add(1, std::memory_order_relaxed);
        if (flags & 2) guarded_.fetch_add(1, std::memory_order_relaxed);
        if (set_force_(full[0], full[1], full[2], dev()) < 0) return fail_in_tick("writing the force");
        return true;
    }

    void logged(double& t, double* x, double* v) const override {
        t = t_;
        for (int j = 0; j < c_.dim; ++j) {
            x[j] = p_[c_.axes[j]];
            v[j] = v_[c_.axes[j]];
        }
    }

    void zero() override {
        if (id_ >= 0 && set_force_(0.0, 0.0, 0.0, dev()) < 0 && error_[0] == '\0') set_failure("writing zero force");
    }

    // After a failed call: zero force and forces disabled (best effort; the first error is kept).
    void emergency() override {
        if (id_ < 0) return;
        set_force_(0.0, 0.0, 0.0, dev());
        enable_force_(false, dev());
    }

    const char* error() const override { return error_; }
    long faults() const override { return faults_.load(std::memory_order_relaxed); }
    long guarded() const override { return guarded_.load(std::memory_order_relaxed); }
    const char* system() const { return system_; }
    bool has_gripper() const { return has_gripper_; }
    bool watchdog_active() const override { return watchdog_active_; }
    bool is_open() const { return id_ >= 0; }

  private:
    using clock = std::chrono::steady_clock;
    using OpenFn = int (*)();
    using IdFn = int (*)(char);
    using Vec3Fn = int (*)(double*, double*, double*, char);
    using ForceFn = int (*)(double, double, double, char);
    using BoolFn = int (*)(bool, char);
    using WatchdogFn = int (*)(unsigned char, char);
    using TextFn = const char* (*)();
    using NameFn = const char* (*)(char);
    using HasFn = bool (*)(char);

    template <class F>
    F symbol(const char* name, bool required) {
#ifdef __unix__
        void* p = dlsym(lib_, name);
#else
        void* p = nullptr;
#endif
        if (!p && required)
            throw std::runtime_error("Force Dimension device: " + c_.library + " has no " + name + " (not the Force Dimension SDK?)");
        return reinterpret_cast<F>(p);
    }

    void load() {
        if (lib_) return;
#ifdef __unix__
        lib_ = dlopen(c_.library.c_str(), RTLD_NOW | RTLD_LOCAL);
        if (!lib_) {
            const char* why = dlerror();
            throw std::runtime_error("Force Dimension device: cannot load the SDK (" + std::string(why ? why : c_.library) + ")");
        }
#else
        throw std::runtime_error("Force Dimension device: the native adapter loads the SDK with dlopen (Linux, macOS)");
#endif
        open_ = symbol<OpenFn>("dhdOpen", true);
        open_id_ = symbol<IdFn>("dhdOpenID", true);
        close_ = symbol<IdFn>("dhdClose", true);
        get_position_ = symbol<Vec3Fn>("dhdGetPosition", true);
        get_velocity_ = symbol<Vec3Fn>("dhdGetLinearVelocity", true);
        set_force_ = symbol<ForceFn>("dhdSetForce", true);
        enable_force_ = symbol<BoolFn>("dhdEnableForce", true);
        gravity_ = symbol<BoolFn>("dhdSetGravityCompensation", true);
        last_error_ = symbol<TextFn>("dhdErrorGetLastStr", false);
        system_name_ = symbol<NameFn>("dhdGetSystemName", false);
        has_gripper_fn_ = symbol<HasFn>("dhdHasGripper", false);
        set_watchdog_ = symbol<WatchdogFn>("dhdSetWatchdog", false);
    }

    // "Force Dimension device: <what> failed (<the SDK's error text>)", as the Python adapter says it.
    std::string failure(const char* what) {
        set_failure(what);
        return error_;
    }
    void set_failure(const char* what) {
        const char* detail = last_error_ ? last_error_() : nullptr;
        std::snprintf(error_, sizeof error_, "Force Dimension device: %s failed (%s)", what,
                      detail && detail[0] ? detail : "no error text");
    }
    bool fail_in_tick(const char* what) {
        if (error_[0] == '\0') set_failure(what);
        emergency();
        return false;
    }

    char dev() const { return static_cast<char>(id_); }

    DhdConfig c_;
    void* lib_ = nullptr;
    int id_ = -1;  // not char: its sign is the platform's
    OpenFn open_ = nullptr;
    IdFn open_id_ = nullptr, close_ = nullptr;
    Vec3Fn get_position_ = nullptr, get_velocity_ = nullptr;
    ForceFn set_force_ = nullptr;
    BoolFn enable_force_ = nullptr, gravity_ = nullptr;
    TextFn last_error_ = nullptr;
    NameFn system_name_ = nullptr;
    HasFn has_gripper_fn_ = nullptr;
    WatchdogFn set_watchdog_ = nullptr;
    double p_[3] = {0, 0, 0}, v_[3] = {0, 0, 0}, hold_[3] = {0, 0, 0};
    double t_ = 0.0;
    clock::time_point t0_{}, armed_at_{};
    std::atomic<long> faults_{0}, guarded_{0};  // read by other threads while the loop runs
    bool has_gripper_ = false, watchdog_active_ = false;
    char system_[128];
    char error_[512] = "";
};

}  // namespace dsguide
