// The publish stage and the network side of the daemon: the address claim, the heartbeat,
// the periodic messages (status, hints, pose, diagnostics, health, layer statistics, DM1), the
// answers to requests and commands, and the tile summaries within the bus-load budget. Every
// frame the daemon transmits leaves through send() here, the receive stage's answers (claim
// defence, transport flow control) queued until then. Fixed memory, bounded per cycle.
#pragma once

#include <cstdint>
#include <memory>

#include "app/anchor_gate.h"
#include "app/config.h"
#include "app/daemon_counters.h"
#include "app/fault_monitor.h"
#include "app/ingest.h"
#include "app/map_stage.h"
#include "app/metered_port.h"
#include "app/new_field.h"
#include "app/pose_stage.h"
#include "app/prior_delivery.h"
#include "app/tc_display.h"
#include "app/vt_display.h"
#include "app/tx_queue.h"
#include "bus/bus_load.h"
#include "bus/can_port.h"
#include "io/coverage_store.h"
#include "j1939/address_claimer.h"
#include "j1939/diagnostics.h"
#include "j1939/heartbeat.h"
#include "j1939/request.h"
#include "j1939/transport.h"
#include "summary/publisher.h"
#include "summary/tile_view.h"

namespace fg::app {

class Publications final : public NetworkFrames {
 public:
  /// What the messages report; all outlive the publications.
  struct Sources {
    MeteredPort& isobus;
    const bus::CanPort* sensor;  ///< may be null
    bus::BusLoadMeter& load;
    j1939::AddressClaimer& claimer;
    const Ingest& ingest;
    const PoseStage& pose;
    MapStage& map;
    const AnchorGate& gate;
    FaultMonitor& faults;
    DaemonCounters& counters;
  };

  Publications(const Config& config, const Sources& sources);

  /// The store (nullptr: none) gets the map's datum once known, and every coverage change
  /// after the tile view. Start-up use.
  void attach_store(io::CoverageStore* store, grid::CoverageChangeSink* sink) {
    store_ = store;
    tile_view_->chain(sink);
    new_field_->attach_store(store);
  }
  const NewField& new_field() const { return *new_field_; }
  /// Shows the ECU on the tractor's terminal with `pool` (vt.enabled; start-up use).
  void attach_vt(const isobus::PoolFile& pool);
  /// The VT client's side, or nullptr without vt.enabled.
  const VtDisplay* vt() const { return vt_.get(); }
  /// The TC client's side, or nullptr without tc.enabled.
  const TcDisplay* tc() const { return tc_.get(); }
  void start(core::TimeUs now_us);
  /// The publish stage.
  void publish(core::TimeUs now_us);
  /// One cycle's elapsed time, for the next cycle health message.
  void record_cycle(core::TimeUs elapsed_us) {
    period_cycle_sum_us_ += elapsed_us;
    if (elapsed_us > period_cycle_max_us_) period_cycle_max_us_ = elapsed_us;
    ++period_cycles_;
  }

  void on_address_claim(const bus::CanFrame& frame, core::TimeUs now_us) override;
  void on_network_frame(const j1939::Id& id, const bus::CanFrame& frame,
                        core::TimeUs now_us) override;

  const summary::TileView& tile_view() const { return *tile_view_; }
  const summary::Publisher& publisher() const { return *publisher_; }
  const j1939::TransportProtocol& transport() const { return *transport_; }
  const PriorDelivery& prior_delivery() const { return *prior_; }
  /// Whether summaries are held back by the bus-load budget at the moment.
  bool throttled() const { return throttled_; }

 private:
  void send(const bus::CanFrame& frame);
  void on_request(const bus::CanFrame& frame, core::TimeUs now_us);
  void on_command(const j1939::Id& id, const bus::CanFrame& frame, core::TimeUs now_us);
  void answer_requests(core::TimeUs now_us, std::uint8_t sa);
  /// Sends our message of `pgn` (0xFF10 .. 0xFF18, DM1, DM2) now. False for other PGNs.
  bool send_message(std::uint32_t pgn, core::TimeUs now_us, std::uint8_t sa);
  void send_periodic(core::TimeUs now_us, std::uint8_t sa);
  void send_status(core::TimeUs now_us, std::uint8_t sa);
  void send_diagnostics(std::uint8_t sa);
  void send_bus_health(std::uint8_t sa);
  void send_cycle_health(core::TimeUs now_us, std::uint8_t sa);
  void send_section_hints(std::uint8_t sa);
  void send_machine_pose(std::uint8_t sa);
  void send_layer_stats(std::uint8_t sa);
  void send_map_integrity(core::TimeUs now_us, std::uint8_t sa);
  void send_input_trust(std::uint8_t sa);
  void send_layer_refused(std::uint8_t sa);
  void send_map_schedule(std::uint8_t sa);
  void send_dm1(core::TimeUs now_us, std::uint8_t sa);
  /// DM2 (previously active DTCs), on request; by BAM when it needs more than one frame.
  void send_dm2(core::TimeUs now_us, std::uint8_t sa);
  /// A DM1 / DM2 payload: one frame, or a BAM to everyone (retried next period when busy).
  void send_dm(std::uint32_t pgn, const j1939::Dm1Payload& payload, core::TimeUs now_us,
               std::uint8_t sa);
  /// The map's datum to the store and the publisher, once the filter has an origin.
  void hand_on_datum();
  /// Tile view, subscriptions and the transport, within the bus-load budget.
  void publish_summaries(core::TimeUs now_us);

  const Config& config_;
  Sources s_;
  io::CoverageStore* store_ = nullptr;
  TxQueue<Ingest::kMaxFramesPerCycle> owed_;  ///< the receive stage's answers
  j1939::Heartbeat heartbeat_;
  std::uint8_t heartbeat_address_ = 0xFE;
  std::unique_ptr<j1939::TransportProtocol> transport_;
  std::unique_ptr<summary::TileView> tile_view_;
  std::unique_ptr<summary::Publisher> publisher_;
  std::unique_ptr<NewField> new_field_;
  std::unique_ptr<PriorDelivery> prior_;  ///< FG_PriorTile / FG_PriorAck / the prior list
  std::unique_ptr<VtDisplay> vt_;         ///< the VT client (vt.enabled), else null
  std::unique_ptr<TcDisplay> tc_;         ///< the TC client (tc.enabled), else null
  j1939::RequestQueue requests_;
  j1939::RequestAnswerLimiter request_limiter_;  ///< answers within the bus budget
  j1939::DmScheduler dm1_schedule_;
  bus::TokenBucket tile_budget_;
  std::uint32_t tile_rate_bps_;  ///< the budget minus the periodic messages
  /// The frames of transfers to us (global_map.delivery_bus_percent of the bit rate).
  bus::TokenBucket delivery_budget_;
  std::uint32_t delivery_rate_bps_;
  bool delivery_held_ = false;  ///< the transport holds windows to us (the share is spent)
  bool throttled_ = false;
  int view_layer_ = 0;         ///< local layer whose changed tiles the tile view drains next
  bool datum_handed_ = false;  ///< the map origin went to the store
  bool publisher_datum_set_ = false;
  core::TimeUs next_status_us_ = 0;
  core::TimeUs next_diagnostics_us_ = 0;
  core::TimeUs next_hints_us_ = 0;
  core::TimeUs next_pose_us_ = 0;
  core::TimeUs next_layer_stats_us_ = 0;
  core::TimeUs period_cycle_sum_us_ = 0;  ///< cycle times since the last cycle health
  core::TimeUs period_cycle_max_us_ = 0;
  std::uint32_t period_cycles_ = 0;
};

}  // namespace fg::app
