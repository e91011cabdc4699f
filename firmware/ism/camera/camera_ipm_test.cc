#include "ism/camera/camera_ipm.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <memory>
#include <tuple>
#include <utility>
#include <vector>

#include "ism/camera/camera_test_support.h"
#include "sensor/camera_frame.h"

namespace fg::ism {
namespace {

using testing::camera_grid_spec;
using testing::camera_pose;
using testing::kCrop;
using testing::kGround;
using testing::kPerson;
constexpr std::uint8_t kPost = 5;
using Cells = std::map<std::pair<std::int64_t, std::int64_t>, int>;

IpmConfig ipm_config(PlaneMode mode = PlaneMode::kDynamic) {
  IpmConfig c;
  c.plane = mode;
  c.max_range_m = 14.0;
  c.classes.count = 3;
  c.classes.entries[0] = {kGround, 0, 0.7, false};
  c.classes.entries[1] = {kPerson, 1, 0.8, true};
  c.classes.entries[2] = {kCrop, 1, 0.75, false};  // a flat marker in the person layer
  return c;
}

struct Rig {
  explicit Rig(const IpmConfig& c, double res = 0.1) : grid(camera_grid_spec(res)), ism(c) {
    for (int l = 0; l < 2; ++l) {
      patch[static_cast<std::size_t>(l)] = std::make_unique<grid::IsmPatch>();
      set[static_cast<std::size_t>(l)] = patch[static_cast<std::size_t>(l)].get();
    }
  }
  std::uint32_t insert(const sensor::LabelImage& img, const pose::PoseEstimate& p) {
    for (int l = 0; l < 2; ++l)
      set[static_cast<std::size_t>(l)]->reset(static_cast<std::uint8_t>(l), true);
    return ism.insert(img, p, grid, set);
  }
  Cells cells(int layer) const {
    Cells out;
    const grid::IsmPatch& p = *set[static_cast<std::size_t>(layer)];
    for (const grid::IsmPatch::Entry& e : testing::patch_cells(p)) out[{e.i, e.j}] = e.a;
    return out;
  }
  grid::SemanticGrid grid;
  IpmIsm ism;
  std::array<std::unique_ptr<grid::IsmPatch>, 2> patch;
  PatchSet set{};
};

/// Cells of `c` whose centre (base_link of a yaw-0 pose at (x0, y0)) is in the box.
template <typename F>
void for_cells_in(const Cells& c, double res, double x0, double y0, double xa, double xb, double ya,
                  double yb, F&& f) {
  for (const auto& [ij, q] : c) {
    const double x = (ij.first + 0.5) * res - x0, y = (ij.second + 0.5) * res - y0;
    if (x >= xa && x <= xb && y >= ya && y <= yb) f(q);
  }
}
int count_in(const Cells& c, double res, double x0, double y0, double xa, double xb, double ya,
             double yb) {
  int n = 0;
  for_cells_in(c, res, x0, y0, xa, xb, ya, yb, [&](int) { ++n; });
  return n;
}

/// A 0.6 m wide, 1.8 m tall person standing 8 m ahead of base_link (and `left` m to the left)
/// on grass.
std::unique_ptr<sensor::LabelImage> person_image(const CameraModel& cam, const pose::Pose3& pose,
                                                 double left = 0.0) {
  const Eigen::Vector3d lo = pose.position + Eigen::Vector3d(8.0, left - 0.3, 0.0);
  const Eigen::Vector3d hi = pose.position + Eigen::Vector3d(8.4, left + 0.3, 1.8);
  return testing::render(cam, pose,
                         [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
                           double t0 = 0.0, t1 = 1e9;  // slab test
                           for (int a = 0; a < 3; ++a) {
                             if (std::fabs(d[a]) < 1e-12) {
                               if (o[a] < lo[a] || o[a] > hi[a]) t0 = 2e9;
                               continue;
                             }
                             double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
                             if (ta > tb) std::swap(ta, tb);
                             t0 = std::max(t0, ta);
                             t1 = std::min(t1, tb);
                           }
                           Eigen::Vector3d g;
                           const bool ground = testing::ground_hit(o, d, g);
                           if (t0 <= t1 && (!ground || t0 < (g - o).norm())) return kPerson;
                           return ground ? kGround : sensor::kLabelBackground;
                         });
}

// ---- the row kernels against the per-cell reference, and bands --------------------------------

using Entries = std::vector<grid::IsmPatch::Entry>;

Entries entries_of(const grid::IsmPatch& p) { return testing::patch_cells(p); }

/// The same cells with the same values, in any order (each list holds a cell once).
bool same_entries(Entries a, Entries b) {
  if (a.size() != b.size()) return false;
  auto by_cell = [](const auto& x, const auto& y) {
    return std::tie(x.j, x.i) < std::tie(y.j, y.i);
  };
  std::sort(a.begin(), a.end(), by_cell);
  std::sort(b.begin(), b.end(), by_cell);
  for (std::size_t k = 0; k < a.size(); ++k) {
    if (a[k].i != b[k].i || a[k].j != b[k].j || a[k].a != b[k].a || a[k].b != b[k].b) return false;
  }
  return true;
}

struct RefCounts {
  std::uint64_t mapped = 0, cut = 0, missing = 0, no_lut = 0, capped = 0;
};

/// The IPM cell by cell, as it was written before the row kernels: every visible cell of
/// for_each_visible_cell, its pixel from IpmIsm::pixel, the Fig. 6 foot per column (spread over
/// the neighbours), one entry per mapped layer (layers in the order the classes name them).
std::vector<Entries> reference_ipm(const IpmIsm& ism, const sensor::LabelImage& img,
                                   const pose::PoseEstimate& p, const grid::SemanticGrid& grid,
                                   RefCounts& n) {
  const IpmConfig& c = ism.config();
  std::vector<int> layers;
  for (int k = 0; k < c.classes.count; ++k) {
    const int l = c.classes.entries[static_cast<std::size_t>(k)].layer;
    if (l >= 0 && std::find(layers.begin(), layers.end(), l) == layers.end()) layers.push_back(l);
  }
  auto value = [&](int layer, std::uint8_t label) {
    double q = c.p_free;
    for (int k = 0; k < c.classes.count; ++k) {
      const CameraClass& e = c.classes.entries[static_cast<std::size_t>(k)];
      if (e.layer == layer && e.class_id == label) q = e.p_class;
    }
    return q;
  };
  auto elevated = [&](std::uint8_t label) {
    for (int k = 0; k < c.classes.count; ++k) {
      const CameraClass& e = c.classes.entries[static_cast<std::size_t>(k)];
      if (e.class_id == label && e.elevated) return true;
    }
    return false;
  };
  std::vector<int> column(img.width, -1), foot(img.width, -1);
  if (c.cut_off) {
    for (int v = img.height - 1; v >= 0; --v) {
      if (!img.row_received[static_cast<std::size_t>(v)]) continue;
      for (int u = 0; u < img.width; ++u) {
        if (column[static_cast<std::size_t>(u)] < 0 &&
            elevated(img.at(static_cast<std::uint16_t>(u), static_cast<std::uint16_t>(v))))
          column[static_cast<std::size_t>(u)] = v;
      }
    }
    for (int u = 0; u < img.width; ++u) {
      for (int w = std::max(0, u - c.cut_off_spread_px);
           w <= std::min(img.width - 1, u + c.cut_off_spread_px); ++w)
        foot[static_cast<std::size_t>(u)] =
            std::max(foot[static_cast<std::size_t>(u)], column[static_cast<std::size_t>(w)]);
    }
  }
  std::vector<Entries> out(layers.size());
  const PlaneView v = ism.view(p.pose);
  bool capped = false;
  const std::int64_t i0 = grid.window_i0(), j0 = grid.window_j0();
  for_each_visible_cell(
      v, grid.lattice(), i0, i0 + grid.side(), j0, j0 + grid.side(), c.max_cells, capped,
      [&](std::int64_t i, std::int64_t j, double x, double y) {
        const PackedPixel px = ism.pixel(v, x, y);
        if (ism.lut() != nullptr && px == kNoPixel) {
          ++n.no_lut;
          return;
        }
        const auto pu = static_cast<std::uint16_t>(px & 0xFF),
                   pv = static_cast<std::uint16_t>(px >> 8);
        const std::uint8_t label = img.at(pu, pv);
        if (!img.row_received[pv] || label == sensor::kLabelMissing) {
          ++n.missing;
          return;
        }
        if (pv < foot[pu]) {
          ++n.cut;
          return;
        }
        ++n.mapped;
        for (std::size_t l = 0; l < layers.size(); ++l) {
          const double q = value(layers[l], label);
          grid::IsmPatch::Entry e{static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), 0, 0};
          if (grid.spec().layers[static_cast<std::size_t>(layers[l])].kind ==
              grid::LayerKind::kLogOdds) {
            e.a = grid::to_prob_u8(q);
          } else {
            const grid::Mass m = mass_of_probability(q);
            e.a = m.o;
            e.b = m.f;
          }
          out[l].push_back(e);
        }
      });
  n.capped += capped;
  return out;
}

TEST(CameraIpm, Fig5ValuesAndOnePatchPerLayer) {
  Rig rig(ipm_config());
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  rig.grid.recenter(25.6, 25.6);
  // Left half of the image grass, right half background.
  auto img = testing::render(
      rig.ism.camera(), p.pose,
      [](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
        Eigen::Vector3d g;
        return testing::ground_hit(o, d, g) && g.y() > 25.6 ? kGround : sensor::kLabelBackground;
      });
  const std::uint32_t n = rig.insert(*img, p);
  const Cells grass = rig.cells(0), person = rig.cells(1);
  EXPECT_EQ(n, grass.size() + person.size());
  EXPECT_EQ(grass.size(), person.size());  // every visible cell once in each layer
  const int q_free = grid::to_prob_u8(0.4), q_grass = grid::to_prob_u8(0.7);
  EXPECT_EQ(count_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, 0.3, 3.0), [&] {
    int k = 0;
    for_cells_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, 0.3, 3.0, [&](int q) { k += q == q_grass; });
    return k;
  }());
  for_cells_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, -3.0, -0.3, [&](int q) { EXPECT_EQ(q, q_free); });
  for (const auto& [ij, q] : person) EXPECT_EQ(q, q_free);
  // Not visible: behind the vehicle, beyond the range.
  EXPECT_EQ(count_in(grass, 0.1, 25.6, 25.6, -10.0, 0.0, -10.0, 10.0), 0);
  EXPECT_EQ(count_in(grass, 0.1, 25.6, 25.6, 16.0, 30.0, -10.0, 10.0), 0);
  EXPECT_GT(count_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, 0.3, 3.0), 500);
  // Fused with distinct_cells: one update per cell.
  const grid::FuseResult r = rig.grid.fuse(*rig.set[0]);
  EXPECT_EQ(r.applied, grass.size());
  EXPECT_EQ(r.duplicates, 0u);
}

