// The real-time haptic loop (dsguide.rt.HapticLoop): a native thread that reads the device, ticks the
// controller and writes the force at a fixed rate, without the GIL. The loop thread shares with the
// others only through lock-free protocols whose every shared word is an atomic (ThreadSanitizer
// accepts them; tests/native/loop_stress.cpp drives each one from several threads):
//   * the controller: a mailbox (one atomic pointer) holds the newest copy not yet taken; the loop
//     takes it between two ticks, resets it and publishes the generation it now ticks; the caller
//     frees a copy only once the loop has published a later generation, or when it takes back a
//     copy the loop never took (so no tick can touch a freed controller);
//   * the hand coupling: a seqlock over atomic words; the loop reads it a bounded number of times
//     and otherwise keeps the last consistent value (a writer preempted half-way never stalls it);
//   * the snapshot: a seqlock over atomic words, written by the loop only;
//   * the log: a single-producer single-consumer ring that never overwrites a row not yet drained:
//     when it is full the new row is dropped and counted (dropped_rows), so a drop is never silent
//     and the rows kept are the run's first.
// The caller's side (set_controller, set_hand, start, stop, ...) may be used from several threads:
// it takes a mutex the loop thread never takes. Nothing in a tick allocates, locks, waits without
// bound or calls Python. Every path out of the loop leaves zero force on the device.
#pragma once

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#ifdef __linux__
#include <pthread.h>
#include <sched.h>
#endif

#include "common.hpp"
#include "device.hpp"
#include "dhd.hpp"
#include "operator.hpp"
#include "vsds.hpp"  // ControllerCore comes from common.hpp

// Test hooks (tests/native/loop_stress.cpp widens the race windows with them); empty here.
#ifndef DSGUIDE_HANDOFF_WINDOW
#define DSGUIDE_HANDOFF_WINDOW()
#endif
#ifndef DSGUIDE_SETHAND_WINDOW
#define DSGUIDE_SETHAND_WINDOW()
#endif

