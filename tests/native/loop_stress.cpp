// Concurrency tests of the real-time loop (src/native/loop.hpp), run under AddressSanitizer and
// ThreadSanitizer by tests/test_sanitizers.py. Each scenario drives the loop's thread hand-offs from
// other threads in tight loops (controller swaps, start/stop, the hand coupling, snapshot, drain,
// stats) and checks what the loop guarantees; a sanitizer report or a failed check exits non-zero.
//
//   loop_stress <scenario> [seconds]
//
// The window hooks widen the nanosecond races the sanitizers are meant to catch: the loop calls
// DSGUIDE_HANDOFF_WINDOW() between taking a new controller and publishing it, set_hand calls
// DSGUIDE_SETHAND_WINDOW() half-way through its write. Both are empty in the library.
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

static std::atomic<int> g_handoff_spin{0};      // spins the loop thread does in the hand-off window
static std::atomic<int> g_sethand_pause_ms{0};  // how long set_hand pauses half-way (once, then reset)

static void handoff_window() {
    for (int i = g_handoff_spin.load(std::memory_order_relaxed); i > 0; --i) std::atomic_signal_fence(std::memory_order_seq_cst);
}
static void sethand_window() {
    int ms = g_sethand_pause_ms.exchange(0);
    if (ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(ms));
}
#define DSGUIDE_HANDOFF_WINDOW() handoff_window()
#define DSGUIDE_SETHAND_WINDOW() sethand_window()

#include "loop.hpp"

using namespace dsguide;
using clock_type = std::chrono::steady_clock;

