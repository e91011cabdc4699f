// Application ISM (paper III.C, Fig. 11): each working section's footprint swept between two
// consecutive poses, rasterised into the global pass-count map (REP-105 `map` frame) and the
// local processed layer (`odom` frame). The local layer is probabilistic: the working area's
// outer edges are blurred by the pose's lateral uncertainty (PoseSpread); the global map, which
// the area figures count, stays crisp.
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include <Eigen/Core>

#include "core/counter.h"
#include "core/limits.h"
#include "core/math.h"
#include "grid/coverage_map.h"
#include "grid/ism_patch.h"
#include "grid/polygon_raster.h"
#include "grid/semantic_grid.h"
#include "pose/pose.h"

namespace fg::ism {

struct ImplementGeometry {
  std::uint8_t section_count = 8;
  std::array<double, core::kMaxSections> section_width_m{};  ///< section 1 = leftmost
  double offset_longitudinal_m = 0.0;  ///< working line ahead (+) / behind (-) the reference
  double offset_lateral_m = 0.0;       ///< implement centre left (+) / right (-)
  double processed_probability = 0.9;  ///< ISM value of a swept cell in the local layer
  /// Largest 1-sigma of the local layer's edge blur (m): a pose lost for long is not smeared
  /// over the whole window. 0 keeps the local layer crisp.
  double blur_max_sigma_m = 1.0;
};

/// The pose's uncertainty across the heading (the only direction a rigid error of a pass
/// moves its long edges): the reference point's lateral variance, its covariance with the
/// yaw, and the yaw variance.
struct PoseSpread {
  double lateral_var_m2 = 0.0;
  double lateral_yaw_cov_m_rad = 0.0;
  double yaw_var_rad2 = 0.0;
};

/// The spread of a pose heading `yaw_rad` whose (x, y, yaw) covariance is `cov`: its position
/// covariance projected on the left normal (-sin, cos). Constant time.
PoseSpread pose_spread(const Eigen::Matrix3d& cov, double yaw_rad);

/// Total width (m) of the sections set in `sections` (bit i = section i+1). Constant time.
double working_width_m(const ImplementGeometry& implement, std::uint16_t sections);

class ImplementFootprint {
 public:
  /// Per-sweep cap on cells visited per section and grid: bounds the cycle cost even for a
  /// sweep longer than the configuration allows for (pose.max_speed_mps over 100 ms), e.g.
  /// after a very late cycle; capped sweeps are counted.
  static constexpr std::int64_t kMaxCellsPerSection = 1 << 15;

  struct Counters {
    // Of both maps together (a sweep of each map counts once).
    core::Counter sweeps;     ///< sweeps with at least one working section
    core::Counter truncated;  ///< sections whose sweep hit kMaxCellsPerSection
    core::Counter held_back;  ///< sweeps not made: the pose stepped back (see sweep_local)
    core::Counter restarted;  ///< sweeps not made: the heading turned too far
    core::Counter jumped;     ///< global sweeps not made: map->odom jumped
  };

  /// A heading change between two sweeps beyond this is no motion a machine makes in one cycle
  /// (a pose jump, or the machine turned while its edge was held back): the edge restarts at
  /// the pose instead of a sweep joining two edges that far apart in direction. A 40 m radius
  /// curve in 5 m steps turns 7.2 degrees a sweep.
  static constexpr double kMaxTurnPerSweepRad = core::deg_to_rad(30.0);
  /// A change of map->odom between two global sweeps that moves the pose further than this is
  /// a jump of the map frame even without a new anchor epoch (GNSS back after a long outage):
  /// the filter's corrections are centimetres a fix with RTK and stay well under a metre with
  /// DGNSS noise.
  static constexpr double kMaxCorrectionPerSweepM = 2.0;

  /// `layer` is the log-odds layer of `local` that receives the processed-area patch.
  /// Allocates its patch buffer (start-up only).
  ImplementFootprint(const ImplementGeometry& geometry, int layer);