namespace dsguide {

// Columns of one log row: t, xm(n), vm(n), uc(n), uh(n), active, closeness, k_perp, fault, lateness.
inline int log_width(int n) { return 1 + 4 * n + 5; }

struct Snapshot {
    double t = 0.0;
    double x[kMaxDim] = {0, 0, 0};
    double v[kMaxDim] = {0, 0, 0};
    double force[kMaxDim] = {0, 0, 0};
    double active = 0.0, closeness = 0.0, k_perp = 0.0, fault = 0.0, tank = NAN, lateness = 0.0;
    double ticks = 0.0;
};

struct LoopStats {
    long ticks = 0;
    long overruns = 0;         // ticks that started later than one period after their deadline
    long watchdog_trips = 0;   // ticks whose force was zeroed by the watchdog or the device guard
    long dropped_rows = 0;     // log rows lost because the ring was full (nobody drained it in time)
    long log_capacity = 0;     // rows the ring holds
    int priority = 0;          // the SCHED_FIFO priority the loop thread runs at (0: the normal scheduler)
    int priority_error = 0;    // errno of a refused real-time request (EPERM without the capability)
    int cpu = -1;              // the CPU the loop thread is pinned to (-1: not pinned)
    int cpu_error = 0;         // errno of a refused pinning
};

// The loop's parameters, every one set by the caller (dsguide.rt.HapticLoop): NaN / -2 mean "not
// set", and the constructor refuses a configuration with an unset field (no default lives here).
struct LoopConfig {
    double rate_hz = NAN;
    double log_capacity = NAN;  // rows of the log ring
    double budget_s = NAN;      // the watchdog's budget of one tick's computation
    double spin_s = NAN;        // busy-wait before each deadline, normal scheduler
    double rt_spin_s = NAN;     // busy-wait before each deadline, SCHED_FIFO
    int priority = -2;          // > 0: ask for SCHED_FIFO at this priority; 0: normal scheduler
    int cpu = -2;               // >= 0: pin the loop thread; -1: not pinned
    int require_watchdog = -2;  // 1: refuse hardware whose firmware watchdog is not armed; 0: allow
};

inline void check_loop_config(const LoopConfig& c) {
    auto need = [](bool ok, const char* what) {
        if (!ok) throw std::invalid_argument(std::string("dsguide._core.LoopConfig: ") + what);
    };
    need(std::isfinite(c.rate_hz) && c.rate_hz >= 1.0 && c.rate_hz <= 20000.0, "rate_hz must be set, in [1, 20000]");
    need(std::isfinite(c.log_capacity) && c.log_capacity >= 1.0 && c.log_capacity <= 1e9, "log_capacity must be set, in [1, 1e9] rows");
    need(std::isfinite(c.budget_s) && c.budget_s > 0.0, "budget_s must be set and positive");
    need(std::isfinite(c.spin_s) && c.spin_s >= 0.0, "spin_s must be set and non-negative");
    need(std::isfinite(c.rt_spin_s) && c.rt_spin_s >= 0.0, "rt_spin_s must be set and non-negative");
    need(c.priority >= 0 && c.priority <= 99, "priority must be set, in [0, 99]");
    need(c.cpu >= -1, "cpu must be set (-1: not pinned)");
    need(c.require_watchdog == 0 || c.require_watchdog == 1, "require_watchdog must be set (0 or 1)");
}

class HapticLoop {
  public:
    // The loop owns its device: a copy of the simulated master (SimDevice) or a hardware adapter
    // (DhdDevice), opened by start() and closed, with zero force, by stop().
    // priority > 0 asks for SCHED_FIFO at that priority for the loop thread (Linux; refused without
    // CAP_SYS_NICE or an rtprio limit, then the loop runs on the normal scheduler and stats() says why).
    // It spins spin_s before each deadline on the normal scheduler, rt_spin_s when FIFO was granted.
    // cpu >= 0 pins the loop thread to that CPU (an isolated core: isolcpus=, cset shield).
    HapticLoop(std::unique_ptr<DeviceIO> device, const LoopConfig& config)
        : dev_(std::move(device)),
          n_(dev_->dim()),
          cfg_(checked(config)),
          period_(1.0 / cfg_.rate_hz),
          width_(log_width(n_)),
          capacity_(static_cast<size_t>(cfg_.log_capacity)),
          ring_(new double[capacity_ * static_cast<size_t>(width_)]),
          lateness_(new std::atomic<double>[kLatenessSamples]) {
        for (size_t i = 0; i < kLatenessSamples; ++i) lateness_[i].store(0.0, std::memory_order_relaxed);
        for (auto& w : snap_) w.store(0.0, std::memory_order_relaxed);
        for (auto& w : hand_) w.store(0.0, std::memory_order_relaxed);
    }
    ~HapticLoop() { stop(); }
    HapticLoop(const HapticLoop&) = delete;
    HapticLoop& operator=(const HapticLoop&) = delete;

    // The controller (a copy, owned here); nullptr is free mode (zero force). While running, the loop
    // takes it between two ticks and resets it; stopped, it is the one the next start() ticks.
    // Copies the loop no longer uses are freed here, in the caller's thread, never in a tick.
    void set_controller(const ControllerCore* ctrl) {
        if (ctrl) need_dim(ctrl->dim());
        std::unique_ptr<ControllerCore> copy(ctrl ? ctrl->clone() : nullptr);  // allocate outside the lock
        std::lock_guard<std::mutex> lock(control_);
        auto h = std::make_unique<Handoff>();
        h->ctrl = std::move(copy);
        h->gen = ++gen_;
        Handoff* raw = h.get();
        owned_.push_back(std::move(h));
        if (!running_.load(std::memory_order_acquire)) {
            discard(mailbox_.exchange(nullptr, std::memory_order_acq_rel));
            adopt(raw);
        } else {
            discard(mailbox_.exchange(raw, std::memory_order_acq_rel));  // never taken by the loop: free it
        }
        collect();
    }

