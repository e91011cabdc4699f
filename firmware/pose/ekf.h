// Planar pose EKF in the REP-105 `odom` frame, plus the `map` -> `odom` transform from GNSS.
//
// Frames (REP-103/105): `map` = local ENU at the field origin (config, or the first fix of good
// enough quality; x east, y north, z up); `odom` = continuous, never jumps (but for a step in
// speed placed by its distance, at most one reading's travel: see on_speed), drifts;
// `base_link` = the vehicle (x forward, y left, z up). Yaw is counter-clockwise from east in
// both frames.
//
// Odom filter, state s = [x, y, yaw, v, b] (5, fixed size):
//   x, y  m     base_link in odom
//   yaw   rad   REP-103 yaw, (-pi, pi]
//   v     m/s   signed forward speed (reverse negative)
//   b     rad/s bias of the rate-of-turn sensor (REP-103 sign)
// Prediction over dt (only while speed and heading are fresh), with w = rate - b when a rate of
// turn is fresh, else w = 0 and a larger yaw process noise:
//   yaw_mid = yaw + w dt/2; x += v dt cos(yaw_mid); y += v dt sin(yaw_mid); yaw += w dt
//   (the chord of a constant-curvature arc), v and b random walks.
// Process noise from spectral densities (so the result does not depend on how often inputs
// arrive): Q_vv = accel_psd dt, Q_yaw = yaw_rate_psd dt (or yaw_rate_psd_no_gyro dt),
// Q_bb = gyro_bias_psd dt, Q_xx = Q_yy = position_psd_per_m |v| dt (wheel/ground slip).
// Measurements (scalar, Joseph form, so P stays symmetric positive semi-definite):
//   speed    z = k v_reported (k: the sensor's scale, its slip estimated from GNSS,
//            pose/odometry_check.h); one source at a time, the best fresh one that no
//            cross-check dropped: MSS > GBSD > WBSD (WBSD is
//            slip-prone and has the largest sigma; an MSS carries the TECU's own choice and
//            is weighted by the sensor it names). Lower-priority sources are counted and
//            ignored while a better one was heard within speed_source_hold_us, so correlated
//            copies are never fused twice; they still count as "speed present" for validity.
//            An innovation beyond kMaxSpeedInnovationMps restarts v from the reading; the
//            position, advanced with the old speed since the previous reading, is moved by
//            what the sensor's distance says was travelled in that interval (a step from
//            standstill would otherwise leave odom a whole reading's travel behind for good);
//            without a distance the position covariance takes the worst case.
//   heading  z = yaw (127250 true heading converted: yaw = pi/2 - heading), innovation wrapped;
//            an innovation beyond kMaxHeadingInnovationRad restarts the yaw from the heading.
//   attitude 127257 pitch/roll are not in the planar state: the latest fresh values (REP-103
//            signs; app/pose_inputs.h converts N2K's) and attitude_sigma go into the 3D pose;
//            without fresh attitude, roll = pitch = 0 with attitude_missing_sigma. z = 0 with
//            z_sigma (the planar odom frame).
// The yaw-rate bias b is observable through heading updates while turning or not.
//
// map -> odom, state m = [tx, ty, theta] (3) with covariance M: p_map = R(theta) p_odom + t.
// GNSS never touches the odom state. A fix (129025 with the quality of the latest 129029, or a
// 129029 alone when no 129025 stream is fresh) of rank >= min_gnss_rank (pose/inputs.h:
// gnss_rank) updates m with sigma by fix method (RTK fixed / float / DGNSS / ...) times
// max(1, HDOP). The antenna lever arm (base_link) is applied. Before each update M's
// translation grows by the increase of the odom position covariance since the previous fix
// (that is exactly the drift the transform has to absorb) plus (scale sigma x distance)^2 (the
// slip not yet estimated) plus map_translation_psd dt.
// Innovations beyond a chi-square gate are rejected and counted; after gnss_reset_after
// consecutive rejections the transform is re-initialised from the fix (map -> odom may jump;
// the local grid, in odom, does not). The first good fix initialises t (theta = 0 with
// map_yaw_sigma0). GNSS latency is not compensated (fix applied at its receive time).
//
// Validity: valid(now) is true while the filter is initialised and speed AND heading are
// fresh (their timeouts). When either goes stale the pose is invalid (mapping must stop; no
// motion is guessed beyond the timeout), the fault counter `pose_invalidations` and the
// per-input timeout counter rise once per loss, and the state is frozen. Resume, when both
// are fresh again: the position stays where it was (odom never jumps), yaw and speed are
// re-initialised from the latest heading and speed (they are absolute measurements; the
// vehicle may have turned during the gap), their cross-covariances cleared, and the position
// covariance grown by (max(|v at loss|, gap_speed_sigma) x gap)^2 per axis: the unknown motion
// during the gap. The next GNSS fixes see that growth in the transform (above) and re-anchor
// map -> odom. The bias is kept.
//
// Time: every call takes the input's receive time (TimeUs); inputs are processed in order, a
// time older than the filter's is applied at the filter's time and counted (`late_inputs`).
// Cost: every call is constant time (5x5 and 3x3 fixed-size Eigen, no loops over history), no
// allocation, no system calls. Memory: sizeof(Ekf), reported by the tests (about 1.3 KiB).
#pragma once

