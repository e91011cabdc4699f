#include "proto/nmea0183.h"

#include <gtest/gtest.h>

#include <cctype>
#include <cstdio>
#include <string>
#include <vector>

namespace fg::proto {
namespace {

/// "$" body "*HH" with the right checksum.
std::string nmea(const std::string& body) {
  unsigned sum = 0;
  for (const char c : body) sum ^= static_cast<unsigned char>(c);
  char hh[4];
  std::snprintf(hh, sizeof hh, "%02X", sum);
  return "$" + body + "*" + hh;
}

/// Feeds `bytes` in chunks of `chunk` and returns the sentences completed.
std::vector<NmeaSentence> feed(Nmea0183Reader& r, const std::string& bytes, std::size_t chunk) {
  std::vector<NmeaSentence> out;
  for (std::size_t i = 0; i < bytes.size(); i += chunk) {
    for (std::size_t k = i; k < i + chunk && k < bytes.size(); ++k) {
      NmeaSentence s;
      if (r.push(static_cast<std::uint8_t>(bytes[k]), s)) out.push_back(s);
    }
  }
  return out;
}

NmeaParse parse(const std::string& line, NmeaSentence& s) {
  return parse_nmea0183(std::string_view(line).substr(1), s);  // without '$'
}

// Recorded-style lines (u-blox F9P, Septentrio, an old GPS-only receiver).
const std::string kGgaRtk =
    nmea("GNGGA,092750.00,5200.0000,N,01000.0000,E,4,12,0.8,61.7,M,45.3,M,1.0,0001");
const std::string kGgaNoFix = "$GPGGA,,,,,,0,00,99.99,,,,,,*48";  // as a receiver sends it
const std::string kRmc = nmea("GNRMC,092750.00,A,5200.0000,N,01000.0000,E,7.78,45.0,241226,,,R");

TEST(Nmea0183, GgaRtkFixedGivesPositionQualityHdopAndEllipsoidAltitude) {
  NmeaSentence s;
  ASSERT_EQ(parse(kGgaRtk, s), NmeaParse::kOk);
  EXPECT_EQ(s.type, NmeaType::kGga);
  EXPECT_EQ(s.talker[0], 'G');
  EXPECT_EQ(s.talker[1], 'N');
  ASSERT_TRUE(s.gga.position_valid);
  EXPECT_DOUBLE_EQ(s.gga.latitude_deg, 52.0);
  EXPECT_DOUBLE_EQ(s.gga.longitude_deg, 10.0);
  EXPECT_EQ(s.gga.quality, GgaQuality::kRtkFixed);
  ASSERT_TRUE(s.gga.hdop_valid);
  EXPECT_DOUBLE_EQ(s.gga.hdop, 0.8);
  ASSERT_TRUE(s.gga.altitude_valid);
  EXPECT_NEAR(s.gga.altitude_m, 61.7 + 45.3, 1e-9);  // MSL + geoid separation
}

TEST(Nmea0183, GgaMinutesAndHemispheres) {
  NmeaSentence s;
  // 48 deg 07.0380' S, 011 deg 31.0000' W, 7 decimals of a minute (RTK receivers).
  ASSERT_EQ(
      parse(nmea("GPGGA,120000.00,4807.0380000,S,01131.0000000,W,2,08,1.2,545.4,M,46.9,M,,"), s),
      NmeaParse::kOk);
  EXPECT_NEAR(s.gga.latitude_deg, -(48.0 + 7.038 / 60.0), 1e-12);
  EXPECT_NEAR(s.gga.longitude_deg, -(11.0 + 31.0 / 60.0), 1e-12);
  EXPECT_EQ(s.gga.quality, GgaQuality::kDgps);
}

TEST(Nmea0183, EmptyFieldsAtNoFixAreNotValidNotZero) {
  NmeaSentence s;
  ASSERT_EQ(parse(kGgaNoFix, s), NmeaParse::kOk);
  EXPECT_FALSE(s.gga.position_valid);
  EXPECT_EQ(s.gga.quality, GgaQuality::kInvalid);
  EXPECT_FALSE(s.gga.altitude_valid);
  EXPECT_TRUE(s.gga.hdop_valid);  // 99.99: sent, and useless
  // Quality present, altitude without geoid separation: not an ellipsoid height.
  ASSERT_EQ(parse(nmea("GLGGA,120000.00,5200.0,N,01000.0,E,1,05,,61.7,M,,M,,"), s), NmeaParse::kOk);
  EXPECT_TRUE(s.gga.position_valid);
  EXPECT_FALSE(s.gga.hdop_valid);
  EXPECT_FALSE(s.gga.altitude_valid);
  ASSERT_EQ(parse(nmea("GPRMC,092751.00,V,,,,,,,241226,,,N"), s), NmeaParse::kOk);
  EXPECT_FALSE(s.rmc.status_valid);
  EXPECT_FALSE(s.rmc.position_valid);
  EXPECT_FALSE(s.rmc.sog_valid);
  EXPECT_FALSE(s.rmc.cog_valid);
  ASSERT_EQ(parse(nmea("GPVTG,,T,,M,0.000,N,0.000,K,N"), s), NmeaParse::kOk);
  EXPECT_FALSE(s.vtg.sog_valid);  // mode N: not a speed of 0
  EXPECT_FALSE(s.vtg.cog_valid);
  ASSERT_EQ(parse(nmea("GPHDT,,T"), s), NmeaParse::kOk);
  EXPECT_FALSE(s.heading.valid);
  ASSERT_EQ(parse(nmea("GPGST,092750.00,,,,,,,"), s), NmeaParse::kOk);
  EXPECT_FALSE(s.gst.valid);
}

TEST(Nmea0183, EveryQualityOfGga) {
  for (int q = 0; q <= 8; ++q) {
    NmeaSentence s;
    ASSERT_EQ(
        parse(nmea("GPGGA,1,5200.0,N,01000.0,E," + std::to_string(q) + ",08,1.0,1,M,1,M,,"), s),
        NmeaParse::kOk);
    EXPECT_EQ(static_cast<int>(s.gga.quality), q);
  }
  NmeaSentence s;
  EXPECT_EQ(parse(nmea("GPGGA,1,5200.0,N,01000.0,E,9,08,1.0,1,M,1,M,,"), s), NmeaParse::kMalformed);
}

TEST(Nmea0183, RmcAndVtgSpeedAndCourse) {
  NmeaSentence s;
  ASSERT_EQ(parse(kRmc, s), NmeaParse::kOk);
  EXPECT_TRUE(s.rmc.status_valid);
  EXPECT_TRUE(s.rmc.position_valid);
  EXPECT_NEAR(s.rmc.sog_mps, 7.78 * 1852.0 / 3600.0, 1e-12);
  EXPECT_DOUBLE_EQ(s.rmc.cog_deg, 45.0);
  ASSERT_EQ(parse(nmea("GPVTG,31.66,T,,M,0.02,N,0.04,K,A"), s), NmeaParse::kOk);
  EXPECT_TRUE(s.vtg.cog_valid);
  EXPECT_DOUBLE_EQ(s.vtg.cog_deg, 31.66);
  EXPECT_NEAR(s.vtg.sog_mps, 0.02 * 1852.0 / 3600.0, 1e-12);
  // NMEA 2.0 VTG (no mode), speed in km/h only; 360 is north.
  ASSERT_EQ(parse(nmea("GPVTG,360.0,T,,M,,N,10.8,K"), s), NmeaParse::kOk);
  EXPECT_DOUBLE_EQ(s.vtg.cog_deg, 0.0);
  EXPECT_NEAR(s.vtg.sog_mps, 3.0, 1e-12);
  EXPECT_EQ(parse(nmea("GPVTG,10.0,T,,M,-1.0,N,,K,A"), s), NmeaParse::kMalformed);
  EXPECT_EQ(parse(nmea("GPVTG,361.0,T,,M,1.0,N,,K,A"), s), NmeaParse::kMalformed);
}

TEST(Nmea0183, HeadingFromHdtAndThsOnlyInModeA) {
  NmeaSentence s;
  ASSERT_EQ(parse("$GPHDT,274.07,T*03", s), NmeaParse::kOk);  // a receiver's line as sent
  EXPECT_EQ(s.type, NmeaType::kHdt);
  EXPECT_TRUE(s.heading.valid);
  EXPECT_DOUBLE_EQ(s.heading.heading_deg, 274.07);
  ASSERT_EQ(parse(nmea("GNTHS,123.45,A"), s), NmeaParse::kOk);
  EXPECT_EQ(s.type, NmeaType::kThs);
  EXPECT_TRUE(s.heading.valid);
  EXPECT_DOUBLE_EQ(s.heading.heading_deg, 123.45);
  for (const char* mode : {"E", "M", "S", "V", ""}) {
    ASSERT_EQ(parse(nmea(std::string("GNTHS,123.45,") + mode), s), NmeaParse::kOk) << mode;
    EXPECT_FALSE(s.heading.valid) << mode;
  }
  EXPECT_EQ(parse(nmea("GNTHS,123.45,X"), s), NmeaParse::kMalformed);
}

TEST(Nmea0183, GstSigmas) {
  NmeaSentence s;
  ASSERT_EQ(parse(nmea("GPGST,092750.00,1.2,0.02,0.01,45.0,0.015,0.012,0.03"), s), NmeaParse::kOk);
  EXPECT_EQ(s.type, NmeaType::kGst);
  ASSERT_TRUE(s.gst.valid);
  EXPECT_DOUBLE_EQ(s.gst.sigma_latitude_m, 0.015);
  EXPECT_DOUBLE_EQ(s.gst.sigma_longitude_m, 0.012);
}

TEST(Nmea0183, ClassifiesBadLines) {
  NmeaSentence s;
  std::string bad = kGgaRtk;
  bad[bad.size() - 1] = bad[bad.size() - 1] == '0' ? '1' : '0';
  EXPECT_EQ(parse(bad, s), NmeaParse::kChecksum);
  std::string lower = kRmc;  // hex digits of either case
  for (std::size_t i = lower.size() - 2; i < lower.size(); ++i)
    lower[i] = static_cast<char>(std::tolower(lower[i]));
  EXPECT_EQ(parse(lower, s), NmeaParse::kOk);
  EXPECT_EQ(parse(kGgaRtk.substr(0, kGgaRtk.size() - 3), s), NmeaParse::kMalformed);  // no *HH
  EXPECT_EQ(parse(nmea("GPGGA,1,52xx.0000,N,01000.0,E,4,12,0.8,61.7,M,45.3,M,,"), s),
            NmeaParse::kMalformed);
  EXPECT_EQ(parse(nmea("GPGGA,1,5260.0000,N,01000.0,E,4,12,0.8,61.7,M,45.3,M,,"), s),
            NmeaParse::kMalformed);  // 60 minutes
  EXPECT_EQ(parse(nmea("GPGGA,1,9100.0000,N,01000.0,E,4,12,0.8,61.7,M,45.3,M,,"), s),
            NmeaParse::kMalformed);  // 91 degrees
  EXPECT_EQ(parse(nmea("GPGGA,1,5200.0000,,01000.0,E,4,12,0.8,61.7,M,45.3,M,,"), s),
            NmeaParse::kMalformed);  // no N / S
  EXPECT_EQ(parse(nmea("GPGGA,1,5200.0000,X,01000.0,E,4,12,0.8,61.7,M,45.3,M,,"), s),
            NmeaParse::kMalformed);
  EXPECT_EQ(parse(nmea("GPGGA,1,5200.0,N,01000.0,E,4,12,0.8,61.7,M,450.0,M,,"), s),
            NmeaParse::kMalformed);  // geoid separation
  EXPECT_EQ(parse(nmea("GPgga,1,5200.0,N,01000.0,E,4,12,0.8,61.7,M,45,M,,"), s),
            NmeaParse::kMalformed);
  EXPECT_EQ(parse(nmea("GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00"), s),
            NmeaParse::kUnsupported);
  EXPECT_EQ(parse(nmea("PUBX,00,081350.00,4717.113210,N"), s), NmeaParse::kUnsupported);
}

TEST(Nmea0183, TalkersGpGnGlGaGbAllParse) {
  for (const char* talker : {"GP", "GN", "GL", "GA", "GB", "BD", "GQ"}) {
    NmeaSentence s;
    ASSERT_EQ(parse(nmea(std::string(talker) + "GGA,1,5200.0,N,01000.0,E,1,08,1.0,1,M,1,M,,"), s),
              NmeaParse::kOk)
        << talker;
    EXPECT_EQ(s.talker[0], talker[0]);
    EXPECT_EQ(s.talker[1], talker[1]);
  }
}

TEST(Nmea0183, ReaderTakesSentencesSplitAcrossReadsInAnyChunking) {
  const std::string stream = kRmc + "\r\n" + kGgaRtk + "\r\n" + nmea("GNTHS,12.5,A") + "\n" +
                             nmea("GPGSV,1,1,00") + "\r\n" + kGgaNoFix + "\r";
  for (std::size_t chunk : {std::size_t{1}, std::size_t{2}, std::size_t{7}, std::size_t{20},
                            std::size_t{64}, stream.size()}) {
    Nmea0183Reader r;
    const std::vector<NmeaSentence> got = feed(r, stream, chunk);
    ASSERT_EQ(got.size(), 4u) << chunk;
    EXPECT_EQ(got[0].type, NmeaType::kRmc);
    EXPECT_EQ(got[1].type, NmeaType::kGga);
    EXPECT_TRUE(got[1].gga.position_valid);
    EXPECT_EQ(got[2].type, NmeaType::kThs);
    EXPECT_EQ(got[3].type, NmeaType::kGga);
    EXPECT_FALSE(got[3].gga.position_valid);
    EXPECT_EQ(r.counters().sentences_ok.value(), 4u);
    EXPECT_EQ(r.counters().unsupported.value(), 1u);
    EXPECT_EQ(r.counters().checksum_errors.value(), 0u);
    EXPECT_EQ(r.counters().malformed.value(), 0u);
  }
}

TEST(Nmea0183, ReaderCountsAndDropsBadLinesAndResynchronises) {
  Nmea0183Reader r;
  std::string bad_sum = kGgaRtk;
  bad_sum[bad_sum.size() - 1] = bad_sum[bad_sum.size() - 1] == '0' ? '1' : '0';
  const std::string overlong = nmea("GPGGA," + std::string(kNmeaMaxLine, '1'));
  const std::string stream = std::string("\x00\xff noise", 8) + bad_sum + "\r\n" +
                             kGgaRtk.substr(0, 30) + kGgaRtk + "\r\n" +  // a line cut by a new '$'
                             overlong + "\r\n" + kRmc + "\r\n";
  const std::vector<NmeaSentence> got = feed(r, stream, 5);
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].type, NmeaType::kGga);
  EXPECT_EQ(got[1].type, NmeaType::kRmc);
  EXPECT_EQ(r.counters().checksum_errors.value(), 1u);
  EXPECT_EQ(r.counters().malformed.value(), 1u);
  EXPECT_EQ(r.counters().overlong.value(), 1u);
  EXPECT_EQ(r.counters().sentences_ok.value(), 2u);
  // The longest line taken: kNmeaMaxLine characters after '$'; one more is overlong.
  const std::string longest = nmea("GPHDT,1." + std::string(kNmeaMaxLine - 13, '0') + ",T");
  ASSERT_EQ(longest.size(), kNmeaMaxLine + 1);
  EXPECT_EQ(feed(r, longest + "\r\n", 1).size(), 1u);
  EXPECT_EQ(
      feed(r, nmea("GPHDT,1." + std::string(kNmeaMaxLine - 12, '0') + ",T") + "\r\n", 1).size(),
      0u);
  EXPECT_EQ(r.counters().overlong.value(), 2u);
}

