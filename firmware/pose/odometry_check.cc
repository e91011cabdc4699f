#include "pose/odometry_check.h"

#include <cmath>

#include "core/math.h"

namespace fg::pose {
namespace {

constexpr core::TimeUs kTogetherUs = 250'000;  ///< two readings this close describe one moment
constexpr double kMovingMps = 0.2;             ///< below: standing, no direction

}  // namespace

OdometryCheck::OdometryCheck(const Config& config) : config_(config) {
  for (Sensor& s : sensors_) s.k_var = config_.scale_sigma0 * config_.scale_sigma0;
}

double OdometryCheck::scale_sigma(int s) const {
  return std::sqrt(sensors_[static_cast<std::size_t>(s)].k_var);
}

bool OdometryCheck::speed_disagrees(core::TimeUs t_us) const {
  for (const Sensor& s : sensors_) {
    if (t_us < s.dropped_until_us) return true;
  }
  return false;
}

double OdometryCheck::travelled_at(const Sensor& s, core::TimeUs t_us) const {
  if (!s.have || t_us <= s.last_us) return s.travelled_m;
  const core::TimeUs held =
      t_us - s.last_us < config_.max_gap_us ? t_us - s.last_us : config_.max_gap_us;
  return s.travelled_m + std::fabs(s.last_mps) * static_cast<double>(held) * 1e-6;
}

void OdometryCheck::on_speed(int index, double reported_mps, core::TimeUs t_us) {
  Sensor& s = sensors_[static_cast<std::size_t>(index)];
  if (s.have && t_us >= s.last_us) {
    const core::TimeUs dt = t_us - s.last_us;
    if (dt > config_.max_gap_us) {
      s.gap = true;
    } else {
      s.travelled_m += std::fabs(s.last_mps) * static_cast<double>(dt) * 1e-6;
    }
  }
  s.have = true;
  s.last_mps = reported_mps;
  if (t_us > s.last_us) s.last_us = t_us;
  if (window_open_ && std::fabs(reported_mps) > kMovingMps) {
    const int sign = reported_mps > 0.0 ? 1 : -1;
    if (window_sign_ == 0) window_sign_ = sign;
    if (sign != window_sign_) window_reversed_ = true;
  }
  compare_pair(index, t_us);
}

void OdometryCheck::compare_pair(int index, core::TimeUs t_us) {
  const Sensor& a = sensors_[static_cast<std::size_t>(index)];
  for (int other = 0; other < kSensors; ++other) {
    if (other == index) continue;
    Sensor& b = sensors_[static_cast<std::size_t>(other)];
    core::TimeUs& since = pair_since_us_[static_cast<std::size_t>(index < other ? index : other)]
                                        [static_cast<std::size_t>(index < other ? other : index)];
    if (!b.have || t_us > b.last_us + kTogetherUs || !speed_usable(index, t_us) ||
        !speed_usable(other, t_us)) {
      since = 0;  // not fresh together, or already dropped: nothing to compare
      continue;
    }
    const double va = a.k * a.last_mps;
    const double vb = b.k * b.last_mps;
    const double bound = std::fmax(config_.disagreement_mps,
                                   config_.disagreement * std::fmax(std::fabs(va), std::fabs(vb)));
    if (std::fabs(va - vb) <= bound) {
      since = 0;
      continue;
    }
    if (since == 0) since = t_us;
    if (t_us - since < config_.disagreement_hold_us) continue;
    // Which one is right is known only if GNSS confirmed one of them lately.
    Sensor& sa = sensors_[static_cast<std::size_t>(index)];
    const bool a_ok = t_us < sa.confirmed_until_us;
    const bool b_ok = t_us < b.confirmed_until_us;
    if (!a_ok || b_ok) sa.dropped_until_us = t_us + config_.drop_us;
    if (!b_ok || a_ok) b.dropped_until_us = t_us + config_.drop_us;
    if (a_ok && b_ok) {  // both confirmed and now apart: neither is trusted
      sa.dropped_until_us = b.dropped_until_us = t_us + config_.drop_us;
    }
    counters_.pair_disagreements.inc();
    since = 0;
  }
}

void OdometryCheck::open_window(const Eigen::Vector2d& p, double yaw, core::TimeUs t_us) {
  window_open_ = true;
  window_p_ = p;
  window_yaw_ = yaw;
  window_sign_ = 0;
  window_reversed_ = false;
  for (Sensor& s : sensors_) {
    s.in_window = s.have && t_us <= s.last_us + config_.max_gap_us;
    s.window_start_m = travelled_at(s, t_us);
    s.gap = false;
  }
}

void OdometryCheck::on_fix(const Eigen::Vector2d& antenna_map, double yaw_map_rad, double sigma_m,
                           double signed_speed_mps, core::TimeUs t_us) {
  if (!window_open_) {
    open_window(antenna_map, yaw_map_rad, t_us);
    return;
  }
  const double turn = core::wrap_angle(yaw_map_rad - window_yaw_);
  if (std::fabs(turn) > config_.max_turn_rad || window_reversed_) {
    open_window(antenna_map, yaw_map_rad, t_us);  // not a straight run: start again here
    return;
  }
  const Eigen::Vector2d chord = antenna_map - window_p_;
  const double b = chord.norm();
  if (b < std::fmax(config_.window_min_m, 30.0 * sigma_m)) return;
  counters_.windows.inc();
  for (Sensor& s : sensors_) {
    if (!s.in_window || s.gap || t_us > s.last_us + config_.max_gap_us) continue;
    const double d = travelled_at(s, t_us) - s.window_start_m;
    const double ratio = b / std::fmax(d, 0.01 * b);  // a sensor reading 0 while moving: 100
    if (std::fabs(ratio - 1.0) > config_.disagreement) {
      s.dropped_until_us = t_us + config_.drop_us;
      counters_.speed_disagreements.inc();
      continue;
    }
    s.confirmed_until_us = t_us + config_.confirm_us;
    s.dropped_until_us = 0;  // GNSS agrees with it: whatever a pair check said is overruled
    if (!config_.estimate_scale) continue;
    s.k_var += config_.scale_walk_sigma * config_.scale_walk_sigma;
    const double r_var = 2.0 * sigma_m * sigma_m / (d * d) + 0.002 * 0.002;
    const double gain = s.k_var / (s.k_var + r_var);
    s.k += gain * (ratio - s.k);
    s.k_var *= 1.0 - gain;
    s.k = std::fmin(std::fmax(s.k, config_.scale_min), config_.scale_max);
  }
  // The course over ground along the chord against base_link's mean yaw (reverse: opposite).
  double course = std::atan2(chord.y(), chord.x());
  if (window_sign_ < 0 || (window_sign_ == 0 && signed_speed_mps < 0.0)) course += core::kPi;
  if (std::fabs(core::wrap_angle(course - (window_yaw_ + 0.5 * turn))) >
      config_.course_disagreement_rad) {
    heading_dropped_until_us_ = t_us + config_.drop_us;
    counters_.course_disagreements.inc();
  }
  open_window(antenna_map, yaw_map_rad, t_us);
}

}  // namespace fg::pose
