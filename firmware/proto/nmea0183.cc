#include "proto/nmea0183.h"

namespace fg::proto {
namespace {

constexpr std::size_t kMaxFields = 24;  ///< GGA has 14, RMC 13: room for extensions
constexpr double kKnotsToMps = 1852.0 / 3600.0;
constexpr double kKmhToMps = 1.0 / 3.6;
// Physical bounds, as for 129029 (proto/navigation.h): beyond them a field is malformed.
constexpr double kAltitudeMinM = -1000.0;
constexpr double kAltitudeMaxM = 20000.0;
constexpr double kGeoidSeparationMaxM = 200.0;
constexpr double kDopMax = 99.99;
constexpr double kSpeedMaxMps = 100.0;  ///< far above any field machine, below nonsense

/// The comma-separated fields after the address; a field beyond the last is empty.
struct Fields {
  std::array<std::string_view, kMaxFields> f{};
  std::size_t n = 0;
  std::string_view operator[](std::size_t i) const { return i < n ? f[i] : std::string_view{}; }
};

enum class Field : std::uint8_t { kEmpty, kValue, kBad };

/// [+-]digits[.digits]; at most 18 digits are taken (the rest of a fraction is below any
/// receiver's resolution). Constant time per character, no locale (strtod would need one).
Field number(std::string_view s, double& out) {
  if (s.empty()) return Field::kEmpty;
  constexpr double kPow10[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8, 1e9,
                               1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18};
  std::size_t i = 0;
  const bool negative = s[0] == '-';
  if (s[0] == '-' || s[0] == '+') i = 1;
  std::uint64_t mantissa = 0;
  int digits = 0;
  int fraction = 0;
  bool dot = false;
  bool any = false;
  for (; i < s.size(); ++i) {
    const char c = s[i];
    if (c == '.' && !dot) {
      dot = true;
      continue;
    }
    if (c < '0' || c > '9') return Field::kBad;
    any = true;
    if (digits == 18) {
      if (!dot) return Field::kBad;  // an integer part beyond 18 digits
      continue;
    }
    mantissa = mantissa * 10u + static_cast<std::uint64_t>(c - '0');
    ++digits;
    if (dot) ++fraction;
  }
  if (!any) return Field::kBad;
  const double v = static_cast<double>(mantissa) / kPow10[fraction];
  out = negative ? -v : v;
  return Field::kValue;
}

/// A non-negative number of at most `max`.
Field bounded(std::string_view s, double max, double& out) {
  const Field f = number(s, out);
  if (f == Field::kValue && !(out >= 0.0 && out <= max)) return Field::kBad;
  return f;
}

/// "ddmm.mmm" / "dddmm.mmm" with its hemisphere letter: both empty = not valid, one of them
/// missing, minutes >= 60, beyond 90 / 180 degrees or a wrong letter = bad.
Field angle(std::string_view value, std::string_view hemisphere, double max_deg, char positive,
            char negative, double& out_deg) {
  if (value.empty() && hemisphere.empty()) return Field::kEmpty;
  double v = 0.0;
  if (number(value, v) != Field::kValue || v < 0.0 || hemisphere.size() != 1) return Field::kBad;
  const double degrees = static_cast<double>(static_cast<std::uint64_t>(v / 100.0));
  const double minutes = v - degrees * 100.0;
  if (!(minutes < 60.0)) return Field::kBad;
  const double deg = degrees + minutes / 60.0;
  if (deg > max_deg) return Field::kBad;
  if (hemisphere[0] == positive) {
    out_deg = deg;
  } else if (hemisphere[0] == negative) {
    out_deg = -deg;
  } else {
    return Field::kBad;
  }
  return Field::kValue;
}

/// Latitude and longitude from fields i .. i+3; kBad if either is bad, kValue if both are set.
Field position(const Fields& f, std::size_t i, double& lat, double& lon) {
  const Field a = angle(f[i], f[i + 1], 90.0, 'N', 'S', lat);
  const Field b = angle(f[i + 2], f[i + 3], 180.0, 'E', 'W', lon);
  if (a == Field::kBad || b == Field::kBad) return Field::kBad;
  return a == Field::kValue && b == Field::kValue ? Field::kValue : Field::kEmpty;
}

/// A course in [0, 360]; 360 is north again.
Field course(std::string_view s, double& deg) {
  const Field f = bounded(s, 360.0, deg);
  if (f == Field::kValue && deg == 360.0) deg = 0.0;
  return f;
}

/// NMEA 2.3+ mode indicator: autonomous, differential, float / fixed RTK, precise are a fix;
/// estimated, manual, simulator and not valid are not. Absent (before 2.3) = a fix.
bool mode_is_fix(std::string_view mode) {
  if (mode.empty()) return true;
  const char c = mode[0];
  return c == 'A' || c == 'D' || c == 'F' || c == 'R' || c == 'P';
}

bool gga(const Fields& f, NmeaGga& out) {
  NmeaGga g;
  const Field pos = position(f, 1, g.latitude_deg, g.longitude_deg);
  if (pos == Field::kBad) return false;
  g.position_valid = pos == Field::kValue;
  const std::string_view q = f[5];
  if (q.size() > 1 || (q.size() == 1 && (q[0] < '0' || q[0] > '8'))) return false;
  g.quality = q.empty() ? GgaQuality::kInvalid : static_cast<GgaQuality>(q[0] - '0');
  const Field hdop = bounded(f[7], kDopMax, g.hdop);
  if (hdop == Field::kBad) return false;
  g.hdop_valid = hdop == Field::kValue;
  double msl = 0.0;
  double separation = 0.0;
  const Field a = number(f[8], msl);
  const Field s = number(f[10], separation);
  if (a == Field::kBad || s == Field::kBad) return false;
  if (s == Field::kValue &&
      !(separation >= -kGeoidSeparationMaxM && separation <= kGeoidSeparationMaxM)) {
    return false;
  }
  if (a == Field::kValue && s == Field::kValue) {
    g.altitude_m = msl + separation;
    if (!(g.altitude_m >= kAltitudeMinM && g.altitude_m <= kAltitudeMaxM)) return false;
    g.altitude_valid = true;
  }
  out = g;
  return true;
}

bool rmc(const Fields& f, NmeaRmc& out) {
  NmeaRmc r;
  const std::string_view status = f[1];
  if (status.size() > 1 || (status.size() == 1 && status[0] != 'A' && status[0] != 'V')) {
    return false;
  }
  const Field pos = position(f, 2, r.latitude_deg, r.longitude_deg);
  double knots = 0.0;
  const Field sog = bounded(f[6], kSpeedMaxMps / kKnotsToMps, knots);
  const Field cog = course(f[7], r.cog_deg);
  if (pos == Field::kBad || sog == Field::kBad || cog == Field::kBad) return false;
  r.status_valid = status == "A" && mode_is_fix(f[11]);
  r.position_valid = r.status_valid && pos == Field::kValue;
  r.sog_valid = r.status_valid && sog == Field::kValue;
  r.sog_mps = knots * kKnotsToMps;
  r.cog_valid = r.status_valid && cog == Field::kValue;
  out = r;
  return true;
}

bool vtg(const Fields& f, NmeaVtg& out) {
  NmeaVtg v;
  double knots = 0.0;
  double kmh = 0.0;
  const Field cog = course(f[0], v.cog_deg);
  const Field sog_kn = bounded(f[4], kSpeedMaxMps / kKnotsToMps, knots);
  const Field sog_kmh = bounded(f[6], kSpeedMaxMps / kKmhToMps, kmh);
  if (cog == Field::kBad || sog_kn == Field::kBad || sog_kmh == Field::kBad) return false;
  const bool fix = mode_is_fix(f[8]);
  v.cog_valid = fix && cog == Field::kValue;
  v.sog_valid = fix && (sog_kn == Field::kValue || sog_kmh == Field::kValue);
  v.sog_mps = sog_kn == Field::kValue ? knots * kKnotsToMps : kmh * kKmhToMps;
  out = v;
  return true;
}

bool heading(const Fields& f, bool ths, NmeaHeading& out) {
  NmeaHeading h;
  const Field v = course(f[0], h.heading_deg);
  if (v == Field::kBad) return false;
  bool mode_ok = true;
  if (ths) {
    const std::string_view m = f[1];
    if (m.size() > 1) return false;
    if (m.size() == 1 && m != "A" && m != "E" && m != "M" && m != "S" && m != "V") return false;
    mode_ok = m == "A";
  }
  h.valid = mode_ok && v == Field::kValue;
  out = h;
  return true;
}

bool gst(const Fields& f, NmeaGst& out) {
  NmeaGst g;
  constexpr double kSigmaMaxM = 1e6;
  const Field lat = bounded(f[5], kSigmaMaxM, g.sigma_latitude_m);
  const Field lon = bounded(f[6], kSigmaMaxM, g.sigma_longitude_m);
  if (lat == Field::kBad || lon == Field::kBad) return false;
  g.valid = lat == Field::kValue && lon == Field::kValue;
  out = g;
  return true;
}

int hex(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

bool upper(char c) { return c >= 'A' && c <= 'Z'; }

}  // namespace

NmeaParse parse_nmea0183(std::string_view line, NmeaSentence& out) {
  // "...*HH": the checksum closes the line; '*' nowhere else, printable ASCII only.
  if (line.size() < 3 || line[line.size() - 3] != '*') return NmeaParse::kMalformed;
  const int hi = hex(line[line.size() - 2]);
  const int lo = hex(line[line.size() - 1]);
  if (hi < 0 || lo < 0) return NmeaParse::kMalformed;
  const std::string_view body = line.substr(0, line.size() - 3);
  unsigned sum = 0;
  for (const char c : body) {
    if (c < 0x20 || c > 0x7E || c == '*' || c == '$') return NmeaParse::kMalformed;
    sum ^= static_cast<unsigned char>(c);
  }
  if (sum != static_cast<unsigned>(hi * 16 + lo)) return NmeaParse::kChecksum;

  const std::size_t comma = body.find(',');
  const std::string_view address = body.substr(0, comma);
  if (!address.empty() && address[0] == 'P') return NmeaParse::kUnsupported;  // proprietary
  if (address.size() != 5) return NmeaParse::kMalformed;
  for (const char c : address) {
    if (!upper(c)) return NmeaParse::kMalformed;
  }
  Fields f;
  if (comma != std::string_view::npos) {
    std::string_view rest = body.substr(comma + 1);
    while (true) {
      if (f.n == kMaxFields) return NmeaParse::kMalformed;
      const std::size_t next = rest.find(',');
      f.f[f.n++] = rest.substr(0, next);
      if (next == std::string_view::npos) break;
      rest = rest.substr(next + 1);
    }
  }
  NmeaSentence s;
  s.talker[0] = address[0];
  s.talker[1] = address[1];
  const std::string_view type = address.substr(2);
  bool ok = false;
  if (type == "GGA") {
    s.type = NmeaType::kGga;
    ok = gga(f, s.gga);
  } else if (type == "RMC") {
    s.type = NmeaType::kRmc;
    ok = rmc(f, s.rmc);
  } else if (type == "VTG") {
    s.type = NmeaType::kVtg;
    ok = vtg(f, s.vtg);
  } else if (type == "HDT" || type == "THS") {
    s.type = type == "HDT" ? NmeaType::kHdt : NmeaType::kThs;
    ok = heading(f, s.type == NmeaType::kThs, s.heading);
  } else if (type == "GST") {
    s.type = NmeaType::kGst;
    ok = gst(f, s.gst);
  } else {
    return NmeaParse::kUnsupported;
  }
  if (!ok) return NmeaParse::kMalformed;
  out = s;
  return NmeaParse::kOk;
}

void Nmea0183Reader::reset() {
  if (in_line_) (overlong_ ? counters_.overlong : counters_.malformed).inc();
  in_line_ = false;
  overlong_ = false;
  len_ = 0;
}

bool Nmea0183Reader::push(std::uint8_t byte, NmeaSentence& out) {
  const char c = static_cast<char>(byte);
  if (c == '$') {
    // A new start inside a line: the line lost its end (a dropped byte, a receiver restart).
    if (in_line_) (overlong_ ? counters_.overlong : counters_.malformed).inc();
    in_line_ = true;
    len_ = 0;
    overlong_ = false;
    return false;
  }
  if (!in_line_) return false;
  if (c == '\r' || c == '\n') {
    in_line_ = false;
    if (overlong_) {
      counters_.overlong.inc();
      return false;
    }
    const NmeaParse p = parse_nmea0183(std::string_view(line_.data(), len_), out);
    count(p);
    return p == NmeaParse::kOk;
  }
  if (len_ < line_.size()) {
    line_[len_++] = c;
  } else {
    overlong_ = true;
  }
  return false;
}

void Nmea0183Reader::count(NmeaParse p) {
  switch (p) {
    case NmeaParse::kOk: counters_.sentences_ok.inc(); break;
    case NmeaParse::kChecksum: counters_.checksum_errors.inc(); break;
    case NmeaParse::kMalformed: counters_.malformed.inc(); break;
    case NmeaParse::kUnsupported: counters_.unsupported.inc(); break;
  }
}

}  // namespace fg::proto
