#include "ism/implement/implement_footprint.h"

#include <cmath>

#include <Eigen/Geometry>

#include "core/math.h"

namespace fg::ism {

double working_width_m(const ImplementGeometry& implement, std::uint16_t sections) {
  double w = 0.0;
  for (unsigned s = 0; s < implement.section_count; ++s) {
    if (((static_cast<unsigned>(sections) >> s) & 1u) != 0) w += implement.section_width_m[s];
  }
  return w;
}

namespace {
// The global map counts passes that fall outside it, so its sweep is not clipped to it (the
// per-section cell cap still bounds the cost).
constexpr std::int64_t kUnclipped = std::int64_t{1} << 40;

// True when the implement's centre moved against the heading `yaw` from `previous` to
// `current`: the working line is back over ground it already passed.
bool moved_back(const std::array<grid::Vec2, core::kMaxSections + 1>& previous,
                const std::array<grid::Vec2, core::kMaxSections + 1>& current, unsigned edges,
                double yaw) {
  const double dx = (current[0].x + current[edges].x) - (previous[0].x + previous[edges].x);
  const double dy = (current[0].y + current[edges].y) - (previous[0].y + previous[edges].y);
  return dx * std::cos(yaw) + dy * std::sin(yaw) < 0.0;
}
}  // namespace

// Only forward progress is swept: a step back along the heading (a GNSS correction pulling the
// map pose back, jitter at a standstill, the machine reversing) keeps the furthest edge, so ground
// passed once is never counted twice by the same pass. Turns are unaffected (the centre moves
// forward; an inner end swinging back over its own strip still counts). A held edge does not
// survive a turn, though: once the heading is kMaxTurnPerSweepRad away from the edge's, the edge
// restarts at the pose (no quad joins two edges at right angles).
ImplementFootprint::Step ImplementFootprint::next_step(bool edge_valid, const Boundaries& edge,
                                                       double edge_yaw_rad,
                                                       const Boundaries& current, double yaw_rad,
                                                       bool on) const {
  if (!edge_valid) return Step::kRecord;
  if (std::abs(core::wrap_angle(yaw_rad - edge_yaw_rad)) > kMaxTurnPerSweepRad) {
    return Step::kRestart;
  }
  if (!on) return Step::kRecord;
  return moved_back(edge, current, geometry_.section_count, yaw_rad) ? Step::kHold : Step::kSweep;
}

ImplementFootprint::ImplementFootprint(const ImplementGeometry& geometry, int layer)
    : geometry_(geometry),
      layer_(layer),
      processed_q_(grid::to_prob_u8(geometry.processed_probability)),
      patch_(std::make_unique<grid::IsmPatch>()) {
  double total = 0.0;
  for (unsigned s = 0; s < geometry_.section_count; ++s) total += geometry_.section_width_m[s];
  lateral_m_[0] = geometry_.offset_lateral_m + 0.5 * total;
  for (unsigned s = 0; s < geometry_.section_count; ++s) {
    lateral_m_[s + 1] = lateral_m_[s] - geometry_.section_width_m[s];
  }
}

void ImplementFootprint::boundaries_at(const pose::Pose2& pose, Boundaries& out) const {
  const Eigen::Rotation2Dd to_map(pose.yaw_rad);
  const Eigen::Vector2d origin(pose.x_m, pose.y_m);
  for (unsigned k = 0; k <= geometry_.section_count; ++k) {
    const Eigen::Vector2d p =
        origin + to_map * Eigen::Vector2d(geometry_.offset_longitudinal_m, lateral_m_[k]);
    out[k] = {p.x(), p.y()};
  }
}

void ImplementFootprint::count(Step step) {
  if (step == Step::kRestart) counters_.restarted.inc();
  if (step == Step::kHold) counters_.held_back.inc();
  if (step == Step::kSweep) counters_.sweeps.inc();
}

void ImplementFootprint::sweep_local(const pose::Pose2& odom_pose, std::uint16_t sections_on,
                                     grid::SemanticGrid& local) {
  Boundaries current;
  Boundaries edge;
  boundaries_at(odom_pose, current);
  if (local_edge_.valid) boundaries_at(local_edge_.pose, edge);
  const Step step = next_step(local_edge_.valid, edge, local_edge_.pose.yaw_rad, current,
                              odom_pose.yaw_rad, sections_on != 0);
  if (step == Step::kSweep) {
    grid::IsmPatch& patch = *patch_;
    patch.reset(static_cast<std::uint8_t>(layer_));
    const grid::ProbU8 q = processed_q_;
    const std::int64_t i0 = local.window_i0();
    const std::int64_t j0 = local.window_j0();
    for (unsigned s = 0; s < geometry_.section_count; ++s) {
      if (((static_cast<unsigned>(sections_on) >> s) & 1u) == 0) continue;
      const grid::Vec2 quad[4] = {edge[s], edge[s + 1], current[s + 1], current[s]};
      const std::int64_t n = grid::rasterize_polygon(
          quad, 4, local.lattice(), i0, i0 + local.side(), j0, j0 + local.side(),
          kMaxCellsPerSection, [&patch, q](std::int64_t i, std::int64_t j) { patch.add(i, j, q); });
      if (n >= kMaxCellsPerSection) counters_.truncated.inc();
    }
    local.fuse(patch);
  }
  if (step != Step::kHold) local_edge_ = {odom_pose, {}, 0, true};
}

void ImplementFootprint::sweep_global(const pose::Pose2& odom_pose,
                                      const pose::Transform2& map_from_odom, std::uint32_t epoch,
                                      std::uint16_t sections_on, grid::CoverageMap& global) {
  const pose::Pose2 pose = map_from_odom.apply(odom_pose);
  if (global_edge_.valid) {
    // Where the edge's transform would put this pose: the difference is the frame's change.
    const pose::Pose2 before = global_edge_.map_from_odom.apply(odom_pose);
    if (epoch != global_edge_.epoch ||
        std::hypot(pose.x_m - before.x_m, pose.y_m - before.y_m) > kMaxCorrectionPerSweepM) {
      counters_.jumped.inc();
      global_edge_ = {pose, map_from_odom, epoch, true};
      return;
    }
  }
  Boundaries current;
  Boundaries edge;
  boundaries_at(pose, current);
  if (global_edge_.valid) boundaries_at(global_edge_.pose, edge);
  const Step step = next_step(global_edge_.valid, edge, global_edge_.pose.yaw_rad, current,
                              pose.yaw_rad, sections_on != 0);
  count(step);
  if (step == Step::kSweep) {
    for (unsigned s = 0; s < geometry_.section_count; ++s) {
      if (((static_cast<unsigned>(sections_on) >> s) & 1u) == 0) continue;
      const grid::Vec2 quad[4] = {edge[s], edge[s + 1], current[s + 1], current[s]};
      const std::int64_t n = grid::rasterize_polygon(
          quad, 4, global.lattice(), -kUnclipped, kUnclipped, -kUnclipped, kUnclipped,
          kMaxCellsPerSection,
          [&global](std::int64_t i, std::int64_t j) { global.add_pass(i, j); });
      if (n >= kMaxCellsPerSection) counters_.truncated.inc();
    }
  }
  if (step != Step::kHold) global_edge_ = {pose, map_from_odom, epoch, true};
}

}  // namespace fg::ism
