// Test support: a serial NMEA 0183 receiver at the simulated tractor's true position, written
// into the master of a pseudo-terminal pair whose slave the daemon reads (--gnss). Used by the
// daemon's serial GNSS test and the allocation test.
#pragma once

#include <cmath>
#include <cstdio>
#include <string>

#include "app/sim_nodes_test_support.h"
#include "bus/pty_test_support.h"
#include "pose/geodesy.h"

namespace fg::app::testing {

/// "$" body "*HH".
inline std::string nmea(const std::string& body) {
  unsigned sum = 0;
  for (const char c : body) sum ^= static_cast<unsigned char>(c);
  char hh[8];
  std::snprintf(hh, sizeof hh, "*%02X", sum);
  return "$" + body + hh;
}

/// NMEA's (d)ddmm.mmmmmmm and its hemisphere: 7 decimals of a minute (RTK receivers).
inline std::string degrees_minutes(double deg, int width, char positive, char negative) {
  const double a = std::fabs(deg);
  const int whole = static_cast<int>(a);
  char buf[40];
  std::snprintf(buf, sizeof buf, "%0*d%010.7f,%c", width, whole, (a - whole) * 60.0,
                deg < 0.0 ? negative : positive);
  return buf;
}

struct SerialReceiver {
  pose::LocalEnu enu{pose::Geodetic{52.0, 10.0, 100.0}};
  double start_east_m = 0.0;  ///< where the tractor's (0, 0) lies in the map
  double start_north_m = 0.0;
  int quality = 4;            ///< GGA fix quality (4 RTK fixed)
  bool heading = false;       ///< also a THS of the tractor's true heading
  bool corrupt_next = false;  ///< the next GGA with a wrong checksum (noise on the line)
  double gst_sigma_m = -1.0;  ///< >= 0: a GST after the GGA, this latitude / longitude sigma

  /// One epoch (RMC, GGA, GSV, [THS]) for `t`'s true position, in two writes split inside the
  /// GGA (a read boundary within a sentence).
  std::string epoch(const Tractor& t) {
    const pose::Geodetic g = enu.to_geodetic({start_east_m + t.x_m, start_north_m + t.y_m, 0.0});
    const std::string pos = degrees_minutes(g.latitude_deg, 2, 'N', 'S') + "," +
                            degrees_minutes(g.longitude_deg, 3, 'E', 'W');
    char alt[64];
    std::snprintf(alt, sizeof alt, ",%.3f,M,45.000,M,1.0,0001", g.height_m - 45.0);
    std::string gga =
        nmea("GNGGA,092750.00," + pos + "," + std::to_string(quality) + ",14,0.7" + alt);
    if (corrupt_next) {
      gga[gga.size() - 1] = gga[gga.size() - 1] == '0' ? '1' : '0';
      corrupt_next = false;
    }
    std::string out = nmea("GNRMC,092750.00,A," + pos + ",7.78,0.0,241226,,,R") + "\r\n" + gga +
                      "\r\n" + nmea("GPGSV,1,1,00") + "\r\n";
    if (gst_sigma_m >= 0.0) {
      char gst[96];
      std::snprintf(gst, sizeof gst, "GNGST,092750.00,0.9,%.3f,%.3f,12.5,%.3f,%.3f,0.040",
                    gst_sigma_m, gst_sigma_m, gst_sigma_m, gst_sigma_m);
      out += nmea(gst) + "\r\n";
    }
    if (heading) {
      char ths[32];
      std::snprintf(ths, sizeof ths, "GNTHS,%.2f,A",
                    t.heading_rad * 180.0 / 3.14159265358979323846);
      out += nmea(ths) + "\r\n";
    }
    return out;
  }
  /// Sends one epoch into the pty's master in two writes.
  bool send(bus::PtyPair& pty, const Tractor& t) {
    const std::string e = epoch(t);
    const std::size_t cut = e.find("GNGGA") + 17;
    return pty.send(std::string_view(e).substr(0, cut)) &&
           pty.send(std::string_view(e).substr(cut));
  }
};

}  // namespace fg::app::testing
