#include "proto/navigation.h"

#include <cmath>

#include "j1939/id.h"

namespace fg::proto {
namespace {

std::uint64_t get_le(const std::uint8_t* d, std::size_t byte, std::size_t n) {
  std::uint64_t v = 0;
  for (std::size_t i = n; i-- > 0;) v = (v << 8) | d[byte + i];
  return v;
}

void put_le(std::uint8_t* d, std::size_t byte, std::size_t n, std::uint64_t v) {
  for (std::size_t i = 0; i < n; ++i) d[byte + i] = static_cast<std::uint8_t>(v >> (8 * i));
}

bus::CanFrame frame(std::uint8_t priority, std::uint32_t pgn, std::uint8_t source) {
  bus::CanFrame f;
  f.id = j1939::encode_id({priority, pgn, source, j1939::kGlobalAddress});
  f.len = 8;
  f.data.fill(0xFF);
  return f;
}

/// Rounds a physical value to a signed raw value clamped to [lo, hi].
std::int64_t to_raw_signed(double value, double scale, std::int64_t lo, std::int64_t hi) {
  const double raw = std::round(value / scale);
  if (!(raw > static_cast<double>(lo))) return lo;  // also NaN
  if (raw >= static_cast<double>(hi)) return hi;
  return static_cast<std::int64_t>(raw);
}

std::uint32_t to_raw_unsigned(double value, double scale, std::uint32_t max_raw) {
  const double raw = std::round(value / scale);
  if (!(raw > 0.0)) return 0;
  return raw >= static_cast<double>(max_raw) ? max_raw : static_cast<std::uint32_t>(raw);
}

// ---- shared: ISO 11783-7 speed (u16 mm/s) + distance (u32 mm) in bytes 0..5 ---------------
enum class Range { kValid, kReserved, kNotAvailable };
Range classify(std::uint64_t raw, std::size_t bytes) {
  const std::uint64_t top = raw >> (8 * (bytes - 1));
  if (top <= 0xFA) return Range::kValid;
  return top >= 0xFE ? Range::kNotAvailable : Range::kReserved;
}

Decode decode_speed_distance(const bus::CanFrame& f, bool& speed_valid, double& speed_mps,
                             bool& distance_valid, double& distance_m) {
  const std::uint64_t speed = get_le(f.data.data(), 0, 2);
  const std::uint64_t distance = get_le(f.data.data(), 2, 4);
  const Range rs = classify(speed, 2);
  const Range rd = classify(distance, 4);
  if (rs == Range::kReserved || rd == Range::kReserved) return Decode::kMalformed;
  speed_valid = rs == Range::kValid;
  speed_mps = speed_valid ? static_cast<double>(speed) * 0.001 : 0.0;
  distance_valid = rd == Range::kValid;
  distance_m = distance_valid ? static_cast<double>(distance) * 0.001 : 0.0;
  return (speed_valid && distance_valid) ? Decode::kOk : Decode::kNotAvailable;
}

/// A direction flagged error leaves the speed's sign unknown: the speed is not used.
Decode apply_direction(Direction direction, Decode d, bool& speed_valid, double& speed_mps) {
  if (direction != Direction::kError) return d;
  speed_valid = false;
  speed_mps = 0.0;
  return Decode::kNotAvailable;
}

void encode_speed_distance(bus::CanFrame& f, bool speed_valid, double speed_mps,
                           bool distance_valid, double distance_m) {
  put_le(f.data.data(), 0, 2, speed_valid ? to_raw_unsigned(speed_mps, 0.001, 0xFAFF) : 0xFFFFu);
  put_le(f.data.data(), 2, 4,
         distance_valid ? to_raw_unsigned(distance_m, 0.001, 0xFAFFFFFFu) : 0xFFFFFFFFu);
}

// ---- shared: NMEA 2000 int16 angle 1e-4 rad in +-pi -----------------------------------------
constexpr std::int64_t kAngleRawMax = 31416;

Decode decode_angle16(const std::uint8_t* d, std::size_t byte, bool& valid, double& rad) {
  const auto s = static_cast<std::int16_t>(static_cast<std::uint16_t>(get_le(d, byte, 2)));
  valid = false;
  rad = 0.0;
  if (s == 0x7FFF || s == 0x7FFE) return Decode::kNotAvailable;
  if (s > kAngleRawMax || s < -kAngleRawMax) return Decode::kMalformed;
  valid = true;
  rad = s * 1e-4;
  return Decode::kOk;
}

void encode_angle16(std::uint8_t* d, std::size_t byte, bool valid, double rad) {
  const std::int64_t raw = valid ? to_raw_signed(rad, 1e-4, -kAngleRawMax, kAngleRawMax) : 0x7FFF;
  put_le(d, byte, 2, static_cast<std::uint16_t>(static_cast<std::int16_t>(raw)));
}

std::int32_t as_i32(std::uint64_t raw) {
  return static_cast<std::int32_t>(static_cast<std::uint32_t>(raw));
}

}  // namespace

// ---- GBSD ----------------------------------------------------------------------------------
Decode decode_gbsd(const bus::CanFrame& f, GroundBasedSpeedDistance& out) {
  if (f.len != 8) return Decode::kMalformed;
  out = GroundBasedSpeedDistance{};
  const Decode d =
      decode_speed_distance(f, out.speed_valid, out.speed_mps, out.distance_valid, out.distance_m);
  if (d == Decode::kMalformed) {
    out = GroundBasedSpeedDistance{};
    return d;
  }
  out.direction = static_cast<Direction>(f.data[7] & 0x3u);
  return apply_direction(out.direction, d, out.speed_valid, out.speed_mps);
}

bus::CanFrame encode_gbsd(const GroundBasedSpeedDistance& v, std::uint8_t source) {
  bus::CanFrame f = frame(3, kPgnGroundBasedSpeedDistance, source);
  encode_speed_distance(f, v.speed_valid, v.speed_mps, v.distance_valid, v.distance_m);
  f.data[7] = static_cast<std::uint8_t>(0xFCu | (static_cast<unsigned>(v.direction) & 0x3u));
  return f;
}

// ---- MSS -----------------------------------------------------------------------------------
Decode decode_mss(const bus::CanFrame& f, MachineSelectedSpeed& out) {
  if (f.len != 8) return Decode::kMalformed;
  out = MachineSelectedSpeed{};
  const Decode d =
      decode_speed_distance(f, out.speed_valid, out.speed_mps, out.distance_valid, out.distance_m);
  if (d == Decode::kMalformed) {
    out = MachineSelectedSpeed{};
    return d;
  }
  const auto source = static_cast<std::uint8_t>((f.data[7] >> 2) & 0x7u);
  if (source == 5 || source == 6) {  // reserved: the sensor named is unknown
    out = MachineSelectedSpeed{};
    return Decode::kMalformed;
  }
  out.exit_reason_code = static_cast<std::uint8_t>(f.data[6] & 0x3Fu);
  out.direction = static_cast<Direction>(f.data[7] & 0x3u);
  out.source = static_cast<SpeedSource>(source);
  out.limit_status = static_cast<std::uint8_t>((f.data[7] >> 5) & 0x7u);
  return apply_direction(out.direction, d, out.speed_valid, out.speed_mps);
}

bus::CanFrame encode_mss(const MachineSelectedSpeed& v, std::uint8_t source) {
  bus::CanFrame f = frame(3, kPgnMachineSelectedSpeed, source);
  encode_speed_distance(f, v.speed_valid, v.speed_mps, v.distance_valid, v.distance_m);
  f.data[6] = static_cast<std::uint8_t>(0xC0u | (v.exit_reason_code & 0x3Fu));
  f.data[7] = static_cast<std::uint8_t>((static_cast<unsigned>(v.direction) & 0x3u) |
                                        ((static_cast<unsigned>(v.source) & 0x7u) << 2) |
                                        ((v.limit_status & 0x7u) << 5));
  return f;
}

// ---- Rate of turn --------------------------------------------------------------------------
namespace {
constexpr std::int64_t kI32ValidMax = 0x7FFFFFFC;
constexpr std::int64_t kI32ValidMin = -0x7FFFFFFFLL - 1;
constexpr std::int32_t kRateOfTurnRawMax = 160'000'000;  // kRateOfTurnMaxRadS / scale
static_assert(kRateOfTurnRawMax * kRateOfTurnScale == kRateOfTurnMaxRadS);
}  // namespace

Decode decode_rate_of_turn(const bus::CanFrame& f, RateOfTurn& out) {
  if (f.len != 8) return Decode::kMalformed;
  out = RateOfTurn{};
  out.sid = f.data[0];
  const std::int32_t raw = as_i32(get_le(f.data.data(), 1, 4));
  if (raw >= 0x7FFFFFFE) return Decode::kNotAvailable;
  // beyond what a machine turns (also the reserved 0x7FFFFFFD): dropped, counted
  if (raw > kRateOfTurnRawMax || raw < -kRateOfTurnRawMax) return Decode::kMalformed;
  out.rate_valid = true;
  out.rate_rad_s = raw * kRateOfTurnScale;
  return Decode::kOk;
}

bus::CanFrame encode_rate_of_turn(const RateOfTurn& v, std::uint8_t source) {
  bus::CanFrame f = frame(2, kPgnRateOfTurn, source);
  f.data[0] = v.sid;
  const std::int64_t raw =
      v.rate_valid ? to_raw_signed(v.rate_rad_s, kRateOfTurnScale, kI32ValidMin, kI32ValidMax)
                   : 0x7FFFFFFF;
  put_le(f.data.data(), 1, 4, static_cast<std::uint32_t>(static_cast<std::int32_t>(raw)));
  return f;
}

// ---- Attitude ------------------------------------------------------------------------------
Decode decode_attitude(const bus::CanFrame& f, Attitude& out) {
  if (f.len != 8) return Decode::kMalformed;
  out = Attitude{};
  out.sid = f.data[0];
  const Decode y = decode_angle16(f.data.data(), 1, out.yaw_valid, out.yaw_rad);
  const Decode p = decode_angle16(f.data.data(), 3, out.pitch_valid, out.pitch_rad);
  const Decode r = decode_angle16(f.data.data(), 5, out.roll_valid, out.roll_rad);
  const bool pitch_beyond =
      out.pitch_valid && std::fabs(out.pitch_rad) > kAttitudePitchRawMax * 1e-4;
  if (y == Decode::kMalformed || p == Decode::kMalformed || r == Decode::kMalformed ||
      pitch_beyond) {
    out = Attitude{};
    return Decode::kMalformed;
  }
  return (out.pitch_valid && out.roll_valid) ? Decode::kOk : Decode::kNotAvailable;
}

bus::CanFrame encode_attitude(const Attitude& v, std::uint8_t source) {
  bus::CanFrame f = frame(3, kPgnAttitude, source);
  f.data[0] = v.sid;
  encode_angle16(f.data.data(), 1, v.yaw_valid, v.yaw_rad);
  encode_angle16(f.data.data(), 3, v.pitch_valid, v.pitch_rad);
  encode_angle16(f.data.data(), 5, v.roll_valid, v.roll_rad);
  return f;
}

// ---- Position rapid ------------------------------------------------------------------------
Decode decode_position_rapid(const bus::CanFrame& f, PositionRapid& out) {
  if (f.len != 8) return Decode::kMalformed;
  out = PositionRapid{};
  const std::int32_t lat = as_i32(get_le(f.data.data(), 0, 4));
  const std::int32_t lon = as_i32(get_le(f.data.data(), 4, 4));
  if (lat >= 0x7FFFFFFE || lon >= 0x7FFFFFFE) return Decode::kNotAvailable;
  if (lat > 900000000 || lat < -900000000 || lon > 1800000000 || lon < -1800000000) {
    return Decode::kMalformed;
  }
  out.valid = true;
  out.latitude_deg = lat * 1e-7;
  out.longitude_deg = lon * 1e-7;
  return Decode::kOk;
}

bus::CanFrame encode_position_rapid(const PositionRapid& v, std::uint8_t source) {
  bus::CanFrame f = frame(2, kPgnPositionRapid, source);
  const std::int64_t lat =
      v.valid ? to_raw_signed(v.latitude_deg, 1e-7, -900000000, 900000000) : 0x7FFFFFFF;
  const std::int64_t lon =
      v.valid ? to_raw_signed(v.longitude_deg, 1e-7, -1800000000, 1800000000) : 0x7FFFFFFF;
  put_le(f.data.data(), 0, 4, static_cast<std::uint32_t>(static_cast<std::int32_t>(lat)));
  put_le(f.data.data(), 4, 4, static_cast<std::uint32_t>(static_cast<std::int32_t>(lon)));
  return f;
}

// ---- GNSS position data --------------------------------------------------------------------
namespace {
constexpr std::int64_t kI64NotAvailable = 0x7FFFFFFFFFFFFFFFLL;
constexpr std::int64_t kLat1e16Max = 900000000000000000LL;
constexpr std::int64_t kLon1e16Max = 1800000000000000000LL;

std::int64_t as_i64(std::uint64_t raw) { return static_cast<std::int64_t>(raw); }
std::int16_t as_i16(std::uint64_t raw) {
  return static_cast<std::int16_t>(static_cast<std::uint16_t>(raw));
}
constexpr std::int64_t kAltitudeRawMin = -1'000'000'000LL;  // kGnssAltitudeMinM in 1e-6 m
constexpr std::int64_t kAltitudeRawMax = 20'000'000'000LL;  // kGnssAltitudeMaxM
static_assert(kAltitudeRawMin == static_cast<std::int64_t>(kGnssAltitudeMinM * 1e6));
static_assert(kAltitudeRawMax == static_cast<std::int64_t>(kGnssAltitudeMaxM * 1e6));
constexpr std::int32_t kSeparationRawMax = 20'000;  // kGnssGeoidalSeparationMaxM in 0.01 m
static_assert(kSeparationRawMax == static_cast<std::int32_t>(kGnssGeoidalSeparationMaxM * 100));
/// A DOP is 0 .. 99.99 or a marker (0x7FFE error, 0x7FFF n.a.).
bool dop_ok(std::int16_t raw) { return (raw >= 0 && raw <= kGnssDopRawMax) || raw >= 0x7FFE; }
}  // namespace

Decode decode_gnss_position(const std::uint8_t* d, std::size_t len, GnssPosition& out) {
  out = GnssPosition{};
  if (d == nullptr || len < kGnssPositionMinLen) return Decode::kMalformed;
  const std::uint8_t stations = d[42];
  if (len < kGnssPositionMinLen + 4u * stations) return Decode::kMalformed;
  const auto method_raw = static_cast<std::uint8_t>(d[31] >> 4);
  if (method_raw > 8 && method_raw < 15) return Decode::kMalformed;
  const std::int64_t lat = as_i64(get_le(d, 7, 8));
  const std::int64_t lon = as_i64(get_le(d, 15, 8));
  const bool pos_na = lat >= kI64NotAvailable - 1 || lon >= kI64NotAvailable - 1;
  if (!pos_na &&
      (lat > kLat1e16Max || lat < -kLat1e16Max || lon > kLon1e16Max || lon < -kLon1e16Max)) {
    return Decode::kMalformed;
  }
  // Physical bounds (navigation.h): checked on the raw values, before anything is filled.
  const std::int64_t alt = as_i64(get_le(d, 23, 8));
  const bool alt_valid = alt < kI64NotAvailable - 1;
  if (alt_valid && (alt < kAltitudeRawMin || alt > kAltitudeRawMax)) return Decode::kMalformed;
  const std::int16_t hdop = as_i16(get_le(d, 34, 2));
  const std::int16_t pdop = as_i16(get_le(d, 36, 2));
  if (!dop_ok(hdop) || !dop_ok(pdop)) return Decode::kMalformed;
  if (d[33] > kGnssMaxSatellites && d[33] < 0xFE) return Decode::kMalformed;
  const std::int32_t sep = as_i32(get_le(d, 38, 4));
  const bool sep_valid = sep < 0x7FFFFFFE;
  if (sep_valid && (sep > kSeparationRawMax || sep < -kSeparationRawMax)) {
    return Decode::kMalformed;
  }
  out.sid = d[0];
  const auto days = static_cast<std::uint16_t>(get_le(d, 1, 2));
  const std::uint64_t time = get_le(d, 3, 4);
  out.date_time_valid = days < 0xFFFD && time < 864000000u;
  out.days_since_1970 = days;
  out.seconds_since_midnight = out.date_time_valid ? static_cast<double>(time) * 1e-4 : 0.0;
  if (!pos_na) {
    out.position_valid = true;
    out.latitude_deg = static_cast<double>(lat) * 1e-16;
    out.longitude_deg = static_cast<double>(lon) * 1e-16;
  }
  out.altitude_valid = alt_valid;
  out.altitude_m = out.altitude_valid ? static_cast<double>(alt) * 1e-6 : 0.0;
  out.gnss_type = static_cast<std::uint8_t>(d[31] & 0x0Fu);
  out.method = static_cast<GnssMethod>(method_raw);
  out.integrity = static_cast<std::uint8_t>(d[32] & 0x3u);
  out.satellites = d[33];
  out.hdop_valid = hdop < 0x7FFE;
  out.hdop = out.hdop_valid ? hdop * 0.01 : 0.0;
  out.pdop_valid = pdop < 0x7FFE;
  out.pdop = out.pdop_valid ? pdop * 0.01 : 0.0;
  out.geoidal_separation_valid = sep_valid;
  out.geoidal_separation_m = out.geoidal_separation_valid ? sep * 0.01 : 0.0;
  out.reference_stations = stations;
  if (stations > 0) {
    const std::uint64_t age = get_le(d, 45, 2);
    out.correction_age_valid = age < 0xFFFD;
    out.correction_age_s = out.correction_age_valid ? static_cast<double>(age) * 0.01 : 0.0;
  }
  if (!out.position_valid || out.method == GnssMethod::kNotAvailable) return Decode::kNotAvailable;
  return Decode::kOk;
}

std::size_t encode_gnss_position(const GnssPosition& v,
                                 std::array<std::uint8_t, kFastPacketMaxLen>& out) {
  out.fill(0xFF);
  std::uint8_t* d = out.data();
  d[0] = v.sid;
  put_le(d, 1, 2, v.date_time_valid ? v.days_since_1970 : 0xFFFFu);
  put_le(d, 3, 4,
         v.date_time_valid ? to_raw_unsigned(v.seconds_since_midnight, 1e-4, 863999999u)
                           : 0xFFFFFFFFu);
  // 1e-16 deg: |raw| <= 1.8e18 < 2^63, and a double rounds it to its ~16 significant digits.
  const auto deg_raw = [](double deg, std::int64_t max_raw) {
    return to_raw_signed(deg, 1e-16, -max_raw, max_raw);
  };
  put_le(d, 7, 8,
         static_cast<std::uint64_t>(v.position_valid ? deg_raw(v.latitude_deg, kLat1e16Max)
                                                     : kI64NotAvailable));
  put_le(d, 15, 8,
         static_cast<std::uint64_t>(v.position_valid ? deg_raw(v.longitude_deg, kLon1e16Max)
                                                     : kI64NotAvailable));
  const std::int64_t alt =
      v.altitude_valid ? to_raw_signed(v.altitude_m, 1e-6, -1000000000000LL, 1000000000000LL)
                       : kI64NotAvailable;
  put_le(d, 23, 8, static_cast<std::uint64_t>(alt));
  d[31] = static_cast<std::uint8_t>((v.gnss_type & 0x0Fu) |
                                    ((static_cast<unsigned>(v.method) & 0x0Fu) << 4));
  d[32] = static_cast<std::uint8_t>(0xFCu | (v.integrity & 0x3u));
  d[33] = v.satellites;
  const auto i16 = [](bool valid, double value, double scale) {
    const std::int64_t raw = valid ? to_raw_signed(value, scale, -32768, 32765) : 0x7FFF;
    return static_cast<std::uint16_t>(static_cast<std::int16_t>(raw));
  };
  put_le(d, 34, 2, i16(v.hdop_valid, v.hdop, 0.01));
  put_le(d, 36, 2, i16(v.pdop_valid, v.pdop, 0.01));
  const std::int64_t sep = v.geoidal_separation_valid ? to_raw_signed(v.geoidal_separation_m, 0.01,
                                                                      kI32ValidMin, kI32ValidMax)
                                                      : 0x7FFFFFFF;
  put_le(d, 38, 4, static_cast<std::uint32_t>(static_cast<std::int32_t>(sep)));
  if (!v.correction_age_valid) {
    d[42] = 0;
    return kGnssPositionMinLen;
  }
  d[42] = 1;
  put_le(d, 43, 2, 0xFFF0u);  // station type 0 (GPS), id n.a.
  put_le(d, 45, 2, to_raw_unsigned(v.correction_age_s, 0.01, 0xFFFCu));
  return kGnssPositionMinLen + 4;
}

}  // namespace fg::proto