static int failures = 0;
#define CHECK(cond, ...)                                          \
    do {                                                          \
        if (!(cond)) {                                            \
            std::fprintf(stderr, "CHECK failed (%s:%d): %s: ", __FILE__, __LINE__, #cond); \
            std::fprintf(stderr, __VA_ARGS__);                    \
            std::fprintf(stderr, "\n");                           \
            ++failures;                                           \
        }                                                         \
    } while (0)

// A controller that says who it is (closeness = its tag), counts its resets and holds a latch that
// reset() clears: a hand-over that does not reset, or ticks a freed copy, shows.
class Tagged : public ControllerCore {
  public:
    explicit Tagged(double tag, int dim = 2) : tag_(tag), dim_(dim), scratch_(64, tag) {}
    int dim() const override { return dim_; }
    void reset() override {
        latched_ = false;
        ++resets_;
        scratch_[0] = tag_;  // a write: a freed copy is caught by AddressSanitizer
        reset_last();
    }
    void tick(double, const double* x, const double*, Command& cmd) override {
        for (int j = 0; j < dim_; ++j) cmd.force[j] = latched_ ? 0.0 : -x[j];
        cmd.active = !latched_;
        cmd.closeness = tag_ + scratch_[0] - scratch_[0];
        cmd.k_perp = latched_ ? 1.0 : 0.0;
        cmd.fault = kFaultNone;
        latched_ = true;  // latched after the first tick: only a reset clears it
    }
    ControllerCore* clone() const override { return new Tagged(*this); }

  private:
    double tag_;
    int dim_;
    std::vector<double> scratch_;
    bool latched_ = true;  // a copy that was never reset starts latched
    long resets_ = 0;
};

static DeviceCore master2() {
    const double lo[2] = {-1, -1}, hi[2] = {1, 1};
    DeviceCore d(2, 0.3, 2.0, 12.0, 1000.0, lo, hi);
    const double x0[2] = {0.01, -0.02}, v0[2] = {0, 0};
    d.reset(x0, v0, 0.0);
    return d;
}

static std::unique_ptr<HapticLoop> make_loop(double rate, size_t capacity, double budget = 1.0) {
    // priority 0: the normal scheduler (sanitizers and SCHED_FIFO do not mix on a shared machine)
    LoopConfig c;
    c.rate_hz = rate;
    c.log_capacity = static_cast<double>(capacity);
    c.budget_s = budget;
    c.spin_s = 2e-4;
    c.rt_spin_s = 1e-4;
    c.priority = 0;
    c.cpu = -1;
    c.require_watchdog = 1;
    return std::make_unique<HapticLoop>(std::make_unique<SimDevice>(master2()), c);
}

static bool wait_until(const std::function<bool()>& done, double seconds) {
    auto end = clock_type::now() + std::chrono::duration<double>(seconds);
    while (clock_type::now() < end) {
        if (done()) return true;
        std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    return done();
}

static long ticks_of(const HapticLoop& l) { return l.stats().ticks; }

static void drain_all(HapticLoop& l, std::vector<double>& into) {
    std::vector<double> buf(4096 * static_cast<size_t>(l.width()));
    size_t got;
    while ((got = l.drain(buf.data(), 4096)) > 0) into.insert(into.end(), buf.begin(), buf.begin() + got * l.width());
}

// Two (and more) set_controller calls in quick succession while the loop runs, with the loop
// thread slowed in the window between taking a copy and publishing it.
static void handoff(double seconds, int threads) {
    auto loop = make_loop(20000.0, 1 << 12);
    Tagged first(1.0);
    loop->set_controller(&first);
    loop->start();
    g_handoff_spin.store(2000);
    std::atomic<bool> stop{false};
    std::vector<std::thread> setters;
    for (int k = 0; k < threads; ++k)
        setters.emplace_back([&, k] {
            Tagged a(10.0 + k), b(20.0 + k);
            while (!stop.load()) {
                loop->set_controller(&a);
                loop->set_controller(&b);
                loop->set_controller(nullptr);
            }
        });
    std::thread drainer([&] {
        std::vector<double> rows;
        while (!stop.load()) {
            rows.clear();
            drain_all(*loop, rows);
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
    });
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    stop.store(true);
    for (auto& t : setters) t.join();
    drainer.join();
    g_handoff_spin.store(0);
    long ticks = ticks_of(*loop);
    loop->stop();
    CHECK(ticks > 100, "the loop ticked %ld times", ticks);
}

// A controller set while running and not yet picked up must not replace, at the next start(), the
// one set while stopped. A 4 Hz loop: stop() comes before its first tick.
static void pending_after_stop(double) {
    auto loop = make_loop(4.0, 64);
    Tagged older(1.0), newer(2.0);
    loop->start();
    loop->set_controller(&older);  // pending: the first tick is 250 ms away
    loop->stop();
    CHECK(ticks_of(*loop) == 0, "the loop ticked before stop()");
    loop->set_controller(&newer);  // set while stopped: this one must run
    loop->start();
    bool ticked = wait_until([&] { return loop->snapshot().ticks >= 1; }, 30.0);
    Snapshot s = loop->snapshot();
    loop->stop();
    CHECK(ticked, "no tick in 30 s");
    CHECK(s.closeness == 2.0, "the loop ticked controller %g, not the one set while stopped (2)", s.closeness);
}

// A controller swapped in while running starts reset (a latch must not carry over).
static void swap_resets(double) {
    auto loop = make_loop(2000.0, 1 << 14);
    Tagged a(1.0), b(2.0);
    loop->set_controller(&a);
    loop->start();
    CHECK(wait_until([&] { return loop->snapshot().ticks >= 5; }, 30.0), "no ticks");
    loop->set_controller(&b);
    CHECK(wait_until([&] { return loop->snapshot().closeness == 2.0; }, 30.0), "the swap never happened");
    loop->stop();
    std::vector<double> rows;
    drain_all(*loop, rows);
    const int w = loop->width(), n = 2;
    const int col_active = 1 + 4 * n, col_close = col_active + 1;
    size_t first_b = 0;
    for (size_t r = 0; r * w < rows.size(); ++r)
        if (rows[r * w + col_close] == 2.0) {
            first_b = r;
            break;
        }
    CHECK(first_b > 0, "no row ticked the swapped-in controller");
    CHECK(rows[first_b * w + col_active] == 1.0, "the swapped-in controller's first tick was latched (not reset)");
}

// The hand coupling written from several threads while the loop reads it, snapshot readers, a
// drainer, stats and lateness readers: the sanitizers see every access.
static void hand_storm(double seconds) {
    auto loop = make_loop(10000.0, 1 << 16);
    Tagged a(1.0);
    loop->set_controller(&a);
    loop->start();
    std::atomic<bool> stop{false};
    std::vector<std::thread> ts;
    for (int k = 0; k < 2; ++k)
        ts.emplace_back([&, k] {
            double target[2] = {0.0, 0.0};
            long i = 0;
            while (!stop.load()) {
                target[0] = 1e-3 * static_cast<double>(i % 100);
                target[1] = -target[0];
                loop->set_hand(target, 100.0 + k, 2.0);
                if (++i % 64 == 0) loop->release_hand();
            }
        });
    for (int k = 0; k < 2; ++k)
        ts.emplace_back([&] {
            while (!stop.load()) {
                Snapshot s = loop->snapshot();
                CHECK(std::isfinite(s.x[0]) && std::isfinite(s.force[1]), "a torn snapshot");
                (void)loop->stats();
                (void)loop->lateness();
            }
        });
    ts.emplace_back([&] {
        std::vector<double> rows;
        while (!stop.load()) {
            rows.clear();
            drain_all(*loop, rows);
        }
    });
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    stop.store(true);
    for (auto& t : ts) t.join();
    loop->stop();
    CHECK(loop->stats().dropped_rows == 0, "%ld rows dropped with a drainer running", loop->stats().dropped_rows);
}

// A writer paused half-way through set_hand (a non-real-time thread preempted mid-write) must not
// stop the loop: it keeps ticking on the last consistent coupling.
static void hand_stall(double) {
    auto loop = make_loop(1000.0, 1 << 12);
    loop->set_controller(nullptr);
    loop->start();
    double target[2] = {0.05, 0.0};
    loop->set_hand(target, 50.0, 2.0);
    CHECK(wait_until([&] { return loop->snapshot().ticks >= 10; }, 30.0), "no ticks");
    g_sethand_pause_ms.store(300);
    std::atomic<long> during{-1};
    std::thread writer([&] {
        double other[2] = {-0.05, 0.0};
        loop->set_hand(other, 50.0, 2.0);  // pauses 300 ms half-way
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    long before = ticks_of(*loop);
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    during.store(ticks_of(*loop) - before);
    writer.join();
    Snapshot s = loop->snapshot();
    loop->stop();
    CHECK(during.load() > 2, "the loop ticked %ld times in 200 ms while set_hand was half-way", during.load());
    CHECK(s.fault == 0 || s.fault == kFaultOverrun, "fault %g", s.fault);
}

// start/stop from one thread while others swap controllers, couple the hand and read.
static void start_stop_storm(double seconds) {
    auto loop = make_loop(10000.0, 1 << 10);
    Tagged a(1.0), b(2.0);
    loop->set_controller(&a);
    std::atomic<bool> stop{false};
    std::vector<std::thread> ts;
    ts.emplace_back([&] {
        while (!stop.load()) {
            loop->start();
            std::this_thread::sleep_for(std::chrono::microseconds(300));
            loop->stop();
        }
    });
    ts.emplace_back([&] {
        while (!stop.load()) {
            loop->set_controller(&b);
            loop->set_controller(&a);
        }
    });
    ts.emplace_back([&] {
        double target[2] = {0.01, 0.01};
        while (!stop.load()) loop->set_hand(target, 20.0, 1.0);
    });
    ts.emplace_back([&] {
        std::vector<double> rows;
        while (!stop.load()) {
            (void)loop->snapshot();
            (void)loop->stats();
            (void)loop->running();
            rows.clear();
            drain_all(*loop, rows);
        }
    });
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    stop.store(true);
    for (auto& t : ts) t.join();
    loop->stop();
    Snapshot s = loop->snapshot();
    CHECK(s.force[0] == 0.0 && s.force[1] == 0.0, "the stopped loop's last force is (%g, %g)", s.force[0], s.force[1]);
}

// A ring of 64 rows and nobody draining: the rows kept are the first ones, every other row is
// counted as dropped; a drainer running while the loop laps the ring keeps every row.
static void ring(double) {
    {
        auto loop = make_loop(2000.0, 64);
        loop->set_controller(nullptr);
        loop->start();
        CHECK(wait_until([&] { return loop->snapshot().ticks >= 400; }, 60.0), "no ticks");
        loop->stop();
        long ticks = loop->stats().ticks, dropped = loop->stats().dropped_rows;
        std::vector<double> rows;
        drain_all(*loop, rows);
        const size_t w = static_cast<size_t>(loop->width()), kept = rows.size() / w;
        CHECK(static_cast<long>(kept) + dropped == ticks, "kept %zu + dropped %ld != ticks %ld", kept, dropped, ticks);
        CHECK(kept == 64, "kept %zu rows of a 64-row ring", kept);
        CHECK(rows[0] == 1e-3, "the first row kept is at t = %g, not the first tick's 1e-3", rows[0]);
    }
    {
        auto loop = make_loop(2000.0, 512);  // 0.25 s of rows, drained every 2 ms over 2 s: eight laps
        loop->set_controller(nullptr);
        loop->start();
        std::vector<double> rows;
        auto end = clock_type::now() + std::chrono::seconds(2);
        while (clock_type::now() < end) {
            drain_all(*loop, rows);
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
        loop->stop();
        drain_all(*loop, rows);
        const size_t w = static_cast<size_t>(loop->width()), kept = rows.size() / w;
        CHECK(static_cast<long>(kept) == loop->stats().ticks, "kept %zu of %ld rows", kept, loop->stats().ticks);
        for (size_t r = 1; r < kept; ++r)
            if (std::fabs(rows[r * w] - rows[(r - 1) * w] - 1e-3) > 1e-9) {
                CHECK(false, "row %zu: t jumps from %g to %g", r, rows[(r - 1) * w], rows[r * w]);
                break;
            }
    }
}

int main(int argc, char** argv) {
    if (argc < 2) {
        std::fprintf(stderr, "usage: loop_stress handoff|handoff_threads|pending_after_stop|swap_resets|hand_storm|hand_stall|start_stop_storm|ring [seconds]\n");
        return 2;
    }
    std::string what = argv[1];
    double seconds = argc > 2 ? std::atof(argv[2]) : 2.0;
    if (what == "handoff") {
        handoff(seconds, 1);
    } else if (what == "handoff_threads") {
        handoff(seconds, 3);
    } else if (what == "pending_after_stop") {
        pending_after_stop(seconds);
    } else if (what == "swap_resets") {
        swap_resets(seconds);
    } else if (what == "hand_storm") {
        hand_storm(seconds);
    } else if (what == "hand_stall") {
        hand_stall(seconds);
    } else if (what == "start_stop_storm") {
        start_stop_storm(seconds);
    } else if (what == "ring") {
        ring(seconds);
    } else {
        std::fprintf(stderr, "unknown scenario %s\n", what.c_str());
        return 2;
    }
    if (failures) {
        std::fprintf(stderr, "%s: %d check(s) failed\n", what.c_str(), failures);
        return 1;
    }
    std::printf("%s: ok\n", what.c_str());
    return 0;
}
