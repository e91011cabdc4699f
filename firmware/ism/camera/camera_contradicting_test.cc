#include "ism/camera/camera_contradicting.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <memory>
#include <vector>

#include "ism/camera/camera_test_support.h"
#include "sensor/camera_frame.h"

namespace fg::ism {
namespace {

using testing::camera_grid_spec;
using testing::camera_pose;
using testing::kCrop;
using testing::kGround;

constexpr double kCropHeight = 0.5;
constexpr double kTrackHalfWidth = 0.25;
constexpr double kTrackOffset = 0.9;  ///< tracks at y = +-0.9 m of the drive line (1.8 m gauge)

ContradictingConfig tramline_config(PlaneMode mode = PlaneMode::kDynamic) {
  ContradictingConfig c;
  c.camera.mount = MountPose{0.5, 0.0, 1.5, 0.0, 0.3, 0.0};  // the paper's 1.5 m camera
  c.plane = mode;
  c.crop_height_m = kCropHeight;
  c.evidence_layer = 2;
  c.conflict_layer = 3;
  c.max_range_m = 10.0;
  return c;
}

/// Crop canopy at 0.5 m everywhere except two bare tracks along x at y = y0 +- 0.9 m.
/// A ray over a track drops into it and sees its floor, or the crop wall beside it.
std::unique_ptr<sensor::LabelImage> tramline_image(const CameraModel& cam, const pose::Pose3& pose,
                                                   double y0) {
  auto track_of = [y0](double y) {
    for (double c : {y0 - kTrackOffset, y0 + kTrackOffset}) {
      if (std::fabs(y - c) < kTrackHalfWidth) return c;
    }
    return 1e9;
  };
  return testing::render(cam, pose,
                         [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
                           if (!(d.z() < -1e-9)) return sensor::kLabelBackground;
                           const Eigen::Vector3d top = o + ((kCropHeight - o.z()) / d.z()) * d;
                           const double track = track_of(top.y());
                           if (track > 1e8) return kCrop;
                           const Eigen::Vector3d floor = o + (-o.z() / d.z()) * d;
                           return std::fabs(floor.y() - track) < kTrackHalfWidth ? kGround : kCrop;
                         });
}

struct Rig {
  explicit Rig(const ContradictingConfig& c) : grid(camera_grid_spec(0.1)), ism(c) {
    ev = std::make_unique<grid::IsmPatch>();
    cf = std::make_unique<grid::IsmPatch>();
    set[2] = ev.get();
    set[3] = cf.get();
  }
  std::uint32_t insert(const sensor::LabelImage& img, const pose::PoseEstimate& p) {
    ev->reset(2, true);
    cf->reset(3, true);
    return ism.insert(img, p, grid, set);
  }
  grid::SemanticGrid grid;
  ContradictingIpmIsm ism;
  std::unique_ptr<grid::IsmPatch> ev, cf;
  PatchSet set{};
};

TEST(CameraContradicting, ReliabilityFollowsEq8) {
  const ContradictingIpmIsm ism(tramline_config());
  // sigma_d = d / h * sigma_h; alpha = L^2 / (L^2 + sigma_d^2), L = 0.5 m.
  EXPECT_NEAR(ism.reliability(0.0, 1.5, 0.5), 1.0, 1e-15);
  EXPECT_NEAR(ism.reliability(10.0, 1.5, 0.5), 0.25 / (0.25 + 100.0 / 9.0), 1e-15);
  EXPECT_NEAR(ism.reliability(1.5, 1.5, 0.5), 0.5, 1e-15);  // sigma_d = L
}

/// Double-precision Dempster's rule on {O, F}.
struct DMass {
  double o = 0, f = 0;
};
DMass dempster(const DMass& a, const DMass& b, double& k) {
  const double at = 1 - a.o - a.f, bt = 1 - b.o - b.f;
  k = a.o * b.f + a.f * b.o;
  const double o = a.o * b.o + a.o * bt + at * b.o, f = a.f * b.f + a.f * bt + at * b.f;
  return {o / (1 - k), f / (1 - k)};
}

TEST(CameraContradicting, CombinationMatchesADoublePrecisionReference) {
  Rig rig(tramline_config());
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  rig.grid.recenter(25.6, 25.6);
  auto img = tramline_image(rig.ism.camera(), p.pose, 25.6);
  rig.insert(*img, p);
  ASSERT_GT(rig.ev->size(), 3000u);
  const auto views = rig.ism.views(p.pose);
  const ContradictingConfig& c = rig.ism.config();
  std::uint32_t checked = 0, conflicting = 0;
  double worst_m = 0.0, worst_k = 0.0;
  std::uint32_t ci = 0;
  for (std::uint32_t n = 0; n < rig.ev->size(); ++n) {
    const grid::IsmPatch::Entry& e = (*rig.ev)[n];
    const double x = (e.i + 0.5) * 0.1, y = (e.j + 0.5) * 0.1;
    const double d = std::hypot(x - views[0].nadir_odom.x(), y - views[0].nadir_odom.y());
    DMass m[2];
    for (int pl = 0; pl < 2; ++pl) {
      double lo, hi;
      if (!row_span(views[static_cast<std::size_t>(pl)], y, lo, hi) || x < lo || x > hi) continue;
      const PackedPixel px = rig.ism.pixel(pl, views[static_cast<std::size_t>(pl)], x, y);
      const std::uint8_t label = img->at(px & 0xFF, static_cast<std::uint16_t>(px >> 8));
      const double alpha =
          rig.ism.reliability(d, views[static_cast<std::size_t>(pl)].camera_height_m,
                              pl == 0 ? c.sigma_ground_m : c.sigma_crop_m);
      if (label == kCrop) m[pl].o = c.crop_mass * alpha;
      if (label == kGround) m[pl].f = c.ground_mass * alpha;
    }
    double k = 0.0;
    const DMass ref = dempster(m[0], m[1], k);
    worst_m =
        std::max({worst_m, std::fabs(e.a / 65535.0 - ref.o), std::fabs(e.b / 65535.0 - ref.f)});
    ++checked;
    // The conflict patch has an entry for each cell where both planes committed.
    const double both = (m[0].o + m[0].f) * (m[1].o + m[1].f);
    if (std::round(both * 65535.0) > 0) {
      ASSERT_LT(ci, rig.cf->size());
      const grid::IsmPatch::Entry& q = (*rig.cf)[ci++];
      ASSERT_EQ(q.i, e.i);
      ASSERT_EQ(q.j, e.j);
      const double p_ref = 0.5 + (c.p_conflict - 0.5) * (2 * k - both);
      worst_k = std::max(worst_k, std::fabs(q.a / 256.0 - p_ref));
      conflicting += k > 0.1;
    }
  }
  EXPECT_EQ(ci, rig.cf->size());
  EXPECT_EQ(checked, rig.ev->size());
  EXPECT_GT(conflicting, 50u);  // the reference saw real conflicts, not only agreement
  EXPECT_LT(worst_m, 4.0 / 65535.0);
  EXPECT_LT(worst_k, 0.5 / 256.0 + 1e-4);
}

TEST(CameraContradicting, TramlinesShowAsConflict) {
  for (PlaneMode mode : {PlaneMode::kDynamic, PlaneMode::kStatic}) {
    Rig rig(tramline_config(mode));
    const double y0 = 25.6;
    rig.grid.recenter(25.6, y0);
    // Drive 10 m along the tramline, one image every 0.5 m.
    for (int f = 0; f < 20; ++f) {
      const pose::PoseEstimate p = camera_pose(10.0 + 0.5 * f, y0, 0.0);
      auto img = tramline_image(rig.ism.camera(), p.pose, y0);
      rig.insert(*img, p);
      rig.grid.fuse(*rig.ev);
      rig.grid.fuse(*rig.cf);
    }
    // Score the driven stretch that every frame saw well: x 22 .. 28 (4 .. 10 m ahead of the
    // first frames' cameras, 2.5 .. 8.5 m of the last).
    int near_n = 0, near_c = 0, far_n = 0, far_c = 0, rows = 0, rows_both = 0;
    for (std::int64_t i = 220; i < 280; ++i) {
      bool track_hit[2] = {false, false};
      for (std::int64_t j = 0; j < 512; ++j) {
        const double y = (j + 0.5) * 0.1 - y0;
        if (std::fabs(y) > 3.0) continue;
        const double to_track = std::min(std::fabs(y - kTrackOffset), std::fabs(y + kTrackOffset));
        const bool conflict = rig.grid.probability(3, i, j) > 0.6;
        if (to_track <= 0.6) {
          ++near_n;
          near_c += conflict;
          if (conflict) track_hit[y > 0] = true;
        } else if (to_track >= 0.8) {
          ++far_n;
          far_c += conflict;
        }
      }
      ++rows;
      rows_both += track_hit[0] && track_hit[1];
    }
    const double near = static_cast<double>(near_c) / near_n,
                 far = static_cast<double>(far_c) / far_n;
    std::printf(
        "[ tramline %s ] conflict cells: %.1f %% within 0.6 m of a track, %.2f %% 0.8 m or more "
        "away; "
        "%d of %d rows show both tracks\n",
        mode == PlaneMode::kStatic ? "static" : "dynamic", 100 * near, 100 * far, rows_both, rows);
    // The conflict is a band of ~0.2-0.3 m at the track edges (of the 1.2 m scored per track).
    EXPECT_GT(near, 0.12);
    EXPECT_LT(far, 0.01);
    EXPECT_GE(rows_both, rows * 95 / 100);  // continuous along both tramlines
  }
}

// ---- the row kernels against the per-cell reference, and bands --------------------------------

using Entries = std::vector<grid::IsmPatch::Entry>;

Entries entries_of(const grid::IsmPatch& p) {
  Entries out;
  for (std::uint32_t k = 0; k < p.size(); ++k) out.push_back(p[k]);
  return out;
}

bool same_entries(const Entries& a, const Entries& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t k = 0; k < a.size(); ++k) {
    if (a[k].i != b[k].i || a[k].j != b[k].j || a[k].a != b[k].a || a[k].b != b[k].b) return false;
  }
  return true;
}

/// The contradicting IPM cell by cell, as it was written before the row kernels: the union of
/// both planes' footprints through for_each_visible_cell_of, each plane's pixel from pixel(),
/// alpha = 1 / (1 + kappa d^2), grid::combine, the entries of both layers.
void reference_contradicting(const ContradictingIpmIsm& ism, const sensor::LabelImage& img,
                             const pose::PoseEstimate& p, const grid::SemanticGrid& grid,
                             Entries& ev, Entries& cf, std::uint64_t& vacuous, bool& capped) {
  const ContradictingConfig& c = ism.config();
  auto log_odds = [&](int l) {
    return grid.spec().layers[static_cast<std::size_t>(l)].kind == grid::LayerKind::kLogOdds;
  };
  auto seen = [&](std::uint8_t label) {
    for (int k = 0; k < c.crop_classes.count; ++k)
      if (c.crop_classes.ids[static_cast<std::size_t>(k)] == label) return 1;
    for (int k = 0; k < c.ground_classes.count; ++k)
      if (c.ground_classes.ids[static_cast<std::size_t>(k)] == label) return 2;
    return 0;
  };
  const std::array<PlaneView, 2> v = ism.views(p.pose);
  std::array<double, 2> kappa{};
  const std::array<double, 2> sigma{c.sigma_ground_m, c.sigma_crop_m};
  for (std::size_t k = 0; k < 2; ++k) {
    const double s = sigma[k] / (v[k].camera_height_m * c.tolerance_m);
    kappa[k] = s * s;
  }
  const double crop_q = c.crop_mass * grid::kMassOne, ground_q = c.ground_mass * grid::kMassOne;
  const double nx = v[0].nadir_odom.x(), ny = v[0].nadir_odom.y();
  const double gain = (c.p_conflict - 0.5) / grid::kMassOne;
  const std::int64_t i0 = grid.window_i0(), j0 = grid.window_j0();
  for_each_visible_cell_of(
      std::array<const PlaneView*, 2>{&v[0], &v[1]}, grid.lattice(), i0, i0 + grid.side(), j0,
      j0 + grid.side(), c.max_cells, capped,
      [&](std::int64_t i, std::int64_t j, double x, double y, unsigned mask) {
        const double d2 = (x - nx) * (x - nx) + (y - ny) * (y - ny);
        std::array<grid::Mass, 2> m{};
        for (std::size_t k = 0; k < 2; ++k) {
          if ((mask & (1u << k)) == 0) continue;
          const PackedPixel px = ism.pixel(static_cast<int>(k), v[k], x, y);
          if (px == kNoPixel) continue;
          const auto pu = static_cast<std::uint16_t>(px & 0xFF),
                     pv = static_cast<std::uint16_t>(px >> 8);
          if (!img.row_received[pv]) continue;
          const int s = seen(img.at(pu, pv));
          if (s == 0) continue;
          const double alpha = 1.0 / (1.0 + kappa[k] * d2);
          const auto q = static_cast<std::uint16_t>((s == 1 ? crop_q : ground_q) * alpha + 0.5);
          (s == 1 ? m[k].o : m[k].f) = q;
        }
        const std::uint32_t c0 = m[0].o + m[0].f, c1 = m[1].o + m[1].f;
        if (c0 == 0 && c1 == 0) {
          ++vacuous;
          return;
        }
        std::uint16_t conflict = 0;
        const grid::Mass fused = grid::combine(m[0], m[1], conflict);
        const auto ii = static_cast<std::int32_t>(i), jj = static_cast<std::int32_t>(j);
        if (log_odds(c.evidence_layer)) {
          ev.push_back({ii, jj, prob_u8_fast(grid::pignistic_occupied(fused)), 0});
        } else {
          ev.push_back({ii, jj, fused.o, fused.f});
        }
        const std::uint32_t both = (c0 * c1 + grid::kMassOne / 2) / grid::kMassOne;
        if (both == 0) return;
        const std::uint32_t kq = std::min<std::uint32_t>(conflict, both);
        if (log_odds(c.conflict_layer)) {
          cf.push_back(
              {ii, jj, prob_u8_fast(0.5 + gain * (2.0 * kq - static_cast<double>(both))), 0});
        } else {
          cf.push_back(
              {ii, jj, static_cast<std::uint16_t>(kq), static_cast<std::uint16_t>(both - kq)});
        }
      });
}

/// Crop rows along the pose's heading (canopy at 0.5 m, 0.45 m wide, every 0.75 m) over bare
/// ground: a ray sees the canopy where it crosses the crop plane over a row, else the ground
/// (or a row's side, crop).
std::unique_ptr<sensor::LabelImage> rows_image(const CameraModel& cam, const pose::Pose3& pose) {
  const double c = std::cos(pose.yaw_rad), s = std::sin(pose.yaw_rad);
  auto in_row = [&](const Eigen::Vector3d& q) {
    const double y = -(q.x() - pose.position.x()) * s + (q.y() - pose.position.y()) * c - 0.375;
    return std::fabs(y - 0.75 * std::round(y / 0.75)) < 0.225;
  };
  return testing::render(cam, pose,
                         [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
                           if (!(d.z() < -1e-9)) return sensor::kLabelBackground;
                           const Eigen::Vector3d top = o + ((kCropHeight - o.z()) / d.z()) * d;
                           if (in_row(top)) return kCrop;
                           return in_row(o + (-o.z() / d.z()) * d) ? kCrop : kGround;
                         });
}

struct ContradictingCase {
  double res;
  std::int32_t side;
  PlaneMode mode;
  double x, y, yaw, roll, pitch;
  std::uint32_t max_cells;
  int evidence_layer, conflict_layer;
  bool drop_rows;
};

/// The max-load grid (2 cm, 1024^2) and the default camera at headings all round, both plane
/// modes, the cap binding, lost rows, the layer kinds swapped (masses BetP into a log-odds layer,
/// the conflict as masses); a 0.1 m grid with the paper's tramlines.
const ContradictingCase kContradictingCases[] = {
    {0.02, 1024, PlaneMode::kDynamic, 40.0, 40.0, 0.3, 0.01, -0.02, 40000, 2, 3, false},
    {0.02, 1024, PlaneMode::kDynamic, 40.2, 39.9, 1.3, -0.02, 0.02, 40000, 2, 3, true},
    {0.02, 1024, PlaneMode::kDynamic, 39.8, 40.1, -2.4, 0.0, 0.0, 9001, 2, 3, false},
    {0.02, 1024, PlaneMode::kStatic, 40.0, 40.0, 2.9, 0.01, 0.0, 40000, 2, 3, false},
    {0.02, 1024, PlaneMode::kDynamic, 40.0, 40.0, -0.9, 0.0, 0.01, 40000, 0, 2, false},
    {0.1, 512, PlaneMode::kDynamic, 25.6, 25.6, 0.0, 0.0, 0.0, 40000, 2, 3, false},
    {0.1, 512, PlaneMode::kStatic, 25.6, 25.6, 0.0, 0.0, 0.0, 40000, 2, 3, false},
};

struct CaseRig {
  explicit CaseRig(const ContradictingCase& cc)
      : grid(camera_grid_spec(cc.res, cc.side)), ism(config_of(cc)) {
    ev = std::make_unique<grid::IsmPatch>();
    cf = std::make_unique<grid::IsmPatch>();
    set[static_cast<std::size_t>(cc.evidence_layer)] = ev.get();
    set[static_cast<std::size_t>(cc.conflict_layer)] = cf.get();
    evidence_layer = static_cast<std::uint8_t>(cc.evidence_layer);
    conflict_layer = static_cast<std::uint8_t>(cc.conflict_layer);
    grid.recenter(cc.x, cc.y);
  }
  static ContradictingConfig config_of(const ContradictingCase& cc) {
    ContradictingConfig c = cc.res > 0.05 ? tramline_config(cc.mode) : ContradictingConfig{};
    c.plane = cc.mode;
    c.crop_height_m = kCropHeight;
    c.evidence_layer = cc.evidence_layer;
    c.conflict_layer = cc.conflict_layer;
    c.max_cells = cc.max_cells;
    c.lut_resolution_m = cc.res / 2;
    return c;
  }
  std::uint32_t insert(const sensor::LabelImage& img, const pose::PoseEstimate& p, Band band = {}) {
    ev->reset(evidence_layer, true);
    cf->reset(conflict_layer, true);
    return ism.insert(img, p, grid, set, band);
  }
  grid::SemanticGrid grid;
  ContradictingIpmIsm ism;
  std::unique_ptr<grid::IsmPatch> ev, cf;
  PatchSet set{};
  std::uint8_t evidence_layer = 0, conflict_layer = 0;
};

std::unique_ptr<sensor::LabelImage> case_image(const ContradictingIpmIsm& ism,
                                               const ContradictingCase& cc,
                                               const pose::PoseEstimate& p) {
  auto img =
      cc.res > 0.05 ? tramline_image(ism.camera(), p.pose, cc.y) : rows_image(ism.camera(), p.pose);
  if (cc.drop_rows) {
    for (int v = 60; v < 66; ++v) img->row_received[static_cast<std::size_t>(v)] = false;
  }
  return img;
}

TEST(CameraContradicting, RowKernelsWriteWhatThePerCellReferenceWrites) {
  std::uint64_t conflicting = 0;
  for (const ContradictingCase& cc : kContradictingCases) {
    auto rig = std::make_unique<CaseRig>(cc);
    const pose::PoseEstimate p = camera_pose(cc.x, cc.y, cc.yaw, cc.roll, cc.pitch);
    auto img = case_image(rig->ism, cc, p);
    const std::uint32_t written = rig->insert(*img, p);
    Entries ev, cf;
    std::uint64_t vacuous = 0;
    bool capped = false;
    reference_contradicting(rig->ism, *img, p, rig->grid, ev, cf, vacuous, capped);
    EXPECT_TRUE(same_entries(entries_of(*rig->ev), ev)) << "res " << cc.res << " yaw " << cc.yaw;
    EXPECT_TRUE(same_entries(entries_of(*rig->cf), cf)) << "res " << cc.res << " yaw " << cc.yaw;
    EXPECT_EQ(written, ev.size() + cf.size());
    EXPECT_GT(ev.size(), cc.res < 0.05 ? 5000u : 3000u);
    EXPECT_EQ(rig->ism.counters().cells_mapped.value(), ev.size());
    EXPECT_EQ(rig->ism.counters().cells_vacuous.value(), vacuous);
    EXPECT_EQ(rig->ism.counters().cells_capped.value(), capped ? 1u : 0u);
    EXPECT_TRUE(cc.max_cells == 40000 || capped);
    for (const grid::IsmPatch::Entry& e : cf) {
      const bool log_odds = cc.conflict_layer == 3;
      conflicting += log_odds ? e.a > 160 : e.a > 6553;  // K > 0.1 (log-odds: p > 0.625)
    }
  }
  EXPECT_GT(conflicting, 1000u);  // the planes did contradict: grid::combine's clash path ran
}

TEST(CameraContradicting, BandsWriteTheWholeInsertsCellsAndFuseToTheSameGrid) {
  for (const ContradictingCase& cc : {kContradictingCases[0], kContradictingCases[2],
                                      kContradictingCases[4], kContradictingCases[5]}) {
    for (int bands : {2, 5, 16}) {
      auto whole = std::make_unique<CaseRig>(cc), split = std::make_unique<CaseRig>(cc);
      const pose::PoseEstimate p = camera_pose(cc.x, cc.y, cc.yaw, cc.roll, cc.pitch);
      auto img = case_image(whole->ism, cc, p);
      const std::uint32_t n_whole = whole->insert(*img, p);
      const Entries ev = entries_of(*whole->ev), cf = entries_of(*whole->cf);
      whole->grid.fuse(*whole->ev);
      whole->grid.fuse(*whole->cf);
      Entries ev_split, cf_split;
      std::uint32_t n_split = 0;
      for (int k = 0; k < bands; ++k) {
        n_split += split->insert(*img, p, Band{k, bands});
        const Entries e = entries_of(*split->ev), f = entries_of(*split->cf);
        ev_split.insert(ev_split.end(), e.begin(), e.end());
        cf_split.insert(cf_split.end(), f.begin(), f.end());
        split->grid.fuse(*split->ev);
        split->grid.fuse(*split->cf);
      }
      EXPECT_EQ(n_split, n_whole);
      EXPECT_TRUE(same_entries(ev_split, ev)) << bands;
      EXPECT_TRUE(same_entries(cf_split, cf)) << bands;
      std::size_t differ = 0;
      const std::int64_t i0 = whole->grid.window_i0(), j0 = whole->grid.window_j0();
      for (std::int64_t j = j0; j < j0 + cc.side; ++j) {
        for (std::int64_t i = i0; i < i0 + cc.side; ++i) {
          for (int l : {0, 3})
            differ += whole->grid.log_odds(l, i, j) != split->grid.log_odds(l, i, j);
          const grid::EvidenceCell& a = whole->grid.evidence(2, i, j);
          const grid::EvidenceCell& b = split->grid.evidence(2, i, j);
          differ += a.m.o != b.m.o || a.m.f != b.m.f || a.k != b.k;
        }
      }
      EXPECT_EQ(differ, 0u) << bands;
      const ContradictingIpmIsm::Counters &cw = whole->ism.counters(), &cs = split->ism.counters();
      EXPECT_EQ(cs.images.value(), cw.images.value());
      EXPECT_EQ(cs.cells_mapped.value(), cw.cells_mapped.value());
      EXPECT_EQ(cs.cells_vacuous.value(), cw.cells_vacuous.value());
      EXPECT_EQ(cs.cells_capped.value(), cw.cells_capped.value());
    }
  }
}

TEST(CameraContradicting, ValidateNamesTheField) {
  std::string error;
  EXPECT_TRUE(ContradictingIpmIsm::validate(tramline_config(), error)) << error;
  ContradictingConfig c = tramline_config();
  c.crop_height_m = 1.6;  // above the camera
  EXPECT_FALSE(ContradictingIpmIsm::validate(c, error));
  EXPECT_NE(error.find("contradicting.crop_height_m"), std::string::npos);
  c = tramline_config();
  c.conflict_layer = c.evidence_layer;
  EXPECT_FALSE(ContradictingIpmIsm::validate(c, error));
  EXPECT_NE(error.find("contradicting.conflict_layer"), std::string::npos);
  c = tramline_config();
  c.ground_classes.ids[0] = kCrop;
  EXPECT_FALSE(ContradictingIpmIsm::validate(c, error));
  EXPECT_NE(error.find("crop_classes and ground_classes"), std::string::npos);
}

}  // namespace
}  // namespace fg::ism
