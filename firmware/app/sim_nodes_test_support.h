// Test support without GoogleTest: the simulated ISOBUS nodes that feed a Daemon's ISOBUS port
// with the frames of a straight drive, as the simulator does on a real bus (a tractor +
// implement, a navigation node), and the configuration that takes its inputs from them. Used
// by the daemon's tests (through daemon_test_support.h, which adds the DaemonRig) and by the
// daemon benchmark (firmware/bench/max_load.h), which must not link GoogleTest.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <random>

#include "app/config.h"
#include "bus/can_frame.h"
#include "core/clock.h"
#include "j1939/address_claimer.h"
#include "j1939/name.h"
#include "pose/geodesy.h"
#include "proto/fast_packet.h"
#include "proto/messages.h"
#include "proto/navigation.h"

namespace fg::app::testing {

/// A configured machine: its inputs are taken from the simulated nodes from their first frame
/// (learned sources wait for SourceSelector::kLearnFrames frames, docs/reliability.md).
inline void configure_sources(Config& c) {
  c.ingest.speed_source_address = 0xF0;
  c.ingest.heading_source_address = 0x1C;
  c.ingest.gnss_source_address = 0x1C;
  c.ingest.implement_source_address = 0x86;
}

/// A machine without a GNSS receiver: the global map in this run's odom frame
/// (global_map.frame = "odom"), which cannot be persisted.
inline void without_gnss(Config& c) {
  c.global_map.frame = MapFrame::kOdom;
  c.storage.enabled = false;
}

inline Config no_gnss_config() {
  Config c = default_config();
  without_gnss(c);
  configure_sources(c);
  return c;
}

/// The NAME a simulated node at `address` claims (industry group 2, arbitrary address capable).
inline std::uint64_t node_name(std::uint8_t address) {
  j1939::NameFields n;
  n.identity_number = 0x100u + address;
  n.manufacturer_code = 0x7FE;
  n.industry_group = 2;
  n.arbitrary_address_capable = true;
  return j1939::pack_name(n);
}

/// The Address Claimed frame of that node, as every node sends before its first message.
inline bus::CanFrame claim_of(std::uint8_t address) {
  return j1939::AddressClaimer::claim_frame(node_name(address), address);
}

struct Tractor {
  double heading_rad = 0.0;  ///< clockwise from north
  double speed_mps = 4.0;
  double distance_m = 0.0;
  double x_m = 0.0;  ///< true position (east, north) of the reference point
  double y_m = 0.0;
  std::uint16_t sections_on = 0xFF;
  std::uint8_t sid = 0;
  bool send_heading = true;  ///< false: 127250 comes from elsewhere (a serial GNSS compass)

  /// Advances `dt_us` and injects heading, WBSD and process data (in that order), received at
  /// `stamp_us` (0: unstamped, the daemon takes its cycle time).
  bool claimed = false;  ///< the claims of the nodes it speaks for went out

  template <typename Port>
  void tick(Port& port, core::TimeUs dt_us, core::TimeUs stamp_us = 0) {
    if (!claimed) {
      inject(port, claim_of(0xF0), stamp_us);  // tractor: WBSD
      inject(port, claim_of(0x1C), stamp_us);  // navigation: heading
      inject(port, claim_of(0x86), stamp_us);  // implement: process data
      claimed = true;
    }
    const double step = speed_mps * static_cast<double>(dt_us) * 1e-6;
    distance_m += step;
    x_m += step * std::sin(heading_rad);
    y_m += step * std::cos(heading_rad);
    proto::VehicleHeading h;
    h.sid = sid++;
    h.heading_valid = true;
    h.heading_rad = heading_rad;
    h.reference = proto::HeadingReference::kTrue;
    if (send_heading) inject(port, proto::encode_vehicle_heading(h, 0x1C), stamp_us);
    proto::WheelBasedSpeedDistance w;
    w.speed_valid = w.distance_valid = true;
    w.speed_mps = speed_mps;
    w.distance_m = distance_m;
    w.direction = proto::Direction::kForward;
    inject(port, proto::encode_wbsd(w, 0xF0), stamp_us);
    proto::ProcessData pd;
    pd.element_number = 1;
    pd.ddi = proto::kDdiActualCondensedWorkState1To16;
    std::uint32_t packed = 0;
    for (unsigned s = 0; s < 16; ++s) packed |= (s < 8 ? ((sections_on >> s) & 1u) : 3u) << (2 * s);
    pd.value = static_cast<std::int32_t>(packed);
    inject(port, proto::encode_process_data(pd, 0x86, 0xFF), stamp_us);
  }

