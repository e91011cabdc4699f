// The ECU on the tractor's terminal (docs/isobus-vt.md): isobus::VtClient fed from the
// daemon's state. Each cycle it builds the view (processed and overlap area, speed, faults,
// sections, look-ahead hints, a health line) and is the client's picture source: the coverage
// map around the machine, north up, the picture's centre snapped to whole picture cells so
// that cells keep their class while the machine moves within one. A "New field" soft key goes
// to the same NewField as the bus command, and its answer shows in the health line for 10 s.
// Fixed memory; poll() is bounded by the picture's G x G cells (one coverage lookup each).
#pragma once

#include <array>
#include <cstdint>

#include "app/config.h"
#include "app/fault_monitor.h"
#include "app/map_stage.h"
#include "app/new_field.h"
#include "app/pose_stage.h"
#include "isobus/vt_client.h"
#include "j1939/transport.h"

namespace fg::app {

class VtDisplay final : public isobus::PictureSource {
 public:
  static constexpr core::TimeUs kAnswerShownUs = 10'000'000;

  VtDisplay(const Config& config, const isobus::PoolFile& pool, const MapStage& map,
            const PoseStage& pose, const FaultMonitor& faults);

  /// A single frame of PGN 0xE600 (VT to ECU).
  void on_frame(const j1939::Id& id, const bus::CanFrame& frame, core::TimeUs now_us) {
    client_.on_frame(frame, id.source, id.destination, now_us);
  }
  /// An Address Claimed from `source` (a VT that claims again has restarted).
  void on_address_claim(std::uint8_t source, core::TimeUs now_us) {
    client_.on_address_claim(source, now_us);
  }
  /// A reassembled message; true when it was our VT's.
  bool on_message(const j1939::TransportMessage& m, std::uint8_t our_address, core::TimeUs now_us) {
    return client_.on_message(m, our_address, now_us);
  }
  /// Builds the view and lets the client send what is due from `sa`.
  void poll(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx, j1939::TransportProtocol& tp);
  /// True once for each release of the "New field" soft key (the commander: vt_address()).
  bool take_new_field_press() { return client_.take_new_field_press(); }
  /// The answer to a new field the soft key asked for: shown in the health line.
  void show_new_field_answer(const NewField::Answer& a, core::TimeUs now_us);

  isobus::Fill cell(int i, int j) const override;

  const isobus::VtClient& client() const { return client_; }
  isobus::VtClient& client() { return client_; }
  const isobus::VtView& view() const { return view_; }

 private:
  void build_view(core::TimeUs now_us);
  void set_health(const char* text);

  const Config& config_;
  const MapStage& map_;
  const PoseStage& pose_;
  const FaultMonitor& faults_;
  isobus::VtClient client_;
  isobus::VtView view_;
  int side_;
  bool picture_valid_ = false;  ///< a global pose: the picture's centre is known
  std::int64_t centre_i_ = 0, centre_j_ = 0;  ///< the machine's picture cell (map frame)
  NewField::Answer answer_{};
  core::TimeUs answer_until_us_ = 0;
};

}  // namespace fg::app
