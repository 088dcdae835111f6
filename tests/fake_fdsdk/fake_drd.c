/* A fake Force Dimension SDK (libdrd/libdhd) for dsguide's tests: the subset of the DHD calls that
 * dsguide.devices.ForceDimensionDevice uses, over a simulated point mass, plus test hooks (fake*).
 * Every other symbol the Python bindings bind at import is a generated stub that fails (stubs.c).
 * The mass integrates in 0.1 ms steps up to the monotonic clock at every position read and force
 * write: the force written is what moves it, with a test "hand" spring and viscous friction. */
#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define NOT_OPEN -1
static int opened = 0, forces_on = 0, gravity = 0;
static double x[3], v[3], f[3], hand_target[3], hand_k = 0.0, hand_b = 0.0;
static double mass = 0.25, friction = 1.0, max_force = 12.0, last_t = -1.0, watchdog = 0.0, last_write = -1.0;
static int watchdog_trips = 0;
static long reads = 0, writes = 0, fail_after = -1, nonzero_writes = 0;
static const char* last_error = "no error";
static int last_errno = 0;
static int system_type = 33; /* omega.3 */
static int nan_velocity = 0;  /* test hook: the velocity reads NaN (the position stays finite) */

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static void advance(void) {
    double t = now();
    if (watchdog > 0 && forces_on && last_write >= 0 && t - last_write > watchdog) { /* the firmware's watchdog */
        forces_on = 0;
        ++watchdog_trips;
    }
    if (last_t < 0) last_t = t;
    double left = t - last_t;
    if (left > 0.01) left = 0.01; /* a stalled caller does not make the mass jump */
    last_t = t;
    const double h = 1e-4;
    while (left > 1e-12) {
        double dt = left < h ? left : h;
        for (int j = 0; j < 3; ++j) {
            double fj = (forces_on ? f[j] : 0.0) + hand_k * (hand_target[j] - x[j]) - hand_b * v[j] - friction * v[j];
            v[j] += dt * fj / mass;
            x[j] += dt * v[j];
        }
        left -= dt;
    }
}

static int fail(const char* what, int code) {
    last_error = what;
    last_errno = code;
    return -1;
}

void dhdGetSDKVersion(int* major, int* minor, int* release, int* revision) {
    *major = 3; *minor = 16; *release = 0; *revision = 0;
}
int dhdErrorGetLast(void) { return last_errno; }
const char* dhdErrorGetLastStr(void) { return last_error; }
const char* dhdErrorGetStr(int e) { (void)e; return last_error; }
double dhdGetTime(void) { return now(); }

int dhdOpen(void) {
    if (getenv("FAKE_FD_NO_DEVICE")) return fail("no device found (fake SDK)", 5);
    opened = 1;
    advance();
    return 0;
}
int dhdOpenID(char id) { return id == 0 ? dhdOpen() : fail("invalid device index (fake SDK)", 20); }
int dhdClose(char id) { (void)id; opened = 0; forces_on = 0; return 0; }
int dhdStop(char id) { (void)id; forces_on = 0; return 0; }
int dhdGetSystemType(char id) { (void)id; return opened ? system_type : fail("device not open (fake SDK)", 12); }
const char* dhdGetSystemName(char id) { (void)id; return system_type == 33 ? "omega.3 (fake)" : "omega.7 (fake)"; }
bool dhdHasGripper(char id) { (void)id; return system_type != 33; }
int dhdGetGripperGap(double* gap, char id) { (void)id; *gap = 0.02; return 0; }
int dhdEnableForce(bool on, char id) { (void)id; if (!opened) return fail("device not open (fake SDK)", 12); forces_on = on; return 0; }
int dhdSetGravityCompensation(bool on, char id) { (void)id; gravity = on; return opened ? 0 : fail("device not open (fake SDK)", 12); }

int dhdGetPosition(double* px, double* py, double* pz, char id) {
    (void)id;
    if (!opened) return fail("device not open (fake SDK)", 12);
    ++reads;
    if (fail_after >= 0 && reads > fail_after) return fail("communication error: USB transfer timed out (fake SDK)", 2);
    advance();
    *px = x[0]; *py = x[1]; *pz = x[2];
    return 0;
}
int dhdGetLinearVelocity(double* vx, double* vy, double* vz, char id) {
    (void)id;
    if (!opened) return fail("device not open (fake SDK)", 12);
    *vx = v[0]; *vy = v[1]; *vz = v[2];
    if (nan_velocity) *vy = NAN;
    return 0;
}
int dhdSetForce(double fx, double fy, double fz, char id) {
    (void)id;
    if (!opened) return fail("device not open (fake SDK)", 12);
    advance();
    last_write = now();
    ++writes;
    double n = sqrt(fx * fx + fy * fy + fz * fz), s = n > max_force ? max_force / n : 1.0;
    f[0] = fx * s; f[1] = fy * s; f[2] = fz * s;
    if (n > 0) ++nonzero_writes;
    return n > max_force ? 2 : 0; /* DHD_MOTOR_SATURATED */
}

int dhdSetWatchdog(unsigned char val, char id) {
    (void)id;
    if (getenv("FAKE_FD_NO_WATCHDOG")) return fail("the watchdog is not supported by this device (fake SDK)", 4);
    watchdog = 125e-6 * val;
    return opened ? 0 : fail("device not open (fake SDK)", 12);
}

/* ---- test hooks ---- */
void fakeReset(int type) {
    opened = forces_on = gravity = 0;
    memset(x, 0, sizeof x); memset(v, 0, sizeof v); memset(f, 0, sizeof f);
    hand_k = hand_b = 0.0; reads = writes = nonzero_writes = 0; fail_after = -1; last_t = -1.0;
    watchdog = 0.0; last_write = -1.0; watchdog_trips = 0; nan_velocity = 0;
    last_error = "no error"; last_errno = 0; system_type = type;
}
void fakeSetPosition(double px, double py, double pz) { x[0] = px; x[1] = py; x[2] = pz; }
void fakeSetHand(double tx, double ty, double tz, double k, double b) {
    hand_target[0] = tx; hand_target[1] = ty; hand_target[2] = tz; hand_k = k; hand_b = b;
}
void fakeFailAfter(long n) { fail_after = n; }
void fakeNanVelocity(int on) { nan_velocity = on; }
void fakeState(double* out) { /* x(3), v(3), f(3), opened, forces_on, gravity, writes, watchdog [s], trips */
    for (int j = 0; j < 3; ++j) { out[j] = x[j]; out[3 + j] = v[j]; out[6 + j] = f[j]; }
    out[9] = opened; out[10] = forces_on; out[11] = gravity; out[12] = (double)writes;
    out[13] = watchdog; out[14] = watchdog_trips;
}

/* the generated stubs (stubs.c) report this */
int fake_stub(const char* name) {
    static char text[160];
    snprintf(text, sizeof text, "%s is not implemented in the fake SDK", name);
    return fail(text, 10);
}
