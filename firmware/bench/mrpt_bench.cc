// fieldgrid's planar range ISM beside MRPT's COccupancyGridMap2D::insertObservation
// (docs/performance.md, "MRPT side by side"): the same scans of a simulated room into the same
// 512 x 512 map at 0.1 m, one scan per benchmark iteration, and the cell-by-cell agreement of
// the two maps after the whole drive.
//
// The two are made to compute the same thing where they can:
//  - Beam angles. fieldgrid's beam k is at -135 deg + k 0.5 deg (541 beams, 270 deg). MRPT's
//    CObservation2DRangeScan documents beam k at -aperture/2 + k aperture/(N-1), but its grid
//    insertion (COccupancyGridMap2D_insert.cpp, 2.5.8) steps aperture/N from -aperture/2: with
//    aperture 270 deg beam 540 would land 0.5 deg short. MRPT gets aperture = 541 x 0.5 deg and
//    a sensor yaw of +0.25 deg, which puts its beam k exactly at -135 deg + k 0.5 deg too
//    (checked before the drive on beams 0, 270 and 540).
//  - Update sizes. MRPT's cells are int8 log-odds in 1/16 (Debian's build), a free ray cell
//    adds p2l(maxFreenessUpdateCertainty), a hit 3 x p2l(maxOccupancyUpdateCertainty). The
//    certainties are chosen for steps of 6/16 and 12/16; fieldgrid's p_free, p_occ are the same
//    log-odds (logistic(-6/16) = 0.407, logistic(12/16) = 0.679), its clamp MRPT's +-127/16.
//  - No return. Both skip it (no_return_clears = false, considerInvalidRangesAsFreeSpace =
//    false): MRPT would clear to half the last valid range, fieldgrid to max_range_m,
//    which in a closed room runs through the walls.
// What stays different is each library's free-space model; the agreement printout names the
// classes.
#include "bench/mrpt_bench.h"

#include <benchmark/benchmark.h>
#include <mrpt/maps/COccupancyGridMap2D.h>
#include <mrpt/obs/CObservation2DRangeScan.h>
#include <mrpt/poses/CPose2D.h>
#include <mrpt/poses/CPose3D.h>
#include <mrpt/version.h>

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "bench/workloads.h"
#include "core/math.h"
#include "grid/ism_patch.h"
#include "grid/semantic_grid.h"
#include "ism/lidar/lidar_planar.h"
#include "sensor/lidar_scan.h"

namespace fg::bench {
namespace {

using core::deg_to_rad;
using grid::IsmPatch;
using grid::SemanticGrid;
using mrpt::maps::COccupancyGridMap2D;
using mrpt::obs::CObservation2DRangeScan;
using mrpt::poses::CPose3D;

constexpr std::int32_t kSide = 512;
constexpr double kResolution = 0.1;
constexpr double kStartDeg = -135.0;
constexpr double kStepDeg = 270.0 / 540.0;
constexpr double kMaxRange = 20.0;
constexpr double kDropout = 0.005;
constexpr double kRangeNoise = 0.01;  ///< 1 sigma, m
constexpr std::uint32_t kRoomScans = 200;
constexpr double kMountX = 0.3, kMountZ = 0.4;  ///< sensor ahead of and above the base
constexpr double kOccupiedP = 0.65, kFreeP = 0.35;

// MRPT's int8 log-odds unit and the steps the certainties below give (checked at start-up).
constexpr double kMrptUnit = 1.0 / 16.0;
constexpr int kMrptFreeStep = 6, kMrptHitStep = 4;  ///< MRPT triples the hit step: 12
constexpr float kMrptFreeCertainty = 0.6f, kMrptOccCertainty = 0.5625f;
constexpr int kMrptCellMax = 127;

/// Floor of the agreement on the cells either map classifies. Measured 99.71 % (MRPT 2.5.8,
/// fieldgrid's exact-DDA rays); hit cells one cell off all round would give about 95 %
/// (estimate: ~1 700 of ~32 000 cells). The margin (~850 cells) is for a change of either ray
/// model that keeps the maps alike.
constexpr double kMinAgreement = 0.97;

double logistic(double l) { return 1.0 / (1.0 + std::exp(-l)); }

/// A failed check: what was printed so far, then why on stderr. Returns false.
__attribute__((format(printf, 1, 2))) bool fail(const char* format, ...) {
  std::fflush(stdout);
  std::va_list args;
  va_start(args, format);
  std::vfprintf(stderr, format, args);
  va_end(args);
  return false;
}

// ---- the room --------------------------------------------------------------------------------

struct Segment {
  double x0, y0, x1, y1;
};
struct Box {
  double x0, y0, x1, y1;
  bool contains(double x, double y) const { return x > x0 && x < x1 && y > y0 && y < y1; }
};

/// A 20 x 16 m room about the origin: four walls, a stub wall from the west wall, two boxes and
/// three square pillars (0.4 m), all axis-aligned. Everything is shifted off the lattice by
/// kShift: a wall on a cell boundary gets its hits on both sides by the range noise, and both
/// maps flip such cells between occupied and free scan by scan.
struct Room {
  static constexpr double kShift = 0.037;
  Box walls;
  std::vector<Box> solids;
  std::vector<Segment> surfaces;