TEST(CameraIpm, CutOffBehindAnElevatedObject) {
  for (bool cut : {true, false}) {
    IpmConfig c = ipm_config();
    c.cut_off = cut;
    Rig rig(c);
    const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
    rig.grid.recenter(25.6, 25.6);
    auto img = person_image(rig.ism.camera(), p.pose);
    rig.insert(*img, p);
    const Cells grass = rig.cells(0), person = rig.cells(1);
    const int q_free = grid::to_prob_u8(0.4), q_person = grid::to_prob_u8(0.8);
    // In front of the person: visible, not person.
    int front = 0;
    for_cells_in(person, 0.1, 25.6, 25.6, 4.0, 7.6, -0.2, 0.2, [&](int q) {
      EXPECT_EQ(q, q_free);
      ++front;
    });
    EXPECT_GT(front, 50);
    // At its foot: person.
    int foot = 0;
    for_cells_in(person, 0.1, 25.6, 25.6, 7.8, 8.6, -0.25, 0.25,
                 [&](int q) { foot += q == q_person; });
    EXPECT_GT(foot, 3);
    // Beside it, behind: grass as usual.
    int beside = 0;
    for_cells_in(grass, 0.1, 25.6, 25.6, 9.5, 13.0, 2.0, 3.0,
                 [&](int q) { beside += q == grid::to_prob_u8(0.7); });
    EXPECT_GT(beside, 100);
    const int behind_person = count_in(person, 0.1, 25.6, 25.6, 9.0, 13.5, -0.15, 0.15);
    const int behind_grass = count_in(grass, 0.1, 25.6, 25.6, 9.0, 13.5, -0.15, 0.15);
    if (cut) {
      // Behind it: unknown in every layer (not written), not stretched.
      EXPECT_EQ(behind_person, 0);
      EXPECT_EQ(behind_grass, 0);
      EXPECT_GT(rig.ism.counters().cells_cut_off.value(), 100u);
    } else {
      // Without the cut-off the person is stretched over the whole range behind it.
      EXPECT_GT(behind_person, 100);
      for_cells_in(person, 0.1, 25.6, 25.6, 9.0, 13.5, -0.15, 0.15,
                   [&](int q) { EXPECT_EQ(q, q_person); });
    }
  }
}

