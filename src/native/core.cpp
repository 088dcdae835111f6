// Python bindings of the native core (nanobind): the module, its constants, and one binding file per
// topic (bind_*.cpp, helpers in bind.hpp). Plain data in and out; the real-time paths (HapticLoop's
// thread) never touch Python objects.
#include "bind.hpp"

NB_MODULE(_core, m) {
    m.doc() = "dsguide's native core: VSDS tick, simulated device, collision check and the real-time haptic loop";
    m.attr("MAX_DIM") = dsguide::kMaxDim;
    m.attr("FAULT_OVERRUN") = dsguide::kFaultOverrun;
    m.attr("FAULT_DEVICE") = dsguide::kFaultDevice;
    dsguide::bind::models(m);
    dsguide::bind::controllers(m);
    dsguide::bind::devices(m);
    dsguide::bind::loop(m);
    dsguide::bind::trial(m);
}
