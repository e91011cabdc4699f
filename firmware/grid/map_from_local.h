// The map <- local frame of the rolling grid, as the lookups beyond the window use it (the
// coverage prior, the global tile store): a rigid 2-D transform whose sine and cosine are
// recomputed only when the yaw changes (it is set every cycle, looked up per cell), and
// whether the local frame is anchored to the map at all.
#pragma once

#include <cmath>
#include <cstdint>

namespace fg::grid {

class MapFromLocal {
 public:
  explicit MapFromLocal(bool valid) : valid_(valid) {}

  /// Constant time: two trigonometric calls when the yaw changed, none otherwise.
  void set(double x_m, double y_m, double yaw_rad, bool valid) {
    valid_ = valid;
    if (yaw_rad != yaw_rad_) {
      yaw_rad_ = yaw_rad;
      cos_ = std::cos(yaw_rad);
      sin_ = std::sin(yaw_rad);
    }
    x_m_ = x_m;
    y_m_ = y_m;
  }
  bool valid() const { return valid_; }
  /// The map point of local point (lx, ly). Constant time.
  void apply(double lx, double ly, double& x, double& y) const {
    x = cos_ * lx - sin_ * ly + x_m_;
    y = sin_ * lx + cos_ * ly + y_m_;
  }
  /// The local point of map point (x, y). Constant time.
  void invert(double x, double y, double& lx, double& ly) const {
    const double dx = x - x_m_, dy = y - y_m_;
    lx = cos_ * dx + sin_ * dy;
    ly = -sin_ * dx + cos_ * dy;
  }

 private:
  bool valid_;
  double x_m_ = 0.0, y_m_ = 0.0, yaw_rad_ = 0.0, cos_ = 1.0, sin_ = 0.0;
};

/// The frame and anchor epoch a window's cells were last placed with on the map, and the rule
/// of a re-anchor, which places them anew (the global layers, the processed layer): a new epoch
/// (map <- odom initialised again), or the frame moving the window's centre more than kJumpM
/// on the map within one (GNSS back after a long outage; the filter's corrections are
/// centimetres a fix, as ImplementFootprint::kMaxCorrectionPerSweepM). Constant time.
class WindowPlacement {
 public:
  static constexpr double kJumpM = 2.0;

  bool placed() const { return placed_; }
  /// The frame of the last placement.
  const MapFromLocal& frame() const { return frame_; }
  /// Whether placing the window (local centre cx, cy) with `now` of `epoch` is a re-anchor.
  bool reanchor(const MapFromLocal& now, std::uint32_t epoch, double cx, double cy) const {
    if (!placed_) return false;
    if (epoch != epoch_) return true;
    double x0 = 0.0, y0 = 0.0, x1 = 0.0, y1 = 0.0;
    frame_.apply(cx, cy, x0, y0);
    now.apply(cx, cy, x1, y1);
    return std::hypot(x1 - x0, y1 - y0) > kJumpM;
  }
  void place(const MapFromLocal& now, std::uint32_t epoch) {
    frame_ = now;
    epoch_ = epoch;
    placed_ = true;
  }

 private:
  MapFromLocal frame_{false};
  std::uint32_t epoch_ = 0;
  bool placed_ = false;
};

}  // namespace fg::grid
