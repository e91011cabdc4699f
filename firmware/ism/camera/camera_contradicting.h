// Contradicting IPM (paper III.A.2, Eq. 8, Fig. 8-9): one crop/ground label image mapped under
// TWO flat-plane assumptions, the ground (z = 0) and the crop canopy (z = crop_height), as two
// Dempster-Shafer evidence ISMs on the frame {O = crop, F = bare ground}, combined per cell by
// Dempster's rule. Where the camera sees ground between crop (a tramline, a wheel track) the
// planes put the same pixels in different cells and the two ISMs contradict: the conflict K
// shows the traces (Fig. 9, right).
//
// ## The two ISMs (per visible cell of each plane's footprint; camera_model.h)
//   crop pixel:    m(O) = crop_mass   x alpha,  m(F) = 0
//   ground pixel:  m(F) = ground_mass x alpha,  m(O) = 0
//   other / row not received / not visible on this plane: vacuous (m(Theta) = 1)
// alpha discounts a plane's evidence by its depth uncertainty (Eq. 8): a plane whose height is
// uncertain by sigma_h, seen from h above it, misplaces a feature at horizontal distance d by
// sigma_d = d / h * sigma_h (h = camera height above THAT plane, d = cell centre to the
// camera's nadir). alpha = L^2 / (L^2 + sigma_d^2) with L = tolerance_m: the evidence keeps its
// full weight where the feature is placed within well under L, half of it where sigma_d = L,
// and tends to 0 far away. One division per cell and plane (no sqrt: sigma_d^2 = d^2 s^2 / h^2).
//
// ## Outputs (one patch each per image)
// - evidence_layer: m_ground (+) m_crop (Dempster's rule, grid::combine, integer). On a
//   log-odds layer: BetP(O) of the combination.
// - conflict_layer (optional, -1 = none): the ISMs' own conflict K. SemanticGrid's evidence
//   cells also keep a recent conflict, but that one is map versus each new patch (temporal);
//   the contradiction between the planes of ONE image exists only here, so it gets its own
//   layer. With c = (1 - m_g(Theta)) (1 - m_c(Theta)), the weight both ISMs committed (K <= c):
//   evidence layer: m(O) = K ("contradicting"), m(F) = c - K ("agreeing");
//   log-odds layer: p = 1/2 + (p_conflict - 1/2) (2K - c), in [1 - p_conflict, p_conflict]
//   (K = c = 1: p_conflict; agreement, K = 0, c = 1: 1 - p_conflict; c = 0: not written).
// Cost: O(rows) + cells of the union of both footprints x (two pixel lookups, two divisions,
// one Dempster combination) + the cut-off-free label reads, the divisions vectorised over row
// pieces. No allocation.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>

#include "core/counter.h"
#include "grid/semantic_grid.h"
#include "ism/camera/camera_ipm.h"
#include "ism/camera/camera_model.h"
#include "ism/patch_set.h"
#include "pose/pose.h"
#include "sensor/camera_frame.h"

namespace fg::ism {

/// A short list of label ids.
struct ClassList {
  int count = 0;
  std::array<std::uint8_t, kMaxCameraClasses> ids{};
};

struct ContradictingConfig {
  CameraGeometry camera;
  PlaneMode plane = PlaneMode::kDynamic;
  ClassList crop_classes{1, {2}};    ///< labels seen as crop canopy
  ClassList ground_classes{1, {1}};  ///< labels seen as bare ground
  double crop_height_m = 0.5;        ///< crop plane z in FP, (0, camera height - 0.1)
  double sigma_ground_m = 0.05;      ///< sigma_h of the ground plane (unevenness)
  double sigma_crop_m = 0.15;        ///< sigma_h of the crop plane (canopy height spread)
  double tolerance_m = 0.5;          ///< L of alpha
  double crop_mass = 0.9;            ///< m(O) of a crop pixel before alpha, (0, 1]
  double ground_mass = 0.9;          ///< m(F) of a ground pixel before alpha, (0, 1]
  int evidence_layer = -1;           ///< grid layer of the combined masses
  int conflict_layer = -1;           ///< grid layer of K, -1 = not written
  double p_conflict = 0.8;           ///< log-odds conflict layer: value at K = c = 1, (0.5, 1)
  double max_range_m = 15.0;
  double min_depth_m = 0.5;
  double lut_resolution_m = 0.05;  ///< kStatic: one table per plane
  std::uint32_t max_cells = 40000;
};

class ContradictingIpmIsm {
 public:
  struct Counters {
    core::Counter images;
    core::Counter pose_invalid;
    core::Counter image_rejected;  ///< size differs from the intrinsics
    core::Counter cells_mapped;    ///< cells with evidence from at least one plane
    core::Counter cells_vacuous;   ///< visible cells where both ISMs are vacuous
    core::Counter cells_capped;    ///< images that hit max_cells
    core::Counter patch_full;
  };

  static bool validate(const ContradictingConfig& config, std::string& error);
  /// `config` must have passed validate(). kStatic builds the two tables (the only allocation).
  explicit ContradictingIpmIsm(const ContradictingConfig& config);

  /// Maps `image` at `pose` into patches[evidence_layer] and, if configured and present,
  /// patches[conflict_layer] (appends; caller resets, distinct_cells = true allowed, and fuses).
  /// Cost: see the header comment; no allocation. `band`: as IpmIsm::insert (each band the
  /// O(rows) set-up again). Returns the patch entries written.
  std::uint32_t insert(const sensor::LabelImage& image, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, const PatchSet& patches, Band band = {});

  /// Views of the ground (0) and crop (1) plane at `pose`.
  std::array<PlaneView, 2> views(const pose::Pose3& pose) const;
  /// Pixel of odom point (x, y) on plane `plane` (0 ground, 1 crop) as insert() uses it.
  PackedPixel pixel(int plane, const PlaneView& view, double x, double y) const;
  /// alpha of the header for a feature at horizontal distance d_m on a plane h_m below the
  /// camera with height uncertainty sigma_h_m.
  double reliability(double d_m, double h_m, double sigma_h_m) const;

  const ContradictingConfig& config() const { return config_; }
  const CameraModel& camera() const { return camera_; }
  const Counters& counters() const { return counters_; }

 private:
  enum class Seen : std::uint8_t { kNothing, kCrop, kGround };
  /// Cells per pass of the row kernel (stack arrays of 42 bytes per cell).
  static constexpr int kChunk = 256;
  ContradictingConfig config_;
  CameraModel camera_;
  std::array<std::unique_ptr<StaticPixelLut>, 2> luts_;
  std::array<Seen, 256> seen_{};
  FootprintPlan plan_;                    ///< the union of both planes' visible cells, as rows
  std::array<std::int64_t, 2> window_{};  ///< the window's first cell (i, j) at band 0
  Counters counters_;
};

}  // namespace fg::ism