    // The hand's virtual coupling: u_h = K (target - x) - B v, published under a seqlock.
    void set_hand(const double* target, double stiffness, double damping) {
        need_simulated("set_hand");
        std::lock_guard<std::mutex> lock(control_);  // one writer at a time
        uint64_t s = hand_seq_.load(std::memory_order_relaxed);
        hand_seq_.store(s + 1, std::memory_order_relaxed);
        std::atomic_thread_fence(std::memory_order_release);
        for (int j = 0; j < kMaxDim; ++j) hand_[j].store(j < n_ ? target[j] : 0.0, std::memory_order_relaxed);
        DSGUIDE_SETHAND_WINDOW();
        hand_[kMaxDim].store(stiffness, std::memory_order_relaxed);
        hand_[kMaxDim + 1].store(damping, std::memory_order_relaxed);
        hand_seq_.store(s + 2, std::memory_order_release);
        hand_on_.store(true, std::memory_order_release);
    }
    void release_hand() { hand_on_.store(false, std::memory_order_release); }

    // A simulated operator as the hand (a copy; before start() only): each tick its force from the
    // device state and the controller force of the previous tick, as in a simulated trial. It takes
    // precedence over the coupling; past the end of its noise it lets go (zero force).
    void set_operator(const OperatorCore* op) {
        std::lock_guard<std::mutex> lock(control_);
        if (running_.load()) throw std::logic_error("dsguide._core.HapticLoop: set the operator before start()");
        if (op) {
            need_simulated("set_operator");
            need_dim(op->dim());
            op_ = std::make_unique<OperatorCore>(*op);
        } else {
            op_.reset();
        }
        for (int j = 0; j < n_; ++j) uc_prev_[j] = 0.0;
    }

    // Open the device (caller's thread; throws with the device's message) without starting the loop:
    // the state the controller is reset at. start() opens it too if this was not called.
    void open(double& t, double* x, double* v) {
        std::lock_guard<std::mutex> lock(control_);
        if (running_.load()) throw std::logic_error("dsguide._core.HapticLoop: open() while running");
        dev_->open();
        opened_ = true;
        if (!dev_->read(t, x, v)) {
            std::string msg = dev_->error();
            dev_->close();
            opened_ = false;
            throw std::runtime_error(msg);
        }
    }

    // Start the loop thread (no-op when running). Hardware whose firmware watchdog could not be
    // armed is refused (closed, zero force) unless the configuration allows it.
    void start() {
        std::lock_guard<std::mutex> lock(control_);
        if (running_.load()) return;
        if (!opened_) {
            dev_->open();
            opened_ = true;
        }
        dev_->arm();
        if (dev_->hardware() && cfg_.require_watchdog == 1 && !dev_->watchdog_active()) {
            dev_->close();
            opened_ = false;
            throw std::runtime_error(
                std::string(dev_->name()) + ": the device's firmware watchdog is not armed (watchdog_s is 0, the SDK has no dhdSetWatchdog, or the call failed): "
                "a loop that hangs would leave its last force on the hand; arm it, or pass allow_no_watchdog=True "
                "(dsguide teleop --allow-no-watchdog) to run without it");
        }
        Snapshot first;  // until the first tick the snapshot is the device's state, not zeros
        dev_->logged(first.t, first.x, first.v);
        write_snapshot(first);
        stop_requested_.store(false);
        ended_.store(false);
        running_.store(true, std::memory_order_release);
        thread_ = std::thread([this] { run(); });
    }

    // Join the thread, then close the device: zero force, forces off, released. A controller set
    // while running and not taken yet becomes the current one (reset), as if the loop had taken it.
    void stop() {
        std::lock_guard<std::mutex> lock(control_);
        if (running_.load()) {
            stop_requested_.store(true);
            if (thread_.joinable()) thread_.join();
            running_.store(false, std::memory_order_release);
            if (Handoff* late = mailbox_.exchange(nullptr, std::memory_order_acq_rel)) adopt(late);
            collect();
        }
        if (opened_) {
            dev_->close();
            opened_ = false;
        }
    }

    bool running() const { return running_.load(); }
    // The thread ended by itself (a device call failed): error() says why; stop() still closes it.
    bool ended() const { return ended_.load(); }
    std::string error() const { return ended_.load() || !running_.load() ? std::string(dev_->error()) : std::string(); }
    const DeviceIO& device() const { return *dev_; }

