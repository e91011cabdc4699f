// Camera ISMs beside naive baselines (docs/performance.md, "Camera ISMs"). One iteration maps
// one 160 x 120 label image (IPM, contradicting IPM) or one list of 32 detections (bbox) with
// the default camera (2 m, 25 deg down, 60 deg HFOV, 15 m range) onto a 0.1 m grid, driving
// north-east at 10 cm per image; insert only (fusion is grid_bench's fuse_camera20k).
// Self-registering (no hook in grid_bench.cc's main): the baselines report their agreement
// with fieldgrid as counters, computed once before timing:
//   same   = fraction of fieldgrid's cells the baseline writes with the same value(s)
//   holes  = fraction of fieldgrid's cells the baseline does not write
//   extra  = baseline cells fieldgrid does not write, relative to fieldgrid's count
// Baselines (the textbook approach, buffers preallocated, containers allocate):
//   ipm_static  : pixel -> cell forward mapping in float, std::map dedupe (first pixel wins)
//   ipm_dynamic : every cell of the range disc's box, chain K [R|t] T recomputed per cell
//                 with dynamic-size Eigen
//   bbox        : dynamic Eigen chain, every cell of the 3-sigma box with std::exp, std::map
#include <benchmark/benchmark.h>

#include <Eigen/Dense>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <utility>

#include "core/math.h"
#include "grid/semantic_grid.h"
#include "ism/camera/camera_bbox.h"
#include "ism/camera/camera_contradicting.h"
#include "ism/camera/camera_ipm.h"
#include "ism/camera/camera_test_support.h"
#include "ism/geometry.h"
#include "ism/patch_set.h"
#include "sensor/camera_frame.h"

