// Free mode (control.base.FreeMode): zero force, guidance off; the input guard as in every controller.
#pragma once

#include "common.hpp"

namespace dsguide {

class FreeCore : public ControllerCore {
  public:
    explicit FreeCore(int dim) : dim_(dim) { reset(); }
    int dim() const override { return dim_; }
    void reset() override { reset_last(); }
    void tick(double t, const double* x, const double* v, Command& cmd) override {
        cmd.saturated = false;
        cmd.closeness = 0.0;
        cmd.k_perp = 0.0;
        if (input_fault(t, x, v, dim_, cmd)) return;
        for (int j = 0; j < dim_; ++j) cmd.force[j] = 0.0;
        cmd.active = false;
    }
    ControllerCore* clone() const override { return new FreeCore(*this); }

  private:
    int dim_;
};

}  // namespace dsguide