    // A consistent copy of the latest state (seqlock read; never blocks the loop). The writer is the
    // loop thread, which no reader can hold up; a reader retries, yielding after a few attempts.
    Snapshot snapshot() const {
        double w[kSnapWords];
        for (int attempt = 0;; ++attempt) {
            uint64_t a = snap_seq_.load(std::memory_order_acquire);
            if (!(a & 1u)) {
                for (int i = 0; i < kSnapWords; ++i) w[i] = snap_[i].load(std::memory_order_relaxed);
                std::atomic_thread_fence(std::memory_order_acquire);
                if (snap_seq_.load(std::memory_order_relaxed) == a) break;
            }
            if (attempt > 16) std::this_thread::yield();
        }
        Snapshot out;
        unpack(w, out);
        return out;
    }

    // Rows written and not drained yet.
    size_t available() const { return write_.load(std::memory_order_acquire) - read_.load(std::memory_order_relaxed); }

    // Copy up to max_rows of the rows written since the last drain into out (max_rows * width);
    // returns the count. One drainer at a time (a mutex the loop never takes).
    size_t drain(double* out, size_t max_rows) {
        std::lock_guard<std::mutex> lock(drain_);
        size_t w = write_.load(std::memory_order_acquire);
        size_t r = read_.load(std::memory_order_relaxed);
        size_t n = std::min(w - r, max_rows);
        const size_t width = static_cast<size_t>(width_);
        for (size_t i = 0; i < n; ++i) {
            const double* row = &ring_[((r + i) % capacity_) * width];
            std::copy(row, row + width, out + i * width);
        }
        read_.store(r + n, std::memory_order_release);  // the writer may reuse these slots now
        return n;
    }

    LoopStats stats() const {
        LoopStats s;
        s.ticks = ticks_.load();
        s.overruns = overruns_.load();
        s.watchdog_trips = trips_.load();
        s.dropped_rows = dropped_.load();
        s.log_capacity = static_cast<long>(capacity_);
        s.priority = granted_.load();
        s.priority_error = priority_error_.load();
        s.cpu = pinned_.load();
        s.cpu_error = cpu_error_.load();
        return s;
    }

    // Lateness of the last min(ticks, samples) ticks [s], for percentiles (each sample is one word:
    // a copy taken while running mixes ticks, never bits).
    std::vector<double> lateness() const {
        size_t n = std::min<size_t>(static_cast<size_t>(ticks_.load()), kLatenessSamples);
        std::vector<double> out(n);
        for (size_t i = 0; i < n; ++i) out[i] = lateness_[i].load(std::memory_order_relaxed);
        return out;
    }

    int dim() const { return n_; }
    int width() const { return width_; }
    double period() const { return period_; }
    static constexpr size_t kLatenessSamples = 1u << 20;  // the last ~4 min at 4 kHz, for percentiles
    static constexpr double kCatchUpPeriods = 10.0;       // after a stall this long, restart the schedule from now
    static constexpr int kHandTries = 8;                  // seqlock reads of the hand per tick before keeping the last value

  private:
    using clock = std::chrono::steady_clock;
    static constexpr int kSnapWords = 1 + 3 * kMaxDim + 7;

    // A controller copy handed to the loop, with its generation (increasing with every set_controller).
    struct Handoff {
        std::unique_ptr<ControllerCore> ctrl;  // nullptr: free mode
        uint64_t gen = 0;
    };

    static LoopConfig checked(const LoopConfig& c) {
        check_loop_config(c);
        return c;
    }
    void need_simulated(const char* what) const {
        if (dev_->hardware())
            throw std::logic_error(std::string("dsguide._core.HapticLoop: ") + what + " is for the simulated master; a person holds a hardware device");
    }

    void need_dim(int d) const {
        if (d != n_) throw std::invalid_argument("dsguide._core.HapticLoop: the controller's dimension is not the device's");
    }

    // Make h the controller the loop ticks, reset (the loop thread while running; else the caller's, under control_).
    void adopt(Handoff* h) {
        ctrl_ = h->ctrl.get();
        if (ctrl_) ctrl_->reset();
        in_use_.store(h->gen, std::memory_order_release);
    }

