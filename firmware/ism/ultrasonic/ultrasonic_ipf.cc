#include "ism/ultrasonic/ultrasonic_ipf.h"

#include <algorithm>
#include <cmath>

#include "core/math.h"
#include "grid/evidence.h"
#include "grid/log_odds.h"
#include "sensor/range_reading.h"

namespace fg::ism {
namespace {

constexpr double kMaxHalfAngleRad = core::deg_to_rad(80.0);  // the cone stays convex
constexpr double kMaxRangeLimitM = 10.0;

std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::uint64_t mix(std::uint64_t a, std::uint64_t b) {
  std::uint64_t s = a ^ b;
  return splitmix64(s);
}

/// xoshiro256** (Blackman & Vigna): 4 words of state, a few ns per draw, no heap.
class Xoshiro256 {
 public:
  explicit Xoshiro256(std::uint64_t key) {
    for (std::uint64_t& w : s_) w = splitmix64(key);
  }
  std::uint64_t next() {
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }
  /// Uniform in the open interval (0, 1): 53 bits, never 0 or 1 (the inverse CDF needs that).
  double open01() { return (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53; }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::array<std::uint64_t, 4> s_{};
};

/// Standard normal quantile, Acklam's rational approximation (relative error < 1.2e-9).
/// Constant time: rational polynomial in the centre (95 % of draws), one log + sqrt in the tails.
double normal_quantile(double p) {
  constexpr double a[] = {-3.969683028665376e+01, 2.209460984245205e+02,  -2.759285104469687e+02,
                          1.383577518672690e+02,  -3.066479806614716e+01, 2.506628277459239e+00};
  constexpr double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                          6.680131188771972e+01, -1.328068155288572e+01};
  constexpr double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                          -2.549732539343734e+00, 4.374664141464968e+00,  2.938163982698783e+00};
  constexpr double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                          3.754408661907416e+00};
  constexpr double kLow = 0.02425;
  auto tail = [&](double q) {
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
  };
  if (p < kLow) return tail(std::sqrt(-2.0 * std::log(p)));
  if (p > 1.0 - kLow) return -tail(std::sqrt(-2.0 * std::log(1.0 - p)));
  const double q = p - 0.5, r = q * q;
  return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
         (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
}

double normal_cdf(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

/// (cos x, sin x): Taylor series to degree 16 / 15 for |x| <= pi/2 (error < 1e-11, a few ns,
/// no call), libm beyond. A particle's angles are a bearing within the cone (<= 80 deg) plus a
/// small pose-yaw sample, so the series nearly always applies.
struct CosSin {
  double c, s;
};
/// Horner's rule in x2 over k[0] + k[1] x2 + ... (unrolled by the compiler).
template <std::size_t N>
double series(const std::array<double, N>& k, double x2) {
  double r = k[N - 1];
  for (std::size_t n = N - 1; n-- > 0;) r = r * x2 + k[n];
  return r;
}
constexpr std::array<double, 8> kSinSeries = {
    1.0,          -1.0 / 6,        1.0 / 120,        -1.0 / 5040,
    1.0 / 362880, -1.0 / 39916800, 1.0 / 6227020800, -1.0 / 1307674368000};
constexpr std::array<double, 9> kCosSeries = {1.0,
                                              -0.5,
                                              1.0 / 24,
                                              -1.0 / 720,
                                              1.0 / 40320,
                                              -1.0 / 3628800,
                                              1.0 / 479001600,
                                              -1.0 / 87178291200,
                                              1.0 / 20922789888000};

CosSin cos_sin(double x) {
  if (!(std::fabs(x) <= 0.5 * core::kPi)) return {std::cos(x), std::sin(x)};
  const double x2 = x * x;
  return {series(kCosSeries, x2), x * series(kSinSeries, x2)};
}

bool finite(double v) { return std::isfinite(v); }

std::string field(int k, const char* name) {
  return "ultrasonic: sensors[" + std::to_string(k) + "]." + name;
}

/// Lower Cholesky factor of a symmetric positive semi-definite 3x3 (x, y, yaw) block; a
/// non-positive pivot leaves its column zero (a degenerate direction is sampled as exact).
struct Chol3 {
  double l00 = 0, l10 = 0, l11 = 0, l20 = 0, l21 = 0, l22 = 0;
};
Chol3 cholesky3(double s00, double s10, double s11, double s20, double s21, double s22) {
  Chol3 l;
  l.l00 = std::sqrt(std::max(s00, 0.0));
  if (l.l00 > 0.0) l.l10 = s10 / l.l00, l.l20 = s20 / l.l00;
  l.l11 = std::sqrt(std::max(s11 - l.l10 * l.l10, 0.0));
  if (l.l11 > 0.0) l.l21 = (s21 - l.l20 * l.l10) / l.l11;
  l.l22 = std::sqrt(std::max(s22 - l.l20 * l.l20 - l.l21 * l.l21, 0.0));
  return l;
}

}  // namespace

bool UltrasonicIpfIsm::validate(const UltrasonicConfig& c, std::string& error) {
  if (c.sensor_count < 1 || c.sensor_count > kMaxRangeSensors) {
    error = "ultrasonic: sensor_count " + std::to_string(c.sensor_count) + " not in 1.." +
            std::to_string(kMaxRangeSensors);
    return false;
  }
  if (c.particles < 1 || c.particles > kMaxParticles) {
    error = "ultrasonic: particles " + std::to_string(c.particles) + " not in 1.." +
            std::to_string(kMaxParticles);
    return false;
  }
  if (c.layer < 0 || c.layer >= grid::kMaxLayers) {
    error = "ultrasonic: layer not in 0..7";
    return false;
  }
  if (!(c.p_occ > 0.5 && c.p_occ < 1.0) || !(c.p_free > 0.0 && c.p_free < 0.5)) {
    error = "ultrasonic: need 0 < p_free < 0.5 < p_occ < 1";
    return false;
  }
  if (!(c.free_margin_sigma >= 0.0 && finite(c.free_margin_sigma))) {
    error = "ultrasonic: free_margin_sigma must be finite and >= 0";
    return false;
  }
  if (!(c.inject_share >= 0.0 && c.inject_share <= 1.0)) {
    error = "ultrasonic: inject_share not in [0, 1]";
    return false;
  }
  if (!(c.jitter_m >= 0.0 && c.jitter_m <= 1.0)) {
    error = "ultrasonic: jitter_m not in [0, 1] m";
    return false;
  }
  for (int k = 0; k < c.sensor_count; ++k) {
    const RangeSensorModel& s = c.sensors[static_cast<std::size_t>(k)];
    if (!finite(s.mount.x_m) || !finite(s.mount.y_m) || !finite(s.mount.yaw_rad)) {
      error = field(k, "mount") + " must be finite";
      return false;
    }
    if (!(s.half_angle_rad > 0.0 && s.half_angle_rad <= kMaxHalfAngleRad)) {
      error = field(k, "half_angle_rad") + " not in (0, 80 deg]";
      return false;
    }
    if (!(s.min_range_m >= 0.0) || !(s.max_range_m > s.min_range_m) ||
        !(s.max_range_m <= kMaxRangeLimitM)) {
      error = field(k, "min_range_m / max_range_m") + ": need 0 <= min < max <= 10 m";
      return false;
    }
    if (!(s.sigma_range_abs_m >= 0.0 && finite(s.sigma_range_abs_m)) ||
        !(s.sigma_range_rel >= 0.0 && finite(s.sigma_range_rel))) {
      error = field(k, "sigma_range_abs_m / sigma_range_rel") + " must be finite and >= 0";
      return false;
    }
    if (s.bearing == BearingModel::kGaussian &&
        !(s.bearing_sigma_rad > 0.0 && finite(s.bearing_sigma_rad))) {
      error = field(k, "bearing_sigma_rad") + " must be > 0 for a Gaussian bearing";
      return false;
    }
    if (!(s.no_echo_range_m >= 0.0 && s.no_echo_range_m <= s.max_range_m)) {
      error = field(k, "no_echo_range_m") + " not in [0, max_range_m]";
      return false;
    }
  }
  return true;
}

UltrasonicIpfIsm::UltrasonicIpfIsm(const UltrasonicConfig& config) : config_(config) {
  if (config_.model == RangeModel::kFilter) {  // every weight 0: no particle yet
    const auto n = static_cast<std::size_t>(config_.sensor_count + 1) * config_.particles;
    sets_ = std::make_unique<Particle[]>(n);
    for (std::size_t k = 0; k < n; ++k) sets_[k] = {0.0, 0.0, 0.0};
  }
  for (int k = 0; k < config_.sensor_count; ++k) {
    const RangeSensorModel& s = config_.sensors[static_cast<std::size_t>(k)];
    if (s.bearing != BearingModel::kGaussian) continue;
    const double c = s.half_angle_rad / s.bearing_sigma_rad;
    cdf_lo_[static_cast<std::size_t>(k)] = normal_cdf(-c);
    cdf_span_[static_cast<std::size_t>(k)] = normal_cdf(c) - normal_cdf(-c);
  }
}

std::uint32_t UltrasonicIpfIsm::max_cells_written(double resolution_m) const {
  double free_cells = 0.0;
  for (int k = 0; k < config_.sensor_count; ++k) {
    const RangeSensorModel& s = config_.sensors[static_cast<std::size_t>(k)];
    free_cells = std::max(free_cells, std::floor(s.half_angle_rad * s.max_range_m * s.max_range_m /
                                                 (resolution_m * resolution_m)));
  }
  return config_.particles + static_cast<std::uint32_t>(free_cells);
}

std::uint32_t UltrasonicIpfIsm::max_spans(double resolution_m) const {
  double rows = 0.0;
  for (int k = 0; k < config_.sensor_count; ++k) {
    const RangeSensorModel& s = config_.sensors[static_cast<std::size_t>(k)];
    rows = std::max(
        rows, std::floor(2.0 * std::max(s.max_range_m, s.no_echo_range_m) / resolution_m) + 2.0);
  }
  return 2 * static_cast<std::uint32_t>(rows) + config_.particles;
}

std::uint32_t UltrasonicIpfIsm::hash(std::int32_t i, std::int32_t j) const {
  std::uint32_t h =
      static_cast<std::uint32_t>(i) * 0x9E3779B1u ^ static_cast<std::uint32_t>(j) * 0x85EBCA77u;
  h ^= h >> 15;
  return (h * 0x2C1B3C6Du >> 7) & (kTableSlots - 1);
}

void UltrasonicIpfIsm::count(std::int32_t i, std::int32_t j, double mass) {
  // At most N distinct cells in 2 kMaxParticles slots: the probe chain always ends.
  for (std::uint32_t h = hash(i, j);; h = (h + 1) & (kTableSlots - 1)) {
    Slot& s = table_[h];
    if (s.generation != generation_) {
      s = {i, j, generation_, mass};
      used_[used_count_++] = static_cast<std::uint16_t>(h);
      return;
    }
    if (s.i == i && s.j == j) {
      s.mass += mass;
      return;
    }
  }
}

template <typename Rng, typename SampleCone>
double UltrasonicIpfIsm::filter_update(int k, bool echo, double r, double ax, double ay,
                                       double axis, const grid::SemanticGrid& grid, Rng& rng,
                                       SampleCone&& sample_cone) {
  const RangeSensorModel& s = config_.sensors[static_cast<std::size_t>(k)];
  const std::uint32_t n = config_.particles;
  Particle* set = &sets_[static_cast<std::size_t>(k) * n];
  const grid::Lattice& lat = grid.lattice();
  const double inv_res = 1.0 / lat.resolution_m;
  auto inside = [&](double x, double y) {
    return grid.contains(static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) * inv_res)),
                         static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) * inv_res)));
  };
  // 1. Recycle what left the window, resample the rest (systematic: one uniform draw, N - M
  //    strata of the cumulative weight), roughen, inject M fresh particles of this cone.
  if (echo) {
    double total = 0.0;
    std::uint32_t recycled = 0;
    for (std::uint32_t q = 0; q < n; ++q) {
      Particle& p = set[q];
      if (p.w > 0.0 && !inside(p.x_m, p.y_m)) {
        p.w = 0.0;
        ++recycled;
      }
      total += p.w;
    }
    if (recycled != 0) counters_.recycled.inc(recycled);
    const auto fresh = static_cast<std::uint32_t>(std::lround(config_.inject_share * n));
    const std::uint32_t keep = total > 0.0 ? n - std::min(fresh, n) : 0;
    Particle* scratch = &sets_[static_cast<std::size_t>(config_.sensor_count) * n];
    const double step = total / static_cast<double>(std::max(keep, 1u));
    double next = step * rng.open01(), cumulative = 0.0;
    std::uint32_t src = 0;
    for (std::uint32_t q = 0; q < keep; ++q, next += step) {
      while (src + 1 < n && cumulative + set[src].w < next) cumulative += set[src++].w;
      const double jx = config_.jitter_m * normal_quantile(rng.open01());
      const double jy = config_.jitter_m * normal_quantile(rng.open01());
      scratch[q] = {set[src].x_m + jx, set[src].y_m + jy, 1.0};
    }
    for (std::uint32_t q = keep; q < n; ++q) {
      scratch[q].w = 1.0;
      sample_cone(rng, scratch[q].x_m, scratch[q].y_m);
    }
    std::copy(scratch, scratch + n, set);
  }
  // 2. Weights by the analytic sensor model from the mean pose (the machine's motion since the
  //    last reading is in that pose), normalised to a mean of 1 (no underflow over long runs).
  //    The range's sigma is the sensor's alone (see sample_pose in insert()).
  const double sigma_r = s.sigma_range_abs_m + s.sigma_range_rel * r;
  const double inv_2var = 0.5 / (sigma_r * sigma_r + 1e-12);
  const double free_depth = echo ? r - config_.free_margin_sigma * std::sqrt(0.5 / inv_2var)
                                 : (s.no_echo_range_m > 0.0 ? s.no_echo_range_m : s.max_range_m);
  const double hit_gain = config_.p_occ / (1.0 - config_.p_occ) - 1.0;
  const double contradicted = config_.p_free / (1.0 - config_.p_free);
  const bool gaussian = s.bearing == BearingModel::kGaussian;
  const double inv_2bvar = gaussian ? 0.5 / (s.bearing_sigma_rad * s.bearing_sigma_rad) : 0.0;
  const double ux = std::cos(axis), uy = std::sin(axis);  // cone axis; edges' inward normals:
  const double nlx = std::sin(axis + s.half_angle_rad), nly = -std::cos(axis + s.half_angle_rad);
  const double nrx = -std::sin(axis - s.half_angle_rad), nry = std::cos(axis - s.half_angle_rad);
  const double reach = echo ? r + 4.0 * std::sqrt(0.5 / inv_2var) : free_depth;
  double total = 0.0, occupied = 0.0;
  for (std::uint32_t q = 0; q < n; ++q) {
    Particle& p = set[q];
    if (p.w <= 0.0) continue;
    const double dx = p.x_m - ax, dy = p.y_m - ay;
    const double along = ux * dx + uy * dy;
    if (along <= 0.0 || nlx * dx + nly * dy < 0.0 || nrx * dx + nry * dy < 0.0 ||
        dx * dx + dy * dy > reach * reach) {
      total += p.w;  // outside the cone or shadowed: no information
      continue;
    }
    const double d = std::sqrt(dx * dx + dy * dy);
    if (d < free_depth) {
      p.w *= contradicted;  // a surface here would have given a shorter echo
    } else if (echo) {
      double g = std::exp(-(d - r) * (d - r) * inv_2var);
      if (gaussian) {
        const double beta = std::atan2(ux * dy - uy * dx, along);
        g *= std::exp(-beta * beta * inv_2bvar);
      }
      if (g > 1e-3) {
        const auto i = static_cast<std::int64_t>(std::floor((p.x_m - lat.origin_x_m) * inv_res));
        const auto j = static_cast<std::int64_t>(std::floor((p.y_m - lat.origin_y_m) * inv_res));
        if (grid.contains(i, j)) {
          count(static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), p.w * g);
          occupied += p.w * g;
        }
      }
      p.w *= 1.0 + hit_gain * g;
    }
    total += p.w;
  }
  if (total > 0.0) {
    const double scale = static_cast<double>(n) / total;
    for (std::uint32_t q = 0; q < n; ++q) set[q].w *= scale;
  }
  return occupied;
}

