// Inverse particle filter ISM for ambiguous range sensors (paper III.A.3, Fig. 10; ultrasonic
// or IR cones). An echo says "the nearest reflector in the cone is at about r", not where in
// the cone. Two models (UltrasonicConfig::model, docs/ultrasonic.md):
//
// ## kFilter (default): a Sequential Importance Resampling filter (Korthals et al. 2016)
// Each sensor keeps a set of N particles, hypothesised surface points in the grid's (odom)
// frame, that persist across its readings: the machine's motion moves them in the sensor frame
// (each reading is seen from its own pose). Per echo at range r, in fixed memory and O(N):
//   1. resample the carried weights (systematic, one draw) into N - M particles, each roughened
//      by N(0, jitter_m), and inject M = inject_share N fresh ones drawn from this reading's
//      cone (the kCone sampler below): the filter recovers from a surface it has not seen yet.
//      Particles whose cell left the grid window carry no weight (recycled); with none alive
//      all N are fresh.
//   2. weight every particle by the analytic sensor model, seen from the mean pose: inside the
//      cone at range d, L = 1 + (odds(p_occ) - 1) g, g = exp(-(d - r)^2 / 2 sigma_r(r)^2) (times
//      exp(-beta^2 / 2 bearing_sigma^2) with a Gaussian bearing); nearer than
//      r - free_margin_sigma sigma_r the particle contradicts the echo: L = odds(p_free);
//      outside the cone or shadowed, L = 1 (no information). The pose's absolute uncertainty is
//      not sampled here nor in the injected particles: consecutive poses in the grid's frame
//      agree, an offset moves the whole set (measured: with it, the HIL drive's peaks trailed
//      the posts by 0.35-0.65 m). A no-echo reading weights the cone up to its free depth by
//      odds(p_free) and neither resamples nor injects: its weights are carried to the next reading.
//   3. embed the density: the echo's reflector is one of the particles near r; cell c gets
//      p = 0.5 + (p_occ - 0.5) share(c), share(c) = sum_{i in c} w_i g_i / sum_i w_i g_i (the
//      posterior that the reflector is in c). One echo is one detection of evidence, as in
//      kCone, but concentrated where the readings of the past agree.
//
// ## kCone (the baseline): a one-reading Monte-Carlo cone model
// N particles drawn independently for every reading and forgotten after it:
//   range    rho  ~ N(r, sigma_r(r)),  sigma_r(r) = sigma_range_abs_m + sigma_range_rel * r;
//   bearing  beta ~ uniform on [-half_angle, half_angle], or N(0, bearing_sigma) truncated to it
//            (inverse CDF: constant time, no rejection loop);
//   pose     (dx, dy, dyaw) = L z, L the Cholesky factor of the (x, y, yaw) block of the pose
//            covariance (when sample_pose), z ~ N(0, I).
// A particle lands at s + rho (cos, sin)(yaw + dyaw + mount_yaw + beta), s the mount point of the
// sampled pose. Particles are counted per cell in a fixed open-addressing table, and
//   p(cell) = 0.5 + (p_occ - 0.5) * count(cell) / N
// (mass normalisation: one echo's evidence, sum over cells of (p - 0.5), is p_occ - 0.5
// whatever the cone width or cell size; normalising by the densest cell instead would count
// one echo as ~2 theta r / res detections). Cells whose quantised p is 0.5 carry no
// information and are not written.
//
// ## Free space (both models)
// Cells ENTIRELY inside the annular sector min_range <= d <= r - free_margin_sigma * sigma_r(r),
// |bearing| <= half_angle, seen from the mean pose and shrunk by free_margin_sigma times the
// pose's position / yaw standard deviation, get p_free, except cells holding particles of the
// reading's occupied mass. "Entirely" (the cell's circumscribed disc inside) means the cell of
// a reflector at range >= r - margin is never freed. No echo: the same sector out to
// no_echo_range_m (0: max_range_m) when no_echo_clears (a soft or angled target can swallow the
// echo). Evidence layers get m(O) = 2p - 1 on particle cells and m(F) = 1 - 2 p_free on free
// cells.
//
// ## Cost (per reading, bounded by construction; no allocation)
// kCone: O(N) for the particles (up to five inverse normal CDFs, one table probe chain each:
// the table is 2 kMaxParticles slots, load <= 1/2). kFilter: O(N) for the resampling (two
// inverse CDFs a particle), M cone draws, and O(N) for the weights (a sqrt, two dot products,
// an exp near r). Both: O(N log N) worst case to sort the particle cells (the holes of the
// free spans), plus O(rows + holes) for the sector: the free cells are row spans (add_span,
// fused 8 cells per vector operation), not entries. Entries (particle cells) <= N; spans <=
// max_spans(res) = 2 rows + N, which the daemon reserves. Cells written <= max_cells_written(res)
// = N + floor(half_angle * R^2 / res^2), R the largest free radius. A full span table loses free
// cells only (counted). Memory: ~44 KiB fixed, plus kFilter's particle sets, allocated at
// construction: (sensor_count + 1) x N x 24 B (16 sensors x 1024: 408 KiB).
//
// ## Determinism
// The generator (xoshiro256**) is re-seeded for every reading from splitmix64(seed, sensor,
// stamp_us). kCone: the same reading gives the same patch bytes whatever was inserted before.
// kFilter: the same sequence of readings gives the same patches (replays and tests reproduce).
// Bit-identity across platforms assumes the same libm (log, sqrt, sincos, exp).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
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