    // Free a copy the loop never took (it came back out of the mailbox). Caller's thread, under control_.
    void discard(Handoff* h) {
        if (!h) return;
        owned_.erase(std::remove_if(owned_.begin(), owned_.end(), [h](const std::unique_ptr<Handoff>& p) { return p.get() == h; }),
                     owned_.end());
    }

    // Free the copies older than the one the loop published it ticks (caller's thread, under control_).
    // The copy in the mailbox and the current one are newer or equal, so they stay.
    void collect() {
        const uint64_t in_use = in_use_.load(std::memory_order_acquire);
        owned_.erase(std::remove_if(owned_.begin(), owned_.end(), [in_use](const std::unique_ptr<Handoff>& p) { return p->gen < in_use; }),
                     owned_.end());
    }

    // Pin the loop thread and ask for the real-time scheduler, before its first tick (not in a tick).
    void request_priority() {
        granted_.store(0);
        priority_error_.store(0);
        pinned_.store(-1);
        cpu_error_.store(0);
#ifdef __linux__
        if (cfg_.cpu >= 0) {
            cpu_set_t set;
            CPU_ZERO(&set);
            CPU_SET(cfg_.cpu, &set);
            int err = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
            if (err == 0) {
                pinned_.store(cfg_.cpu);
            } else {
                cpu_error_.store(err);
            }
        }
#else
        if (cfg_.cpu >= 0) cpu_error_.store(ENOSYS);
#endif
        if (cfg_.priority <= 0) return;
#ifdef __linux__
        sched_param sp{};
        sp.sched_priority = cfg_.priority;
        int err = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
        if (err == 0) {
            granted_.store(cfg_.priority);
        } else {
            priority_error_.store(err);
        }
#else
        priority_error_.store(ENOSYS);
#endif
    }

