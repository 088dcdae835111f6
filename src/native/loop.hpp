// The real-time haptic loop (dsguide.rt.HapticLoop): a native thread that reads the device, ticks the
// controller and writes the force at a fixed rate, without the GIL. Python talks to it only through
// lock-free structures: a seqlock snapshot (display rate), a single-producer ring buffer for the log,
// an atomically swapped controller (a new reference after regenerate) and an atomically published
// hand target (the operator's virtual coupling). Nothing in a tick allocates, locks or calls Python.
// Every path out of the loop leaves zero force on the device.
#pragma once

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <memory>
#include <stdexcept>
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
    long watchdog_trips = 0;   // ticks whose force was zeroed by the watchdog
    long dropped_rows = 0;     // log rows lost because Python did not drain the ring in time
    int priority = 0;          // the SCHED_FIFO priority the loop thread runs at (0: the normal scheduler)
    int priority_error = 0;    // errno of a refused real-time request (EPERM without the capability)
    int cpu = -1;              // the CPU the loop thread is pinned to (-1: not pinned)
    int cpu_error = 0;         // errno of a refused pinning
};

class HapticLoop {
  public:
    // The loop owns its device: a copy of the simulated master (SimDevice) or a hardware adapter
    // (DhdDevice), opened by start() and closed, with zero force, by stop().
    // priority > 0 asks for SCHED_FIFO at that priority for the loop thread (Linux; refused without
    // CAP_SYS_NICE or an rtprio limit, then the loop runs on the normal scheduler and stats() says why).
    // It spins spin_s before each deadline on the normal scheduler, rt_spin_s when FIFO was granted.
    // cpu >= 0 pins the loop thread to that CPU (an isolated core: isolcpus=, cset shield).
    HapticLoop(std::unique_ptr<DeviceIO> device, double rate_hz, size_t log_capacity, double budget_s, double spin_s, int priority,
               double rt_spin_s, int cpu)
        : dev_(std::move(device)),
          n_(dev_->dim()),
          period_(1.0 / rate_hz),
          budget_(budget_s),
          spin_(spin_s),
          rt_spin_(rt_spin_s),
          priority_(priority),
          cpu_(cpu),
          width_(log_width(n_)),
          ring_(log_capacity * static_cast<size_t>(log_width(dev_->dim()))),
          capacity_(log_capacity),
          lateness_(kLatenessSamples, 0.0) {}

    ~HapticLoop() { stop(); }

    // The controller (a copy, owned here); nullptr is free mode (zero force). The loop swaps it in
    // between ticks; copies the loop no longer uses are freed here, in the caller's thread, never in a tick.
    void set_controller(const ControllerCore* ctrl) {
        ControllerCore* raw = nullptr;
        if (ctrl) {
            need_dim(ctrl->dim());
            owned_.push_back(std::unique_ptr<ControllerCore>(ctrl->clone()));
            raw = owned_.back().get();
        }
        if (!running_.load()) {
            ctrl_ = raw;
            if (ctrl_) ctrl_->reset();
            active_.store(raw);
        } else {
            pending_ptr_.store(raw, std::memory_order_relaxed);
            has_pending_.store(true, std::memory_order_release);
        }
        collect();
    }

    // The hand's virtual coupling: u_h = K (target - x) - B v, target published atomically.
    void set_hand(const double* target, double stiffness, double damping) {
        need_simulated("set_hand");
        uint64_t s = hand_seq_.load(std::memory_order_relaxed);
        hand_seq_.store(s + 1, std::memory_order_release);
        std::atomic_thread_fence(std::memory_order_release);
        for (int j = 0; j < n_; ++j) hand_target_[j] = target[j];
        hand_k_ = stiffness;
        hand_b_ = damping;
        std::atomic_thread_fence(std::memory_order_release);
        hand_seq_.store(s + 2, std::memory_order_release);
        hand_on_.store(true);
    }
    void release_hand() { hand_on_.store(false); }

