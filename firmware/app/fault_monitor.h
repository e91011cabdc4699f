// The daemon's DM1 faults (faults.h): each cycle, every watched condition into the fault
// table, whose changes the publications send; the store's record of earlier runs as the
// previously active faults (DM2) until a DM3 clears them. Constant time.
#pragma once

#include <array>
#include <cstddef>

#include "app/anchor_gate.h"
#include "app/config.h"
#include "app/faults.h"
#include "app/ingest.h"
#include "app/map_stage.h"
#include "app/pose_stage.h"
#include "app/sensor_channel.h"
#include "canopen/remote_nodes.h"
#include "io/coverage_store.h"
#include "j1939/address_claimer.h"
#include "j1939/diagnostics.h"

namespace fg::app {

class FaultMonitor {
 public:
  /// What the faults watch; all outlive the monitor.
  struct Watched {
    const j1939::AddressClaimer& claimer;
    const Ingest& ingest;
    const PoseStage& pose;
    const MapStage& map;
    const AnchorGate& gate;
    const SensorChannels& channels;
  };

  FaultMonitor(const Config& config, const Watched& watched);
  void attach_store(io::CoverageStore* store) { store_ = store; }
  /// The CANopen sensor nodes whose heartbeat loss is kCanopenSensorLost (start-up use).
  void watch_canopen_sensors(const canopen::RemoteNodes* nodes) { canopen_sensors_ = nodes; }
  /// The store's fault record of earlier runs (RestoreReport::recorded_faults). Start-up use.
  void load_storage_history(const io::CoverageStore::FaultCounts& recorded);
  void start(core::TimeUs now_us) { started_us_ = now_us; }
  /// The executive saw a cycle end after the next one was due.
  void count_overrun() { overrun_pending_ = true; }

  void update(core::TimeUs now_us);
  /// DM3: clears the previously active faults, in the table and in the store's record.
  void clear_previous();

  const j1939::FaultTable& table() const { return faults_; }
  j1939::FaultTable& table() { return faults_; }
  bool active(Fault f) const { return faults_.active(index(f)); }

 private:
  std::size_t index(Fault f) const { return index_[static_cast<std::size_t>(f)]; }
  void set(Fault f, bool active, core::TimeUs now_us) {
    faults_.set_active(index(f), active, now_us);
  }
  /// A signal last heard at `last_us` (or never since start) is older than `timeout_us`.
  bool silent(core::TimeUs last_us, core::TimeUs timeout_us, core::TimeUs now_us) const {
    const core::TimeUs since = last_us > started_us_ ? last_us : started_us_;
    return now_us > since + timeout_us;
  }
  void update_inputs(core::TimeUs now_us);
  void update_map(core::TimeUs now_us);
  void update_storage(core::TimeUs now_us);

  const Config& config_;
  Watched watched_;
  io::CoverageStore* store_ = nullptr;
  const canopen::RemoteNodes* canopen_sensors_ = nullptr;
  std::uint64_t tile_failures_seen_ = 0;
  core::TimeUs last_tile_failure_us_ = 0;
  j1939::FaultTable faults_;
  std::array<std::size_t, static_cast<std::size_t>(Fault::kCount)> index_{};
  core::TimeUs started_us_ = 0;
  core::TimeUs last_overrun_us_ = 0;
  bool overrun_pending_ = false;
  double dropped_m2_seen_ = 0.0;      ///< the gate's dropped area at the last update
  core::TimeUs last_drop_us_ = 0;     ///< when it last grew
  std::uint32_t refusals_seen_ = 0;   ///< patches that lost cells, at the last update
  core::TimeUs last_refusal_us_ = 0;  ///< when that last grew
};

}  // namespace fg::app
