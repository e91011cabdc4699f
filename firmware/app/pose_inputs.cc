#include "app/pose_inputs.h"

#include "pose/inputs.h"

namespace fg::app {
namespace {

double signed_speed(double magnitude_mps, proto::Direction d) {
  return d == proto::Direction::kReverse ? -magnitude_mps : magnitude_mps;
}

/// The estimator's terms of the MSS speed source and the 129029 fix method.
pose::SpeedSource speed_source(proto::SpeedSource s) {
  switch (s) {
    case proto::SpeedSource::kWheelBased: return pose::SpeedSource::kWheelBased;
    case proto::SpeedSource::kGroundBased: return pose::SpeedSource::kGroundBased;
    case proto::SpeedSource::kNavigationBased: return pose::SpeedSource::kNavigationBased;
    default: return pose::SpeedSource::kOther;
  }
}

pose::GnssMethod gnss_method(proto::GnssMethod m) {
  switch (m) {
    case proto::GnssMethod::kGnssFix: return pose::GnssMethod::kGnss;
    case proto::GnssMethod::kDgnssFix: return pose::GnssMethod::kDgnss;
    case proto::GnssMethod::kPreciseGnss: return pose::GnssMethod::kPrecise;
    case proto::GnssMethod::kRtkFloat: return pose::GnssMethod::kRtkFloat;
    case proto::GnssMethod::kRtkFixed: return pose::GnssMethod::kRtkFixed;
    default: return pose::GnssMethod::kNone;
  }
}

pose::GnssMethod gnss_method(proto::GgaQuality q) {
  switch (q) {
    case proto::GgaQuality::kGps: return pose::GnssMethod::kGnss;
    case proto::GgaQuality::kDgps: return pose::GnssMethod::kDgnss;
    case proto::GgaQuality::kPps: return pose::GnssMethod::kPrecise;
    case proto::GgaQuality::kRtkFixed: return pose::GnssMethod::kRtkFixed;
    case proto::GgaQuality::kRtkFloat: return pose::GnssMethod::kRtkFloat;
    default: return pose::GnssMethod::kNone;  // invalid, estimated, manual, simulation
  }
}

/// The three ISO 11783-7 speed messages share speed, distance (one wrap) and direction.
template <typename Message>
pose::SpeedReading reading(pose::SpeedSensor sensor, const Message& v) {
  pose::SpeedReading r;
  r.sensor = sensor;
  r.signed_speed_mps = signed_speed(v.speed_mps, v.direction);
  r.distance_valid = v.distance_valid;
  r.distance_m = v.distance_m;
  r.distance_wrap_m = proto::kWbsdDistanceWrapM;
  return r;
}

/// A 129029 and a GGA carry the same fix fields; only their quality's terms differ.
template <typename Fix>
pose::GnssFix gnss_fix(const Fix& v, pose::GnssMethod method) {
  pose::GnssFix f;
  f.position_valid = v.position_valid;
  f.latitude_deg = v.latitude_deg;
  f.longitude_deg = v.longitude_deg;
  f.altitude_valid = v.altitude_valid;
  f.altitude_m = v.altitude_m;
  f.method = method;
  f.hdop_valid = v.hdop_valid;
  f.hdop = v.hdop;
  return f;
}

}  // namespace

void feed(pose::Ekf& ekf, const proto::WheelBasedSpeedDistance& v, core::TimeUs now_us) {
  if (v.speed_valid) ekf.on_speed(reading(pose::SpeedSensor::kWheel, v), now_us);
}

void feed(pose::Ekf& ekf, const proto::GroundBasedSpeedDistance& v, core::TimeUs now_us) {
  if (v.speed_valid) ekf.on_speed(reading(pose::SpeedSensor::kGround, v), now_us);
}

void feed(pose::Ekf& ekf, const proto::MachineSelectedSpeed& v, core::TimeUs now_us) {
  if (v.speed_valid) {
    pose::SpeedReading r = reading(pose::SpeedSensor::kMachineSelected, v);
    r.mss_source = speed_source(v.source);
    ekf.on_speed(r, now_us);
  }
}

void feed(pose::Ekf& ekf, const proto::RateOfTurn& v, core::TimeUs now_us) {
  if (v.rate_valid) ekf.on_yaw_rate(-v.rate_rad_s, now_us);
}

void feed(pose::Ekf& ekf, const proto::Attitude& v, core::TimeUs now_us) {
  // Starboard down = right side down: a positive REP-103 roll; bow up turns about +y (left)
  // the negative way.
  ekf.on_attitude({v.pitch_valid && v.roll_valid, v.roll_rad, -v.pitch_rad}, now_us);
}

void feed(pose::Ekf& ekf, const proto::PositionRapid& v, core::TimeUs now_us) {
  ekf.on_position_update({v.valid, v.latitude_deg, v.longitude_deg}, now_us);
}

void feed(pose::Ekf& ekf, const proto::GnssPosition& v, core::TimeUs now_us) {
  ekf.on_gnss_fix(gnss_fix(v, gnss_method(v.method)), now_us);
}

void feed(pose::Ekf& ekf, const proto::NmeaGga& v, bool sigma_valid, double sigma_m,
          core::TimeUs now_us) {
  pose::GnssFix f = gnss_fix(v, gnss_method(v.quality));
  f.sigma_valid = sigma_valid;
  f.sigma_m = sigma_m;
  ekf.on_gnss_fix(f, now_us);
}

}  // namespace fg::app