  /// Sweeps the working sections (bit i of `sections_on` = section i+1) into the local processed
  /// layer (`odom`) from the pose of the previous call to `odom_pose`: the cells covered form ONE
  /// patch fused into the layer. The first call (and the first after a reset) only records the
  /// pose. Boundary points are computed from the pose, so consecutive sweeps and neighbouring
  /// sections share bit-identical edges: no gaps, no double counting. Only forward progress
  /// counts: while a pose lies behind the previous edge along its heading (jitter, reversing)
  /// with sections on, the edge is held until the implement is past it again. A heading more
  /// than kMaxTurnPerSweepRad away from the edge's restarts the edge at the pose, unswept.
  /// With `spread`, the outer edges of each run of adjacent working sections are blurred: a
  /// cell at lateral offset y gets p = 0.5 + P(y inside) (processed_probability - 0.5), P the
  /// chance that the run's edges, displaced by the working line's lateral error (sigma^2 =
  /// lateral variance + 2 a cov + a^2 yaw variance at the working line's offset a, capped at
  /// blur_max_sigma_m), enclose y. Below half a cell the sweep stays crisp (RTK). The sweep's
  /// ends along the track stay crisp: a stop is known only after its cells were fused.
  /// Cost: O(cells covered) plus a band of 3 sigma outside each outer edge, bounded by
  /// kMaxCellsPerSection per section.
  void sweep_local(const pose::Pose2& odom_pose, std::uint16_t sections_on,
                   grid::SemanticGrid& local, const PoseSpread& spread = {});
  /// The same rule for the global pass-count map (`map`), at `odom_pose` mapped by
  /// `map_from_odom` of anchor `epoch` (it changes when map->odom is re-initialised): every
  /// cell covered gets one more pass. A correction of map->odom since the edge was drawn (the
  /// filter following its fixes) is swept like motion, and one that pulls the pose back is held
  /// (no false overlap); a new epoch, or a change that moves the pose further than
  /// kMaxCorrectionPerSweepM, is a jump and restarts the edge at the pose, unswept: no jump is
  /// ever swept (counted as jumped). Cost: O(cells covered), bounded by kMaxCellsPerSection
  /// per section.
  void sweep_global(const pose::Pose2& odom_pose, const pose::Transform2& map_from_odom,
                    std::uint32_t epoch, std::uint16_t sections_on, grid::CoverageMap& global);
  /// Both maps in one frame (map_from_odom = identity).
  void sweep(const pose::Pose2& pose, std::uint16_t sections_on, grid::CoverageMap& global,
             grid::SemanticGrid& local) {
    sweep_local(pose, sections_on, local);
    sweep_global(pose, pose::Transform2{}, 0, sections_on, global);
  }

  /// Forgets the previous poses so that no sweep bridges a gap in the pose (e.g. pose lost).
  void reset() { local_edge_.valid = global_edge_.valid = false; }
  /// Forgets one map's previous pose.
  void reset_local() { local_edge_.valid = false; }
  void reset_global() { global_edge_.valid = false; }

  const ImplementGeometry& geometry() const { return geometry_; }
  const Counters& counters() const { return counters_; }

 private:
  using Boundaries = std::array<grid::Vec2, core::kMaxSections + 1>;
  /// Where a map's next sweep starts: the pose its boundary points are made from, in the
  /// map's frame, and (global map) the map->odom it was drawn with.
  struct Edge {
    pose::Pose2 pose{};
    pose::Transform2 map_from_odom{};
    std::uint32_t epoch = 0;
    bool valid = false;
    double band_m = 0.0;  ///< local: the blur band its outer points were pushed out by
  };
  /// What one map does with a new pose: only record it as its edge (first pose, sections off),
  /// sweep to it, hold its edge (the pose stepped back) or restart there (turned too far).
  enum class Step { kRecord, kSweep, kHold, kRestart };
  void boundaries_at(const pose::Pose2& pose, Boundaries& out) const;
  /// Edge sigma (m) of `spread`, capped; 0 when below half a cell of `resolution_m`.
  double edge_sigma_m(const PoseSpread& spread, double resolution_m) const;
  /// `edge` / `current`: the sweep's boundary points, as the crisp sweep has them.
  void sweep_blurred(const Boundaries& edge, const Boundaries& current, const pose::Pose2& pose,
                     std::uint16_t sections_on, double sigma_m, double band_m,
                     grid::SemanticGrid& local);
  Step next_step(bool edge_valid, const Boundaries& edge, double edge_yaw_rad,
                 const Boundaries& current, double yaw_rad, bool on) const;
  void count(Step step);

  ImplementGeometry geometry_;
  int layer_;
  grid::ProbU8 processed_q_;
  std::unique_ptr<grid::IsmPatch> patch_;
  std::array<double, core::kMaxSections + 1> lateral_m_{};  ///< boundary offsets, left first
  Edge local_edge_;
  Edge global_edge_;
  Counters counters_;
};

}  // namespace fg::ism