#include <cstdint>

#include <Eigen/Core>

#include "core/clock.h"
#include "core/counter.h"
#include "core/math.h"
#include "pose/geodesy.h"
#include "pose/inputs.h"
#include "pose/odometry_check.h"
#include "pose/pose.h"

namespace fg::pose {

struct Transform2Estimate {
  Transform2 transform;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  ///< of (x, y, yaw)
  bool valid = false;                                    ///< initialised from a good fix
};

class Ekf {
 public:
  /// A receiver's own sigma is taken down to 5 mm: below, an RTK receiver's optimism would make
  /// every later fix a jump the gate refuses.
  static constexpr double kMinGnssSigmaM = 0.005;
  /// A heading innovation beyond this (30 degrees) is a jump, not noise: the yaw restarts from
  /// the heading (counted) instead of the filter averaging across it.
  static constexpr double kMaxHeadingInnovationRad = core::deg_to_rad(30.0);
  /// A speed innovation beyond this (a step of 1 m/s between two readings, 10 m/s^2 at 10 Hz)
  /// restarts the speed from the reading (counted) instead of the filter trailing it.
  static constexpr double kMaxSpeedInnovationMps = 1.0;
  using StateVector = Eigen::Matrix<double, 5, 1>;
  using StateCovariance = Eigen::Matrix<double, 5, 5>;
  enum Index : int { kX = 0, kY = 1, kYaw = 2, kV = 3, kBias = 4 };

  struct Config {
    core::TimeUs speed_timeout_us = 500'000;
    core::TimeUs heading_timeout_us = 500'000;
    core::TimeUs yaw_rate_timeout_us = 200'000;
    core::TimeUs attitude_timeout_us = 500'000;
    /// A speed sensor heard within this time suppresses the lesser ones (MSS > GBSD > WBSD);
    /// after it, the next best takes over (without a gap in validity).
    core::TimeUs speed_source_hold_us = 250'000;
    core::TimeUs gnss_quality_timeout_us = 2'500'000;  ///< 129029 quality applies to 129025
    core::TimeUs gnss_rapid_timeout_us = 500'000;      ///< 129025 stream fresh: 129029 pos unused
    // Process noise (spectral densities).
    double accel_psd = 0.1;              ///< m^2/s^3
    double yaw_rate_psd = 1e-5;          ///< rad^2/s, with a rate of turn
    double yaw_rate_psd_no_gyro = 0.05;  ///< rad^2/s, without
    double gyro_bias_psd = 1e-9;         ///< rad^2/s^3
    double position_psd_per_m = 2e-4;    ///< m^2 per metre travelled
    // Measurement noise (1 sigma).
    double speed_sigma_wheel_mps = 0.15;
    double speed_sigma_ground_mps = 0.05;
    double speed_sigma_mss_mps = 0.08;  ///< MSS naming a blended / simulated / n.a. source
    double heading_sigma_rad = 0.01;
    double attitude_sigma_rad = 0.01;
    double attitude_missing_sigma_rad = 0.05;
    double z_sigma_m = 0.05;
    double max_speed_mps = 20.0;  ///< larger speeds are rejected (counted)
    double initial_bias_sigma_rad_s = 0.01;
    double gap_speed_sigma_mps = 1.0;  ///< lower bound of the speed assumed during a gap
    // GNSS / map -> odom.
    int min_gnss_rank = 2;  ///< gnss_rank: 1 GNSS, 2 DGNSS, 3 precise, 4 float, 5 fixed
    double gnss_sigma_gnss_m = 2.5;
    double gnss_sigma_dgnss_m = 0.7;
    double gnss_sigma_precise_m = 0.5;
    double gnss_sigma_rtk_float_m = 0.3;
    double gnss_sigma_rtk_fixed_m = 0.03;
    double gnss_gate_chi2 = 16.0;  ///< 2 degrees of freedom (99.97 %)
    unsigned gnss_reset_after = 10;
    double map_yaw_sigma0_rad = 0.01;
    double map_yaw_psd = 1e-8;          ///< rad^2/s
    double map_translation_psd = 1e-4;  ///< m^2/s
    double antenna_x_m = 0.0;           ///< GNSS antenna in base_link
    double antenna_y_m = 0.0;
    bool has_origin = false;  ///< else the first good fix becomes the origin
    Geodetic origin;
    OdometryCheck::Config odometry;  ///< speed scale (slip) and cross-checks
  };

