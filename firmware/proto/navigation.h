// Codecs of the navigation inputs of the pose estimator: ISO 11783-7 ground-based and machine
// selected speed, NMEA 2000 rate of turn, attitude, position rapid (single frames, in
// dbc/fieldgrid.dbc) and GNSS position data 129029 (a fast-packet message, reassembled by
// proto/fast_packet.h; not expressible in a DBC, its layout is below). SI units on this side,
// the J1939 / NMEA 2000 scalings only here. All functions: constant time, no allocation.
//
// Sources of the layouts (public): ISO 11783-7 speed messages as AgIsoStack++ reads and writes
// them (isobus_speed_distance_messages.cpp: GBSD = speed u16 mm/s, distance u32 mm, byte 6
// reserved, byte 7 bits 0-1 direction; MSS = same speed/distance, byte 6 bits 0-5 exit/reason
// code, byte 7 bits 0-1 direction, 2-4 speed source, 5-7 limit status), the NMEA 2000 field
// list as published by canboat (127251, 127257, 129025, 129029).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "proto/messages.h"

namespace fg::proto {

inline constexpr std::uint32_t kPgnGroundBasedSpeedDistance = 0xFE49;
inline constexpr std::uint32_t kPgnMachineSelectedSpeed = 0xF022;
inline constexpr std::uint32_t kPgnRateOfTurn = 0x1F113;        // NMEA 2000 127251
inline constexpr std::uint32_t kPgnAttitude = 0x1F119;          // NMEA 2000 127257
inline constexpr std::uint32_t kPgnPositionRapid = 0x1F801;     // NMEA 2000 129025
inline constexpr std::uint32_t kPgnGnssPositionData = 0x1F805;  // NMEA 2000 129029 (fast packet)

// ---- ISO 11783-7 ground-based speed and distance (0xFE49) ---------------------------------
/// Same speed / distance ranges and wrap as WBSD (kWbsdDistanceWrapM); direction as WBSD: a
/// direction flagged *error* leaves the speed's sign unknown, so the speed is not valid
/// (kNotAvailable); a direction *not available* is taken as forward (many tractors send none).
struct GroundBasedSpeedDistance {
  bool speed_valid = false;
  double speed_mps = 0.0;  ///< magnitude; the sign is in `direction`
  bool distance_valid = false;
  double distance_m = 0.0;  ///< cumulative, wraps at kWbsdDistanceWrapM
  Direction direction = Direction::kNotAvailable;
};

/// kOk when speed and distance are valid; kNotAvailable when either is error / n.a. (the
/// other is still filled) or the direction is error; kMalformed on a length other than 8 or a
/// reserved raw value (speed 0xFB00..0xFDFF, distance 0xFB000000..0xFDFFFFFF).
Decode decode_gbsd(const bus::CanFrame& f, GroundBasedSpeedDistance& out);
bus::CanFrame encode_gbsd(const GroundBasedSpeedDistance& v, std::uint8_t source);

// ---- ISO 11783-7 machine selected speed (0xF022) ------------------------------------------
/// Which sensor the tractor ECU selected (3 bits).
enum class SpeedSource : std::uint8_t {
  kWheelBased = 0,
  kGroundBased = 1,
  kNavigationBased = 2,
  kBlended = 3,
  kSimulated = 4,
  kNotAvailable = 7,
};

struct MachineSelectedSpeed {
  bool speed_valid = false;
  double speed_mps = 0.0;  ///< magnitude; the sign is in `direction`
  bool distance_valid = false;
  double distance_m = 0.0;               ///< cumulative, wraps at kWbsdDistanceWrapM
  std::uint8_t exit_reason_code = 0x3F;  ///< 6 bits; 0x3F = not available
  Direction direction = Direction::kNotAvailable;
  SpeedSource source = SpeedSource::kNotAvailable;
  std::uint8_t limit_status = 7;  ///< 3 bits
};

/// Classification as decode_gbsd; also kMalformed for a reserved speed source (5, 6). The exit
/// code and limit status are passed through unchecked (not used).
Decode decode_mss(const bus::CanFrame& f, MachineSelectedSpeed& out);
bus::CanFrame encode_mss(const MachineSelectedSpeed& v, std::uint8_t source);

// ---- NMEA 2000 rate of turn (127251) -------------------------------------------------------
inline constexpr double kRateOfTurnScale = 3.125e-8;  // 1/32 x 1e-6 rad/s
/// Largest |rate of turn| accepted. A field machine turns at most ~1.5 rad/s (a tracked
/// tractor spinning on the spot); 5 rad/s (286 deg/s, above the +-250 deg/s of a typical MEMS
/// gyro) leaves room for a simulator running faster than real time (20 m/s, the pose's speed
/// limit, on a 5 m headland turn is 4 rad/s). The field itself reaches +-67 rad/s.
inline constexpr double kRateOfTurnMaxRadS = 5.0;

struct RateOfTurn {
  std::uint8_t sid = 0xFF;
  bool rate_valid = false;
  /// NMEA 2000 sign: positive turning to starboard (clockwise seen from above). The REP-103
  /// yaw rate (counter-clockwise positive) is the negative of this.
  double rate_rad_s = 0.0;
};

/// Raw int32: 0x7FFFFFFF n.a., 0x7FFFFFFE error (kNotAvailable), 0x7FFFFFFD reserved or
/// |rate| > kRateOfTurnMaxRadS (kMalformed). Length 8 only.
Decode decode_rate_of_turn(const bus::CanFrame& f, RateOfTurn& out);
bus::CanFrame encode_rate_of_turn(const RateOfTurn& v, std::uint8_t source);

// ---- NMEA 2000 attitude (127257) -----------------------------------------------------------
/// Angles int16 1e-4 rad: yaw and roll in +-pi, pitch in +-pi/2 (an Euler pitch beyond is
/// the same attitude as another triple: not a valid encoding); 0x7FFF / 0x7FFE n.a. / error,
/// beyond the range malformed (the whole frame).
/// NMEA 2000 signs as sent: yaw clockwise from north, pitch bow up positive, roll starboard
/// down positive. The estimator converts to REP-103 (see pose/ekf.h).
inline constexpr std::int16_t kAttitudePitchRawMax = 15708;  // pi/2 in 1e-4 rad, rounded up

struct Attitude {
  std::uint8_t sid = 0xFF;
  bool yaw_valid = false;
  double yaw_rad = 0.0;
  bool pitch_valid = false;
  double pitch_rad = 0.0;
  bool roll_valid = false;
  double roll_rad = 0.0;
};

/// kOk when pitch and roll (the values the estimator uses) are valid; yaw may be n.a.
Decode decode_attitude(const bus::CanFrame& f, Attitude& out);
bus::CanFrame encode_attitude(const Attitude& v, std::uint8_t source);

// ---- NMEA 2000 position rapid update (129025) ----------------------------------------------
struct PositionRapid {
  bool valid = false;
  double latitude_deg = 0.0;   ///< WGS84, north positive
  double longitude_deg = 0.0;  ///< WGS84, east positive
};

/// int32 1e-7 deg each. Either 0x7FFFFFFF / 0x7FFFFFFE -> kNotAvailable (the other is then
/// not looked at: nothing is used); |lat| > 90 or |lon| > 180 (also 0x7FFFFFFD) ->
/// kMalformed. Length 8 only.
Decode decode_position_rapid(const bus::CanFrame& f, PositionRapid& out);
bus::CanFrame encode_position_rapid(const PositionRapid& v, std::uint8_t source);

// ---- NMEA 2000 GNSS position data (129029, fast packet) ------------------------------------
// Payload layout (little-endian), 43 bytes + 4 per reference station:
//   0 SID u8 | 1 date u16 days since 1970-01-01 | 3 time u32 0.0001 s since midnight |
//   7 latitude i64 1e-16 deg | 15 longitude i64 1e-16 deg | 23 altitude i64 1e-6 m (WGS84
//   ellipsoid) | 31 bits 0-3 GNSS type, 4-7 method | 32 bits 0-1 integrity, 2-7 reserved |
//   33 satellites u8 | 34 HDOP i16 0.01 | 36 PDOP i16 0.01 | 38 geoidal separation i32 0.01 m |
//   42 reference stations u8 | per station: u16 (bits 0-3 type, 4-15 id), u16 age 0.01 s.
inline constexpr std::size_t kGnssPositionMinLen = 43;
inline constexpr std::size_t kFastPacketMaxLen = 223;

// Physical bounds of 129029's values: a fix outside them is kMalformed (counted and dropped),
// so it never reaches the estimator or the persisted map datum (app: map.datum).
/// Altitude above the WGS84 ellipsoid: the lowest land (Dead Sea shore, -430 m MSL) and the
/// geoid's lowest point (-106 m) stay above -1000 m; 20 km is above any field.
inline constexpr double kGnssAltitudeMinM = -1000.0;
inline constexpr double kGnssAltitudeMaxM = 20000.0;
/// HDOP / PDOP raw int16 0.01: 0 .. 9999 (99.99); 0x7FFF n.a. and 0x7FFE error are "not
/// valid"; negative values and 10000 .. 0x7FFD are malformed.
inline constexpr std::int16_t kGnssDopRawMax = 9999;
/// Satellites used: GPS, GLONASS, Galileo and BeiDou have ~120 satellites in orbit, about half
/// above the horizon at once; 100 leaves room for regional systems and SBAS. 0xFE (error) and
/// 0xFF (n.a.) are accepted as markers; 101 .. 0xFD are malformed.
inline constexpr std::uint8_t kGnssMaxSatellites = 100;
/// Geoidal separation (geoid above ellipsoid): the EGM96 geoid lies within -107 .. +86 m.
inline constexpr double kGnssGeoidalSeparationMaxM = 200.0;

/// Fix quality (129029 "method"), ordered so that a larger value is (up to kRtkFloat) a
/// better fix; kRtkFloat is worse than kRtkFixed, so compare with gnss_method_rank().
enum class GnssMethod : std::uint8_t {
  kNoGnss = 0,
  kGnssFix = 1,
  kDgnssFix = 2,
  kPreciseGnss = 3,
  kRtkFixed = 4,
  kRtkFloat = 5,
  kEstimated = 6,  ///< dead reckoning
  kManualInput = 7,
  kSimulated = 8,
  kNotAvailable = 15,
};

/// Quality rank for thresholds: no fix / estimated / manual / simulated / n.a. 0, GNSS 1,
/// DGNSS 2, precise 3, RTK float 4, RTK fixed 5.
constexpr int gnss_method_rank(GnssMethod m) {
  switch (m) {
    case GnssMethod::kGnssFix: return 1;
    case GnssMethod::kDgnssFix: return 2;
    case GnssMethod::kPreciseGnss: return 3;
    case GnssMethod::kRtkFloat: return 4;
    case GnssMethod::kRtkFixed: return 5;
    default: return 0;
  }
}

struct GnssPosition {
  std::uint8_t sid = 0xFF;
  bool date_time_valid = false;
  std::uint16_t days_since_1970 = 0xFFFF;
  double seconds_since_midnight = 0.0;
  bool position_valid = false;
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
  bool altitude_valid = false;
  double altitude_m = 0.0;       ///< above the WGS84 ellipsoid
  std::uint8_t gnss_type = 0xF;  ///< 0 GPS, 1 GLONASS, 2 GPS+GLONASS, ... (4 bits)
  GnssMethod method = GnssMethod::kNotAvailable;
  std::uint8_t integrity = 3;      ///< 0 no checking, 1 safe, 2 caution, 3 n.a.
  std::uint8_t satellites = 0xFF;  ///< 0xFF n.a.
  bool hdop_valid = false;
  double hdop = 0.0;
  bool pdop_valid = false;
  double pdop = 0.0;
  bool geoidal_separation_valid = false;
  double geoidal_separation_m = 0.0;
  std::uint8_t reference_stations = 0;
  bool correction_age_valid = false;
  double correction_age_s = 0.0;  ///< age of the first reference station's corrections
};

/// Decodes a reassembled 129029 payload. kMalformed when shorter than 43 bytes or than the
/// reference stations it declares, or |lat| > 90, |lon| > 180 (unless one of them is n.a.),
/// a method 9..14, or a value outside the physical bounds above (altitude, HDOP, PDOP,
/// satellites, geoidal separation); kNotAvailable when the position is n.a. (int64 max /
/// max-1) or the method is n.a.; else kOk (a kOk fix may still be kNoGnss: check `method`).
/// Every value it returns is finite. Constant time (reads at most the first station).
Decode decode_gnss_position(const std::uint8_t* data, std::size_t len, GnssPosition& out);
/// Encodes `v` with one reference station when correction_age_valid (else none) into `out`;
/// returns the payload length (43 or 47).
std::size_t encode_gnss_position(const GnssPosition& v,
                                 std::array<std::uint8_t, kFastPacketMaxLen>& out);

}  // namespace fg::proto