namespace fg::bench {
namespace {

using grid::IsmPatch;
using ism::PlaneMode;

constexpr std::uint8_t kGrass = 1, kCrop = 2, kPerson = 3;
constexpr double kRes = 0.1;
constexpr std::int32_t kSide = 512;
constexpr int kFrames = 64;  ///< poses of the drive, cycled

grid::GridSpec camera_spec() {
  grid::GridSpec s;
  s.resolution_m = kRes;
  s.side_cells = kSide;
  s.layer_count = 4;
  s.layers[0].name = "grass";
  s.layers[1].name = "person";
  s.layers[2].name = "crop";
  s.layers[2].kind = grid::LayerKind::kEvidence;
  s.layers[3].name = "conflict";
  return s;
}

pose::PoseEstimate frame_pose(int f) {
  pose::PoseEstimate p;
  const double s = 0.1 * (f % kFrames);
  p.pose.position = Eigen::Vector3d(25.6 + 0.7071 * s, 25.6 + 0.7071 * s, 0.0);
  p.pose.yaw_rad = 0.25 * core::kPi;
  p.pose.roll_rad = 0.01;
  p.pose.pitch_rad = -0.02;
  p.covariance.diagonal() << 0.0025, 0.0025, 0.0, 0.0, 0.0, 7.6e-5;
  p.valid = true;
  return p;
}

ism::IpmConfig ipm_config(PlaneMode mode) {
  ism::IpmConfig c;
  c.plane = mode;
  c.classes.count = 2;  // crop strips: neither class, p_free in both layers
  c.classes.entries[0] = {kGrass, 0, 0.7, false};
  c.classes.entries[1] = {kPerson, 1, 0.8, true};
  return c;
}

/// A full label image of the default camera, pixel (u, v) labelled label_of(u, ray, origin)
/// (ray and camera position in base_link).
template <typename LabelOf>
std::unique_ptr<sensor::LabelImage> render(LabelOf&& label_of) {
  auto out = std::make_unique<sensor::LabelImage>();
  const ism::CameraModel cam{ism::CameraGeometry{}};
  out->width = sensor::kMaxLabelWidth;
  out->height = sensor::kMaxLabelHeight;
  for (int v = 0; v < out->height; ++v) {
    out->row_received[static_cast<std::size_t>(v)] = true;
    for (int u = 0; u < out->width; ++u) {
      out->labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth +
                  static_cast<std::size_t>(u)] =
          label_of(u, cam.ray_base(Eigen::Vector2d(u, v)), cam.position_base());
    }
  }
  return out;
}

/// Grass with crop strips and a person 7 m ahead, seen from the drive's first pose.
const sensor::LabelImage& label_image() {
  static const std::unique_ptr<sensor::LabelImage> img =
      render([](int u, const Eigen::Vector3d& d, const Eigen::Vector3d& o) {
        std::uint8_t label = sensor::kLabelBackground;
        if (d.z() < 0.0) {
          const Eigen::Vector3d g = o - o.z() / d.z() * d;
          label = std::fmod(std::fabs(g.y()), 2.0) < 0.4 ? kCrop : kGrass;
          if (std::fabs(g.y()) < 0.3 && g.x() > 7.0 && u > 74 && u < 86) label = kPerson;
        }
        return label;
      });
  return *img;
}

/// fieldgrid's image pipeline: patches allocated once, reset + insert per image.
struct IpmRig {
  explicit IpmRig(PlaneMode mode) : grid(camera_spec()), ism(ipm_config(mode)) {
    for (std::size_t l = 0; l < 2; ++l) {
      patches[l] = std::make_unique<IsmPatch>();
      set[l] = patches[l].get();
    }
    grid.recenter(29.0, 29.0);
  }
  std::uint32_t map(const sensor::LabelImage& img, const pose::PoseEstimate& p) {
    set[0]->reset(0, true);
    set[1]->reset(1, true);
    return ism.insert(img, p, grid, set);
  }
  grid::SemanticGrid grid;
  ism::IpmIsm ism;
  std::array<std::unique_ptr<IsmPatch>, 2> patches;
  ism::PatchSet set{};
};

using CellValues = std::map<std::pair<std::int32_t, std::int32_t>, std::array<std::uint16_t, 2>>;

/// The two patches' cells, entries and the IPM's rows alike (ism::testing::patch_cells).
CellValues cells_of(const IsmPatch& a, const IsmPatch& b) {
  CellValues out;
  for (const IsmPatch::Entry& e : ism::testing::patch_cells(a)) out[{e.i, e.j}][0] = e.a;
  for (const IsmPatch::Entry& e : ism::testing::patch_cells(b)) out[{e.i, e.j}][1] = e.a;
  return out;
}

void agreement(benchmark::State& st, const CellValues& fg, const CellValues& base) {
  double same = 0, holes = 0, extra = 0;
  for (const auto& [c, v] : fg) {
    const auto b = base.find(c);
    if (b == base.end()) {
      ++holes;
    } else {
      same += b->second == v;
    }
  }
  for (const auto& [c, v] : base) extra += fg.count(c) == 0;
  const double n = static_cast<double>(fg.size());
  st.counters["same"] = same / n;
  st.counters["holes"] = holes / n;
  st.counters["extra"] = extra / n;
}

/// The two layers' value of a label, as the IPM config says (the baselines' lookup).
std::array<std::uint16_t, 2> ipm_values(std::uint8_t label) {
  const std::uint16_t q_free = grid::to_prob_u8(0.4), q_grass = grid::to_prob_u8(0.7),
                      q_person = grid::to_prob_u8(0.8);
  return {label == kGrass ? q_grass : q_free, label == kPerson ? q_person : q_free};
}

// ---- baselines -------------------------------------------------------------------------------

/// Forward mapping: every pixel centre to the ground in float, its cell into a std::map (the
/// first pixel of a cell wins), then the patches. The cut-off is the same column rule.
class ForwardIpm {
 public:
  ForwardIpm() : cam_(ism::CameraGeometry{}) {}
  void map(const sensor::LabelImage& img, const pose::PoseEstimate& p, IsmPatch& a, IsmPatch& b) {
    cells_.clear();
    Eigen::MatrixXf hinv = cam_.homography(0.0, 0.0, 0.0).cast<float>().inverse();  // static plane
    const float c = std::cos(static_cast<float>(p.pose.yaw_rad)),
                s = std::sin(static_cast<float>(p.pose.yaw_rad));
    const Eigen::Vector3d centre = cam_.position_base();
    std::array<int, sensor::kMaxLabelWidth> foot{};
    foot.fill(-1);
    for (int v = img.height - 1; v >= 0; --v) {
      for (int u = 0; u < img.width; ++u) {
        const std::uint8_t l = img.at(static_cast<std::uint16_t>(u), static_cast<std::uint16_t>(v));
        if (foot[static_cast<std::size_t>(u)] < 0 && l == kPerson)
          foot[static_cast<std::size_t>(u)] = v;
      }
    }
    for (int v = 0; v < img.height; ++v) {
      for (int u = 0; u < img.width; ++u) {
        if (v < foot[static_cast<std::size_t>(u)]) continue;
        Eigen::VectorXf px(3);
        px << static_cast<float>(u), static_cast<float>(v), 1.0f;
        const Eigen::VectorXf q = hinv * px;
        if (!(q(2) != 0.0f)) continue;
        const float xb = q(0) / q(2), yb = q(1) / q(2);
        const Eigen::Vector3d h = cam_.homography(0.0, 0.0, 0.0) * Eigen::Vector3d(xb, yb, 1.0);
        if (h.z() < 0.5) continue;  // min_depth
        if (std::hypot(xb - static_cast<float>(centre.x()), yb - static_cast<float>(centre.y())) >
            15.0f)
          continue;
        const float x = c * xb - s * yb + static_cast<float>(p.pose.position.x());
        const float y = s * xb + c * yb + static_cast<float>(p.pose.position.y());
        const auto i = static_cast<std::int32_t>(std::floor(x / static_cast<float>(kRes)));
        const auto j = static_cast<std::int32_t>(std::floor(y / static_cast<float>(kRes)));
        cells_.emplace(std::make_pair(i, j), ipm_values(img.at(static_cast<std::uint16_t>(u),
                                                               static_cast<std::uint16_t>(v))));
      }
    }
    a.reset(0);
    b.reset(1);
    for (const auto& [ij, val] : cells_) {
      a.add(ij.first, ij.second, static_cast<grid::ProbU8>(val[0]));
      b.add(ij.first, ij.second, static_cast<grid::ProbU8>(val[1]));
    }
  }

