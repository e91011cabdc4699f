#include "pose/dead_reckoning.h"

#include <cmath>

namespace fg::pose {
namespace {

constexpr double kPi = 3.141592653589793;

double wrap_pi(double a) {
  while (a > kPi) a -= 2.0 * kPi;
  while (a <= -kPi) a += 2.0 * kPi;
  return a;
}

}  // namespace

void DeadReckoning::on_heading(double heading_rad, core::TimeUs now_us) {
  yaw_rad_ = wrap_pi(kPi / 2.0 - heading_rad);
  if (!have_heading_) yaw_at_last_step_ = yaw_rad_;
  pose_.yaw_rad = yaw_rad_;
  have_heading_ = true;
  heading_at_us_ = now_us;
}

void DeadReckoning::on_wheel(const proto::WheelBasedSpeedDistance& wbsd, core::TimeUs now_us) {
  const bool reverse = wbsd.direction == proto::Direction::kReverse;
  double step_m = 0.0;
  bool have_step = false;
  if (wbsd.distance_valid) {
    if (have_distance_) {
      double delta = wbsd.distance_m - last_distance_m_;
      if (delta < 0.0) delta += proto::kWbsdDistanceWrapM;  // counter wrapped
      step_m = delta;
      have_step = true;
    }
    have_distance_ = true;
    last_distance_m_ = wbsd.distance_m;
  } else if (wbsd.speed_valid && have_wheel_) {
    const core::TimeUs dt_us = now_us - wheel_at_us_;
    if (dt_us <= config_.speed_timeout_us) {
      step_m = wbsd.speed_mps * static_cast<double>(dt_us) * 1e-6;
      have_step = true;
      counters_.speed_fallbacks.inc();
    }
    // The odometer's next value would count this stretch again: restart its baseline.
    have_distance_ = false;
  }
  if (wbsd.speed_valid) {
    speed_mps_ = reverse ? -wbsd.speed_mps : wbsd.speed_mps;
    have_wheel_ = true;
    wheel_at_us_ = now_us;
  }
  if (!have_step || step_m == 0.0) return;
  if (step_m > config_.max_step_m) {
    counters_.distance_jumps.inc();
    return;
  }
  if (!have_heading_ || now_us - heading_at_us_ > config_.heading_timeout_us) {
    counters_.steps_without_heading.inc();
    return;
  }
  // Chord of a constant-curvature arc points along the mean of its end headings.
  const double mid = yaw_at_last_step_ + 0.5 * wrap_pi(yaw_rad_ - yaw_at_last_step_);
  const double signed_step = reverse ? -step_m : step_m;
  pose_.x_m += signed_step * std::cos(mid);
  pose_.y_m += signed_step * std::sin(mid);
  yaw_at_last_step_ = yaw_rad_;
}

bool DeadReckoning::valid(core::TimeUs now_us) const {
  return have_heading_ && have_wheel_ && now_us - heading_at_us_ <= config_.heading_timeout_us &&
         now_us - wheel_at_us_ <= config_.speed_timeout_us;
}

}  // namespace fg::pose
