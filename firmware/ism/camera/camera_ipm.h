// Camera IPM ISM of a segmentation label image (paper III.A.2, Eq. 7, Fig. 4-6).
//
// One image = ONE patch per mapped layer. For every grid cell whose centre the camera sees on
// the ground plane (camera_model.h: visible set, cell -> pixel, each cell exactly once):
//   pixel's class maps to the layer:   p_class            (> 0.5, "occupied by the class")
//   any other class, or background:    p_free             (< 0.5, "not this class")
//   outside the view / beyond range:   not written        (= 0.5, no information)
//   row not received (lost frame):     not written
//   behind an elevated object (Fig. 6): not written (unknown, not stretched, see below)
// The label image carries no per-pixel confidence, so the class value is p_class itself.
// Evidence layers get the least-committed mass with BetP(O) = p: m(O) = max(0, 2p - 1),
// m(F) = max(0, 1 - 2p), as the LiDAR ISMs do.
//
// ## Elevated-object cut-off (Fig. 6)
// An elevated class (a person, an obstacle; configurable) violates the ground-plane assumption:
// its upper pixels would be stretched far behind it. Per image column, from the bottom (near)
// to the top (far), the first received pixel of an elevated class is the object's FOOT: cells
// mapping to that pixel get its class as usual (the object is mapped where it stands); cells
// mapping to any pixel above it in that column are unknown (not written). One pass over the
// label image per insert (W x H bytes), then one comparison per cell. The paper's "ray trace
// along the focal axis" is the image column: exact for a camera without roll about its
// optical axis (the column is then a vertical plane through the camera).
//
// ## Plane modes
// kDynamic: per-frame homography from the pose's roll / pitch (Eq. 7 with V_T_FP from the IMU),
// per cell 9 flops and a division (view_pixel). kStatic: plane fixed in base_link; per cell a 2D
// rotation into base_link and a load from a StaticPixelLut built at construction (memory: see
// StaticPixelLut, 2 bytes per table cell; the default ~167 KiB).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>

#include "core/counter.h"
#include "grid/semantic_grid.h"
#include "ism/camera/camera_model.h"
#include "ism/patch_set.h"
#include "pose/pose.h"
#include "sensor/camera_frame.h"

namespace fg::ism {

inline constexpr int kMaxCameraClasses = 8;

/// A label-image / detection class and what the camera ISMs do with it.
struct CameraClass {
  std::uint8_t class_id = sensor::kLabelBackground;
  std::int8_t layer = -1;  ///< grid layer of the class, -1 = not mapped (cut-off only)
  double p_class = 0.7;    ///< ISM probability of a cell showing the class, in (0.5, 1)
  bool elevated = false;   ///< stands up from the ground: IPM cut-off behind it (Fig. 6)
};
struct CameraClassTable {
  int count = 0;
  std::array<CameraClass, kMaxCameraClasses> entries{};
};

struct IpmConfig {
  CameraGeometry camera;
  PlaneMode plane = PlaneMode::kDynamic;
  CameraClassTable classes;
  double p_free = 0.4;  ///< visible cells without the class, in (0, 0.5)
  bool cut_off = true;  ///< Fig. 6 behind elevated classes
  /// Perspective leans an upright object's silhouette edges (a down-pitched camera's verticals
  /// converge below the image), so an edge column can hold only upper-body pixels, whose
  /// ground projection lies behind the object: each column's foot is the nearest foot within
  /// this many columns. Costs (2n + 1) x width per image; 0 = per column only.
  int cut_off_spread_px = 2;
  double max_range_m = 15.0;  ///< footprint cap: horizontal distance from the camera's nadir
  double min_depth_m = 0.5;   ///< nothing nearer along the optical axis (> 0)
  double lut_resolution_m =
      0.05;  ///< kStatic table cell; <= the grid's cell (half is a good choice)
  std::uint32_t max_cells = 40000;  ///< hard cap of cells per image (<= IsmPatch::kMaxCells)
};

/// Per-image write targets: the distinct mapped layers that have a patch, with their kinds.
struct CameraTargets {
  int count = 0;
  std::array<grid::IsmPatch*, grid::kMaxLayers> patch{};
  std::array<bool, grid::kMaxLayers> log_odds{};
  std::array<int, grid::kMaxLayers> slot{};  ///< index into the ISM's value tables
};

class IpmIsm {
 public:
  struct Counters {
    core::Counter images;          ///< insert() calls mapped
    core::Counter pose_invalid;    ///< refused: pose not valid
    core::Counter image_rejected;  ///< refused: size differs from the intrinsics
    core::Counter cells_mapped;    ///< visible cells written (each into every target layer)
    core::Counter cells_cut_off;   ///< visible cells behind an elevated object (unknown)
    core::Counter cells_missing;   ///< visible cells on a row not received
    core::Counter cells_capped;    ///< images that hit max_cells
    core::Counter cells_no_lut;    ///< kStatic: visible cell outside the table (not written)
    core::Counter patch_full;      ///< entries a full patch refused
  };

