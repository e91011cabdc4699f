// NMEA 0183 from a serial GNSS receiver: a line assembler for arbitrary byte chunks and the
// sentences the pose uses or may use, GGA, RMC, VTG, HDT, THS and GST, from any talker (GP, GN,
// GL, GA, GB, BD, ...). Wire terms only (the GGA fix quality as sent, knots converted to m/s,
// degrees kept); app/pose_inputs.h maps them into the estimator's inputs.
//
// A line is '$' .. CR or LF. It is a sentence when it has a 5-letter address (talker + type),
// comma-separated fields and the checksum "*HH" (XOR of the characters between '$' and '*',
// two hex digits of either case). A missing checksum, a line cut by a new '$' or a field that
// does not parse is malformed; a line longer than kNmeaMaxLine is overlong; both are counted
// and dropped, as are checksum mismatches and the types not listed (unsupported: GSA, GSV,
// proprietary $P...). An empty field is "not valid", never zero: a receiver without a fix
// sends "$GPGGA,,,,,,0,00,99.99,,,,,,*48".
//
// Sources (public): the NMEA 0183 field lists as gpsd documents them (NMEA.txt, "GGA", "RMC",
// "VTG", "HDT", "THS", "GST") and the u-blox and Septentrio receiver manuals' examples.
//
// Cost: push() is constant time per byte; the byte that ends a line parses it, linear in its
// at most kNmeaMaxLine characters. No allocation; sizeof(Nmea0183Reader) < 256 bytes.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "core/counter.h"

namespace fg::proto {

/// NMEA 0183 allows 82 characters with '$' and CR LF; receivers in high-precision mode (RTK,
/// 7+ decimals of minutes) send longer GGA / GST lines. 120 takes them and bounds a line.
inline constexpr std::size_t kNmeaMaxLine = 120;

enum class NmeaType : std::uint8_t { kGga, kRmc, kVtg, kHdt, kThs, kGst };

/// GGA fix quality as sent (field 6): 0 invalid, 1 GPS, 2 DGPS, 3 PPS (precise), 4 RTK fixed,
/// 5 RTK float, 6 estimated (dead reckoning), 7 manual, 8 simulation.
enum class GgaQuality : std::uint8_t {
  kInvalid = 0,
  kGps = 1,
  kDgps = 2,
  kPps = 3,
  kRtkFixed = 4,
  kRtkFloat = 5,
  kEstimated = 6,
  kManual = 7,
  kSimulation = 8,
};

/// GGA: time, position, quality, satellites, HDOP, altitude.
struct NmeaGga {
  bool position_valid = false;                ///< latitude and longitude present
  double latitude_deg = 0.0;                  ///< WGS84, north positive
  double longitude_deg = 0.0;                 ///< WGS84, east positive
  GgaQuality quality = GgaQuality::kInvalid;  ///< an empty field is kInvalid
  bool hdop_valid = false;
  double hdop = 0.0;
  /// MSL altitude + geoid separation (both present), i.e. above the WGS84 ellipsoid.
  bool altitude_valid = false;
  double altitude_m = 0.0;
};

/// RMC: status A (valid) / V (warning), position, speed and course over ground. A mode
/// indicator N (NMEA 2.3+) is not valid either. Everything is not valid unless the status is A.
struct NmeaRmc {
  bool status_valid = false;
  bool position_valid = false;
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
  bool sog_valid = false;
  double sog_mps = 0.0;
  bool cog_valid = false;
  double cog_deg = 0.0;  ///< true, clockwise from north, [0, 360)
};

/// VTG: course over ground (true) and speed; a mode indicator N makes both not valid.
struct NmeaVtg {
  bool sog_valid = false;
  double sog_mps = 0.0;
  bool cog_valid = false;
  double cog_deg = 0.0;
};

/// HDT or THS: true heading, clockwise from north, [0, 360). THS is valid only in mode A
/// (autonomous); E (estimated), M (manual), S (simulator) and V (invalid) are not.
struct NmeaHeading {
  bool valid = false;
  double heading_deg = 0.0;
};

/// GST: 1-sigma errors of latitude and longitude (m).
struct NmeaGst {
  bool valid = false;  ///< both sigmas present
  double sigma_latitude_m = 0.0;
  double sigma_longitude_m = 0.0;
};

/// One parsed sentence: `type` says which member holds it (HDT and THS both fill `heading`).
struct NmeaSentence {
  NmeaType type = NmeaType::kGga;
  char talker[2] = {'G', 'P'};
  NmeaGga gga;
  NmeaRmc rmc;
  NmeaVtg vtg;
  NmeaHeading heading;
  NmeaGst gst;
};

enum class NmeaParse : std::uint8_t { kOk, kChecksum, kMalformed, kUnsupported };

/// Parses one line without its '$' and line end ("GPGGA,...*HH"). `out` is written only on
/// kOk. Linear in the line's length; no allocation.
NmeaParse parse_nmea0183(std::string_view line, NmeaSentence& out);

/// Assembles lines from byte chunks in any split (a sentence across reads, byte by byte),
/// CR, LF or CR LF line ends; bytes before a '$' (noise, a cut line's tail) are skipped.
class Nmea0183Reader {
 public:
  struct Counters {
    core::Counter sentences_ok;     ///< supported, checksum right, fields well-formed
    core::Counter checksum_errors;  ///< "*HH" present and not the XOR of the line
    core::Counter malformed;        ///< no checksum, bad address or field, cut by a new '$'
    core::Counter unsupported;      ///< a well-formed sentence of a type not listed above
    core::Counter overlong;         ///< longer than kNmeaMaxLine
  };

  /// Feeds one byte. True when it ended a line that parsed (kOk): the sentence is in `out`.
  bool push(std::uint8_t byte, NmeaSentence& out);
  /// Drops a line in progress (the port was closed: the next bytes are another stream's, and
  /// joined to the old half line they could pass the checksum one time in 256). Counted
  /// malformed if there was one.
  void reset();
  const Counters& counters() const { return counters_; }

 private:
  void count(NmeaParse p);

  Counters counters_;
  std::array<char, kNmeaMaxLine> line_{};
  std::size_t len_ = 0;
  bool in_line_ = false;
  bool overlong_ = false;
};

}  // namespace fg::proto
