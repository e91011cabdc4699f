// Fuzz target: the NMEA 0183 line assembler and sentence parser (proto/nmea0183.h). Input: raw
// bytes as a serial port delivers them (the seeds are receiver streams: GGA, RMC, VTG, HDT, THS,
// GST, no-fix lines, bad checksums, noise, overlong lines).
//
// Checked for every input, against a reference model of the documented line rules ('$' starts
// a line and cuts an open one, CR or LF ends it, bytes outside a line are skipped, more than
// kNmeaMaxLine characters make it overlong):
// - the reader completes exactly the lines the model cuts, with parse_nmea0183's result on
//   each, and its counters are the model's (every line ended or cut counted once);
// - every sentence it returns holds only finite values inside their documented ranges.
#include <array>
#include <cstdint>
#include <string_view>

#include "fuzz/fuzz_check.h"
#include "proto/nmea0183.h"

namespace fg::proto {
namespace {

void check_values(const NmeaSentence& s) {
  switch (s.type) {
    case NmeaType::kGga:
      if (s.gga.position_valid) {
        FUZZ_CHECK_RANGE(s.gga.latitude_deg, -90.0, 90.0);
        FUZZ_CHECK_RANGE(s.gga.longitude_deg, -180.0, 180.0);
      }
      FUZZ_CHECK(static_cast<int>(s.gga.quality) <= 8);
      if (s.gga.hdop_valid) FUZZ_CHECK_RANGE(s.gga.hdop, 0.0, 99.99);
      if (s.gga.altitude_valid) FUZZ_CHECK_RANGE(s.gga.altitude_m, -1000.0, 20000.0);
      break;
    case NmeaType::kRmc:
      if (s.rmc.position_valid) {
        FUZZ_CHECK(s.rmc.status_valid);
        FUZZ_CHECK_RANGE(s.rmc.latitude_deg, -90.0, 90.0);
        FUZZ_CHECK_RANGE(s.rmc.longitude_deg, -180.0, 180.0);
      }
      if (s.rmc.sog_valid) FUZZ_CHECK_RANGE(s.rmc.sog_mps, 0.0, 100.0 + 1e-9);
      if (s.rmc.cog_valid) FUZZ_CHECK(s.rmc.cog_deg >= 0.0 && s.rmc.cog_deg < 360.0);
      break;
    case NmeaType::kVtg:
      if (s.vtg.sog_valid) FUZZ_CHECK_RANGE(s.vtg.sog_mps, 0.0, 100.0 + 1e-9);
      if (s.vtg.cog_valid) FUZZ_CHECK(s.vtg.cog_deg >= 0.0 && s.vtg.cog_deg < 360.0);
      break;
    case NmeaType::kHdt:
    case NmeaType::kThs:
      if (s.heading.valid)
        FUZZ_CHECK(s.heading.heading_deg >= 0.0 && s.heading.heading_deg < 360.0);
      break;
    case NmeaType::kGst:
      if (s.gst.valid) {
        FUZZ_CHECK_RANGE(s.gst.sigma_latitude_m, 0.0, 1e6);
        FUZZ_CHECK_RANGE(s.gst.sigma_longitude_m, 0.0, 1e6);
      }
      break;
  }
}

struct Model {
  std::array<char, kNmeaMaxLine + 1> line{};
  std::size_t len = 0;
  bool open = false;
  std::uint32_t ok = 0, checksum = 0, malformed = 0, unsupported = 0, overlong = 0;

  /// The documented rules for one byte; true when it ends a line that parses.
  bool push(char c) {
    if (c == '$') {
      if (open) ++(len > kNmeaMaxLine ? overlong : malformed);
      open = true;
      len = 0;
      return false;
    }
    if (!open) return false;
    if (c == '\r' || c == '\n') {
      open = false;
      if (len > kNmeaMaxLine) {
        ++overlong;
        return false;
      }
      NmeaSentence s;
      switch (parse_nmea0183(std::string_view(line.data(), len), s)) {
        case NmeaParse::kOk: ++ok; return true;
        case NmeaParse::kChecksum: ++checksum; return false;
        case NmeaParse::kMalformed: ++malformed; return false;
        case NmeaParse::kUnsupported: ++unsupported; return false;
      }
      return false;
    }
    if (len < line.size()) line[len] = c;
    if (len <= kNmeaMaxLine) ++len;
    return false;
  }
};

}  // namespace
}  // namespace fg::proto

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace fg::proto;
  Nmea0183Reader reader;
  Model model;
  for (std::size_t i = 0; i < size; ++i) {
    NmeaSentence s;
    const bool got = reader.push(data[i], s);
    FUZZ_CHECK(got == model.push(static_cast<char>(data[i])));
    if (got) check_values(s);
  }
  const Nmea0183Reader::Counters& c = reader.counters();
  FUZZ_CHECK(c.sentences_ok.value() == model.ok);
  FUZZ_CHECK(c.checksum_errors.value() == model.checksum);
  FUZZ_CHECK(c.malformed.value() == model.malformed);
  FUZZ_CHECK(c.unsupported.value() == model.unsupported);
  FUZZ_CHECK(c.overlong.value() == model.overlong);
  return 0;
}