  struct Counters {
    core::Counter pose_invalidations;  ///< fault: valid -> invalid transitions
    core::Counter speed_timeouts;      ///< ... of which speed went stale
    core::Counter heading_timeouts;    ///< ... of which heading went stale
    core::Counter resumes;
    core::Counter late_inputs;
    core::Counter speed_updates;
    core::Counter speed_superseded;    ///< a better speed source was fresh
    core::Counter speed_rejected;      ///< beyond max_speed_mps / not finite
    core::Counter speed_dropped;       ///< from a sensor a cross-check dropped (odometry())
    core::Counter speed_resets;        ///< speed restarted from a reading that stepped
    core::Counter speed_steps_placed;  ///< of those, placed by the sensor's distance
    core::Counter heading_updates;
    core::Counter heading_dropped;  ///< while the heading disagrees with the GNSS course
    core::Counter heading_resets;   ///< yaw restarted from a heading that jumped
    core::Counter gnss_updates;
    core::Counter gnss_measured_sigma;  ///< fixes (and updates) with the receiver's own sigma
    core::Counter gnss_below_threshold;
    core::Counter gnss_no_quality;  ///< 129025 without a fresh 129029 quality
    core::Counter gnss_while_invalid;
    core::Counter gnss_gated;
    core::Counter gnss_resets;
  };

  explicit Ekf(const Config& config);

  // ---- inputs, in arrival order; each constant time --------------------------------------
  /// A speed sensor's reading (its distance, where sent, places a step in speed).
  void on_speed(const SpeedReading& r, core::TimeUs now_us);
  /// REP-103 yaw rate (counter-clockwise positive).
  void on_yaw_rate(double yaw_rate_rad_s, core::TimeUs now_us);
  /// True heading, clockwise from north (proto::true_heading_rad of a kOk 127250).
  void on_heading(double true_heading_rad, core::TimeUs now_us);
  /// Roll and pitch; one not valid only advances the filter to `now_us`.
  void on_attitude(const Attitude& v, core::TimeUs now_us);
  /// A position of the latest full fix's quality (129025); one not valid only advances the
  /// filter.
  void on_position_update(const PositionUpdate& v, core::TimeUs now_us);
  /// A full fix (129029): its quality, and its position unless a position update stream is
  /// fresh.
  void on_gnss_fix(const GnssFix& v, core::TimeUs now_us);
  /// Advances time without an input: detects timeouts (counters) and predicts. Call once a
  /// cycle after the inputs.
  void tick(core::TimeUs now_us);

  // ---- outputs; const, constant time -------------------------------------------------------
  bool valid(core::TimeUs now_us) const;
  /// base_link in odom, predicted to `now_us` (not beyond the freshness deadline), with the
  /// 6x6 covariance of (x, y, z, roll, pitch, yaw); `valid` as valid(now_us).
  PoseEstimate odom_pose(core::TimeUs now_us) const;
  /// base_link in map = map_from_odom o odom_pose. Covariance: the transform's, plus the odom
  /// position covariance grown since the last fix, plus the odom yaw variance (the absolute
  /// odom position covariance is not added: it is what the transform absorbs).
  /// `valid` needs valid(now_us) and an initialised transform.
  PoseEstimate map_pose(core::TimeUs now_us) const;
  Transform2Estimate map_from_odom() const;
  /// The map origin (valid once configured or set by the first good fix).
  bool has_origin() const { return has_origin_; }
  const Geodetic& origin() const { return enu_.origin(); }
  const LocalEnu& map_enu() const { return enu_; }