 private:
  ism::CameraModel cam_;
  CellValues cells_;
};

/// Cell -> pixel with the chain recomputed per cell in dynamic-size Eigen: every cell of the
/// range disc's bounding box, K [R|t] T (4x4 odom -> base from the pose's attitude) times the
/// cell centre, visibility tested per cell.
class PerCellEigenIpm {
 public:
  PerCellEigenIpm() : cam_(ism::CameraGeometry{}) {}
  void map(const sensor::LabelImage& img, const pose::PoseEstimate& p, IsmPatch& a, IsmPatch& b) {
    a.reset(0);
    b.reset(1);
    std::array<int, sensor::kMaxLabelWidth> foot{};
    foot.fill(-1);
    for (int v = img.height - 1; v >= 0; --v) {
      for (int u = 0; u < img.width; ++u) {
        const std::uint8_t l = img.at(static_cast<std::uint16_t>(u), static_cast<std::uint16_t>(v));
        if (foot[static_cast<std::size_t>(u)] < 0 && l == kPerson)
          foot[static_cast<std::size_t>(u)] = v;
      }
    }
    const Eigen::Matrix3d r_ob =
        ism::rotation_rpy(p.pose.roll_rad, p.pose.pitch_rad, p.pose.yaw_rad);
    const Eigen::Matrix3d r_level = ism::level_rotation(p.pose.roll_rad, p.pose.pitch_rad);
    const Eigen::Vector3d nadir3 =
        ism::rotation_rpy(0, 0, p.pose.yaw_rad) * (r_level * cam_.position_base()) +
        p.pose.position;
    const ism::PinholeIntrinsics& k = cam_.geometry().intrinsics;
    const double r = 15.0;
    const auto i_lo = static_cast<std::int64_t>(std::floor((nadir3.x() - r) / kRes));
    const auto i_hi = static_cast<std::int64_t>(std::floor((nadir3.x() + r) / kRes));
    const auto j_lo = static_cast<std::int64_t>(std::floor((nadir3.y() - r) / kRes));
    const auto j_hi = static_cast<std::int64_t>(std::floor((nadir3.y() + r) / kRes));
    for (std::int64_t j = j_lo; j <= j_hi; ++j) {
      for (std::int64_t i = i_lo; i <= i_hi; ++i) {
        const double x = (static_cast<double>(i) + 0.5) * kRes,
                     y = (static_cast<double>(j) + 0.5) * kRes;
        if (std::hypot(x - nadir3.x(), y - nadir3.y()) > r) continue;
        // The level ground plane of the pose (z = 0 in the yaw-only frame of base_link).
        Eigen::MatrixXd kmat(3, 3), rt(3, 4), t_base_odom = Eigen::MatrixXd::Identity(4, 4);
        kmat << k.fx_px, 0, k.cx_px, 0, k.fy_px, k.cy_px, 0, 0, 1;
        rt.leftCols(3) = cam_.r_base_optical().transpose();
        rt.col(3) = -cam_.r_base_optical().transpose() * cam_.position_base();
        t_base_odom.topLeftCorner(3, 3) = r_ob.transpose();
        t_base_odom.topRightCorner(3, 1) = -r_ob.transpose() * p.pose.position;
        Eigen::VectorXd xo(4);
        xo << x, y, p.pose.position.z(), 1.0;
        const Eigen::VectorXd uvw = kmat * rt * t_base_odom * xo;
        if (uvw(2) < 0.5) continue;
        const double u = uvw(0) / uvw(2), v = uvw(1) / uvw(2);
        if (u < -0.5 || u >= k.width - 0.5 || v < -0.5 || v >= k.height - 0.5) continue;
        const int pu = static_cast<int>(std::floor(u + 0.5)),
                  pv = static_cast<int>(std::floor(v + 0.5));
        if (pv < foot[static_cast<std::size_t>(pu)]) continue;
        const auto val =
            ipm_values(img.at(static_cast<std::uint16_t>(pu), static_cast<std::uint16_t>(pv)));
        a.add(i, j, static_cast<grid::ProbU8>(val[0]));
        b.add(i, j, static_cast<grid::ProbU8>(val[1]));
      }
    }
  }