  Room() {
    auto box = [](double x0, double y0, double x1, double y1) {
      return Box{x0 + kShift, y0 + kShift, x1 + kShift, y1 + kShift};
    };
    walls = box(-10.0, -8.0, 10.0, 8.0);
    solids = {box(-5.0, 1.0, -3.0, 2.2), box(3.0, -3.0, 4.2, -1.5)};
    for (const auto& [x, y] : {std::pair{0.0, 0.0}, std::pair{7.5, 6.0}, std::pair{-7.5, -5.5}}) {
      solids.push_back(box(x - 0.2, y - 0.2, x + 0.2, y + 0.2));
    }
    auto outline = [this](const Box& b) {
      surfaces.push_back({b.x0, b.y0, b.x1, b.y0});
      surfaces.push_back({b.x1, b.y0, b.x1, b.y1});
      surfaces.push_back({b.x1, b.y1, b.x0, b.y1});
      surfaces.push_back({b.x0, b.y1, b.x0, b.y0});
    };
    outline(walls);
    for (const Box& b : solids) outline(b);
    surfaces.push_back({-10.0 + kShift, -2.0 + kShift, -7.0 + kShift, -2.0 + kShift});
  }
  /// No ray reaches (x, y): inside a solid or outside the walls.
  bool behind(double x, double y) const {
    if (!walls.contains(x, y)) return true;
    return std::any_of(solids.begin(), solids.end(),
                       [x, y](const Box& b) { return b.contains(x, y); });
  }
};

/// Distance along the unit direction (dx, dy) from (ox, oy) to the first surface, or infinity.
double cast(const std::vector<Segment>& surfaces, double ox, double oy, double dx, double dy) {
  double best = std::numeric_limits<double>::infinity();
  for (const Segment& g : surfaces) {
    const double ex = g.x1 - g.x0, ey = g.y1 - g.y0;
    const double den = dx * ey - dy * ex;
    if (std::fabs(den) < 1e-12) continue;  // parallel
    const double wx = g.x0 - ox, wy = g.y0 - oy;
    const double t = (wx * ey - wy * ex) / den;
    const double u = (wx * dy - wy * dx) / den;
    if (t > 0.0 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
  }
  return best;
}

/// Whether segment g meets the closed square [x0, x0 + r] x [y0, y0 + r] (Liang-Barsky).
bool touches(const Segment& g, double x0, double y0, double r) {
  double t0 = 0.0, t1 = 1.0;
  const double d[2] = {g.x1 - g.x0, g.y1 - g.y0};
  const double p[2] = {g.x0, g.y0};
  const double lo[2] = {x0, y0};
  for (int a = 0; a < 2; ++a) {
    if (d[a] == 0.0) {
      if (p[a] < lo[a] || p[a] > lo[a] + r) return false;
      continue;
    }
    double ta = (lo[a] - p[a]) / d[a], tb = (lo[a] + r - p[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

// ---- the drive: the same scans in each library's form ----------------------------------------

struct RoomDrive {
  Room room;
  std::vector<pose::PoseEstimate> poses;
  std::vector<sensor::LidarScan> scans;
  std::vector<CPose3D> mrpt_poses;
  std::vector<CObservation2DRangeScan> observations;
  std::uint32_t dropouts = 0, out_of_range = 0;
};

pose::PoseEstimate fg_pose(double x, double y, double yaw) {
  pose::PoseEstimate e;
  e.pose.position = Eigen::Vector3d(x, y, 0.0);
  e.pose.yaw_rad = yaw;
  e.valid = true;
  return e;
}

/// MRPT's scan header: `aperture`, the extra sensor yaw and the ray count (see the top of the
/// file); `exact` = false is the layout MRPT's documentation suggests (aperture 270 deg).
CObservation2DRangeScan mrpt_scan(bool exact = true) {
  CObservation2DRangeScan o;
  o.resizeScan(kLidarBeams);
  const double step = deg_to_rad(kStepDeg);
  o.aperture = static_cast<float>(exact ? kLidarBeams * step : (kLidarBeams - 1) * step);
  o.rightToLeft = true;
  o.maxRange = static_cast<float>(kMaxRange);
  o.sensorPose = CPose3D(kMountX, 0.0, kMountZ, exact ? 0.5 * step : 0.0, 0.0, 0.0);
  for (int b = 0; b < kLidarBeams; ++b) o.setScanRangeValidity(b, false);
  return o;
}

sensor::LidarScan fg_scan() {
  sensor::LidarScan s;
  s.beam_count = static_cast<std::uint16_t>(kLidarBeams);
  for (int b = 0; b < kLidarBeams; ++b) s.beams[b].status = sensor::BeamStatus::kMissing;
  return s;
}

/// One beam of both scans: a return of `range_mm`, or a no-return (range_mm = 0).
void set_beam(sensor::LidarScan& s, CObservation2DRangeScan& o, int b, std::uint16_t range_mm) {
  s.beams[b].range_mm = range_mm;
  s.beams[b].status = range_mm != 0 ? sensor::BeamStatus::kValid : sensor::BeamStatus::kNoReturn;
  o.setScanRange(b, static_cast<float>(range_mm * 1e-3));
  o.setScanRangeValidity(b, range_mm != 0);
}

/// One lap of an ellipse (6.5 x 5 m half axes) around the room's centre, counter-clockwise,
/// heading along the path, kRoomScans scans 16 cm apart; ranges from exact ray casting plus
/// noise, rounded to mm as the sensor bus carries them.
const RoomDrive& room_drive() {
  static const RoomDrive drive = [] {
    RoomDrive d;
    std::mt19937 rng(11);
    std::normal_distribution<double> noise(0.0, kRangeNoise);
    std::bernoulli_distribution dropout(kDropout);
    for (std::uint32_t k = 0; k < kRoomScans; ++k) {
      const double t = core::kTwoPi * k / kRoomScans;
      const double x = 6.5 * std::cos(t), y = 5.0 * std::sin(t);
      const double yaw = std::atan2(5.0 * std::cos(t), -6.5 * std::sin(t));
      d.poses.push_back(fg_pose(x, y, yaw));
      d.mrpt_poses.emplace_back(x, y, 0.0, yaw, 0.0, 0.0);
      sensor::LidarScan s = fg_scan();
      s.sequence = k;
      CObservation2DRangeScan o = mrpt_scan();
      const double ox = x + kMountX * std::cos(yaw), oy = y + kMountX * std::sin(yaw);
      for (int b = 0; b < kLidarBeams; ++b) {
        const double a = yaw + deg_to_rad(kStartDeg + b * kStepDeg);
        const double r = cast(d.room.surfaces, ox, oy, std::cos(a), std::sin(a)) + noise(rng);
        const long mm = std::lround(r * 1000.0);
        const bool lost = dropout(rng);
        std::uint16_t range_mm = 0;
        if (lost) {
          ++d.dropouts;
        } else if (!(mm < std::lround(kMaxRange * 1000.0))) {
          ++d.out_of_range;  // the sensor sends none (at exactly max range the two differ)
        } else {
          range_mm = static_cast<std::uint16_t>(mm);
        }
        set_beam(s, o, b, range_mm);
      }
      d.scans.push_back(s);
      d.observations.push_back(std::move(o));
    }
    return d;
  }();
  return drive;
}

// ---- the two maps ----------------------------------------------------------------------------

grid::GridSpec room_spec() {
  grid::GridSpec s;
  s.resolution_m = kResolution;
  s.side_cells = kSide;
  s.layer_count = 1;
  grid::LayerSpec& l = s.layers[0];
  l.name = "obstacle";
  l.clamp_min_p = logistic(-kMrptCellMax * kMrptUnit);
  l.clamp_max_p = logistic(kMrptCellMax * kMrptUnit);
  l.occupied_p = kOccupiedP;
  l.free_p = kFreeP;
  std::string error;
  if (!grid::validate(s, error)) throw std::runtime_error(error);
  return s;
}

ism::PlanarConfig room_planar_config() {
  ism::PlanarConfig c;
  ism::LidarGeometry& g = c.geometry;
  g.beam_count = static_cast<std::uint16_t>(kLidarBeams);
  g.start_angle_rad = deg_to_rad(kStartDeg);
  g.angle_increment_rad = deg_to_rad(kStepDeg);
  g.mount.x_m = kMountX;
  g.mount.z_m = kMountZ;
  g.max_range_m = kMaxRange;
  c.p_free = logistic(-kMrptFreeStep * kMrptUnit);
  c.p_occ = logistic(3 * kMrptHitStep * kMrptUnit);
  c.no_return_clears = false;
  c.resolution_m = room_spec().resolution_m;
  std::string error;
  if (!ism::PlanarLidarIsm::validate(c, error)) throw std::runtime_error(error);
  return c;
}

/// fieldgrid as the daemon runs it: one patch allocated once, reset, insert, fuse.
class FieldgridRoom {
 public:
  FieldgridRoom()
      : grid_(room_spec()), ism_(room_planar_config()), patch_(std::make_unique<IsmPatch>()) {
    ism_.reserve(*patch_);
  }
  void map(const sensor::LidarScan& scan, const pose::PoseEstimate& pose) {
    patch_->reset(static_cast<std::uint8_t>(ism_.config().layer), true);  // distinct cells
    ism_.insert(scan, pose, grid_, *patch_);
    grid_.fuse(*patch_);
  }
  void map(std::uint32_t k) { map(room_drive().scans[k], room_drive().poses[k]); }
  /// The ISM's share of map(k): the patch of scan k, not fused (the grid stays empty, which
  /// the ISM does not read).
  void insert_only(std::uint32_t k) {
    patch_->reset(static_cast<std::uint8_t>(ism_.config().layer), true);
    ism_.insert(room_drive().scans[k], room_drive().poses[k], grid_, *patch_);
  }
  /// P(occupied) of world cell (i, j).
  double p_occ(std::int64_t i, std::int64_t j) const { return grid_.probability(0, i, j); }
  const ism::PlanarLidarIsm& ism() const { return ism_; }

 private:
  SemanticGrid grid_;
  ism::PlanarLidarIsm ism_;
  std::unique_ptr<IsmPatch> patch_;
};

/// MRPT's grid over the same 51.2 m square: its cell (cx, cy) is fieldgrid's (cx - 256, cy - 256).
class MrptRoom {
 public:
  MrptRoom() : map_(-25.6f, 25.6f, -25.6f, 25.6f, static_cast<float>(kResolution)) {
    auto& o = map_.insertionOptions;
    o.maxDistanceInsertion = static_cast<float>(kMaxRange);
    o.maxOccupancyUpdateCertainty = kMrptOccCertainty;
    o.maxFreenessUpdateCertainty = kMrptFreeCertainty;
    o.considerInvalidRangesAsFreeSpace = false;
    o.wideningBeamsWithDistance = false;
    o.decimation = 1;
    if (!same_size()) throw std::runtime_error("MRPT grid is not 512 x 512");
  }
  void map(const CObservation2DRangeScan& scan, const CPose3D& pose) {
    map_.insertObservation(scan, pose);
  }
  void map(std::uint32_t k) { map(room_drive().observations[k], room_drive().mrpt_poses[k]); }
  /// MRPT's cells hold P(free).
  double p_occ(std::int64_t i, std::int64_t j) const {
    return 1.0 - map_.getCell(static_cast<int>(i + kSide / 2), static_cast<int>(j + kSide / 2));
  }
  bool same_size() const { return map_.getSizeX() == kSide && map_.getSizeY() == kSide; }

 private:
  COccupancyGridMap2D map_;
};

// ---- agreement -------------------------------------------------------------------------------

enum Cls { kOcc = 0, kFree = 1, kUnknown = 2 };
constexpr const char* kClsName[] = {"occupied", "free", "unknown"};
Cls classify(double p) { return p >= kOccupiedP ? kOcc : (p <= kFreeP ? kFree : kUnknown); }

/// Where a cell is: a surface meets it; its centre is behind a surface (Room::behind); one of
/// its eight neighbours is a surface cell; elsewhere.
enum Place { kSurface = 0, kBehind = 1, kBeside = 2, kOpen = 3 };
constexpr int kPlaces = 4;

std::size_t at(std::int64_t i, std::int64_t j) {
  return static_cast<std::size_t>(j + kSide / 2) * kSide + static_cast<std::size_t>(i + kSide / 2);
}

std::vector<Place> places(const Room& room) {
  std::vector<Place> p(static_cast<std::size_t>(kSide) * kSide, kOpen);
  for (std::int64_t j = -kSide / 2; j < kSide / 2; ++j) {
    for (std::int64_t i = -kSide / 2; i < kSide / 2; ++i) {
      const double x0 = i * kResolution, y0 = j * kResolution;
      const bool surface =
          std::any_of(room.surfaces.begin(), room.surfaces.end(),
                      [&](const Segment& g) { return touches(g, x0, y0, kResolution); });
      if (surface) {
        p[at(i, j)] = kSurface;
      } else if (room.behind(x0 + 0.5 * kResolution, y0 + 0.5 * kResolution)) {
        p[at(i, j)] = kBehind;
      }
    }
  }
  std::vector<Place> out = p;
  for (std::int64_t j = -kSide / 2 + 1; j + 1 < kSide / 2; ++j) {
    for (std::int64_t i = -kSide / 2 + 1; i + 1 < kSide / 2; ++i) {
      if (p[at(i, j)] != kOpen) continue;
      for (std::int64_t dj = -1; dj <= 1; ++dj) {
        for (std::int64_t di = -1; di <= 1; ++di) {
          if (p[at(i + di, j + dj)] == kSurface) out[at(i, j)] = kBeside;
        }
      }
    }
  }
  return out;
}

struct Cell {
  std::int64_t i = 0, j = 0;
  bool operator==(const Cell& o) const { return i == o.i && j == o.j; }
};

/// fieldgrid's end cell of beam b (double, as lidar_planar.cc).
Cell fg_end_cell(const sensor::LidarScan& s, const pose::PoseEstimate& p, int b) {
  const double yaw = p.pose.yaw_rad, r = s.beams[b].range_m();
  const double a = yaw + deg_to_rad(kStartDeg + b * kStepDeg);
  const double x = p.pose.position.x() + kMountX * std::cos(yaw) + r * std::cos(a);
  const double y = p.pose.position.y() + kMountX * std::sin(yaw) + r * std::sin(a);
  return {static_cast<std::int64_t>(std::floor(x / kResolution)),
          static_cast<std::int64_t>(std::floor(y / kResolution))};
}

/// MRPT's end cell of every beam (meaningful for valid ones) as its simple-ray insertion computes
/// it: float arithmetic, the angle accumulated beam by beam, x_min -25.6f
/// (COccupancyGridMap2D_insert.cpp, 2.5.8), in fieldgrid's cell indices. The beam landing check
/// compares this with MRPT itself.
std::vector<Cell> mrpt_end_cells(const CObservation2DRangeScan& o, const CPose3D& robot) {
  const mrpt::poses::CPose2D laser(robot + o.sensorPose);
  const float px = static_cast<float>(laser.x()), py = static_cast<float>(laser.y());
  float a = static_cast<float>(laser.phi() - 0.5f * o.aperture);
  const float da = o.aperture / static_cast<float>(o.getScanSize());
  const float res = static_cast<float>(kResolution), lo = -25.6f;
  std::vector<Cell> cells(o.getScanSize());
  for (std::size_t b = 0; b < o.getScanSize(); ++b, a += da) {
    const float r = std::min(static_cast<float>(kMaxRange), o.getScanRange(b));
    cells[b] = {static_cast<int>((px + std::cos(a) * r - lo) / res) - kSide / 2,
                static_cast<int>((py + std::sin(a) * r - lo) / res) - kSide / 2};
  }
  return cells;
}

/// The cell each library marks occupied after one beam `b` of `range` m alone, at a pose off
/// the lattice, and MRPT's end cell by mrpt_end_cells(); `exact` as in mrpt_scan().
struct Landing {
  Cell fieldgrid, mrpt, mrpt_computed;
};
Landing landing(int b, double range, bool exact) {
  const pose::PoseEstimate pose = fg_pose(1.234, -0.567, deg_to_rad(30.0));
  const CPose3D mrpt_pose(1.234, -0.567, 0.0, deg_to_rad(30.0), 0.0, 0.0);
  sensor::LidarScan s = fg_scan();
  CObservation2DRangeScan o = mrpt_scan(exact);
  set_beam(s, o, b, static_cast<std::uint16_t>(std::lround(range * 1000.0)));
  FieldgridRoom f;
  MrptRoom m;
  f.map(s, pose);
  m.map(o, mrpt_pose);
  Landing l;
  l.mrpt_computed = mrpt_end_cells(o, mrpt_pose)[static_cast<std::size_t>(b)];
  int nf = 0, nm = 0;
  for (std::int64_t j = -kSide / 2; j < kSide / 2; ++j) {
    for (std::int64_t i = -kSide / 2; i < kSide / 2; ++i) {
      if (classify(f.p_occ(i, j)) == kOcc) l.fieldgrid = {i, j}, ++nf;
      if (classify(m.p_occ(i, j)) == kOcc) l.mrpt = {i, j}, ++nm;
    }
  }
  if (nf != 1 || nm != 1) throw std::runtime_error("a single beam must mark one cell occupied");
  return l;
}

bool check_setup() {
  const int free_step = COccupancyGridMap2D::p2l(kMrptFreeCertainty);
  const int hit_step = COccupancyGridMap2D::p2l(kMrptOccCertainty);
  if (free_step != kMrptFreeStep || hit_step != kMrptHitStep) {
    return fail("MRPT peer: p2l gives steps %d / %d, expected %d / %d\n", free_step, hit_step,
                kMrptFreeStep, kMrptHitStep);
  }
  const ism::PlanarConfig c = room_planar_config();
  auto fg_step = [](double p) {  // the increment fieldgrid's table applies: logit(byte / 256)
    const int q = grid::to_prob_u8(p);
    return std::log(q / (256.0 - q));
  };
  std::printf(
      "update (log-odds): free ray cell %.4f fieldgrid (p_free %.4f) vs %.4f MRPT (free "
      "certainty %.4f); hit %.4f (p_occ %.4f) vs %.4f (occupancy certainty %.4f, tripled); "
      "both saturate at +-%.2f\n",
      fg_step(c.p_free), c.p_free, -free_step * kMrptUnit, kMrptFreeCertainty, fg_step(c.p_occ),
      c.p_occ, 3 * hit_step * kMrptUnit, kMrptOccCertainty, kMrptCellMax * kMrptUnit);
  // 19.5 m: 0.5 deg is 17 cm there, almost two cells.
  bool ok = true;
  std::printf("beam landing, one beam of 19.5 m alone, occupied cell (i, j):\n");
  for (int b : {0, kLidarBeams / 2, kLidarBeams - 1}) {
    const Landing l = landing(b, 19.5, true), nominal = landing(b, 19.5, false);
    std::printf(
        "  beam %3d: fieldgrid (%lld, %lld), MRPT (%lld, %lld); MRPT with aperture 270 deg "
        "(%lld, %lld)\n",
        b, static_cast<long long>(l.fieldgrid.i), static_cast<long long>(l.fieldgrid.j),
        static_cast<long long>(l.mrpt.i), static_cast<long long>(l.mrpt.j),
        static_cast<long long>(nominal.mrpt.i), static_cast<long long>(nominal.mrpt.j));
    ok = ok && l.fieldgrid == l.mrpt && l.mrpt_computed == l.mrpt &&
         nominal.mrpt_computed == nominal.mrpt;
  }
  if (!ok) {
    return fail(
        "MRPT peer: a beam lands in different cells (fieldgrid, MRPT, or MRPT's end point as "
        "mrpt_end_cells computes it)\n");
  }
  return true;
}

}  // namespace

bool print_mrpt_agreement() {
  std::printf("\n== MRPT %d.%d.%d side by side: planar scans into 512 x 512 at 0.1 m ==\n",
              MRPT_VERSION >> 8, (MRPT_VERSION >> 4) & 0xf, MRPT_VERSION & 0xf);
  const RoomDrive& d = room_drive();
  std::printf(
      "room 20 x 16 m (%zu surface segments), %u scans on an ellipse lap, %d beams over 270 deg, "
      "range noise %.0f cm, max range %.0f m: %u dropouts (%.2f %%), %u beyond max range; "
      "no-returns skipped by both\n",
      d.room.surfaces.size(), kRoomScans, kLidarBeams, kRangeNoise * 100.0, kMaxRange, d.dropouts,
      100.0 * d.dropouts / (kRoomScans * kLidarBeams), d.out_of_range);
  if (!check_setup()) return false;

  FieldgridRoom f;
  MrptRoom m;
  long long beams = 0, end_cells_differ = 0;
  for (std::uint32_t k = 0; k < kRoomScans; ++k) {
    f.map(k);
    m.map(k);
    const std::vector<Cell> ends = mrpt_end_cells(d.observations[k], d.mrpt_poses[k]);
    for (int b = 0; b < kLidarBeams; ++b) {
      if (d.scans[k].beams[b].status != sensor::BeamStatus::kValid) continue;
      ++beams;
      end_cells_differ += !(fg_end_cell(d.scans[k], d.poses[k], b) == ends[b]);
    }
  }
  if (!m.same_size()) return fail("MRPT peer: MRPT resized its grid during the drive\n");
  const std::vector<Place> place = places(d.room);
  long long n[3][3] = {};
  long long by_place[3][3][kPlaces] = {};  // [fieldgrid][MRPT][place]
  for (std::int64_t j = -kSide / 2; j < kSide / 2; ++j) {
    for (std::int64_t i = -kSide / 2; i < kSide / 2; ++i) {
      const Cls a = classify(f.p_occ(i, j)), b = classify(m.p_occ(i, j));
      ++n[a][b];
      ++by_place[a][b][place[at(i, j)]];
    }
  }
  long long fg_count[3] = {}, mrpt_count[3] = {}, same = 0, total = 0;
  long long differ_at[kPlaces] = {};
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) {
      fg_count[a] += n[a][b];
      mrpt_count[b] += n[a][b];
      total += n[a][b];
      if (a == b) {
        same += n[a][b];
        continue;
      }
      for (int w = 0; w < kPlaces; ++w) differ_at[w] += by_place[a][b][w];
    }
  }
  const long long known = total - n[kUnknown][kUnknown];
  const double agreement = static_cast<double>(same - n[kUnknown][kUnknown]) / known;
  std::printf(
      "maps after %u scans (occupied p >= %.2f, free p <= %.2f): fieldgrid %lld / %lld / %lld, "
      "MRPT %lld / %lld / %lld (occupied / free / unknown); fieldgrid patch entries refused: %u\n",
      kRoomScans, kOccupiedP, kFreeP, fg_count[kOcc], fg_count[kFree], fg_count[kUnknown],
      mrpt_count[kOcc], mrpt_count[kFree], mrpt_count[kUnknown],
      f.ism().counters().patch_full.value());
  std::printf("\n| fieldgrid \\ MRPT | occupied | free | unknown |\n|---|---:|---:|---:|\n");
  for (int a = 0; a < 3; ++a) {
    std::printf("| %s | %lld | %lld | %lld |\n", kClsName[a], n[a][kOcc], n[a][kFree],
                n[a][kUnknown]);
  }
  std::printf(
      "\nagreement: %lld of %lld cells (%.2f %%); %.2f %% of the %lld cells either map "
      "classifies (floor %.1f %%)\n",
      same, total, 100.0 * same / total, 100.0 * agreement, known, 100.0 * kMinAgreement);
  std::printf("disagreements by place (on a surface / behind one / beside one / open):\n");
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) {
      if (a == b || n[a][b] == 0) continue;
      std::printf("  fieldgrid %s, MRPT %s: %lld (%lld / %lld / %lld / %lld)\n", kClsName[a],
                  kClsName[b], n[a][b], by_place[a][b][kSurface], by_place[a][b][kBehind],
                  by_place[a][b][kBeside], by_place[a][b][kOpen]);
    }
  }
  std::printf(
      "why:\n"
      "  on a surface (%lld): cells the drive sees hit by some beams and grazed by others, so\n"
      "    they swing between occupied and free scan by scan in both maps and the last scans\n"
      "    decide. The models differ exactly there: which cells a grazing ray clears\n"
      "    (fieldgrid the cells whose centre is inside the polygon of the returns, MRPT a\n"
      "    Bresenham line between the cell indices of each ray's end points) and how one scan\n"
      "    combines in a cell (fieldgrid one update per scan, a hit winning; MRPT the sum of\n"
      "    every ray's, so a hit and two grazing rays cancel).\n"
      "  behind a surface (%lld): inside a solid or outside the walls, where no ray goes;\n"
      "    MRPT's index-space line can cut through such a cell next to its end cell.\n"
      "  beside a surface or open (%lld): cells few rays reach (corner shadows), where the\n"
      "    two models cover different cells.\n"
      "  end cells: %lld of %lld returns end in another cell in MRPT's float arithmetic than in\n"
      "    fieldgrid's double (mrpt_end_cells), too few to show in the maps.\n",
      differ_at[kSurface], differ_at[kBehind], differ_at[kBeside] + differ_at[kOpen],
      end_cells_differ, beams);
  if (agreement < kMinAgreement) {
    return fail("MRPT peer: agreement %.2f %% is below the floor of %.1f %%\n", 100.0 * agreement,
                100.0 * kMinAgreement);
  }
  return true;
}

void register_mrpt() {
  // One scan per iteration, exactly one lap per repetition from an empty map (a fresh map per
  // repetition): at ~1 ms and ~0.1 ms per scan a time-based count would give the two libraries
  // different stretches of the lap.
  auto run = [](benchmark::State& st, auto& map, auto step) {
    std::uint32_t k = 0;
    for (auto _ : st) {
      step(map, k++);
      benchmark::ClobberMemory();
    }
    st.SetItemsProcessed(st.iterations() * kLidarBeams);
    st.counters["beams/s"] =
        benchmark::Counter(kLidarBeams, benchmark::Counter::kIsIterationInvariantRate);
  };
  room_drive();  // built outside the timed runs
  benchmark::RegisterBenchmark("mrpt_room_10cm/512/fieldgrid",
                               [run](benchmark::State& st) {
                                 FieldgridRoom map;
                                 run(st, map, [](FieldgridRoom& m, std::uint32_t k) { m.map(k); });
                               })
      ->Unit(benchmark::kMicrosecond)
      ->Iterations(kRoomScans);
  // fieldgrid's ISM alone (insert, no fuse): the split of the figure above.
  benchmark::RegisterBenchmark("mrpt_room_10cm/512/fieldgrid_ism",
                               [run](benchmark::State& st) {
                                 FieldgridRoom map;
                                 run(st, map,
                                     [](FieldgridRoom& m, std::uint32_t k) { m.insert_only(k); });
                               })
      ->Unit(benchmark::kMicrosecond)
      ->Iterations(kRoomScans);
  benchmark::RegisterBenchmark("mrpt_room_10cm/512/mrpt",
                               [run](benchmark::State& st) {
                                 MrptRoom map;
                                 run(st, map, [](MrptRoom& m, std::uint32_t k) { m.map(k); });
                               })
      ->Unit(benchmark::kMicrosecond)
      ->Iterations(kRoomScans);
}

}  // namespace fg::bench
