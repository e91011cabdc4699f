#include "ism/implement_footprint.h"

#include <Eigen/Geometry>

namespace fg::ism {
namespace {
// The global map counts passes that fall outside it, so its sweep is not clipped to it (the
// per-section cell cap still bounds the cost).
constexpr std::int64_t kUnclipped = std::int64_t{1} << 40;
}  // namespace

ImplementFootprint::ImplementFootprint(const ImplementGeometry& geometry, int layer)
    : geometry_(geometry), layer_(layer),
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

void ImplementFootprint::sweep(const pose::Pose2& pose, std::uint16_t sections_on,
                               grid::CoverageMap& global, grid::SemanticGrid& local) {
  Boundaries current;
  boundaries_at(pose, current);
  if (have_previous_ && sections_on != 0) {
    counters_.sweeps.inc();
    patch_->reset(static_cast<std::uint8_t>(layer_));
    grid::IsmPatch& patch = *patch_;
    const grid::ProbU8 q = processed_q_;
    const std::int64_t local_i0 = local.window_i0();
    const std::int64_t local_j0 = local.window_j0();
    for (unsigned s = 0; s < geometry_.section_count; ++s) {
      if (((static_cast<unsigned>(sections_on) >> s) & 1u) == 0) continue;
      const grid::Vec2 quad[4] = {previous_[s], previous_[s + 1], current[s + 1], current[s]};
      const std::int64_t g = grid::rasterize_polygon(
          quad, 4, global.lattice(), -kUnclipped, kUnclipped, -kUnclipped, kUnclipped,
          kMaxCellsPerSection,
          [&global](std::int64_t i, std::int64_t j) { global.add_pass(i, j); });
      const std::int64_t l = grid::rasterize_polygon(
          quad, 4, local.lattice(), local_i0, local_i0 + local.side(), local_j0,
          local_j0 + local.side(), kMaxCellsPerSection,
          [&patch, q](std::int64_t i, std::int64_t j) { patch.add(i, j, q); });
      if (g >= kMaxCellsPerSection || l >= kMaxCellsPerSection) counters_.truncated.inc();
    }
    local.fuse(patch);
  }
  previous_ = current;
  have_previous_ = true;
}

}  // namespace fg::ism