    // A simulated operator as the hand (a copy; before start() only): each tick its force from the
    // device state and the controller force of the previous tick, as in a simulated trial. It takes
    // precedence over the coupling; past the end of its noise it lets go (zero force).
    void set_operator(const OperatorCore* op) {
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

    void start() {
        if (running_.load()) return;
        if (!opened_) {
            dev_->open();
            opened_ = true;
        }
        dev_->arm();
        Snapshot first;  // until the first tick the snapshot is the device's state, not zeros
        dev_->logged(first.t, first.x, first.v);
        write_snapshot(first);
        stop_requested_.store(false);
        ended_.store(false);
        running_.store(true);
        thread_ = std::thread([this] { run(); });
    }

    // Join the thread, then close the device: zero force, forces off, released.
    void stop() {
        if (running_.load()) {
            stop_requested_.store(true);
            if (thread_.joinable()) thread_.join();
            running_.store(false);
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

    // A consistent copy of the latest state (seqlock read; never blocks the loop).
    Snapshot snapshot() const {
        Snapshot out;
        for (;;) {
            uint64_t a = snap_seq_.load(std::memory_order_acquire);
            if (a & 1u) continue;
            std::atomic_thread_fence(std::memory_order_acquire);
            out = snap_;
            std::atomic_thread_fence(std::memory_order_acquire);
            if (snap_seq_.load(std::memory_order_acquire) == a) return out;
        }
    }

    // Copy the rows written since the last drain into out (capacity rows * width); returns the count.
    size_t drain(double* out, size_t max_rows) {
        size_t w = write_.load(std::memory_order_acquire);
        size_t r = read_.load(std::memory_order_relaxed);
        if (w - r > capacity_) {  // the writer lapped us: skip to the oldest row still in the ring
            r = w - capacity_;
        }
        size_t n = std::min(w - r, max_rows);
        for (size_t i = 0; i < n; ++i) {
            const double* row = &ring_[((r + i) % capacity_) * width_];
            std::copy(row, row + width_, out + i * width_);
        }
        read_.store(r + n, std::memory_order_relaxed);
        return n;
    }

    LoopStats stats() const {
        LoopStats s;
        s.ticks = ticks_.load();
        s.overruns = overruns_.load();
        s.watchdog_trips = trips_.load();
        s.dropped_rows = static_cast<long>(dropped_.load());
        s.priority = granted_.load();
        s.priority_error = priority_error_.load();
        s.cpu = pinned_.load();
        s.cpu_error = cpu_error_.load();
        return s;
    }

    // Lateness of the last min(ticks, samples) ticks [s], for percentiles (copied; call after stop()
    // or accept a sample that straddles two writes).
    std::vector<double> lateness() const {
        size_t n = std::min<size_t>(static_cast<size_t>(ticks_.load()), lateness_.size());
        return std::vector<double>(lateness_.begin(), lateness_.begin() + static_cast<long>(n));
    }

    int width() const { return width_; }
    double period() const { return period_; }
    static constexpr size_t kLatenessSamples = 1u << 20;  // the last ~4 min at 4 kHz, for percentiles
    static constexpr double kCatchUpPeriods = 10.0;       // after a stall this long, restart the schedule from now

  private:
    using clock = std::chrono::steady_clock;

    void need_simulated(const char* what) const {
        if (dev_->hardware())
            throw std::logic_error(std::string("dsguide._core.HapticLoop: ") + what + " is for the simulated master; a person holds a hardware device");
    }

    void need_dim(int d) const {
        if (d != n_) throw std::invalid_argument("dsguide._core.HapticLoop: the controller's dimension is not the device's");
    }

    // Free the controller copies the loop can no longer be using (caller's thread only).
    void collect() {
        ControllerCore* keep_a = active_.load(std::memory_order_acquire);
        ControllerCore* keep_b = has_pending_.load(std::memory_order_acquire) ? pending_ptr_.load(std::memory_order_relaxed) : nullptr;
        if (running_.load()) keep_b = pending_ptr_.load(std::memory_order_relaxed);  // it may be picked up any moment
        owned_.erase(std::remove_if(owned_.begin(), owned_.end(),
                                    [&](const std::unique_ptr<ControllerCore>& p) { return p.get() != keep_a && p.get() != keep_b; }),
                     owned_.end());
    }

    // Pin the loop thread and ask for the real-time scheduler, before its first tick (not in a tick).
    void request_priority() {
        granted_.store(0);
        priority_error_.store(0);
        pinned_.store(-1);
        cpu_error_.store(0);
#ifdef __linux__
        if (cpu_ >= 0) {
            cpu_set_t set;
            CPU_ZERO(&set);
            CPU_SET(cpu_, &set);
            int err = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
            if (err == 0) {
                pinned_.store(cpu_);
            } else {
                cpu_error_.store(err);
            }
        }
#else
        if (cpu_ >= 0) cpu_error_.store(ENOSYS);
#endif
        if (priority_ <= 0) return;
#ifdef __linux__
        sched_param sp{};
        sp.sched_priority = priority_;
        int err = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
        if (err == 0) {
            granted_.store(priority_);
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
        const double spin_s = granted_.load() > 0 ? rt_spin_ : spin_;
        const auto spin = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(spin_s));
        Command cmd;
        double uh[kMaxDim] = {0, 0, 0}, applied[kMaxDim] = {0, 0, 0};
        while (!stop_requested_.load(std::memory_order_relaxed)) {
            deadline += period;
            std::this_thread::sleep_until(deadline - spin);
            while (clock::now() < deadline) {
            }
            auto started = clock::now();
            double late = std::chrono::duration<double>(started - deadline).count();
            if (has_pending_.exchange(false, std::memory_order_acq_rel)) {  // a new reference, between ticks
                ctrl_ = pending_ptr_.load(std::memory_order_relaxed);
                if (ctrl_) ctrl_->reset();
                active_.store(ctrl_, std::memory_order_release);
            }
            if (!dev_->read(t_, x_, v_)) break;  // a failed device call: zero force already, the loop ends
            tick(cmd, uh);
            double took = std::chrono::duration<double>(clock::now() - started).count();
            if (took > budget_) {  // the watchdog: an overrunning tick leaves no stale force behind
                for (int j = 0; j < n_; ++j) cmd.force[j] = 0.0;
                cmd.fault |= kFaultOverrun;
                trips_.fetch_add(1, std::memory_order_relaxed);
            }
            if (late > period_) overruns_.fetch_add(1, std::memory_order_relaxed);
            if (!dev_->write(cmd.force, uh, applied)) break;
            for (int j = 0; j < n_; ++j) uc_prev_[j] = cmd.force[j];  // what the operator feels next tick
            long k = ticks_.fetch_add(1, std::memory_order_relaxed);
            lateness_[static_cast<size_t>(k) % lateness_.size()] = late;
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
        Snapshot s = snap_;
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
        if (!hand_on_.load(std::memory_order_relaxed)) {
            for (int j = 0; j < n_; ++j) uh[j] = 0.0;
            return;
        }
        double target[kMaxDim], k, b;
        for (;;) {
            uint64_t a = hand_seq_.load(std::memory_order_acquire);
            if (a & 1u) continue;
            std::atomic_thread_fence(std::memory_order_acquire);
            for (int j = 0; j < n_; ++j) target[j] = hand_target_[j];
            k = hand_k_;
            b = hand_b_;
            std::atomic_thread_fence(std::memory_order_acquire);
            if (hand_seq_.load(std::memory_order_acquire) == a) break;
        }
        for (int j = 0; j < n_; ++j) uh[j] = k * (target[j] - x[j]) - b * v[j];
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
        // log row (single producer): overwrite the oldest row when Python is late, and count it
        size_t w = write_.load(std::memory_order_relaxed);
        double* row = &ring_[(w % capacity_) * width_];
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
        if (w - read_.load(std::memory_order_relaxed) >= capacity_) dropped_.fetch_add(1, std::memory_order_relaxed);
        write_.store(w + 1, std::memory_order_release);
    }

    void write_snapshot(const Snapshot& s) {
        uint64_t q = snap_seq_.load(std::memory_order_relaxed);
        snap_seq_.store(q + 1, std::memory_order_relaxed);
        std::atomic_thread_fence(std::memory_order_release);
        snap_ = s;
        std::atomic_thread_fence(std::memory_order_release);
        snap_seq_.store(q + 2, std::memory_order_release);
    }

    std::unique_ptr<DeviceIO> dev_;
    bool opened_ = false;  // the caller's thread only
    std::atomic<bool> ended_{false};
    double t_ = 0.0, x_[kMaxDim] = {0, 0, 0}, v_[kMaxDim] = {0, 0, 0};  // the loop thread's last read
    int n_;
    double period_, budget_, spin_, rt_spin_;
    int priority_, cpu_;
    std::atomic<int> granted_{0}, priority_error_{0}, pinned_{-1}, cpu_error_{0};
    int width_;
    std::vector<double> ring_;
    size_t capacity_;
    std::atomic<size_t> write_{0};
    std::atomic<size_t> read_{0};  // advanced by the drainer, read by the loop for the drop counter
    std::vector<double> lateness_;
    std::vector<std::unique_ptr<ControllerCore>> owned_;  // touched by the caller's thread only
    ControllerCore* ctrl_ = nullptr;                      // the loop's controller (the loop thread only, while running)
    std::atomic<ControllerCore*> active_{nullptr}, pending_ptr_{nullptr};
    std::atomic<bool> has_pending_{false};
    std::atomic<bool> running_{false}, stop_requested_{false}, hand_on_{false};
    std::atomic<uint64_t> hand_seq_{0};
    double hand_target_[kMaxDim] = {0, 0, 0};
    double hand_k_ = 0.0, hand_b_ = 0.0;
    std::unique_ptr<OperatorCore> op_;  // set before start only; then the loop thread's
    double uc_prev_[kMaxDim] = {0, 0, 0};
    std::atomic<uint64_t> snap_seq_{0};
    Snapshot snap_;
    std::atomic<long> ticks_{0}, overruns_{0}, trips_{0};
    std::atomic<unsigned long> dropped_{0};
    std::thread thread_;
};

}  // namespace dsguide
