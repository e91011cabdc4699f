// The ECU in the tractor's task controller (docs/isobus-tc.md): isobus::TcClient with the
// device description built from the implement at start-up, fed each cycle from the daemon's
// state: the processed area (DDI 116), the time worked (119, while a section works), the width
// working (67), the work state (141), each section's state (161) and the distance travelled
// (for distance triggers). Fixed memory; poll() is bounded by the client's trigger table.
#pragma once

#include <cstdint>

#include "app/config.h"
#include "app/map_stage.h"
#include "app/pose_stage.h"
#include "isobus/ddop.h"
#include "isobus/tc_client.h"
#include "j1939/transport.h"

namespace fg::app {

class TcDisplay {
 public:
  /// `name` is the NAME the ECU claims with (the DDOP carries it; the TC checks it).
  TcDisplay(const Config& config, std::uint64_t name, const MapStage& map, const PoseStage& pose);

  /// A single frame of PGN 0xCB00.
  void on_frame(const j1939::Id& id, const bus::CanFrame& frame, core::TimeUs now_us) {
    client_.on_frame(frame, id.source, id.destination, now_us);
  }
  /// A reassembled message; true when it was our TC's.
  bool on_message(const j1939::TransportMessage& m, std::uint8_t our_address, core::TimeUs now_us) {
    return client_.on_message(m, our_address, now_us);
  }
  /// Builds the view (integrating time worked and distance) and lets the client send.
  void poll(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx, j1939::TransportProtocol& tp);

  const isobus::TcClient& client() const { return client_; }
  const isobus::Ddop& ddop() const { return ddop_; }
  const isobus::TcView& view() const { return view_; }

 private:
  const Config& config_;
  const MapStage& map_;
  const PoseStage& pose_;
  isobus::Ddop ddop_;
  isobus::TcClient client_;
  isobus::TcView view_;
  core::TimeUs last_us_ = 0;
  double worked_s_ = 0.0;
  double distance_mm_ = 0.0;
};

}  // namespace fg::app
