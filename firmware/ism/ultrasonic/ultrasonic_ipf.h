// Inverse particle filter ISM for ambiguous range sensors (paper III.A.3, Fig. 10; ultrasonic
// or IR cones). An echo says "the nearest reflector in the cone is at about r", not where in
// the cone: the ISM samples that uncertainty instead of guessing a beam axis.
//
// ## Per reading (ONE patch, docs/ultrasonic.md)
// N particles (runtime `particles` <= kMaxParticles), each drawn independently:
//   range    rho  ~ N(r, sigma_r(r)),  sigma_r(r) = sigma_range_abs_m + sigma_range_rel * r;
//   bearing  beta ~ uniform on [-half_angle, half_angle], or N(0, bearing_sigma) truncated to it
//            (inverse CDF: constant time, no rejection loop);
//   pose     (dx, dy, dyaw) = L z, L the Cholesky factor of the (x, y, yaw) block of the pose
//            covariance (when sample_pose), z ~ N(0, I).
// A particle lands at s + rho (cos, sin)(yaw + dyaw + mount_yaw + beta), s the mount point of the
// sampled pose. Particles are counted per cell in a fixed open-addressing table.
//
// ## Particle density -> probability (mass normalisation)
//   p(cell) = 0.5 + (p_occ - 0.5) * count(cell) / N.
// One echo is one detection: its evidence, sum over cells of (p - 0.5), is p_occ - 0.5 whatever
// the cone width or cell size, shared among the cells in proportion to the probability that the
// reflector is there. A narrow, close cone concentrates it (a cell holding every particle gets
// p_occ, like a LiDAR hit); a wide, far one spreads it thin. Normalising by the densest cell
// instead would give every cell of a uniform arc p_occ, i.e. count one echo as ~2 theta r / res
// detections and saturate the arc's cells after a few readings. With mass normalisation, a
// point seen from several positions collects every reading's share where the arcs intersect,
// while the rest of each arc falls inside a later reading's free cone (Moravec-Elfes). Cells
// whose quantised p is 0.5 (fewer than about N / (512 (p_occ - 0.5)) particles) carry no
// information and are not written.
//
// ## Free space
// Cells ENTIRELY inside the annular sector min_range <= d <= r - free_margin_sigma * sigma_r(r),
// |bearing| <= half_angle, seen from the mean pose and shrunk by free_margin_sigma times the
// pose's position / yaw standard deviation, get p_free, except cells holding particles of the
// same reading. "Entirely" (the cell's circumscribed disc inside) means the cell of a reflector
// at range >= r - margin is never freed. No echo: the same sector out to no_echo_range_m
// (0: max_range_m) when no_echo_clears (a soft or angled target can swallow the echo).
// Evidence layers get m(O) = 2p - 1 on particle cells and m(F) = 1 - 2 p_free on free cells.
//
// ## Cost (per reading, bounded by construction; no allocation)
// O(N) for the particles (one sincos, up to five inverse normal CDFs, one table probe chain
// each: the table is 2 kMaxParticles slots, load <= 1/2), O(N log N) worst case to sort the
// particle cells (the holes of the free spans), plus O(rows + holes) for the sector: the free
// cells are row spans (add_span, fused 8 cells per vector operation), not entries. Entries
// (particle cells) <= N; spans <= max_spans(res) = 2 rows + N, which the daemon reserves.
// Cells written <= max_cells_written(res) = N + floor(half_angle * R^2 / res^2), R the
// largest free radius: the free cells lie entirely inside a sector of area half_angle * R^2.
// A full span table loses free cells only (counted).
//
// ## Determinism
// The generator (xoshiro256**) is re-seeded for every reading from splitmix64(seed, sensor,
// stamp_us): the same reading gives the same patch bytes whatever was inserted before (replays
// and tests reproduce), different seeds or stamps give independent particles. Bit-identity
// across platforms assumes the same libm (log, sqrt, sincos).
#pragma once

#include <array>
#include <cstdint>
#include <string>

#include "core/counter.h"
#include "core/math.h"
#include "grid/semantic_grid.h"
#include "pose/pose.h"
#include "sensor/range_reading.h"

