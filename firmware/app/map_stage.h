// The map stage: the implement footprint swept into the local grid along the pose stage's
// steps and, through the anchor gate, into the global coverage map; then each sensor
// channel's pending measurements through its ISMs. Fixed memory; bounded by the pose stage's
// step limit, the gate's commit limit and each channel's own.
#pragma once

#include <cstddef>

#include "app/anchor_gate.h"
#include "app/config.h"
#include "app/grid_writer.h"
#include "app/pose_stage.h"
#include "app/sensor_channel.h"
#include "grid/coverage_map.h"
#include "grid/coverage_prior.h"
#include "grid/semantic_grid.h"
#include "io/coverage_store.h"
#include "ism/implement/implement_footprint.h"
#include "pose/pose.h"

namespace fg::app {

class MapStage {
 public:
  /// Steps the anchor gate hands on to the global map per cycle (one or two in steady state;
  /// more after a hold, which drains at this rate: 4096 held steps in 2.6 s).
  static constexpr std::size_t kMaxCommitsPerCycle = 16;

  MapStage(const Config& config, const PoseStage& pose, AnchorGate& gate);
  /// The store's bounded resync runs here (nullptr: none). Start-up use.
  void attach_store(io::CoverageStore* store) { store_ = store; }

  void run(SensorChannels& channels, core::TimeUs now_us);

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

  const PoseStage& pose_;
  AnchorGate& gate_;
  io::CoverageStore* store_ = nullptr;
  grid::SemanticGrid local_;
  GridWriter writer_;
  grid::CoverageMap coverage_;
  int processed_layer_;
  grid::CoveragePrior processed_prior_;
  ism::ImplementFootprint footprint_;
  bool mapping_active_ = false;
  bool have_global_ = false;
  pose::Pose2 last_global_{};
};

}  // namespace fg::app
