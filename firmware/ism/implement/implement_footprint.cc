#include "ism/implement/implement_footprint.h"

#include <algorithm>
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

PoseSpread pose_spread(const Eigen::Matrix3d& cov, double yaw_rad) {
  const Eigen::Vector2d n(-std::sin(yaw_rad), std::cos(yaw_rad));
  return {n.dot(cov.topLeftCorner<2, 2>() * n), n.dot(cov.block<2, 1>(0, 2)), cov(2, 2)};
}

double ImplementFootprint::edge_sigma_m(const PoseSpread& spread, double resolution_m) const {
  const double a = geometry_.offset_longitudinal_m;
  const double var =
      spread.lateral_var_m2 + 2.0 * a * spread.lateral_yaw_cov_m_rad + a * a * spread.yaw_var_rad2;
  const double sigma = std::min(std::sqrt(std::max(var, 0.0)), geometry_.blur_max_sigma_m);
  return sigma < 0.5 * resolution_m ? 0.0 : sigma;
}

// The whole implement's sweep, widened by the blur band on both sides, is one polygon: a cell
// gets the chance that it lies inside a run of working sections once the runs are shifted by
// the working line's lateral error e ~ N(0, sigma^2). For a run between lateral offsets
// right < left that is Phi((left - y) / sigma) + Phi((y - right) / sigma) - 1; the runs are
// disjoint, so their chances add. Cells more than 3 sigma from every edge take 0 or 1 without
// an erfc.
void ImplementFootprint::sweep_blurred(const Boundaries& edge, const Boundaries& current,
                                       const pose::Pose2& pose, std::uint16_t sections_on,
                                       double sigma_m, double band_m, grid::SemanticGrid& local) {
  struct Run {
    double left, right;
  };
  std::array<Run, core::kMaxSections> runs{};
  int run_count = 0;
  bool open = false;
  for (unsigned s = 0; s < geometry_.section_count; ++s) {
    const bool on = ((static_cast<unsigned>(sections_on) >> s) & 1u) != 0;
    if (on && open) {
      runs[static_cast<std::size_t>(run_count - 1)].right = lateral_m_[s + 1];
    } else if (on) {
      runs[static_cast<std::size_t>(run_count++)] = {lateral_m_[s], lateral_m_[s + 1]};
    }
    open = on;
  }
  // The outer boundary points pushed out along their pose's left normal: the edge's by the
  // band it was drawn with, so consecutive sweeps still share bit-identical corners.
  const unsigned last = geometry_.section_count;
  const auto out = [](const grid::Vec2& p, double yaw, double by) {
    return grid::Vec2{p.x - by * std::sin(yaw), p.y + by * std::cos(yaw)};
  };
  const double edge_yaw = local_edge_.pose.yaw_rad;
  const double edge_band = local_edge_.band_m;
  const grid::Vec2 quad[4] = {
      out(edge[0], edge_yaw, edge_band), out(edge[last], edge_yaw, -edge_band),
      out(current[last], pose.yaw_rad, -band_m), out(current[0], pose.yaw_rad, band_m)};
  grid::IsmPatch& patch = *patch_;
  patch.reset(static_cast<std::uint8_t>(layer_));
  const grid::Lattice& lat = local.lattice();
  const double res = lat.resolution_m;
  const double nx = -std::sin(pose.yaw_rad);
  const double ny = std::cos(pose.yaw_rad);
  const double gain = geometry_.processed_probability - 0.5;
  const double band = 3.0 * sigma_m;
  const double inv = sigma_m > 0.0 ? 1.0 / (sigma_m * std::sqrt(2.0)) : 0.0;
  const auto phi = [inv](double d) { return 0.5 * std::erfc(-d * inv); };
  const std::int64_t i0 = local.window_i0();
  const std::int64_t j0 = local.window_j0();
  const std::int64_t n = grid::rasterize_polygon(
      quad, 4, lat, i0, i0 + local.side(), j0, j0 + local.side(),
      kMaxCellsPerSection * geometry_.section_count, [&](std::int64_t i, std::int64_t j) {
        const double cx = lat.origin_x_m + (static_cast<double>(i) + 0.5) * res;
        const double cy = lat.origin_y_m + (static_cast<double>(j) + 0.5) * res;
        const double y = nx * (cx - pose.x_m) + ny * (cy - pose.y_m);
        double inside = 0.0;
        for (int k = 0; k < run_count; ++k) {
          const double dl = runs[static_cast<std::size_t>(k)].left - y;
          const double dr = y - runs[static_cast<std::size_t>(k)].right;
          if (dl > band && dr > band) {
            inside += 1.0;
          } else if (sigma_m > 0.0 && dl > -band && dr > -band) {
            inside += phi(dl) + phi(dr) - 1.0;
          }
        }
        const grid::ProbU8 q = grid::to_prob_u8(0.5 + std::clamp(inside, 0.0, 1.0) * gain);
        if (q != grid::kProbUnknown) patch.add(i, j, q);
      });
  if (n >= kMaxCellsPerSection * geometry_.section_count) counters_.truncated.inc();
  local.fuse(patch);
}

void ImplementFootprint::sweep_local(const pose::Pose2& odom_pose, std::uint16_t sections_on,
                                     grid::SemanticGrid& local, const PoseSpread& spread) {
  Boundaries current;
  Boundaries edge;
  boundaries_at(odom_pose, current);
  if (local_edge_.valid) boundaries_at(local_edge_.pose, edge);
  const Step step = next_step(local_edge_.valid, edge, local_edge_.pose.yaw_rad, current,
                              odom_pose.yaw_rad, sections_on != 0);
  const double sigma = edge_sigma_m(spread, local.lattice().resolution_m);
  const double band = 3.0 * sigma;
  if (step == Step::kSweep && (sigma > 0.0 || local_edge_.band_m > 0.0)) {
    sweep_blurred(edge, current, odom_pose, sections_on, sigma, band, local);
  } else if (step == Step::kSweep) {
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
  if (step != Step::kHold) local_edge_ = {odom_pose, {}, 0, true, band};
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