std::uint32_t UltrasonicIpfIsm::insert(const sensor::RangeReading& reading,
                                       const pose::PoseEstimate& pose,
                                       const grid::SemanticGrid& grid, grid::IsmPatch& patch) {
  if (reading.sensor >= config_.sensor_count) {
    counters_.rejected.inc();
    return 0;
  }
  const RangeSensorModel& s = config_.sensors[reading.sensor];
  const bool echo = reading.valid;
  if (echo && !(finite(reading.range_m) && reading.range_m >= s.min_range_m &&
                reading.range_m <= s.max_range_m)) {
    counters_.rejected.inc();
    return 0;
  }
  if (!pose.valid) {
    counters_.pose_invalid.inc();
    return 0;
  }
  if (!echo) {
    counters_.no_echo.inc();
    if (!config_.no_echo_clears) return 0;
  } else {
    counters_.readings.inc();
  }

  // Pose in the plane (roll and pitch are not modelled) and its (x, y, yaw) uncertainty.
  const pose::PoseCovariance& cov = pose.covariance;
  Chol3 l;
  double sigma_pos_m = 0.0, sigma_yaw_rad = 0.0;
  if (config_.sample_pose) {
    l = cholesky3(cov(0, 0), cov(1, 0), cov(1, 1), cov(5, 0), cov(5, 1), cov(5, 5));
    const double half_tr = 0.5 * (cov(0, 0) + cov(1, 1));
    const double dev = std::hypot(0.5 * (cov(0, 0) - cov(1, 1)), cov(1, 0));
    sigma_yaw_rad = std::sqrt(std::max(cov(5, 5), 0.0));
    // Sensor-origin std bound: largest xy eigenvalue plus the mount lever swung by the yaw.
    sigma_pos_m = std::sqrt(std::max(half_tr + dev, 0.0)) +
                  std::hypot(s.mount.x_m, s.mount.y_m) * sigma_yaw_rad;
    if (!finite(sigma_pos_m) || !finite(l.l20 + l.l21 + l.l22)) {
      counters_.pose_invalid.inc();
      return 0;
    }
  }
  const double bx = pose.pose.position.x(), by = pose.pose.position.y(), yaw = pose.pose.yaw_rad;
  const double cy = std::cos(yaw), sy = std::sin(yaw);
  const double ax = bx + cy * s.mount.x_m - sy * s.mount.y_m;  // mount point, mean pose
  const double ay = by + sy * s.mount.x_m + cy * s.mount.y_m;
  const double axis = yaw + s.mount.yaw_rad;
  const double axis_c = std::cos(axis), axis_s = std::sin(axis);

  const bool log_odds =
      grid.spec().layers[static_cast<std::size_t>(config_.layer)].kind == grid::LayerKind::kLogOdds;
  std::uint32_t written = 0, full = 0;
  auto add = [&](std::int64_t i, std::int64_t j, double p) {  // a particle cell, p > 0.5
    const bool ok = log_odds ? patch.add(i, j, grid::to_prob_u8(p))
                             : patch.add(i, j, grid::to_mass(2.0 * p - 1.0, 0.0));
    written += ok;
    full += !ok;
  };
  const grid::ProbU8 free_p = grid::to_prob_u8(config_.p_free);
  const grid::Mass free_m = grid::to_mass(0.0, 1.0 - 2.0 * config_.p_free);
  auto add_free = [&](std::int64_t i_begin, std::int64_t i_end, std::int64_t j) {  // [begin, end)
    if (i_end <= i_begin) return;
    const bool ok = log_odds ? patch.add_span(i_begin, i_end, j, free_p)
                             : patch.add_span(i_begin, i_end, j, free_m);
    const auto n = static_cast<std::uint32_t>(i_end - i_begin);
    written += ok ? n : 0;
    full += ok ? 0 : n;
  };

  if (++generation_ == 0) {  // every 2^32 readings: stale stamps could alias, clear once
    for (Slot& slot : table_) slot.generation = 0;
    generation_ = 1;
  }
  used_count_ = 0;
  const grid::Lattice& lat = grid.lattice();
  const double inv_res = 1.0 / lat.resolution_m;
  const double r = reading.range_m;
  const double sigma_r = s.sigma_range_abs_m + s.sigma_range_rel * r;

  // ---- particles ----
  Xoshiro256 rng(mix(config_.seed, mix(reading.sensor, mix(0, reading.stamp_us))));
  const bool gaussian = s.bearing == BearingModel::kGaussian;
  const double lo = cdf_lo_[reading.sensor], span = cdf_span_[reading.sensor];
  // The filter's particles live in the grid's frame, where consecutive poses agree: the pose's
  // absolute uncertainty moves a whole set, not its particles against each other, so neither
  // its injected particles nor its weights sample it (the free-space margin still does).
  const bool jitter =
      config_.sample_pose && config_.model == RangeModel::kCone && (l.l00 + l.l11 + l.l22) > 0.0;
  // One particle of the one-reading cone model (kCone's every particle, kFilter's injected ones).
  auto sample_cone = [&](Xoshiro256& g, double& px, double& py) {
    const double rho = std::max(0.0, r + sigma_r * normal_quantile(g.open01()));
    double beta = gaussian ? s.bearing_sigma_rad * normal_quantile(lo + span * g.open01())
                           : s.half_angle_rad * (2.0 * g.open01() - 1.0);
    beta = std::clamp(beta, -s.half_angle_rad, s.half_angle_rad);  // quantile rounding only
    // Angles as rotations of the mean pose's (cos, sin): the sampled offsets are small.
    double ox = ax, oy = ay, turn = beta;
    if (jitter) {
      const double z0 = normal_quantile(g.open01()), z1 = normal_quantile(g.open01()),
                   z2 = normal_quantile(g.open01());
      const double dyaw = l.l20 * z0 + l.l21 * z1 + l.l22 * z2;
      const CosSin d = cos_sin(dyaw);
      const double c2 = cy * d.c - sy * d.s, s2 = sy * d.c + cy * d.s;  // yaw + dyaw
      ox = bx + l.l00 * z0 + c2 * s.mount.x_m - s2 * s.mount.y_m;
      oy = by + l.l10 * z0 + l.l11 * z1 + s2 * s.mount.x_m + c2 * s.mount.y_m;
      turn += dyaw;
    }
    const CosSin t = cos_sin(turn);  // axis + turn
    px = ox + rho * (axis_c * t.c - axis_s * t.s);
    py = oy + rho * (axis_s * t.c + axis_c * t.s);
  };
  double mass = 0.0;  // the echo's occupied mass in the table
  if (config_.model == RangeModel::kFilter) {
    mass = filter_update(reading.sensor, echo, r, ax, ay, axis, grid, rng, sample_cone);
  } else if (echo) {
    std::uint32_t outside = 0;
    for (std::uint32_t k = 0; k < config_.particles; ++k) {
      double px, py;
      sample_cone(rng, px, py);
      const auto i = static_cast<std::int64_t>(std::floor((px - lat.origin_x_m) * inv_res));
      const auto j = static_cast<std::int64_t>(std::floor((py - lat.origin_y_m) * inv_res));
      if (!grid.contains(i, j)) {
        ++outside;
        continue;
      }
      count(static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), 1.0);
    }
    if (outside != 0) counters_.particles_outside.inc(outside);
    mass = static_cast<double>(config_.particles);
  }
  if (echo && mass > 0.0) {
    const double per_mass = (config_.p_occ - 0.5) / mass;
    for (std::uint32_t u = 0; u < used_count_; ++u) {
      const Slot& slot = table_[used_[u]];
      const double p = 0.5 + per_mass * slot.mass;
      if (grid::to_prob_u8(p) == grid::kProbUnknown) continue;  // no information
      add(slot.i, slot.j, p);
    }
  }

  // ---- free annular sector, cells entirely inside (circumscribed disc), row spans ----
  const double k = config_.free_margin_sigma;
  const double margin = lat.resolution_m * 0.7071067811865476 + k * sigma_pos_m;
  const double half = s.half_angle_rad - k * sigma_yaw_rad;
  const double r_free =
      echo ? r - k * sigma_r : (s.no_echo_range_m > 0.0 ? s.no_echo_range_m : s.max_range_m);
  const double r_out = r_free - margin, r_in = s.min_range_m + margin;
  // Particle cells inside the free radius (also those written as no information) are holes in
  // the free spans: their keys (row << 16 | column from the window origin), sorted. Most
  // particles lie beyond the radius; the sort is O(N log N) at worst, no allocation.
  const std::int64_t wi0 = grid.window_i0(), wj0 = grid.window_j0();
  const double reach = r_out + lat.resolution_m;  // a cell wider than rounding at the edge
  std::uint32_t holes = 0;
  for (std::uint32_t u = 0; u < used_count_; ++u) {
    const Slot& slot = table_[used_[u]];
    const double dx = lat.origin_x_m + (slot.i + 0.5) * lat.resolution_m - ax;
    const double dy = lat.origin_y_m + (slot.j + 0.5) * lat.resolution_m - ay;
    if (dx * dx + dy * dy > reach * reach) continue;  // no free cell is that far out
    holes_[holes++] =
        static_cast<std::uint32_t>(slot.j - wj0) << 16 | static_cast<std::uint32_t>(slot.i - wi0);
  }
  std::sort(holes_.begin(), holes_.begin() + holes);
  std::uint32_t hole = 0;  // the first hole not in an earlier row
  if (half > 0.0 && r_out > r_in) {
    // Inward normals of the two cone edges: n . (c - a) >= margin keeps the disc inside.
    const double nlx = std::sin(axis + half), nly = -std::cos(axis + half);
    const double nrx = -std::sin(axis - half), nry = std::cos(axis - half);
    const std::int64_t side = grid.side();
    auto centre_index = [&](double x, double origin) { return (x - origin) * inv_res - 0.5; };
    const std::int64_t j_lo = std::max<std::int64_t>(
        wj0, static_cast<std::int64_t>(std::ceil(centre_index(ay - r_out, lat.origin_y_m))));
    const std::int64_t j_hi = std::min<std::int64_t>(
        wj0 + side - 1,
        static_cast<std::int64_t>(std::floor(centre_index(ay + r_out, lat.origin_y_m))));
    for (std::int64_t j = j_lo; j <= j_hi; ++j) {
      const double dy = lat.origin_y_m + (static_cast<double>(j) + 0.5) * lat.resolution_m - ay;
      const double w_out = std::sqrt(std::max(r_out * r_out - dy * dy, 0.0));
      double xl = ax - w_out, xr = ax + w_out;
      bool empty = false;
      auto half_plane = [&](double nx, double ny) {  // nx (x - ax) >= margin - ny dy
        const double rhs = margin - ny * dy;
        if (std::fabs(nx) < 1e-12) {
          empty = empty || rhs > 0.0;
        } else if (nx > 0.0) {
          xl = std::max(xl, ax + rhs / nx);
        } else {
          xr = std::min(xr, ax + rhs / nx);
        }
      };
      half_plane(nlx, nly);
      half_plane(nrx, nry);
      if (empty || xl > xr) continue;
      const std::int64_t i_lo = std::max<std::int64_t>(
          wi0, static_cast<std::int64_t>(std::ceil(centre_index(xl, lat.origin_x_m))));
      const std::int64_t i_hi = std::min<std::int64_t>(
          wi0 + side - 1, static_cast<std::int64_t>(std::floor(centre_index(xr, lat.origin_x_m))));
      // Blind zone: centres strictly inside the disc of radius r_in are skipped.
      std::int64_t skip_lo = 1, skip_hi = 0;
      if (dy * dy < r_in * r_in) {
        const double w_in = std::sqrt(r_in * r_in - dy * dy);
        skip_lo =
            static_cast<std::int64_t>(std::floor(centre_index(ax - w_in, lat.origin_x_m))) + 1;
        skip_hi = static_cast<std::int64_t>(std::ceil(centre_index(ax + w_in, lat.origin_x_m))) - 1;
      }
      // [i_lo, i_hi] without the blind zone is at most two intervals; particle cells split
      // them into spans.
      const auto row = static_cast<std::uint32_t>(j - wj0);
      while (hole < holes && holes_[hole] >> 16 < row) ++hole;
      auto free_interval = [&](std::int64_t a, std::int64_t b) {  // [a, b]
        std::int64_t begin = a;
        for (std::uint32_t h = hole; h < holes && holes_[h] >> 16 == row; ++h) {
          const std::int64_t i = wi0 + (holes_[h] & 0xFFFFu);
          if (i < begin) continue;
          if (i > b) break;
          add_free(begin, i, j);
          begin = i + 1;
        }
        add_free(begin, b + 1, j);
      };
      if (skip_lo > skip_hi || skip_hi < i_lo || skip_lo > i_hi) {
        free_interval(i_lo, i_hi);
      } else {
        free_interval(i_lo, skip_lo - 1);
        free_interval(skip_hi + 1, i_hi);
      }
    }
  }
  if (full != 0) counters_.patch_full.inc(full);
  return written;
}

}  // namespace fg::ism