enum class RangeModel : std::uint8_t {
  kFilter,  ///< SIR inverse particle filter: particle sets carried across readings
  kCone,    ///< one-reading Monte-Carlo cone model (the baseline)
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
  bool sample_pose = true;  ///< kCone: particles also sample the pose covariance (x, y, yaw)
  std::uint64_t seed = 0x5EED'F1E1'D6A1'D000ull;
  RangeModel model = RangeModel::kFilter;
  double inject_share = 0.2;  ///< kFilter: share of an echo's particles drawn fresh, [0, 1]
  double jitter_m = 0.02;     ///< kFilter: roughening of the resampled particles (1 sigma), >= 0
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
    core::Counter recycled;           ///< kFilter: particles dropped because they left the window
  };

  /// Checks a configuration; false and a message naming the field otherwise. Start-up only.
  static bool validate(const UltrasonicConfig& config, std::string& error);

  /// `config` must have passed validate(). Start-up only: kFilter allocates its particle sets
  /// here ((sensor_count + 1) x particles x 24 B); nothing allocates afterwards.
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
  /// before and fuses it after: one patch per reading). kFilter also updates the sensor's
  /// particle set (readings in time order; `grid`'s window recycles what left it). Entries
  /// (particle cells) and spans (free cells) cover distinct cells, so the caller may reset with
  /// distinct_cells = true. Cells outside `grid`'s window are not written. Cost: O(N + rows + free
  /// cells), see the header comment; no allocation. Returns the entries written.
  std::uint32_t insert(const sensor::RangeReading& reading, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, grid::IsmPatch& patch);

  const UltrasonicConfig& config() const { return config_; }
  const Counters& counters() const { return counters_; }

  /// kFilter: a hypothesised surface point in the grid's frame and its weight (0: none).
  struct Particle {
    double x_m, y_m, w;
  };
  /// kFilter: sensor `sensor`'s particle set (config().particles entries); empty for kCone.
  const Particle* particles(int sensor) const {
    return sets_ ? &sets_[static_cast<std::size_t>(sensor) * config_.particles] : nullptr;
  }

 private:
  static constexpr std::uint32_t kTableSlots = 2 * kMaxParticles;  // power of two, load <= 1/2
  struct Slot {
    std::int32_t i, j;
    std::uint32_t generation;  ///< slot is in use for the current reading iff == generation_
    double mass;               ///< kCone: particles; kFilter: sum of w g
  };
  /// Adds a particle's `mass` to cell (i, j). Expected O(1) probes.
  void count(std::int32_t i, std::int32_t j, double mass);
  /// kFilter, step 1 (resample, roughen, inject) and 2 (weights) of one reading of sensor `k`;
  /// the echo's particle cells are counted in the table. `sample_cone(rng, x, y)` draws one
  /// cone particle. Returns the occupied mass counted (0: none near the echo).
  template <typename Rng, typename SampleCone>
  double filter_update(int k, bool echo, double r, double ax, double ay, double axis,
                       const grid::SemanticGrid& grid, Rng& rng, SampleCone&& sample_cone);
  std::uint32_t hash(std::int32_t i, std::int32_t j) const;

  UltrasonicConfig config_;
  /// Per sensor, kGaussian: the standard normal CDF at -+half_angle / bearing_sigma.
  std::array<double, kMaxRangeSensors> cdf_lo_{}, cdf_span_{};
  std::array<Slot, kTableSlots> table_{};
  std::array<std::uint16_t, kMaxParticles> used_{};  ///< slots in use, in first-hit order
  /// The particle cells of the current reading, (row << 16 | column) from the window origin,
  /// sorted: the holes in the free spans.
  std::array<std::uint32_t, kMaxParticles> holes_{};
  /// kFilter: sensor_count sets of N particles, then N of resampling scratch.
  std::unique_ptr<Particle[]> sets_;
  std::uint32_t used_count_ = 0;
  std::uint32_t generation_ = 0;
  Counters counters_;
};

}  // namespace fg::ism
