// The map stage: the implement footprint swept into the local grid along the pose stage's
// steps and, through the anchor gate, into the global coverage map; then the sensor channels'
// measurements through their ISMs, a step at a time, the oldest measurement first, while the
// cycle's map budget holds the next step's estimate (cost_model.h); what does not fit waits
// for the next cycle, its pose already captured at its measurement time. Fixed memory;
// bounded by the pose stage's step limit, the gate's commit limit and the map budget.
#pragma once

#include <array>
#include <cstddef>
#include <memory>

#include "app/anchor_gate.h"
#include "app/config.h"
#include "app/daemon_counters.h"
#include "app/grid_writer.h"
#include "app/pose_stage.h"
#include "app/sensor_channel.h"
#include "grid/coverage_map.h"
#include "grid/map_from_local.h"
#include "grid/coverage_prior.h"
#include "grid/semantic_grid.h"
#include "io/coverage_store.h"
#include "io/global_map.h"
#include "io/tile_store.h"
#include "ism/implement/implement_footprint.h"
#include "pose/pose.h"

namespace fg::app {

class MapStage {
 public:
  /// Steps the anchor gate hands on to the global map per cycle (one or two in steady state;
  /// more after a hold, which drains at this rate: 4096 held steps in 2.6 s).
  static constexpr std::size_t kMaxCommitsPerCycle = 16;

  /// `clock` measures the map budget (the daemon's stage clock).
  MapStage(const Config& config, const PoseStage& pose, AnchorGate& gate, const core::Clock& clock,
           core::TimeUs budget_us, DaemonCounters& counters);
  /// The store's bounded resync runs here (nullptr: none). Start-up use.
  void attach_store(io::CoverageStore* store) { store_ = store; }
  /// The tile store of [[global_map.layers]] (nullptr: none): those grid layers are kept in
  /// the map frame beyond the window (docs/maps.md). Start-up use: allocates the global map's
  /// tables; `store` must have io::GlobalMap::buffers_needed() buffers and outlive this.
  void attach_tiles(io::TileStore* store);
  /// nullptr without [[global_map.layers]].
  io::GlobalMap* global_layers() { return global_layers_.get(); }
  const io::GlobalMap* global_layers() const { return global_layers_.get(); }

  void run(SensorChannels& channels, core::TimeUs now_us);

  /// The longest time from a measurement to its last step (cycle time minus measurement time)
  /// since the last take_latency_max() (FG_MapSchedule), and since start.
  core::TimeUs take_latency_max() {
    const core::TimeUs v = latency_max_us_;
    latency_max_us_ = 0;
    return v;
  }
  core::TimeUs latency_worst_us() const { return latency_worst_us_; }
  /// Each channel's steps (by its position in SensorChannels): measured time and the
  /// estimate beside it, the cost model's calibration at run time (fg_bench_daemon prints it).
  struct StepStats {
    StageStats time;
    core::TimeUs estimate_max_us = 0;
    double worst_ratio = 0.0;  ///< max measured / estimate
  };
  const StepStats& step_stats(std::size_t channel) const { return step_stats_[channel]; }
  grid::SemanticGrid& local() { return local_; }
  const grid::SemanticGrid& local() const { return local_; }
  GridWriter& writer() { return writer_; }
  const GridWriter& writer() const { return writer_; }
  grid::CoverageMap& coverage() { return coverage_; }
  const grid::CoverageMap& coverage() const { return coverage_; }
  int processed_layer() const { return processed_layer_; }
  const ism::ImplementFootprint& footprint() const { return footprint_; }
  bool mapping_active() const { return mapping_active_; }
  /// The machine in the global map at the latest step, when anchored.
  bool have_global() const { return have_global_; }
  const pose::Pose2& last_global() const { return last_global_; }

 private:
  void sweep_local();
  void commit_global(core::TimeUs now_us);
  void map_sensors(SensorChannels& channels, core::TimeUs now_us);

  const PoseStage& pose_;
  AnchorGate& gate_;
  io::CoverageStore* store_ = nullptr;
  const core::Clock& clock_;
  core::TimeUs budget_us_;
  DaemonCounters& counters_;
  core::TimeUs latency_max_us_ = 0, latency_worst_us_ = 0;
  std::array<StepStats, SensorChannels::kCapacity> step_stats_{};
  grid::SemanticGrid local_;
  GridWriter writer_;
  grid::CoverageMap coverage_;
  int processed_layer_;
  grid::CoveragePrior processed_prior_;
  ism::ImplementFootprint footprint_;
  bool mapping_active_ = false;
  bool have_global_ = false;
  pose::Pose2 last_global_{};
  GlobalMapSettings global_settings_;
  std::unique_ptr<io::GlobalMap> global_layers_;
  bool tiles_datum_set_ = false;
  /// The processed layer's window on the coverage map, and its re-entry, owed until the gate
  /// has handed on every released step.
  grid::MapFromLocal processed_frame_{false};
  grid::WindowPlacement processed_placement_;
  bool processed_reenter_ = false;
};

}  // namespace fg::app
