// The estimator's inputs in its own terms (SI units, REP-103 signs), so pose depends on no wire
// format: app/pose_inputs.h turns the decoded ISOBUS / NMEA 2000 messages into these.
#pragma once

#include <cstdint>

namespace fg::pose {

/// Speed sensors, in rank order: a fresh better one suppresses the lesser (pose/ekf.h).
enum class SpeedSensor : std::uint8_t { kWheel = 0, kGround = 1, kMachineSelected = 2 };

/// The sensor behind a machine-selected speed, which sets its sigma.
enum class SpeedSource : std::uint8_t {
  kWheelBased,
  kGroundBased,
  kNavigationBased,
  kOther,  ///< blended, simulated or not named
};

/// One reading of a speed sensor (ISO 11783-7 wheel- and ground-based speed, machine selected
/// speed). The cumulative distance, where the sensor sends one, says how far the machine went
/// since the previous reading: when the speed steps, it places the step (Ekf::on_speed).
struct SpeedReading {
  SpeedSensor sensor = SpeedSensor::kWheel;
  double signed_speed_mps = 0.0;
  SpeedSource mss_source = SpeedSource::kOther;  ///< the MSS's sensor, which sets its sigma
  bool distance_valid = false;
  double distance_m = 0.0;       ///< cumulative, counted up in either direction
  double distance_wrap_m = 0.0;  ///< where the distance wraps to 0
};

/// Fix method of a GNSS position, ordered by quality: gnss_rank() is its rank, the scale of
/// Ekf::Config::min_gnss_rank.
enum class GnssMethod : std::uint8_t {
  kNone = 0,  ///< no fix, or one not measured (estimated, manual, simulated)
  kGnss = 1,
  kDgnss = 2,
  kPrecise = 3,
  kRtkFloat = 4,
  kRtkFixed = 5,
};

constexpr int gnss_rank(GnssMethod m) { return static_cast<int>(m); }

/// A full GNSS fix (NMEA 2000 129029): its quality applies to the position updates that follow
/// it while it is fresh.
struct GnssFix {
  bool position_valid = false;
  double latitude_deg = 0.0;   ///< WGS84
  double longitude_deg = 0.0;  ///< WGS84
  bool altitude_valid = false;
  double altitude_m = 0.0;  ///< above the WGS84 ellipsoid
  GnssMethod method = GnssMethod::kNone;
  bool hdop_valid = false;
  double hdop = 0.0;
  /// The receiver's own 1-sigma of the horizontal position (NMEA 0183 GST): when valid it is
  /// the fix's sigma, instead of the method's (Ekf::Config::gnss_sigma_*) times the HDOP.
  bool sigma_valid = false;
  double sigma_m = 0.0;
};

/// A position between full fixes (NMEA 2000 129025 rapid update), of the latest fix's quality.
struct PositionUpdate {
  bool valid = false;
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
};

/// Roll and pitch of base_link, REP-103 (roll right side down positive, pitch nose down
/// positive).
struct Attitude {
  bool valid = false;  ///< both angles known
  double roll_rad = 0.0;
  double pitch_rad = 0.0;
};

}  // namespace fg::pose