  /// False and a message naming the field and its range otherwise. Start-up only.
  static bool validate(const IpmConfig& config, std::string& error);

  /// `config` must have passed validate(). Builds the value tables and, for kStatic, the LUT
  /// (the only allocation).
  explicit IpmIsm(const IpmConfig& config);

  /// Maps `image` at `pose` into patches[layer] of every mapped layer (appends; the caller
  /// resets before, optionally with distinct_cells = true since each cell is written at most
  /// once per layer, and fuses after). Cells outside `grid`'s window are skipped; layer kinds
  /// come from grid.spec(). Cost: W x H bytes (cut-off pass, only with elevated classes) +
  /// O(rows) + visible cells x (pixel lookup + one entry per target layer); visible cells <=
  /// min(max_cells, cells of the range disc in the window). No allocation.
  /// `band` (camera_model.h): only band k of n of those cells; the n bands together write
  /// exactly the whole insert's entries, each band the W x H + O(rows) set-up again (image
  /// counters in band 0). The bands of one image come in order 0 .. n-1, with the same image
  /// and pose; they plan over the window as it was at band 0, so the window may scroll between
  /// them (e.g. bands in later cycles). Returns the patch entries written.
  std::uint32_t insert(const sensor::LabelImage& image, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, const PatchSet& patches, Band band = {});

  /// The ground-plane view at `pose` and the pixel insert() uses for odom point (x, y) in it
  /// (LUT or homography by mode; kNoPixel outside the LUT). For tests and tools.
  PlaneView view(const pose::Pose3& pose) const;
  PackedPixel pixel(const PlaneView& view, double x, double y) const;

  const IpmConfig& config() const { return config_; }
  const CameraModel& camera() const { return camera_; }
  const StaticPixelLut* lut() const { return lut_.get(); }
  const Counters& counters() const { return counters_; }

 private:
  /// Cells per pass of the row kernel (stack arrays of 12 bytes per cell).
  static constexpr int kChunk = 256;
  /// Shorter runs of adjacent cells go into a log-odds patch as entries, not rows: a row costs
  /// a row-table slot and a vector operation of 8 cells; a run of scattered cells (a label
  /// image full of holes) stays within the row table this way.
  static constexpr std::uint32_t kMinRowCells = 8;
  template <bool kLut>
  std::uint32_t map_cells(const sensor::LabelImage& image, const PlaneView& view,
                          const grid::Lattice& lat, const CameraTargets& t, std::uint32_t begin,
                          std::uint32_t end);

  IpmConfig config_;
  CameraModel camera_;
  std::unique_ptr<StaticPixelLut> lut_;
  int layer_count_ = 0;
  std::array<int, grid::kMaxLayers> layers_{};                          ///< distinct mapped layers
  std::array<std::array<grid::ProbU8, 256>, grid::kMaxLayers> prob_{};  ///< [slot][label]
  std::array<std::array<grid::Mass, 256>, grid::kMaxLayers> mass_{};
  std::array<std::uint8_t, kMaxCameraClasses> elevated_ids_{};  ///< padded with the first
  bool any_elevated_ = false;
  std::array<std::int16_t, sensor::kMaxLabelWidth> foot_{};  ///< per column: the foot row, -1 none
  std::array<std::int16_t, sensor::kMaxLabelWidth> column_foot_{};  ///< scratch: before the spread
  FootprintPlan plan_;                    ///< the visible cells of the image being mapped, as rows
  std::array<std::int64_t, 2> window_{};  ///< the window's first cell (i, j) at band 0
  Counters counters_;
};

/// Mass with BetP(O) = p (least committed). Start-up.
grid::Mass mass_of_probability(double p);
/// The distinct layers of `layers[0..count)` that have a patch in `patches`, with their kinds.
CameraTargets camera_targets(const std::array<int, grid::kMaxLayers>& layers, int count,
                             const grid::SemanticGrid& grid, const PatchSet& patches);

}  // namespace fg::ism
