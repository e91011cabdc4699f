#include "app/fault_monitor.h"

namespace fg::app {

FaultMonitor::FaultMonitor(const Config& config, const Watched& watched)
    : config_(config), watched_(watched) {
  for (const FaultDtc& d : kFaultDtcs) {
    const std::uint32_t spn = d.fault == Fault::kAddressViolation
                                  ? kAddressViolationSpnBase + config.j1939.preferred_address
                                  : d.spn;
    index_[static_cast<std::size_t>(d.fault)] = faults_.register_fault({spn, d.fmi});
  }
}

void FaultMonitor::update(core::TimeUs now_us) {
  update_inputs(now_us);
  set(Fault::kPoseLost, !watched_.pose.pose_valid(), now_us);
  if (overrun_pending_) {
    last_overrun_us_ = now_us;
    overrun_pending_ = false;
  }
  set(Fault::kDeadlineOverrun, last_overrun_us_ != 0 && now_us < last_overrun_us_ + 5'000'000,
      now_us);
  update_map(now_us);
  // ISO 11783-5: the DTC names the address that is violated, ours at the moment.
  const j1939::AddressClaimer& claimer = watched_.claimer;
  if (claimer.claimed()) {
    faults_.set_spn(index(Fault::kAddressViolation), kAddressViolationSpnBase + claimer.address());
  }
  set(Fault::kAddressViolation, claimer.violation_recent(now_us), now_us);
  update_storage(now_us);
}

void FaultMonitor::update_inputs(core::TimeUs now_us) {
  const PoseStage& pose = watched_.pose;
  set(Fault::kSpeedMissing, silent(pose.last_speed_us(), config_.pose.speed_timeout_us, now_us),
      now_us);
  set(Fault::kHeadingMissing,
      silent(pose.last_heading_us(), config_.pose.heading_timeout_us, now_us), now_us);
  set(Fault::kProcessDataMissing,
      silent(pose.sections_at_us(), config_.implement.process_data_timeout_us, now_us), now_us);
  for (const SensorChannel* c : watched_.channels) {
    set(c->missing_fault(),
        silent(c->last_heard_us(), config_.diagnostics.sensor_timeout_us, now_us), now_us);
  }
  set(Fault::kCanopenSensorLost, canopen_sensors_ != nullptr && canopen_sensors_->any_lost(),
      now_us);
  set(Fault::kSourceConflict, watched_.ingest.conflict(now_us), now_us);
  set(Fault::kInputErratic, watched_.ingest.erratic(now_us), now_us);
  const pose::OdometryCheck& odometry = pose.ekf().odometry();
  set(Fault::kOdometryDisagrees,
      odometry.speed_disagrees(now_us) || odometry.course_disagrees(now_us), now_us);
}

void FaultMonitor::update_map(core::TimeUs now_us) {
  // Working without an anchor (coverage held), or coverage dropped within the last 5 s.
  const AnchorGate& gate = watched_.gate;
  if (gate.dropped_m2() != dropped_m2_seen_) {
    dropped_m2_seen_ = gate.dropped_m2();
    last_drop_us_ = now_us;
  }
  bool frame_valid = false;
  watched_.pose.map_from_odom(frame_valid);
  const bool held = watched_.map.mapping_active() && !(gate.anchored(now_us) && frame_valid);
  set(Fault::kMapNotAnchored, held || (last_drop_us_ != 0 && now_us < last_drop_us_ + 5'000'000),
      now_us);
  // A patch lost evidence within the last 5 s (FG_LayerRefused says which layer, how much).
  if (watched_.map.writer().refusals() != refusals_seen_) {
    refusals_seen_ = watched_.map.writer().refusals();
    last_refusal_us_ = now_us;
  }
  set(Fault::kEvidenceRefused, last_refusal_us_ != 0 && now_us < last_refusal_us_ + 5'000'000,
      now_us);
  // The global tile store: what it set aside latches for the run; failures hold 5 s.
  if (const io::GlobalMap* g = watched_.map.global_layers()) {
    const io::TileStore::Counters& s = g->store().counters();
    const io::GlobalMap::Counters& c = g->counters();
    set(Fault::kTilesSetAside,
        s.corrupt_tiles.value() + s.foreign_tiles.value() + s.foreign_stores.value() != 0, now_us);
    const std::uint64_t failures = std::uint64_t{c.store_errors.value()} +
                                   c.budget_refusals.value() + c.lost_cells.value() +
                                   s.write_errors.value() + s.read_errors.value();
    if (failures != tile_failures_seen_) {
      tile_failures_seen_ = failures;
      last_tile_failure_us_ = now_us;
    }
    set(Fault::kTilesFailing,
        last_tile_failure_us_ != 0 && now_us < last_tile_failure_us_ + 5'000'000, now_us);
  }
}

void FaultMonitor::update_storage(core::TimeUs now_us) {
  io::CoverageStore::Faults f;
  if (store_ != nullptr) f = store_->faults();
  // Failing now, or what restore set aside this run; a lost directory and a failed final
  // save have their own DTCs (and latch for the run), so this one clears once repaired.
  set(Fault::kStorage, f.storage || f.snapshot_rejected || f.journal_rejected || f.datum_rejected,
      now_us);
  set(Fault::kSnapshotSetAside, f.snapshot_rejected, now_us);
  set(Fault::kJournalDamaged, f.journal_rejected, now_us);
  set(Fault::kDatumSetAside, f.datum_rejected, now_us);
  set(Fault::kFinalSaveFailed, f.final_save_failed, now_us);
  set(Fault::kStateDirLost, f.state_dir_lost, now_us);
}

void FaultMonitor::clear_previous() {
  faults_.clear_previous();
  if (store_ != nullptr) store_->clear_previous_faults();
}

void FaultMonitor::load_storage_history(const io::CoverageStore::FaultCounts& recorded) {
  using Kind = io::CoverageStore::FaultKind;
  auto load = [&](Fault fault, std::uint32_t count) {
    const auto n =
        static_cast<std::uint8_t>(count < j1939::kOccurrenceMax ? count : j1939::kOccurrenceMax);
    if (n != 0) faults_.load_previous(index(fault), n);
  };
  load(Fault::kStorage, recorded.of(Kind::kWriteErrors));
  load(Fault::kSnapshotSetAside, recorded.of(Kind::kSnapshotSetAside));
  load(Fault::kJournalDamaged, recorded.of(Kind::kJournalDamaged));
  load(Fault::kDatumSetAside, recorded.of(Kind::kDatumSetAside));
  load(Fault::kFinalSaveFailed, recorded.of(Kind::kFinalSaveFailed));
  load(Fault::kStateDirLost, recorded.of(Kind::kStateDirLost));
}

}  // namespace fg::app