 private:
  ism::CameraModel cam_;
};

// ---- bbox ------------------------------------------------------------------------------------

ism::BboxConfig bbox_config() {
  ism::BboxConfig c;
  c.classes.count = 1;
  c.classes.entries[0] = {kPerson, 1, 0.85, true};
  c.max_cells_per_blob = 4096;  // no shrink: the baseline has none
  return c;
}

const sensor::DetectionList& detection_list() {
  static const std::unique_ptr<sensor::DetectionList> list = [] {
    auto out = std::make_unique<sensor::DetectionList>();
    const ism::CameraModel cam{ism::CameraGeometry{}};
    out->count = sensor::kMaxDetections;
    for (int n = 0; n < sensor::kMaxDetections; ++n) {
      const double x = 5.0 + 0.3 * n, y = -3.0 + 0.19 * n;
      Eigen::Vector2d foot, head;
      cam.project(Eigen::Vector3d(x, y, 0.0), foot);
      cam.project(Eigen::Vector3d(x, y, 1.8), head);
      sensor::Detection& d = out->detections[static_cast<std::size_t>(n)];
      d.class_id = kPerson;
      d.confidence = 0.6 + 0.01 * n;
      d.u_min = foot.x() - 40.0 / x;
      d.u_max = foot.x() + 40.0 / x;
      d.v_min = head.y();
      d.v_max = foot.y();
      d.has_distance = n % 2 == 1;
      d.distance_m = std::hypot(x - 1.0, y);
    }
    return out;
  }();
  return *list;
}

/// Dynamic-Eigen covariance, every cell of the k-sigma box with std::exp, std::map per list.
class NaiveBbox {
 public:
  explicit NaiveBbox(const ism::BboxConfig& c) : ism_(c) {}
  void map(const sensor::DetectionList& list, const pose::PoseEstimate& p, IsmPatch& patch) {
    best_.clear();
    const double k = ism_.config().truncation_sigma, k2 = k * k, floor_w = std::exp(-0.5 * k2);
    for (int n = 0; n < list.count; ++n) {
      const sensor::Detection& d = list.detections[static_cast<std::size_t>(n)];
      ism::Blob b;
      if (d.confidence < ism_.config().min_confidence || !ism_.estimate(d, p, b)) continue;
      Eigen::MatrixXd cov = b.cov;
      const Eigen::MatrixXd info = cov.inverse();
      const double hx = k * std::sqrt(cov(0, 0)), hy = k * std::sqrt(cov(1, 1));
      const double amp = (0.85 - 0.5) * d.confidence;
      const auto ic = static_cast<std::int64_t>(std::floor(b.centre.x() / kRes));
      const auto jc = static_cast<std::int64_t>(std::floor(b.centre.y() / kRes));
      for (auto j = static_cast<std::int64_t>(std::floor((b.centre.y() - hy) / kRes));
           j <= static_cast<std::int64_t>(std::floor((b.centre.y() + hy) / kRes)); ++j) {
        for (auto i = static_cast<std::int64_t>(std::floor((b.centre.x() - hx) / kRes));
             i <= static_cast<std::int64_t>(std::floor((b.centre.x() + hx) / kRes)); ++i) {
          Eigen::VectorXd dx(2);
          dx(0) = (static_cast<double>(i) + 0.5) * kRes - b.centre.x();
          dx(1) = (static_cast<double>(j) + 0.5) * kRes - b.centre.y();
          const Eigen::VectorXd idx = info * dx;
          const double d2 = dx(0) * idx(0) + dx(1) * idx(1);
          double w = (std::exp(-0.5 * d2) - floor_w) / (1.0 - floor_w);
          if (i == ic && j == jc)
            w = 1.0;
          else if (!(d2 < k2) || !(w > 0.0))
            continue;
          const auto q = grid::to_prob_u8(0.5 + amp * w);
          auto [it, fresh] = best_.emplace(
              std::make_pair(static_cast<std::int32_t>(i), static_cast<std::int32_t>(j)), q);
          if (!fresh && q > it->second) it->second = q;
        }
      }
    }
    patch.reset(1);
    for (const auto& [ij, q] : best_) patch.add(ij.first, ij.second, q);
  }