// A port that closed mid-line (unplugged, reopened): the new stream's first bytes are the
// tail of some other sentence. After reset() they are skipped up to the next '$', not joined
// to the old half line (which they would pass the checksum with one time in 256).
TEST(Nmea0183, AResetDropsTheHalfLineOfAClosedPort) {
  Nmea0183Reader r;
  EXPECT_TRUE(feed(r, kGgaRtk.substr(0, 25), 7).empty());
  r.reset();
  EXPECT_EQ(r.counters().malformed.value(), 1u);
  const std::vector<NmeaSentence> got = feed(r, kGgaRtk.substr(25) + "\r\n" + kRmc + "\r\n", 7);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].type, NmeaType::kRmc);
  EXPECT_EQ(r.counters().checksum_errors.value(), 0u);
  EXPECT_EQ(r.counters().malformed.value(), 1u);
  EXPECT_EQ(r.counters().sentences_ok.value(), 1u);
}

/// A 20 Hz receiver for 10 s (GGA + RMC + VTG + THS + GST each epoch, 200 epochs, 1000
/// sentences, one checksum error per second) read in 115200-baud cycles of 10 ms (115 bytes).
TEST(Nmea0183, TwentyHertzStreamInBaudSizedReads) {
  std::string stream;
  int expected_gga = 0;
  for (int e = 0; e < 200; ++e) {
    char body[128];
    const double minutes = 0.0001 * e;  // 0.185 m per epoch northwards
    std::snprintf(
        body, sizeof body,
        "GNGGA,0927%05.2f,52%010.7f,N,01000.0000000,E,4,14,0.7,61.700,M,45.300,M,1.0,0001",
        e * 0.05, minutes);
    std::string gga = nmea(body);
    if (e % 20 == 7)
      gga[gga.size() - 1] = gga[gga.size() - 1] == '0' ? '1' : '0';
    else
      ++expected_gga;
    stream += nmea("GNRMC,092750.00,A,5200.0000,N,01000.0000,E,7.78,0.0,241226,,,R") + "\r\n" +
              gga + "\r\n" + nmea("GNVTG,0.0,T,,M,7.78,N,14.41,K,R") + "\r\n" +
              nmea("GNTHS,0.5,A") + "\r\n" +
              nmea("GNGST,092750.00,1.2,0.02,0.01,45.0,0.015,0.012,0.03") + "\r\n";
  }
  Nmea0183Reader r;
  const std::vector<NmeaSentence> got = feed(r, stream, 115);
  int gga = 0;
  double last_lat = 0.0;
  for (const NmeaSentence& s : got) {
    if (s.type != NmeaType::kGga) continue;
    ++gga;
    EXPECT_GE(s.gga.latitude_deg, last_lat);
    last_lat = s.gga.latitude_deg;
  }
  EXPECT_EQ(gga, expected_gga);
  EXPECT_EQ(r.counters().checksum_errors.value(), 10u);
  EXPECT_EQ(r.counters().sentences_ok.value(), 990u);
  EXPECT_EQ(r.counters().malformed.value(), 0u);
}

}  // namespace
}  // namespace fg::proto