TEST(CameraIpm, LeaningSilhouetteEdgesAreCutOffToo) {
  // Off the optical axis the person's vertical edges lean in the image (the verticals of a
  // down-pitched camera converge below it): edge columns hold only upper-body pixels, whose
  // ground projection lies metres behind the person. Taking the foot from the neighbouring
  // columns cuts them off.
  const int q_person = grid::to_prob_u8(0.8);
  int stray[2] = {0, 0};
  for (int spread : {0, 2}) {
    IpmConfig c = ipm_config();
    c.cut_off_spread_px = spread;
    Rig rig(c);
    const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
    rig.grid.recenter(25.6, 25.6);
    auto img = person_image(rig.ism.camera(), p.pose, -3.0);  // 3 m to the right
    rig.insert(*img, p);
    for_cells_in(rig.cells(1), 0.1, 25.6, 25.6, 9.0, 14.0, -6.0, 0.0,
                 [&](int q) { stray[spread / 2] += q == q_person; });
    int foot = 0;
    for_cells_in(rig.cells(1), 0.1, 25.6, 25.6, 7.8, 8.6, -3.3, -2.7,
                 [&](int q) { foot += q == q_person; });
    EXPECT_GT(foot, 3) << spread;
  }
  EXPECT_GT(stray[0], 0);  // per column: person cells behind the person
  EXPECT_EQ(stray[1], 0);  // with the spread: none
}