  const StateVector& state() const { return s_; }
  const StateCovariance& covariance() const { return P_; }
  const Counters& counters() const { return counters_; }
  const Config& config() const { return config_; }
  /// Speed scales (slip) and the cross-checks of speed and heading against GNSS.
  const OdometryCheck& odometry() const { return check_; }
  /// The speed sensor of the latest speed update, -1 before the first.
  int speed_sensor_in_use() const { return sensor_in_use_; }

 private:
  enum class Mode : std::uint8_t { kUninitialised, kValid, kInvalid };

  bool fresh(core::TimeUs last_us, bool have, core::TimeUs timeout_us, core::TimeUs now_us) const;
  bool inputs_fresh(core::TimeUs now_us) const;
  core::TimeUs deadline_us() const;
  /// Moves the filter to `now_us`: timeouts (counted, state frozen) or prediction.
  void advance(core::TimeUs now_us);
  /// Predicts (s, P) by dt; the rate of turn is used when fresh at `end_us`.
  void predict(double dt_s, core::TimeUs end_us, StateVector& s, StateCovariance& P) const;
  void update_scalar(int index, double innovation, double variance);
  void start_or_resume(core::TimeUs now_us);
  void gnss_fix(const Geodetic& g, double sigma_m, core::TimeUs now_us);
  double gnss_sigma(GnssMethod method, bool hdop_valid, double hdop) const;
  /// The latest fix's sigma: the receiver's own (not below kMinGnssSigmaM), else the method's.
  double quality_sigma();
  double speed_sigma(SpeedSensor sensor, SpeedSource mss_source) const;
  /// The distance `r` went since `previous_m` (unwrapped); false when it is not a travel over
  /// `dt_s` (went back, or beyond the speed limit).
  bool travel(double previous_m, const SpeedReading& r, double dt_s, double& travelled_m) const;

  Config config_;
  Counters counters_;
  OdometryCheck check_;
  int sensor_in_use_ = -1;
  Mode mode_ = Mode::kUninitialised;
  StateVector s_ = StateVector::Zero();
  StateCovariance P_ = StateCovariance::Zero();
  core::TimeUs t_us_ = 0;  ///< time of s_ / P_

  // Latest inputs.
  bool have_speed_ = false;
  double speed_mps_ = 0.0;
  double speed_sigma_mps_ = 0.0;
  core::TimeUs speed_us_ = 0;
  bool have_sensor_[3] = {false, false, false};
  core::TimeUs sensor_us_[3] = {0, 0, 0};
  /// Each sensor's latest distance reading (valid = it sent one), for a step's travel.
  struct Odometer {
    bool valid = false;
    double distance_m = 0.0;
    core::TimeUs t_us = 0;
  };
  Odometer odometer_[3];
  bool have_heading_ = false;
  double heading_yaw_rad_ = 0.0;
  core::TimeUs heading_us_ = 0;
  bool have_rate_ = false;
  double rate_rad_s_ = 0.0;
  core::TimeUs rate_us_ = 0;
  bool have_attitude_ = false;
  double roll_rad_ = 0.0;
  double pitch_rad_ = 0.0;
  core::TimeUs attitude_us_ = 0;
  // Gap bookkeeping.
  core::TimeUs invalid_since_us_ = 0;
  double speed_at_loss_mps_ = 0.0;

  // map -> odom.
  bool has_origin_ = false;
  LocalEnu enu_;
  bool map_valid_ = false;
  Eigen::Vector3d m_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d M_ = Eigen::Matrix3d::Zero();
  Eigen::Matrix2d pxy_at_fix_ = Eigen::Matrix2d::Zero();  ///< odom P_xy at the last fix
  Eigen::Vector2d xy_at_fix_ = Eigen::Vector2d::Zero();   ///< odom position at the last fix
  core::TimeUs map_us_ = 0;
  unsigned gnss_rejections_ = 0;
  bool have_quality_ = false;
  GnssMethod quality_method_ = GnssMethod::kNone;
  bool quality_hdop_valid_ = false;
  double quality_hdop_ = 0.0;
  bool quality_sigma_valid_ = false;  ///< the latest fix carried the receiver's sigma
  double quality_sigma_m_ = 0.0;
  bool quality_altitude_valid_ = false;
  double quality_altitude_m_ = 0.0;
  core::TimeUs quality_us_ = 0;
  core::TimeUs rapid_us_ = 0;
  bool have_rapid_ = false;
};

}  // namespace fg::pose