    void run() {
        request_priority();
        auto t0 = clock::now();
        auto deadline = t0;
        const auto period = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(period_));
        const double spin_s = granted_.load() > 0 ? cfg_.rt_spin_s : cfg_.spin_s;
        const auto spin = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(spin_s));
        Command cmd;
        double uh[kMaxDim] = {0, 0, 0}, applied[kMaxDim] = {0, 0, 0};
        while (!stop_requested_.load(std::memory_order_relaxed)) {
            deadline += period;
            std::this_thread::sleep_until(deadline - spin);
            while (clock::now() < deadline) {
            }
            if (stop_requested_.load(std::memory_order_relaxed)) break;  // asked to stop while waiting: no further tick
            auto started = clock::now();
            double late = std::chrono::duration<double>(started - deadline).count();
            if (Handoff* h = mailbox_.exchange(nullptr, std::memory_order_acq_rel)) {  // a new reference, between ticks
                DSGUIDE_HANDOFF_WINDOW();
                adopt(h);
            }
            if (!dev_->read(t_, x_, v_)) break;  // a failed device call: zero force already, the loop ends
            tick(cmd, uh);
            double took = std::chrono::duration<double>(clock::now() - started).count();
            if (took > cfg_.budget_s) {  // the watchdog: an overrunning tick leaves no stale force behind
                for (int j = 0; j < n_; ++j) cmd.force[j] = 0.0;
                cmd.fault |= kFaultOverrun;
                trips_.fetch_add(1, std::memory_order_relaxed);
            }
            if (late > period_) overruns_.fetch_add(1, std::memory_order_relaxed);
            if (!dev_->write(cmd.force, uh, applied)) break;
            for (int j = 0; j < n_; ++j) uc_prev_[j] = cmd.force[j];  // what the operator feels next tick
            long k = ticks_.load(std::memory_order_relaxed);
            lateness_[static_cast<size_t>(k) % kLatenessSamples].store(late, std::memory_order_relaxed);
            ticks_.store(k + 1, std::memory_order_release);
            publish(cmd, applied, uh, late, k + 1);
            if (late > kCatchUpPeriods * period_) deadline = clock::now();  // do not try to catch up a long stall
        }
        // every path out of the loop leaves zero force: on the simulated master the last command applied
        // is zero; a hardware device gets zero force here (and again when stop() closes it)
        if (stop_requested_.load()) {
            dev_->zero();
        } else {
            ended_.store(true);  // a device call failed: emergency() left zero force
        }
        double w[kSnapWords];
        for (int i = 0; i < kSnapWords; ++i) w[i] = snap_[i].load(std::memory_order_relaxed);
        Snapshot s;
        unpack(w, s);
        for (int j = 0; j < n_; ++j) s.force[j] = 0.0;
        write_snapshot(s);
    }

    void tick(Command& cmd, double* uh) {
        const double* x = x_;
        const double* v = v_;
        double t = t_;
        bool finite = std::isfinite(t + dot(x, x, n_) + dot(v, v, n_));
        if (!finite) {  // a failed device read: no force
            for (int j = 0; j < n_; ++j) cmd.force[j] = uh[j] = 0.0;
            cmd.fault = kFaultDevice;
            cmd.active = false;
            cmd.closeness = cmd.k_perp = 0.0;
            trips_.fetch_add(1, std::memory_order_relaxed);
            return;
        }
        if (ctrl_) {
            ctrl_->tick(t, x, v, cmd);
        } else {
            for (int j = 0; j < n_; ++j) cmd.force[j] = 0.0;
            cmd.active = false;
            cmd.fault = kFaultNone;
            cmd.closeness = cmd.k_perp = 0.0;
        }
        hand(x, v, uh);
    }

    void hand(const double* x, const double* v, double* uh) {
        if (op_) {  // a simulated operator holds the device
            if (!op_->force(x, v, uc_prev_, uh))
                for (int j = 0; j < n_; ++j) uh[j] = 0.0;
            return;
        }
        if (!hand_on_.load(std::memory_order_acquire)) {
            for (int j = 0; j < n_; ++j) uh[j] = 0.0;
            return;
        }
        // bounded: a writer preempted half-way (a non-real-time thread under a FIFO loop) cannot stall the tick
        for (int attempt = 0; attempt < kHandTries; ++attempt) {
            uint64_t a = hand_seq_.load(std::memory_order_acquire);
            if (a & 1u) continue;
            double w[kMaxDim + 2];
            for (int i = 0; i < kMaxDim + 2; ++i) w[i] = hand_[i].load(std::memory_order_relaxed);
            std::atomic_thread_fence(std::memory_order_acquire);
            if (hand_seq_.load(std::memory_order_relaxed) == a) {
                for (int i = 0; i < kMaxDim + 2; ++i) hand_last_[i] = w[i];
                break;
            }
        }
        const double k = hand_last_[kMaxDim], b = hand_last_[kMaxDim + 1];
        for (int j = 0; j < n_; ++j) uh[j] = k * (hand_last_[j] - x[j]) - b * v[j];
    }

    void publish(const Command& cmd, const double* force, const double* uh, double late, long ticks) {
        Snapshot s;
        dev_->logged(s.t, s.x, s.v);
        for (int j = 0; j < n_; ++j) s.force[j] = force[j];
        s.active = cmd.active ? 1.0 : 0.0;
        s.closeness = cmd.closeness;
        s.k_perp = cmd.k_perp;
        s.fault = cmd.fault;
        s.tank = cmd.tank;
        s.lateness = late;
        s.ticks = static_cast<double>(ticks);
        write_snapshot(s);
        // the log row (single producer): a full ring drops the new row and counts it, never overwrites
        size_t w = write_.load(std::memory_order_relaxed);
        if (w - read_.load(std::memory_order_acquire) >= capacity_) {
            dropped_.fetch_add(1, std::memory_order_relaxed);
            return;
        }
        double* row = &ring_[(w % capacity_) * static_cast<size_t>(width_)];
        int c = 0;
        row[c++] = s.t;
        for (int j = 0; j < n_; ++j) row[c++] = s.x[j];
        for (int j = 0; j < n_; ++j) row[c++] = s.v[j];
        for (int j = 0; j < n_; ++j) row[c++] = force[j];
        for (int j = 0; j < n_; ++j) row[c++] = uh[j];
        row[c++] = s.active;
        row[c++] = s.closeness;
        row[c++] = s.k_perp;
        row[c++] = s.fault;
        row[c++] = late;
        write_.store(w + 1, std::memory_order_release);
    }

    static void pack(const Snapshot& s, double* w) {
        int c = 0;
        w[c++] = s.t;
        for (int j = 0; j < kMaxDim; ++j) w[c++] = s.x[j];
        for (int j = 0; j < kMaxDim; ++j) w[c++] = s.v[j];
        for (int j = 0; j < kMaxDim; ++j) w[c++] = s.force[j];
        w[c++] = s.active;
        w[c++] = s.closeness;
        w[c++] = s.k_perp;
        w[c++] = s.fault;
        w[c++] = s.tank;
        w[c++] = s.lateness;
        w[c++] = s.ticks;
    }
    static void unpack(const double* w, Snapshot& s) {
        int c = 0;
        s.t = w[c++];
        for (int j = 0; j < kMaxDim; ++j) s.x[j] = w[c++];
        for (int j = 0; j < kMaxDim; ++j) s.v[j] = w[c++];
        for (int j = 0; j < kMaxDim; ++j) s.force[j] = w[c++];
        s.active = w[c++];
        s.closeness = w[c++];
        s.k_perp = w[c++];
        s.fault = w[c++];
        s.tank = w[c++];
        s.lateness = w[c++];
        s.ticks = w[c++];
    }

    // One writer at a time: the loop thread while it runs, else the caller under control_.
    void write_snapshot(const Snapshot& s) {
        double w[kSnapWords];
        pack(s, w);
        uint64_t q = snap_seq_.load(std::memory_order_relaxed);
        snap_seq_.store(q + 1, std::memory_order_relaxed);
        std::atomic_thread_fence(std::memory_order_release);
        for (int i = 0; i < kSnapWords; ++i) snap_[i].store(w[i], std::memory_order_relaxed);
        snap_seq_.store(q + 2, std::memory_order_release);
    }

    std::unique_ptr<DeviceIO> dev_;
    int n_;
    LoopConfig cfg_;
    double period_;
    int width_;
    size_t capacity_;
    std::unique_ptr<double[]> ring_;                  // capacity_ rows; a slot is the writer's until drained
    std::unique_ptr<std::atomic<double>[]> lateness_;  // kLatenessSamples, written by the loop thread

    // the caller's side
    std::mutex control_;  // set_controller, set_hand, set_operator, open, start, stop (never the loop thread)
    std::mutex drain_;    // one drainer at a time
    bool opened_ = false;
    std::thread thread_;
    std::vector<std::unique_ptr<Handoff>> owned_;
    uint64_t gen_ = 0;

    // shared (atomics only)
    std::atomic<Handoff*> mailbox_{nullptr};  // the newest copy the loop has not taken yet
    std::atomic<uint64_t> in_use_{0};        // the generation the loop ticks
    std::atomic<bool> running_{false}, stop_requested_{false}, ended_{false}, hand_on_{false};
    std::atomic<uint64_t> hand_seq_{0};
    std::atomic<double> hand_[kMaxDim + 2];  // target (kMaxDim), stiffness, damping
    std::atomic<uint64_t> snap_seq_{0};
    std::atomic<double> snap_[kSnapWords];
    std::atomic<size_t> write_{0};
    std::atomic<size_t> read_{0};
    std::atomic<long> ticks_{0}, overruns_{0}, trips_{0}, dropped_{0};
    std::atomic<int> granted_{0}, priority_error_{0}, pinned_{-1}, cpu_error_{0};

    // the loop thread's (the caller's only while no thread runs)
    ControllerCore* ctrl_ = nullptr;
    double t_ = 0.0, x_[kMaxDim] = {0, 0, 0}, v_[kMaxDim] = {0, 0, 0};  // the last device read
    double hand_last_[kMaxDim + 2] = {0, 0, 0, 0, 0};                    // the last consistent coupling
    std::unique_ptr<OperatorCore> op_;                                    // set before start only
    double uc_prev_[kMaxDim] = {0, 0, 0};
};

}  // namespace dsguide