TEST(CameraIpm, MissingRowsAreNotWritten) {
  Rig rig(ipm_config());
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  rig.grid.recenter(25.6, 25.6);
  auto img =
      testing::render(rig.ism.camera(), p.pose,
                      [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return kGround; });
  rig.insert(*img, p);
  const std::size_t full = rig.cells(0).size();
  for (int v = 60; v < 80; ++v) {
    img->row_received[static_cast<std::size_t>(v)] = false;
    for (int u = 0; u < 160; ++u)
      img->labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth +
                  static_cast<std::size_t>(u)] = sensor::kLabelMissing;
  }
  rig.insert(*img, p);
  EXPECT_LT(rig.cells(0).size(), full);
  EXPECT_EQ(rig.cells(0).size() + rig.ism.counters().cells_missing.value(), full);
  // Wrong size: refused.
  img->width = 80;
  EXPECT_EQ(rig.insert(*img, p), 0u);
  EXPECT_EQ(rig.ism.counters().image_rejected.value(), 1u);
}

TEST(CameraIpm, RunsOfAdjacentCellsAreRowsScatteredCellsEntries) {
  // Whole ground: the footprint's runs go into the log-odds patch as rows (a few entries at
  // most, for runs shorter than a vector). Every other pixel column missing: the cells that
  // stay are scattered, and go in as entries; nothing is refused either way.
  Rig rig(ipm_config(), 0.05);
  const pose::PoseEstimate p = camera_pose(12.8, 12.8, 0.0);
  rig.grid.recenter(12.8, 12.8);
  auto img =
      testing::render(rig.ism.camera(), p.pose,
                      [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return kGround; });
  rig.insert(*img, p);
  const grid::IsmPatch& whole = *rig.set[0];
  EXPECT_GT(whole.row_count(), 50u);
  EXPECT_LT(whole.size() * 20, whole.cell_count());
  EXPECT_EQ(whole.overflows(), 0u);
  const std::size_t all = rig.cells(0).size();
  for (int v = 0; v < 120; ++v) {
    for (int u = 1; u < 160; u += 2)
      img->labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth +
                  static_cast<std::size_t>(u)] = sensor::kLabelMissing;
  }
  rig.insert(*img, p);
  const grid::IsmPatch& scattered = *rig.set[0];
  EXPECT_GT(scattered.size() * 2, scattered.cell_count());  // mostly entries
  EXPECT_EQ(scattered.overflows(), 0u);
  EXPECT_LT(rig.cells(0).size(), all);
  EXPECT_GT(rig.cells(0).size() * 3, all);
}

