#include "pose/ekf.h"

#include <cmath>

#include <Eigen/LU>

#include "core/math.h"

namespace fg::pose {
namespace {

double seconds(core::TimeUs us) { return static_cast<double>(us) * 1e-6; }

double sq(double v) { return v * v; }

Eigen::Matrix2d rot(double a) {
  const double c = std::cos(a);
  const double s = std::sin(a);
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  return r;
}

/// d rot(a) / da applied to v.
Eigen::Vector2d drot(double a, const Eigen::Vector2d& v) {
  const double c = std::cos(a);
  const double s = std::sin(a);
  return {-s * v.x() - c * v.y(), c * v.x() - s * v.y()};
}

}  // namespace

Ekf::Ekf(const Config& config) : config_(config), check_(config.odometry) {
  if (config_.has_origin) {
    enu_ = LocalEnu(config_.origin);
    has_origin_ = true;
  }
}

bool Ekf::fresh(core::TimeUs last_us, bool have, core::TimeUs timeout_us,
                core::TimeUs now_us) const {
  return have && (now_us <= last_us || now_us - last_us <= timeout_us);
}

bool Ekf::inputs_fresh(core::TimeUs now_us) const {
  return fresh(speed_us_, have_speed_, config_.speed_timeout_us, now_us) &&
         fresh(heading_us_, have_heading_, config_.heading_timeout_us, now_us);
}

core::TimeUs Ekf::deadline_us() const {
  const core::TimeUs a = speed_us_ + config_.speed_timeout_us;
  const core::TimeUs b = heading_us_ + config_.heading_timeout_us;
  return a < b ? a : b;
}

bool Ekf::valid(core::TimeUs now_us) const { return mode_ == Mode::kValid && inputs_fresh(now_us); }

void Ekf::predict(double dt, core::TimeUs end_us, StateVector& s, StateCovariance& P) const {
  const bool gyro = fresh(rate_us_, have_rate_, config_.yaw_rate_timeout_us, end_us);
  const double w = gyro ? rate_rad_s_ - s(kBias) : 0.0;
  const double v = s(kV);
  const double yaw_mid = s(kYaw) + 0.5 * w * dt;
  const double c = std::cos(yaw_mid);
  const double sn = std::sin(yaw_mid);
  s(kX) += v * dt * c;
  s(kY) += v * dt * sn;
  s(kYaw) = core::wrap_angle(s(kYaw) + w * dt);

  StateCovariance F = StateCovariance::Identity();
  F(kX, kYaw) = -v * dt * sn;
  F(kX, kV) = dt * c;
  F(kY, kYaw) = v * dt * c;
  F(kY, kV) = dt * sn;
  if (gyro) {
    F(kX, kBias) = 0.5 * v * dt * dt * sn;
    F(kY, kBias) = -0.5 * v * dt * dt * c;
    F(kYaw, kBias) = -dt;
  }
  const double qp = config_.position_psd_per_m * std::fabs(v) * dt;
  StateVector q;
  q << qp, qp, (gyro ? config_.yaw_rate_psd : config_.yaw_rate_psd_no_gyro) * dt,
      config_.accel_psd * dt, config_.gyro_bias_psd * dt;
  StateCovariance next = F * P * F.transpose();
  next.diagonal() += q;
  P = 0.5 * (next + next.transpose());
}

void Ekf::update_scalar(int i, double innovation, double variance) {
  const double S = P_(i, i) + variance;
  const StateVector K = P_.col(i) / S;
  s_ += K * innovation;
  s_(kYaw) = core::wrap_angle(s_(kYaw));
  StateCovariance A = StateCovariance::Identity();
  A.col(i) -= K;  // I - K e_i^T
  StateCovariance next = A * P_ * A.transpose();
  next += (K * K.transpose()) * variance;
  P_ = 0.5 * (next + next.transpose());
}

void Ekf::advance(core::TimeUs now_us) {
  if (now_us < t_us_) {
    counters_.late_inputs.inc();
    return;
  }
  if (mode_ != Mode::kValid) {  // uninitialised or frozen by a gap
    t_us_ = now_us;
    return;
  }
  const core::TimeUs deadline = deadline_us();
  if (now_us > deadline) {
    if (deadline > t_us_) predict(seconds(deadline - t_us_), deadline, s_, P_);
    mode_ = Mode::kInvalid;
    invalid_since_us_ = deadline > t_us_ ? deadline : t_us_;
    speed_at_loss_mps_ = s_(kV);
    counters_.pose_invalidations.inc();
    if (!fresh(speed_us_, have_speed_, config_.speed_timeout_us, now_us)) {
      counters_.speed_timeouts.inc();
    }
    if (!fresh(heading_us_, have_heading_, config_.heading_timeout_us, now_us)) {
      counters_.heading_timeouts.inc();
    }
    t_us_ = now_us;
    return;
  }
  if (now_us > t_us_) predict(seconds(now_us - t_us_), now_us, s_, P_);
  t_us_ = now_us;
}

void Ekf::start_or_resume(core::TimeUs now_us) {
  if (mode_ == Mode::kValid || !inputs_fresh(now_us)) return;
  const double sh2 = sq(config_.heading_sigma_rad);
  const double sv2 = sq(speed_sigma_mps_);
  if (mode_ == Mode::kUninitialised) {
    s_ = StateVector::Zero();
    P_ = StateCovariance::Zero();
    P_(kBias, kBias) = sq(config_.initial_bias_sigma_rad_s);
  } else {
    const double gap_s = now_us > invalid_since_us_ ? seconds(now_us - invalid_since_us_) : 0.0;
    const double speed = std::fmax(std::fabs(speed_at_loss_mps_), config_.gap_speed_sigma_mps);
    const double g2 = sq(speed * gap_s);
    P_.row(kYaw).setZero();
    P_.col(kYaw).setZero();
    P_.row(kV).setZero();
    P_.col(kV).setZero();
    P_(kX, kX) += g2;
    P_(kY, kY) += g2;
    counters_.resumes.inc();
    check_.restart();  // odom did not follow the machine through the gap
  }
  s_(kYaw) = heading_yaw_rad_;
  s_(kV) = speed_mps_;
  P_(kYaw, kYaw) = sh2;
  P_(kV, kV) = sv2;
  mode_ = Mode::kValid;
  if (now_us > t_us_) t_us_ = now_us;
}

// ---- speed -----------------------------------------------------------------------------------
bool Ekf::travel(double previous_m, const SpeedReading& r, double dt_s, double& travelled_m) const {
  double d = r.distance_m - previous_m;
  if (d < 0.0 && r.distance_wrap_m > 0.0) d += r.distance_wrap_m;
  // A distance that went back, or further than the speed limit allows (a sensor restart), says
  // nothing about the interval. 0.1 m covers the distance's and the clock's resolution.
  if (!(d >= 0.0) || d > config_.max_speed_mps * dt_s + 0.1) return false;
  travelled_m = d;
  return true;
}

double Ekf::speed_sigma(SpeedSensor sensor, SpeedSource mss_source) const {
  switch (sensor) {
    case SpeedSensor::kWheel: return config_.speed_sigma_wheel_mps;
    case SpeedSensor::kGround: return config_.speed_sigma_ground_mps;
    case SpeedSensor::kMachineSelected:
      switch (mss_source) {
        case SpeedSource::kWheelBased: return config_.speed_sigma_wheel_mps;
        case SpeedSource::kGroundBased:
        case SpeedSource::kNavigationBased: return config_.speed_sigma_ground_mps;
        default: return config_.speed_sigma_mss_mps;
      }
  }
  return config_.speed_sigma_wheel_mps;
}

void Ekf::on_speed(const SpeedReading& r, core::TimeUs now_us) {
  advance(now_us);
  double v = r.signed_speed_mps;
  if (!std::isfinite(v) || std::fabs(v) > config_.max_speed_mps) {
    counters_.speed_rejected.inc();
    return;
  }
  const auto rank = static_cast<unsigned>(r.sensor);
  const Odometer before = odometer_[rank];
  odometer_[rank] = {r.distance_valid && std::isfinite(r.distance_m), r.distance_m, now_us};
  check_.on_speed(static_cast<int>(rank), v, now_us);
  if (!check_.speed_usable(static_cast<int>(rank), now_us)) {
    counters_.speed_dropped.inc();  // as if the sensor were absent: a lesser one takes over
    return;
  }
  v *= check_.scale(static_cast<int>(rank));
  for (unsigned better = rank + 1; better < 3; ++better) {
    if (fresh(sensor_us_[better], have_sensor_[better], config_.speed_source_hold_us, now_us)) {
      counters_.speed_superseded.inc();
      if (now_us > speed_us_) speed_us_ = now_us;  // speed is present, from a lesser sensor
      return;
    }
  }
  have_sensor_[rank] = true;
  if (now_us > sensor_us_[rank]) sensor_us_[rank] = now_us;
  const core::TimeUs previous_speed_us = have_speed_ ? speed_us_ : now_us;
  have_speed_ = true;
  speed_mps_ = v;
  speed_sigma_mps_ = speed_sigma(r.sensor, r.mss_source);
  if (now_us > speed_us_) speed_us_ = now_us;
  sensor_in_use_ = static_cast<int>(rank);
  if (mode_ != Mode::kValid) {
    start_or_resume(now_us);
    return;
  }
  if (std::fabs(v - s_(kV)) > kMaxSpeedInnovationMps) {
    // A step no tractor makes between two readings (an instant stop or start, as a simulator
    // sends): the speed starts again from the reading instead of the filter trailing it.
    // The step fell somewhere since the previous reading, and the position already advanced
    // with the old speed over that interval. Where this sensor's distance covers the same
    // interval it says how far the machine went: the position is moved along the heading by
    // the difference (to the distance's 1 mm). Otherwise it is off by up to the step times
    // the interval: the position covariance takes that, and GNSS pulls the pose back instead
    // of being gated (odom itself keeps the error).
    const double dt = now_us > previous_speed_us ? seconds(now_us - previous_speed_us) : 0.0;
    const Eigen::Vector2d heading(std::cos(s_(kYaw)), std::sin(s_(kYaw)));
    double travelled_m = 0.0;
    if (odometer_[rank].valid && before.valid && before.t_us == previous_speed_us &&
        travel(before.distance_m, r, dt, travelled_m)) {
      const double direction = std::fabs(v) >= std::fabs(s_(kV)) ? v : s_(kV);
      const double along_m =
          std::copysign(travelled_m * check_.scale(static_cast<int>(rank)), direction) -
          s_(kV) * dt;
      s_(kX) += along_m * heading.x();
      s_(kY) += along_m * heading.y();
      counters_.speed_steps_placed.inc();
    } else {
      P_.block<2, 2>(kX, kX) += sq((v - s_(kV)) * dt) * heading * heading.transpose();
    }
    s_(kV) = v;
    P_.row(kV).setZero();
    P_.col(kV).setZero();
    P_(kV, kV) = sq(speed_sigma_mps_);
    counters_.speed_resets.inc();
    return;
  }
  update_scalar(kV, v - s_(kV), sq(speed_sigma_mps_));
  counters_.speed_updates.inc();
}

// ---- yaw rate, heading, attitude ------------------------------------------------------------
void Ekf::on_yaw_rate(double yaw_rate_rad_s, core::TimeUs now_us) {
  advance(now_us);  // the interval before now used the previous rate (zero-order hold)
  if (!std::isfinite(yaw_rate_rad_s)) return;
  have_rate_ = true;
  rate_rad_s_ = yaw_rate_rad_s;
  if (now_us > rate_us_) rate_us_ = now_us;
}

void Ekf::on_heading(double true_heading_rad, core::TimeUs now_us) {
  advance(now_us);
  if (!std::isfinite(true_heading_rad)) return;
  if (!check_.heading_usable(now_us)) {
    counters_.heading_dropped.inc();  // disagrees with the GNSS course: as if absent
    return;
  }
  have_heading_ = true;
  heading_yaw_rad_ = core::wrap_angle(core::kHalfPi - true_heading_rad);
  if (now_us > heading_us_) heading_us_ = now_us;
  if (mode_ != Mode::kValid) {
    start_or_resume(now_us);
    return;
  }
  const double innovation = core::wrap_angle(heading_yaw_rad_ - s_(kYaw));
  if (std::fabs(innovation) > kMaxHeadingInnovationRad) {
    // The heading jumped further than any turn between two readings: it is an absolute
    // measurement, so the yaw starts again from it instead of averaging a wrong state.
    s_(kYaw) = heading_yaw_rad_;
    P_.row(kYaw).setZero();
    P_.col(kYaw).setZero();
    P_(kYaw, kYaw) = sq(config_.heading_sigma_rad);
    counters_.heading_resets.inc();
    return;
  }
  update_scalar(kYaw, innovation, sq(config_.heading_sigma_rad));
  counters_.heading_updates.inc();
}

void Ekf::on_attitude(const Attitude& v, core::TimeUs now_us) {
  advance(now_us);
  if (!v.valid) return;
  have_attitude_ = true;
  roll_rad_ = v.roll_rad;
  pitch_rad_ = v.pitch_rad;
  if (now_us > attitude_us_) attitude_us_ = now_us;
}

void Ekf::tick(core::TimeUs now_us) { advance(now_us); }

// ---- GNSS -> map from odom ------------------------------------------------------------------
double Ekf::gnss_sigma(GnssMethod method, bool hdop_valid, double hdop) const {
  double sigma = config_.gnss_sigma_gnss_m;
  switch (method) {
    case GnssMethod::kDgnss: sigma = config_.gnss_sigma_dgnss_m; break;
    case GnssMethod::kPrecise: sigma = config_.gnss_sigma_precise_m; break;
    case GnssMethod::kRtkFloat: sigma = config_.gnss_sigma_rtk_float_m; break;
    case GnssMethod::kRtkFixed: sigma = config_.gnss_sigma_rtk_fixed_m; break;
    default: break;
  }
  return (hdop_valid && hdop > 1.0) ? sigma * hdop : sigma;
}

void Ekf::on_position_update(const PositionUpdate& v, core::TimeUs now_us) {
  advance(now_us);
  if (!v.valid) return;
  have_rapid_ = true;
  if (now_us > rapid_us_) rapid_us_ = now_us;
  if (!fresh(quality_us_, have_quality_, config_.gnss_quality_timeout_us, now_us)) {
    counters_.gnss_no_quality.inc();
    return;
  }
  if (gnss_rank(quality_method_) < config_.min_gnss_rank) {
    counters_.gnss_below_threshold.inc();
    return;
  }
  Geodetic g{v.latitude_deg, v.longitude_deg,
             quality_altitude_valid_ ? quality_altitude_m_ : enu_.origin().height_m};
  gnss_fix(g, quality_sigma(), now_us);
}

void Ekf::on_gnss_fix(const GnssFix& v, core::TimeUs now_us) {
  advance(now_us);
  have_quality_ = true;
  quality_method_ = v.position_valid ? v.method : GnssMethod::kNone;
  quality_hdop_valid_ = v.hdop_valid;
  quality_hdop_ = v.hdop;
  quality_sigma_valid_ = v.sigma_valid;
  quality_sigma_m_ = v.sigma_m;
  quality_altitude_valid_ = v.altitude_valid;
  quality_altitude_m_ = v.altitude_m;
  if (now_us > quality_us_) quality_us_ = now_us;
  if (!v.position_valid) return;
  if (fresh(rapid_us_, have_rapid_, config_.gnss_rapid_timeout_us, now_us)) return;
  if (gnss_rank(v.method) < config_.min_gnss_rank) {
    counters_.gnss_below_threshold.inc();
    return;
  }
  Geodetic g{v.latitude_deg, v.longitude_deg,
             v.altitude_valid ? v.altitude_m : enu_.origin().height_m};
  gnss_fix(g, quality_sigma(), now_us);
}

double Ekf::quality_sigma() {
  if (!quality_sigma_valid_) return gnss_sigma(quality_method_, quality_hdop_valid_, quality_hdop_);
  counters_.gnss_measured_sigma.inc();
  return std::fmax(quality_sigma_m_, kMinGnssSigmaM);
}

void Ekf::gnss_fix(const Geodetic& g, double sigma_m, core::TimeUs now_us) {
  if (!valid(now_us)) {
    counters_.gnss_while_invalid.inc();
    return;
  }
  if (!has_origin_) {
    enu_ = LocalEnu(g);
    has_origin_ = true;
  }
  const Eigen::Vector2d p = enu_.to_enu(g).head<2>();
  const Eigen::Vector2d lever{config_.antenna_x_m, config_.antenna_y_m};
  const double yaw = s_(kYaw);
  const Eigen::Vector2d a = s_.head<2>() + rot(yaw) * lever;  // antenna in odom
  const Eigen::Matrix2d pxy = P_.topLeftCorner<2, 2>();
  const double r2 = sq(sigma_m);

  const auto initialise = [&](double theta, double theta_var) {
    m_.head<2>() = p - rot(theta) * a;
    m_(2) = theta;
    M_ = Eigen::Matrix3d::Zero();
    M_(0, 0) = M_(1, 1) = r2;
    M_(2, 2) = theta_var;
    pxy_at_fix_ = pxy;
    xy_at_fix_ = s_.head<2>();
    map_us_ = now_us;
    gnss_rejections_ = 0;
    map_valid_ = true;
    check_.restart();
    check_.on_fix(p, core::wrap_angle(yaw + theta), sigma_m, s_(kV), now_us);
  };
  if (!map_valid_) {
    initialise(0.0, sq(config_.map_yaw_sigma0_rad));
    counters_.gnss_updates.inc();
    return;
  }

  // Grow the transform by the odom drift since the previous fix (and a small random walk).
  const double dt = now_us > map_us_ ? seconds(now_us - map_us_) : 0.0;
  const double scale_sigma = sensor_in_use_ >= 0 ? check_.scale_sigma(sensor_in_use_) : 0.0;
  const double slip_m2 = sq(scale_sigma * (s_.head<2>() - xy_at_fix_).norm());
  M_(0, 0) +=
      std::fmax(0.0, pxy(0, 0) - pxy_at_fix_(0, 0)) + slip_m2 + config_.map_translation_psd * dt;
  M_(1, 1) +=
      std::fmax(0.0, pxy(1, 1) - pxy_at_fix_(1, 1)) + slip_m2 + config_.map_translation_psd * dt;
  M_(2, 2) += config_.map_yaw_psd * dt;
  pxy_at_fix_ = pxy;
  xy_at_fix_ = s_.head<2>();
  map_us_ = now_us;

  const double theta = m_(2);
  const Eigen::Vector2d predicted = rot(theta) * a + m_.head<2>();
  const Eigen::Vector2d innovation = p - predicted;
  Eigen::Matrix<double, 2, 3> H;
  H.leftCols<2>().setIdentity();
  H.col(2) = drot(theta, a);
  const Eigen::Vector2d lever_jac = rot(theta) * drot(yaw, lever);
  Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * r2;
  R += lever_jac * lever_jac.transpose() * P_(kYaw, kYaw);
  const Eigen::Matrix2d S = H * M_ * H.transpose() + R;
  const Eigen::Matrix2d S_inv = S.inverse();
  const double d2 = innovation.dot(S_inv * innovation);
  if (!(d2 <= config_.gnss_gate_chi2)) {
    counters_.gnss_gated.inc();
    if (++gnss_rejections_ >= config_.gnss_reset_after) {
      initialise(theta, M_(2, 2));
      counters_.gnss_resets.inc();
    }
    return;
  }
  gnss_rejections_ = 0;
  const Eigen::Matrix<double, 3, 2> K = M_ * H.transpose() * S_inv;
  m_ += K * innovation;
  m_(2) = core::wrap_angle(m_(2));
  const Eigen::Matrix3d A = Eigen::Matrix3d::Identity() - K * H;
  const Eigen::Matrix3d next = A * M_ * A.transpose() + K * R * K.transpose();
  M_ = 0.5 * (next + next.transpose());
  counters_.gnss_updates.inc();
  check_.on_fix(p, core::wrap_angle(yaw + m_(2)), sigma_m, s_(kV), now_us);
}

// ---- outputs ---------------------------------------------------------------------------------
PoseEstimate Ekf::odom_pose(core::TimeUs now_us) const {
  PoseEstimate e;
  e.stamp_us = now_us;
  if (mode_ == Mode::kUninitialised) return e;
  StateVector s = s_;
  StateCovariance P = P_;
  if (mode_ == Mode::kValid) {
    const core::TimeUs deadline = deadline_us();
    const core::TimeUs end = now_us < deadline ? now_us : deadline;
    if (end > t_us_) predict(seconds(end - t_us_), end, s, P);
  }
  e.pose.position = Eigen::Vector3d(s(kX), s(kY), 0.0);
  e.pose.yaw_rad = s(kYaw);
  const bool att = fresh(attitude_us_, have_attitude_, config_.attitude_timeout_us, now_us);
  e.pose.roll_rad = att ? roll_rad_ : 0.0;
  e.pose.pitch_rad = att ? pitch_rad_ : 0.0;
  const double att_var = sq(att ? config_.attitude_sigma_rad : config_.attitude_missing_sigma_rad);
  PoseCovariance& C = e.covariance;
  C.setZero();
  C.topLeftCorner<2, 2>() = P.topLeftCorner<2, 2>();
  C(0, 5) = C(5, 0) = P(kX, kYaw);
  C(1, 5) = C(5, 1) = P(kY, kYaw);
  C(5, 5) = P(kYaw, kYaw);
  C(2, 2) = sq(config_.z_sigma_m);
  C(3, 3) = att_var;
  C(4, 4) = att_var;
  e.valid = valid(now_us);
  return e;
}

PoseEstimate Ekf::map_pose(core::TimeUs now_us) const {
  PoseEstimate e = odom_pose(now_us);
  if (!map_valid_) {
    e.valid = false;
    return e;
  }
  const double theta = m_(2);
  const Eigen::Vector2d p_odom = e.pose.position.head<2>();
  const Eigen::Matrix2d r = rot(theta);
  const Eigen::Vector2d p_map = r * p_odom + m_.head<2>();
  Eigen::Matrix3d J = Eigen::Matrix3d::Identity();
  J.block<2, 1>(0, 2) = drot(theta, p_odom);
  Eigen::Matrix3d C3 = J * M_ * J.transpose();
  Eigen::Matrix2d drift = Eigen::Matrix2d::Zero();
  drift(0, 0) = std::fmax(0.0, e.covariance(0, 0) - pxy_at_fix_(0, 0));
  drift(1, 1) = std::fmax(0.0, e.covariance(1, 1) - pxy_at_fix_(1, 1));
  C3.topLeftCorner<2, 2>() += r * drift * r.transpose();
  C3(2, 2) += e.covariance(5, 5);
  e.pose.position.head<2>() = p_map;
  e.pose.yaw_rad = core::wrap_angle(e.pose.yaw_rad + theta);
  PoseCovariance& C = e.covariance;
  const int idx[3] = {0, 1, 5};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) C(idx[i], idx[j]) = C3(i, j);
  }
  return e;
}

Transform2Estimate Ekf::map_from_odom() const {
  Transform2Estimate t;
  t.transform = {m_(0), m_(1), m_(2)};
  t.covariance = M_;
  t.valid = map_valid_;
  return t;
}

}  // namespace fg::pose
