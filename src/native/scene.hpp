// The scene's per-tick collision test: the native twin of dsguide.scene.Scene.collision_check.
#pragma once

#include <vector>

#include "common.hpp"

namespace dsguide {

class SceneCore {
  public:
    // boxes: (B, 2, n) flattened: lower corner then upper corner of each collider.
    SceneCore(int dim, std::vector<double> boxes, double radius) : dim_(dim), boxes_(std::move(boxes)), r2_(radius * radius) {}

    int dim() const { return dim_; }

    bool touches(const double* p) const {
        const int n = dim_;
        const size_t B = boxes_.size() / (2 * n);
        for (size_t b = 0; b < B; ++b) {
            const double* lo = &boxes_[b * 2 * n];
            const double* hi = lo + n;
            double d2 = 0.0;
            for (int j = 0; j < n; ++j) {
                double g = p[j] < lo[j] ? lo[j] - p[j] : (p[j] > hi[j] ? p[j] - hi[j] : 0.0);
                d2 += g * g;
            }
            if (d2 <= r2_) return true;
        }
        return false;
    }

  private:
    int dim_;
    std::vector<double> boxes_;
    double r2_;
};

}  // namespace dsguide