TEST(CameraIpm, StaticLutAndDynamicHomographyWriteTheSamePatch) {
  IpmConfig s = ipm_config(PlaneMode::kStatic), d = ipm_config(PlaneMode::kDynamic);
  s.lut_resolution_m = 0.05;
  Rig a(s, 0.05), b(d, 0.05);
  const pose::PoseEstimate p = camera_pose(12.8, 12.8, 0.0);
  a.grid.recenter(12.8, 12.8);
  b.grid.recenter(12.8, 12.8);
  auto img = person_image(a.ism.camera(), p.pose);
  a.insert(*img, p);
  b.insert(*img, p);
  ASSERT_GT(a.set[0]->cell_count(), 10000u);
  EXPECT_EQ(a.cells(0), b.cells(0));
  EXPECT_EQ(a.cells(1), b.cells(1));
}

TEST(CameraIpm, DynamicPlaneFollowsThePitchStaticDoesNot) {
  // A flat 0.5 m marker 10 m ahead, seen with the vehicle pitched 3 deg nose-down.
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0, 0.0, 0.05);
  double centroid[2] = {0, 0};
  for (PlaneMode mode : {PlaneMode::kDynamic, PlaneMode::kStatic}) {
    Rig rig(ipm_config(mode));
    rig.grid.recenter(25.6, 25.6);
    auto img = testing::render(
        rig.ism.camera(), p.pose,
        [](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
          Eigen::Vector3d g;
          if (!testing::ground_hit(o, d, g)) return sensor::kLabelBackground;
          return g.x() > 35.6 && g.x() < 36.1 && std::fabs(g.y() - 25.6) < 0.25 ? kCrop : kGround;
        });
    rig.insert(*img, p);
    double sx = 0;
    int n = 0;
    for (const auto& [ij, q] : rig.cells(1)) {
      if (q != grid::to_prob_u8(0.75)) continue;
      sx += (ij.first + 0.5) * 0.1 - 25.6;
      ++n;
    }
    ASSERT_GT(n, 0);
    centroid[mode == PlaneMode::kStatic] = sx / n;
  }
  EXPECT_NEAR(centroid[0], 10.25, 0.1);
  EXPECT_GT(std::fabs(centroid[1] - 10.25), 1.0);
}

/// A crop-row field as the max-load bench renders it (rows along the pose's heading every
/// 0.75 m, 0.3 m wide), a person 9 m ahead and a post 6 m ahead, 2.1 m to the right.
std::unique_ptr<sensor::LabelImage> field_image(const CameraModel& cam, const pose::Pose3& pose) {
  const double c = std::cos(pose.yaw_rad), s = std::sin(pose.yaw_rad);
  return testing::render(
      cam, pose, [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
        // Ray in the pose's frame (yaw only; the attitude is in the ray already).
        const Eigen::Vector3d ob((o.x() - pose.position.x()) * c + (o.y() - pose.position.y()) * s,
                                 -(o.x() - pose.position.x()) * s + (o.y() - pose.position.y()) * c,
                                 o.z());
        const Eigen::Vector3d db(d.x() * c + d.y() * s, -d.x() * s + d.y() * c, d.z());
        double t_best = 1e9;
        std::uint8_t label = sensor::kLabelBackground;
        if (db.z() < -1e-9) {
          t_best = -ob.z() / db.z();
          const Eigen::Vector3d g = ob + t_best * db;
          const double r = g.y() - 0.375;
          label = std::fabs(r - 0.75 * std::round(r / 0.75)) < 0.15 ? kCrop : kGround;
        }
        const struct {
          double x, y, w, h;
          std::uint8_t label;
        } objects[] = {{9.0, 0.0, 0.5, 1.8, kPerson}, {6.0, -2.1, 0.2, 1.2, kPost}};
        for (const auto& b : objects) {
          if (!(db.x() > 1e-9)) continue;
          const double t = (b.x - ob.x()) / db.x();
          const Eigen::Vector3d q = ob + t * db;
          if (t > 0.0 && t < t_best && std::fabs(q.y() - b.y) <= 0.5 * b.w && q.z() >= 0.0 &&
              q.z() <= b.h) {
            t_best = t;
            label = b.label;
          }
        }
        return label;
      });
}