  template <typename Port>
  static void inject(Port& port, bus::CanFrame f, core::TimeUs stamp_us) {
    f.timestamp_us = stamp_us;
    port.inject(f);
  }
};

/// A GNSS / inertial navigation node (0x1C): rate of turn, attitude and position rapid every
/// call, GNSS position data (129029, fast packet) every 10th, for the tractor's true position
/// seen from a map origin (plus `offset`, to fake a GNSS jump).
struct Navigation {
  pose::LocalEnu enu{pose::Geodetic{52.0, 10.0, 100.0}};
  double start_east_m = 0.0;  ///< where the tractor's (0, 0) lies in the map
  double start_north_m = 0.0;
  double offset_east_m = 0.0;
  double noise_m = 0.0;  ///< Gaussian noise (1 sigma) on east and north of every fix
  proto::GnssMethod method = proto::GnssMethod::kRtkFixed;
  std::mt19937 rng{1};
  std::uint8_t sequence = 0;
  int calls = 0;

  template <typename Port>
  void tick(Port& port, const Tractor& t, core::TimeUs stamp_us) {
    proto::RateOfTurn r;
    r.rate_valid = true;
    Tractor::inject(port, proto::encode_rate_of_turn(r, 0x1C), stamp_us);
    proto::Attitude a;
    a.pitch_valid = a.roll_valid = true;
    Tractor::inject(port, proto::encode_attitude(a, 0x1C), stamp_us);
    std::normal_distribution<double> noise(0.0, noise_m > 0.0 ? noise_m : 1.0);
    const double ne = noise_m > 0.0 ? noise(rng) : 0.0;
    const double nn = noise_m > 0.0 ? noise(rng) : 0.0;
    const pose::Geodetic g = enu.to_geodetic(
        {start_east_m + t.x_m + offset_east_m + ne, start_north_m + t.y_m + nn, 0.0});
    proto::PositionRapid p;
    p.valid = true;
    p.latitude_deg = g.latitude_deg;
    p.longitude_deg = g.longitude_deg;
    Tractor::inject(port, proto::encode_position_rapid(p, 0x1C), stamp_us);
    if (calls++ % 10 != 0) return;
    proto::GnssPosition q;
    q.position_valid = q.altitude_valid = q.hdop_valid = true;
    q.latitude_deg = g.latitude_deg;
    q.longitude_deg = g.longitude_deg;
    q.altitude_m = g.height_m;
    q.method = method;
    q.satellites = 14;
    q.hdop = 0.8;
    std::array<std::uint8_t, proto::kFastPacketMaxLen> payload{};
    const std::size_t len = proto::encode_gnss_position(q, payload);
    std::array<bus::CanFrame, proto::kFastPacketMaxFrames> frames{};
    const std::size_t n =
        proto::encode_fast_packet(proto::kPgnGnssPositionData, 3, 0x1C, sequence, payload.data(),
                                  len, frames.data(), frames.size());
    sequence = static_cast<std::uint8_t>((sequence + 1) % 8);
    for (std::size_t i = 0; i < n; ++i) Tractor::inject(port, frames[i], stamp_us);
  }
};

}  // namespace fg::app::testing