 private:
  ism::BboxIsm ism_;
  std::map<std::pair<std::int32_t, std::int32_t>, grid::ProbU8> best_;
};

/// Per cell the most informative (here: largest) of fieldgrid's entries, as fuse picks it.
std::map<std::pair<std::int32_t, std::int32_t>, int> fused_view(const IsmPatch& p) {
  std::map<std::pair<std::int32_t, std::int32_t>, int> out;
  for (std::uint32_t k = 0; k < p.size(); ++k) {
    int& v = out[{p[k].i, p[k].j}];
    v = std::max<int>(v, p[k].a);
  }
  return out;
}

// ---- benchmarks ------------------------------------------------------------------------------

void rates(benchmark::State& st, double cells_per_iteration, double pixels_per_iteration) {
  using C = benchmark::Counter;
  st.counters["cells/s"] = C(cells_per_iteration, C::kIsIterationInvariantRate);
  if (pixels_per_iteration > 0)
    st.counters["pixels/s"] = C(pixels_per_iteration, C::kIsIterationInvariantRate);
}

constexpr double kPixels = static_cast<double>(sensor::kMaxLabelWidth) * sensor::kMaxLabelHeight;

void ipm_fieldgrid(benchmark::State& st, PlaneMode mode) {
  IpmRig rig(mode);
  const sensor::LabelImage& img = label_image();
  const double cells = rig.map(img, frame_pose(0)) / 2.0;
  int f = 0;
  for (auto _ : st) {
    benchmark::DoNotOptimize(rig.map(img, frame_pose(f++)));
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations());
  rates(st, cells, kPixels);
}

template <typename Baseline>
void ipm_baseline(benchmark::State& st, PlaneMode mode) {
  IpmRig rig(mode);
  Baseline base;
  IsmPatch& a = *rig.patches[0];
  IsmPatch& b = *rig.patches[1];
  const sensor::LabelImage& img = label_image();
  rig.map(img, frame_pose(0));
  const CellValues fg = cells_of(a, b);
  auto pa = std::make_unique<IsmPatch>(), pb = std::make_unique<IsmPatch>();
  base.map(img, frame_pose(0), *pa, *pb);
  agreement(st, fg, cells_of(*pa, *pb));
  int f = 0;
  for (auto _ : st) {
    base.map(img, frame_pose(f++), *pa, *pb);
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations());
  rates(st, static_cast<double>(fg.size()), kPixels);
}

void bbox_fieldgrid(benchmark::State& st) {
  grid::SemanticGrid grid(camera_spec());
  grid.recenter(29.0, 29.0);
  ism::BboxIsm ism(bbox_config());
  auto patch = std::make_unique<IsmPatch>();
  ism::PatchSet set{};
  set[1] = patch.get();
  const sensor::DetectionList& list = detection_list();
  int f = 0;
  for (auto _ : st) {
    patch->reset(1);
    benchmark::DoNotOptimize(ism.insert(list, frame_pose(f++), grid, set));
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations() * list.count);
  st.counters["detections/s"] =
      benchmark::Counter(list.count, benchmark::Counter::kIsIterationInvariantRate);
}

void bbox_baseline(benchmark::State& st) {
  grid::SemanticGrid grid(camera_spec());
  grid.recenter(29.0, 29.0);
  ism::BboxIsm ism(bbox_config());
  NaiveBbox base(bbox_config());
  auto a = std::make_unique<IsmPatch>(), b = std::make_unique<IsmPatch>();
  ism::PatchSet set{};
  set[1] = a.get();
  const sensor::DetectionList& list = detection_list();
  a->reset(1);
  ism.insert(list, frame_pose(0), grid, set);
  base.map(list, frame_pose(0), *b);
  const auto fg = fused_view(*a), bl = fused_view(*b);
  double same = 0, off = 0;
  for (const auto& [c, v] : fg) {
    const auto it = bl.find(c);
    if (it == bl.end()) continue;
    same += it->second == v;
    off += std::abs(it->second - v) > 1;
  }
  st.counters["same"] = same / static_cast<double>(fg.size());
  st.counters["beyond_1q"] = off / static_cast<double>(fg.size());
  st.counters["cells_ratio"] = static_cast<double>(bl.size()) / static_cast<double>(fg.size());
  int f = 0;
  for (auto _ : st) {
    base.map(list, frame_pose(f++), *b);
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations() * list.count);
  st.counters["detections/s"] =
      benchmark::Counter(list.count, benchmark::Counter::kIsIterationInvariantRate);
}

void contradicting_fieldgrid(benchmark::State& st, PlaneMode mode) {
  grid::SemanticGrid grid(camera_spec());
  grid.recenter(29.0, 29.0);
  ism::ContradictingConfig c;
  c.plane = mode;
  c.evidence_layer = 2;
  c.conflict_layer = 3;
  ism::ContradictingIpmIsm ism(c);
  auto ev = std::make_unique<IsmPatch>(), cf = std::make_unique<IsmPatch>();
  ism::PatchSet set{};
  set[2] = ev.get();
  set[3] = cf.get();
  const sensor::LabelImage& img = label_image();
  ev->reset(2, true);
  cf->reset(3, true);
  ism.insert(img, frame_pose(0), grid, set);
  const double cells = ev->size();
  int f = 0;
  for (auto _ : st) {
    ev->reset(2, true);
    cf->reset(3, true);
    benchmark::DoNotOptimize(ism.insert(img, frame_pose(f++), grid, set));
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations());
  rates(st, cells, kPixels);
}

// ---- the maximum configured load (firmware/bench/max_load.toml) -------------------------------
// 2 cm cells, 1024^2 window, the vehicle at its centre; IPM into four log-odds layers (ground,
// crop, and two elevated classes), the contradicting IPM into an evidence and a log-odds layer;
// the default camera, dynamic plane; a crop-row field as max_load.cc renders it (rows along the
// drive every 0.75 m, a person 9 m ahead, a post to the right). Per image ~40 000 cells (the
// max_cells cap binds: the footprint inside the window is larger).

constexpr std::uint8_t kMlGround = 1, kMlCrop = 2, kMlPerson = 4, kMlPost = 5;

grid::GridSpec max_load_spec() {
  grid::GridSpec s;
  s.resolution_m = 0.02;
  s.side_cells = 1024;
  s.layer_count = 8;
  const char* names[] = {"processed", "ground", "crop",     "human",
                         "obstacle",  "canopy", "conflict", "range"};
  for (std::size_t l = 0; l < 8; ++l) s.layers[l].name = names[l];
  s.layers[5].kind = grid::LayerKind::kEvidence;
  return s;
}

ism::IpmConfig max_load_ipm() {
  ism::IpmConfig c;
  c.classes.count = 4;
  c.classes.entries[0] = {kMlGround, 1, 0.7, false};
  c.classes.entries[1] = {kMlCrop, 2, 0.7, false};
  c.classes.entries[2] = {kMlPerson, 3, 0.8, true};
  c.classes.entries[3] = {kMlPost, 4, 0.8, true};
  return c;
}

ism::ContradictingConfig max_load_contradicting() {
  ism::ContradictingConfig c;
  c.crop_classes = {1, {kMlCrop}};
  c.ground_classes = {1, {kMlGround}};
  c.evidence_layer = 5;
  c.conflict_layer = 6;
  return c;
}

/// Frame f of the max-load drive: heading 0.3 rad, 10 cm per image, a little roll and pitch.
pose::PoseEstimate max_load_pose(int f) {
  pose::PoseEstimate p = frame_pose(0);
  const double s = 0.1 * (f % kFrames);
  p.pose.position = Eigen::Vector3d(40.0 + 0.955 * s, 40.0 + 0.296 * s, 0.0);
  p.pose.yaw_rad = 0.3;
  return p;
}

const sensor::LabelImage& max_load_image() {
  static const std::unique_ptr<sensor::LabelImage> img =
      render([](int, const Eigen::Vector3d& d, const Eigen::Vector3d& o) {
        std::uint8_t label = sensor::kLabelBackground;
        double t_best = 1e9;
        if (d.z() < 0.0) {
          t_best = -o.z() / d.z();
          const Eigen::Vector3d g = o + t_best * d;
          const double r = g.y() - 0.375;
          const bool row = std::fabs(r - 0.75 * std::round(r / 0.75)) < 0.15;
          label = std::hypot(g.x(), g.y()) > 20.0 || row ? kMlCrop : kMlGround;
        }
        const struct {
          double x, y, w, h;
          std::uint8_t label;
        } objects[] = {{9.0, 0.0, 0.5, 1.8, kMlPerson}, {6.0, -2.1, 0.2, 1.2, kMlPost}};
        for (const auto& b : objects) {
          if (!(d.x() > 1e-9)) continue;
          const double t = (b.x - o.x()) / d.x();
          const Eigen::Vector3d q = o + t * d;
          if (t > 0.0 && t < t_best && std::fabs(q.y() - b.y) <= 0.5 * b.w && q.z() >= 0.0 &&
              q.z() <= b.h) {
            t_best = t;
            label = b.label;
          }
        }
        return label;
      });
  return *img;
}

/// Both ISMs of the max-load camera with their patches (allocated once).
struct MaxLoadRig {
  MaxLoadRig()
      : grid(max_load_spec()), ipm(max_load_ipm()), contradicting(max_load_contradicting()) {
    for (std::size_t l = 1; l <= 6; ++l) {
      patches[l] = std::make_unique<IsmPatch>();
      (l <= 4 ? ipm_set : contradicting_set)[l] = patches[l].get();
    }
    grid.recenter(40.0, 40.0);
  }
  void reset() {
    for (std::size_t l = 1; l <= 6; ++l) patches[l]->reset(static_cast<std::uint8_t>(l), true);
  }
  grid::SemanticGrid grid;
  ism::IpmIsm ipm;
  ism::ContradictingIpmIsm contradicting;
  std::array<std::unique_ptr<IsmPatch>, 8> patches;
  ism::PatchSet ipm_set{}, contradicting_set{};
};

/// which: 0 IPM, 1 contradicting, 2 both (one image of the max-load cycle), the image in
/// `bands` bands one after the other (each band's set-up repeated: per band = whole / bands +
/// set-up, the set-up = (T(n) - T(1)) / (n - 1)).
void max_load_insert(benchmark::State& st, int which, int bands = 1) {
  auto rig = std::make_unique<MaxLoadRig>();
  const sensor::LabelImage& img = max_load_image();
  rig->reset();
  rig->ipm.insert(img, max_load_pose(0), rig->grid, rig->ipm_set);
  rig->contradicting.insert(img, max_load_pose(0), rig->grid, rig->contradicting_set);
  const auto cells = static_cast<double>(which == 1 ? rig->patches[5]->cell_count()
                                                    : rig->patches[1]->cell_count());
  int f = 0;
  for (auto _ : st) {
    rig->reset();
    const pose::PoseEstimate p = max_load_pose(f++);
    for (int k = 0; k < bands; ++k) {
      const ism::Band band{k, bands};
      if (which != 1)
        benchmark::DoNotOptimize(rig->ipm.insert(img, p, rig->grid, rig->ipm_set, band));
      if (which != 0) {
        benchmark::DoNotOptimize(
            rig->contradicting.insert(img, p, rig->grid, rig->contradicting_set, band));
      }
    }
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations());
  st.counters["cells"] = cells;
  st.counters["ns/cell"] = benchmark::Counter(  // time / (iterations x cells), in ns
      cells * 1e-9, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

const bool registered = [] {
  auto reg = [](const char* name, auto fn) {
    benchmark::RegisterBenchmark(name, fn)->Unit(benchmark::kMicrosecond);
  };
  reg("camera_ipm_static_lut/512/fieldgrid",
      [](benchmark::State& st) { ipm_fieldgrid(st, PlaneMode::kStatic); });
  reg("camera_ipm_static_lut/512/baseline",
      [](benchmark::State& st) { ipm_baseline<ForwardIpm>(st, PlaneMode::kStatic); });
  reg("camera_ipm_dynamic/512/fieldgrid",
      [](benchmark::State& st) { ipm_fieldgrid(st, PlaneMode::kDynamic); });
  reg("camera_ipm_dynamic/512/baseline",
      [](benchmark::State& st) { ipm_baseline<PerCellEigenIpm>(st, PlaneMode::kDynamic); });
  reg("camera_bbox32/512/fieldgrid", bbox_fieldgrid);
  reg("camera_bbox32/512/baseline", bbox_baseline);
  reg("camera_contradicting_dynamic/512/fieldgrid",
      [](benchmark::State& st) { contradicting_fieldgrid(st, PlaneMode::kDynamic); });
  reg("camera_contradicting_static/512/fieldgrid",
      [](benchmark::State& st) { contradicting_fieldgrid(st, PlaneMode::kStatic); });
  reg("camera_max_load/ipm", [](benchmark::State& st) { max_load_insert(st, 0); });
  reg("camera_max_load/contradicting", [](benchmark::State& st) { max_load_insert(st, 1); });
  reg("camera_max_load/both", [](benchmark::State& st) { max_load_insert(st, 2); });
  for (int bands : {4, 16}) {
    const std::string n = std::to_string(bands);
    reg(("camera_max_load/ipm_bands/" + n).c_str(),
        [bands](benchmark::State& st) { max_load_insert(st, 0, bands); });
    reg(("camera_max_load/contradicting_bands/" + n).c_str(),
        [bands](benchmark::State& st) { max_load_insert(st, 1, bands); });
  }
  return true;
}();

}  // namespace
}  // namespace fg::bench