/// Ground and person layers log-odds, crop into the evidence layer 2, two elevated classes.
IpmConfig field_config(PlaneMode mode, std::uint32_t max_cells, double res) {
  IpmConfig c;
  c.plane = mode;
  c.lut_resolution_m = res / 2;
  c.max_cells = max_cells;
  c.classes.count = 4;
  c.classes.entries[0] = {kGround, 0, 0.7, false};
  c.classes.entries[1] = {kCrop, 2, 0.75, false};
  c.classes.entries[2] = {kPerson, 1, 0.8, true};
  c.classes.entries[3] = {kPost, 1, 0.85, true};
  return c;
}

struct FieldCase {
  double res;
  std::int32_t side;
  PlaneMode mode;
  double x, y, yaw, roll, pitch;
  std::uint32_t max_cells;
  bool drop_rows;
};

/// Real workloads: the max-load grid (2 cm, 1024^2) at headings all round, both plane modes,
/// the cap binding (mid-row), lost rows; and a 0.1 m grid.
const FieldCase kFieldCases[] = {
    {0.02, 1024, PlaneMode::kDynamic, 40.0, 40.0, 0.3, 0.01, -0.02, 40000, false},
    {0.02, 1024, PlaneMode::kDynamic, 40.3, 39.9, 1.2, -0.02, 0.03, 40000, false},
    {0.02, 1024, PlaneMode::kDynamic, 39.7, 40.2, 2.8, 0.0, 0.0, 40000, true},
    {0.02, 1024, PlaneMode::kDynamic, 40.1, 40.1, -2.0, 0.02, 0.01, 7001, false},
    {0.02, 1024, PlaneMode::kStatic, 40.0, 40.0, -0.7, 0.01, -0.02, 40000, false},
    {0.02, 1024, PlaneMode::kStatic, 40.2, 39.8, 1.9, 0.0, 0.0, 12345, true},
    {0.1, 512, PlaneMode::kDynamic, 25.6, 25.6, 0.25 * core::kPi, 0.01, -0.02, 40000, false},
    {0.1, 512, PlaneMode::kStatic, 25.6, 25.6, 3.0, 0.0, 0.0, 40000, false},
};

std::unique_ptr<sensor::LabelImage> field_case_image(const IpmIsm& ism, const FieldCase& fc,
                                                     const pose::PoseEstimate& p) {
  auto img = field_image(ism.camera(), p.pose);
  if (fc.drop_rows) {
    for (int v = 50; v < 58; ++v) img->row_received[static_cast<std::size_t>(v)] = false;
    for (int u = 0; u < 160; ++u)
      img->labels[70 * sensor::kMaxLabelWidth + u] = sensor::kLabelMissing;
  }
  return img;
}

/// Layers 0, 1 (log-odds) and 2 (evidence) of camera_grid_spec(res, side).
struct FieldRig {
  FieldRig(const IpmConfig& c, double res, std::int32_t side)
      : grid(camera_grid_spec(res, side)), ism(c) {
    for (std::size_t l = 0; l < 3; ++l) {
      patch[l] = std::make_unique<grid::IsmPatch>();
      set[l] = patch[l].get();
    }
  }
  std::uint32_t insert(const sensor::LabelImage& img, const pose::PoseEstimate& p, Band band = {}) {
    for (std::size_t l = 0; l < 3; ++l) set[l]->reset(static_cast<std::uint8_t>(l), true);
    return ism.insert(img, p, grid, set, band);
  }
  grid::SemanticGrid grid;
  IpmIsm ism;
  std::array<std::unique_ptr<grid::IsmPatch>, 3> patch;
  PatchSet set{};
};