namespace fg::ism {

/// Particle capacity per reading (the scratch table is sized from it).
inline constexpr std::uint32_t kMaxParticles = 1024;
/// Sensors one ISM instance serves (RangeReading::sensor indexes them).
inline constexpr int kMaxRangeSensors = 16;

enum class BearingModel : std::uint8_t {
  kUniform,   ///< the echo is equally likely anywhere in the cone
  kGaussian,  ///< N(0, bearing_sigma_rad) truncated to the cone: stronger on the axis
};

/// A cone sensor's mount in base_link (planar: height and tilt are not modelled; the slant
/// range is mapped as horizontal range).
struct RangeSensorMount {
  double x_m = 0.0;
  double y_m = 0.0;
  double yaw_rad = 0.0;  ///< cone axis, counter-clockwise from base_link x
};

struct RangeSensorModel {
  RangeSensorMount mount;
  double half_angle_rad = core::deg_to_rad(20.0);  ///< 20 deg: half the beam width, in (0, 80 deg]
  double min_range_m = 0.15;  ///< blind zone: never freed, shorter echoes dropped
  double max_range_m = 4.0;
  double sigma_range_abs_m = 0.02;
  double sigma_range_rel = 0.01;  ///< sigma_r(r) = abs + rel * r
  BearingModel bearing = BearingModel::kUniform;
  double bearing_sigma_rad = core::deg_to_rad(10.0);  ///< kGaussian only
  double no_echo_range_m = 0.0;                       ///< free depth of a no-echo reading; 0: max
};

struct UltrasonicConfig {
  std::array<RangeSensorModel, kMaxRangeSensors> sensors{};
  int sensor_count = 1;
  int layer = 0;                   ///< grid layer of the patch (log-odds or evidence)
  std::uint32_t particles = 256;   ///< N, 1..kMaxParticles
  double p_occ = 0.9;              ///< ISM probability of a cell holding all N particles, (0.5, 1)
  double p_free = 0.4;             ///< the cone short of the echo, (0, 0.5)
  double free_margin_sigma = 2.0;  ///< free only up to r - k sigma_r (and k sigma of the pose)
  bool no_echo_clears = true;
  bool sample_pose = true;  ///< particles also sample the pose covariance (x, y, yaw)
  std::uint64_t seed = 0x5EED'F1E1'D6A1'D000ull;
};

class UltrasonicIpfIsm {
 public:
  struct Counters {
    core::Counter readings;  ///< echoes mapped
    core::Counter no_echo;   ///< no-echo readings (mapped when no_echo_clears)
    core::Counter rejected;  ///< unknown sensor, non-finite range, echo outside [min, max]
    core::Counter pose_invalid;
    core::Counter particles_outside;  ///< particles that fell outside the grid window
    core::Counter patch_full;         ///< entries a full patch refused (free cells only)
  };

  /// Checks a configuration; false and a message naming the field otherwise. Start-up only.
  static bool validate(const UltrasonicConfig& config, std::string& error);

  /// `config` must have passed validate(). No allocation (fixed member storage, ~40 KiB).
  explicit UltrasonicIpfIsm(const UltrasonicConfig& config);

  /// Upper bound on the patch entries one reading writes at cell size `resolution_m`:
  /// N + floor(half_angle * R^2 / res^2) over the configured sensors, R their largest free
  /// radius (max_range_m, or no_echo_range_m when larger). Constant time per sensor.
  std::uint32_t max_cells_written(double resolution_m) const;

  /// Upper bound on the free spans one reading writes at cell size `resolution_m`: two a row
  /// (the blind zone splits a row) over the rows of the largest free radius, plus one a
  /// particle cell (a hole splits a span). The daemon reserves it in the patch (reserve()).
  std::uint32_t max_spans(double resolution_m) const;
  /// Grows `patch`'s span table to max_spans(resolution_m). Start-up only: allocates.
  void reserve(grid::IsmPatch& patch, double resolution_m) const {
    patch.reserve_spans(max_spans(resolution_m));
  }

  /// Maps one reading at `pose` into `patch` (appends; the caller resets it to config().layer
  /// before and fuses it after: one patch per reading). Entries (particle cells) and spans (free
  /// cells) cover distinct cells, so the caller may reset with distinct_cells = true. Cells outside `grid`'s window are not written.
  /// Cost: O(N + rows + free cells), see the header comment; no allocation. Returns the entries
  /// written.
  std::uint32_t insert(const sensor::RangeReading& reading, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, grid::IsmPatch& patch);

  const UltrasonicConfig& config() const { return config_; }
  const Counters& counters() const { return counters_; }

 private:
  static constexpr std::uint32_t kTableSlots = 2 * kMaxParticles;  // power of two, load <= 1/2
  struct Slot {
    std::int32_t i, j;
    std::uint32_t generation;  ///< slot is in use for the current reading iff == generation_
    std::uint32_t count;
  };
  /// Counts a particle in cell (i, j). Expected O(1) probes.
  void count(std::int32_t i, std::int32_t j);
  std::uint32_t hash(std::int32_t i, std::int32_t j) const;

  UltrasonicConfig config_;
  /// Per sensor, kGaussian: the standard normal CDF at -+half_angle / bearing_sigma.
  std::array<double, kMaxRangeSensors> cdf_lo_{}, cdf_span_{};
  std::array<Slot, kTableSlots> table_{};
  std::array<std::uint16_t, kMaxParticles> used_{};  ///< slots in use, in first-hit order
  /// The particle cells of the current reading, (row << 16 | column) from the window origin,
  /// sorted: the holes in the free spans.
  std::array<std::uint32_t, kMaxParticles> holes_{};
  std::uint32_t used_count_ = 0;
  std::uint32_t generation_ = 0;
  Counters counters_;
};

}  // namespace fg::ism
