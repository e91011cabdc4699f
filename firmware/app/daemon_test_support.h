// Test support: a tractor + implement that feeds a Daemon's fake ISOBUS port with the frames
// of a straight drive, as the simulator does on a real bus.
#pragma once

#include <cmath>
#include <cstdint>

#include "app/daemon.h"
#include "bus/fake_can_port.h"
#include "core/clock.h"
#include "proto/messages.h"

namespace fg::app::testing {

struct Tractor {
  double heading_rad = 0.0;  ///< clockwise from north
  double speed_mps = 4.0;
  double distance_m = 0.0;
  std::uint16_t sections_on = 0xFF;
  std::uint8_t sid = 0;

  /// Advances `dt_us` and injects heading, WBSD and process data (in that order).
  template <typename Port>
  void tick(Port& port, core::TimeUs dt_us) {
    distance_m += speed_mps * static_cast<double>(dt_us) * 1e-6;
    proto::VehicleHeading h;
    h.sid = sid++;
    h.heading_valid = true;
    h.heading_rad = heading_rad;
    h.reference = proto::HeadingReference::kTrue;
    port.inject(proto::encode_vehicle_heading(h, 0x1C));
    proto::WheelBasedSpeedDistance w;
    w.speed_valid = w.distance_valid = true;
    w.speed_mps = speed_mps;
    w.distance_m = distance_m;
    w.direction = proto::Direction::kForward;
    port.inject(proto::encode_wbsd(w, 0xF0));
    proto::ProcessData pd;
    pd.element_number = 1;
    pd.ddi = proto::kDdiActualCondensedWorkState1To16;
    std::uint32_t packed = 0;
    for (unsigned s = 0; s < 16; ++s) packed |= (s < 8 ? ((sections_on >> s) & 1u) : 3u) << (2 * s);
    pd.value = static_cast<std::int32_t>(packed);
    port.inject(proto::encode_process_data(pd, 0x86, 0xFF));
  }
};

}  // namespace fg::app::testing