TEST(CameraIpm, RowKernelsWriteWhatThePerCellReferenceWrites) {
  std::uint64_t cut = 0;
  for (const FieldCase& fc : kFieldCases) {
    auto rig =
        std::make_unique<FieldRig>(field_config(fc.mode, fc.max_cells, fc.res), fc.res, fc.side);
    const pose::PoseEstimate p = camera_pose(fc.x, fc.y, fc.yaw, fc.roll, fc.pitch);
    rig->grid.recenter(fc.x, fc.y);
    auto img = field_case_image(rig->ism, fc, p);
    const std::uint32_t written = rig->insert(*img, p);
    RefCounts n;
    const std::vector<Entries> ref = reference_ipm(rig->ism, *img, p, rig->grid, n);
    ASSERT_EQ(ref.size(), 3u);
    const std::size_t layer_of_slot[3] = {0, 2, 1};  // the order the classes name the layers
    std::size_t total = 0;
    for (std::size_t k = 0; k < 3; ++k) {
      EXPECT_TRUE(same_entries(entries_of(*rig->set[layer_of_slot[k]]), ref[k]))
          << "res " << fc.res << " yaw " << fc.yaw << " layer " << layer_of_slot[k];
      total += ref[k].size();
    }
    EXPECT_EQ(written, total);
    EXPECT_GT(ref[0].size(), fc.res < 0.05 ? 5000u : 1000u);
    const IpmIsm::Counters& c = rig->ism.counters();
    EXPECT_EQ(c.cells_mapped.value(), n.mapped);
    EXPECT_EQ(c.cells_cut_off.value(), n.cut);
    EXPECT_EQ(c.cells_missing.value(), n.missing);
    EXPECT_EQ(c.cells_no_lut.value(), n.no_lut);
    EXPECT_EQ(c.cells_capped.value(), n.capped);
    EXPECT_TRUE(fc.max_cells == 40000 || n.capped == 1u);
    EXPECT_TRUE(!fc.drop_rows || n.missing > 0u);
    cut += n.cut;
  }
  EXPECT_GT(cut, 1000u);  // behind the person and the post
}

/// Cells of the field rigs' two log-odds layers and evidence layer where two grids differ, and
/// the log-odds cells the first one informs, over its window.
struct GridDifference {
  std::size_t differ = 0, written = 0;
};
GridDifference difference(const grid::SemanticGrid& x, const grid::SemanticGrid& y) {
  GridDifference d;
  const std::int64_t i0 = x.window_i0(), j0 = x.window_j0();
  for (std::int64_t j = j0; j < j0 + x.side(); ++j) {
    for (std::int64_t i = i0; i < i0 + x.side(); ++i) {
      for (int l = 0; l < 2; ++l) {
        d.differ += x.log_odds(l, i, j) != y.log_odds(l, i, j);
        d.written += x.log_odds(l, i, j) != 0;
      }
      const grid::EvidenceCell& a = x.evidence(2, i, j);
      const grid::EvidenceCell& b = y.evidence(2, i, j);
      d.differ += a.m.o != b.m.o || a.m.f != b.m.f || a.k != b.k;
    }
  }
  return d;
}

TEST(CameraIpm, BandsWriteTheWholeInsertsCellsAndFuseToTheSameGrid) {
  for (const FieldCase& fc : {kFieldCases[0], kFieldCases[3], kFieldCases[5], kFieldCases[6]}) {
    for (int bands : {2, 3, 7, 16}) {
      const IpmConfig config = field_config(fc.mode, fc.max_cells, fc.res);
      auto whole = std::make_unique<FieldRig>(config, fc.res, fc.side);
      auto split = std::make_unique<FieldRig>(config, fc.res, fc.side);
      const pose::PoseEstimate p = camera_pose(fc.x, fc.y, fc.yaw, fc.roll, fc.pitch);
      whole->grid.recenter(fc.x, fc.y);
      split->grid.recenter(fc.x, fc.y);
      auto img = field_case_image(whole->ism, fc, p);
      const std::uint32_t n_whole = whole->insert(*img, p);
      std::array<Entries, 3> want, got;
      for (std::size_t l = 0; l < 3; ++l) {
        want[l] = entries_of(*whole->set[l]);
        whole->grid.fuse(*whole->set[l]);
      }
      std::uint32_t n_split = 0;
      for (int k = 0; k < bands; ++k) {
        n_split += split->insert(*img, p, Band{k, bands});
        for (std::size_t l = 0; l < 3; ++l) {
          const Entries e = entries_of(*split->set[l]);
          got[l].insert(got[l].end(), e.begin(), e.end());
          split->grid.fuse(*split->set[l]);
        }
      }
      EXPECT_EQ(n_split, n_whole);
      for (std::size_t l = 0; l < 3; ++l) EXPECT_TRUE(same_entries(got[l], want[l])) << bands;
      // The grids, cell by cell.
      const GridDifference d = difference(whole->grid, split->grid);
      EXPECT_EQ(d.differ, 0u) << bands;
      EXPECT_GT(d.written, 2000u);
      const IpmIsm::Counters &cw = whole->ism.counters(), &cs = split->ism.counters();
      EXPECT_EQ(cs.images.value(), cw.images.value());
      EXPECT_EQ(cs.cells_mapped.value(), cw.cells_mapped.value());
      EXPECT_EQ(cs.cells_cut_off.value(), cw.cells_cut_off.value());
      EXPECT_EQ(cs.cells_missing.value(), cw.cells_missing.value());
      EXPECT_EQ(cs.cells_no_lut.value(), cw.cells_no_lut.value());
      EXPECT_EQ(cs.cells_capped.value(), cw.cells_capped.value());
    }
  }
}

TEST(CameraIpm, BandsPlanOverTheWindowOfBandZeroSoTheWindowMayScrollBetweenThem) {
  // The daemon maps an image's bands over several cycles; the window scrolls in between.
  const FieldCase& fc = kFieldCases[0];
  const IpmConfig config = field_config(fc.mode, fc.max_cells, fc.res);
  auto whole = std::make_unique<FieldRig>(config, fc.res, fc.side);
  auto split = std::make_unique<FieldRig>(config, fc.res, fc.side);
  const pose::PoseEstimate p = camera_pose(fc.x, fc.y, fc.yaw, fc.roll, fc.pitch);
  whole->grid.recenter(fc.x, fc.y);
  split->grid.recenter(fc.x, fc.y);
  auto img = field_case_image(whole->ism, fc, p);
  const double dx = 0.3 * fc.side * fc.res, dy = -0.2 * fc.side * fc.res;
  whole->insert(*img, p);
  for (std::size_t l = 0; l < 3; ++l) whole->grid.fuse(*whole->set[l]);
  whole->grid.recenter(fc.x + dx, fc.y + dy);
  constexpr int kBands = 5;
  for (int k = 0; k < kBands; ++k) {
    split->insert(*img, p, Band{k, kBands});
    for (std::size_t l = 0; l < 3; ++l) split->grid.fuse(*split->set[l]);
    if (k == 1) split->grid.recenter(fc.x + dx, fc.y + dy);  // between bands 1 and 2
  }
  ASSERT_EQ(whole->grid.window_i0(), split->grid.window_i0());
  ASSERT_NE(whole->grid.window_i0(), 0);
  const GridDifference d = difference(whole->grid, split->grid);
  EXPECT_EQ(d.differ, 0u);
  EXPECT_GT(d.written, 1000u);
}

TEST(CameraIpm, AnInvalidBandWritesNothing) {
  Rig rig(ipm_config());
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  rig.grid.recenter(25.6, 25.6);
  auto img = person_image(rig.ism.camera(), p.pose);
  for (int l = 0; l < 2; ++l)
    rig.set[static_cast<std::size_t>(l)]->reset(static_cast<std::uint8_t>(l), true);
  EXPECT_EQ(rig.ism.insert(*img, p, rig.grid, rig.set, Band{2, 2}), 0u);
  EXPECT_EQ(rig.ism.insert(*img, p, rig.grid, rig.set, Band{0, 0}), 0u);
  EXPECT_EQ(rig.ism.counters().images.value(), 0u);
}

TEST(CameraIpm, ValidateNamesTheField) {
  std::string error;
  EXPECT_TRUE(IpmIsm::validate(ipm_config(), error)) << error;
  IpmConfig c = ipm_config();
  c.p_free = 0.6;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.p_free"), std::string::npos);
  c = ipm_config();
  c.classes.entries[1].p_class = 0.4;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.classes[1].p_class"), std::string::npos);
  c = ipm_config(PlaneMode::kStatic);
  c.lut_resolution_m = 0.01;
  c.max_range_m = 40.0;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.lut_resolution_m"), std::string::npos);
  c = ipm_config();
  c.max_cells = 0;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.max_cells"), std::string::npos);
}

}  // namespace
}  // namespace fg::ism
