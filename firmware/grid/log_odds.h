// Fixed-point log-odds (Eq. 1 of the paper in log form) and the lookup table that turns an
// inverse-sensor-model probability into an increment without log/exp in the cycle.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

namespace fg::grid {

/// Log-odds are int16 in units of 1/1024: +-32 covers probabilities 1e-14 .. 1 - 1e-14.
inline constexpr double kLogOddsScale = 1024.0;

/// An ISM probability quantised to a byte: p = q / 256, q in 1..255. q = 128 is exactly 0.5,
/// which Eq. 1 turns into a zero increment: "no information" changes nothing.
using ProbU8 = std::uint8_t;
inline constexpr ProbU8 kProbUnknown = 128;

/// Nearest ProbU8 to p (clamped to 1..255). Start-up / ISM side, not per cell.
inline ProbU8 to_prob_u8(double p) {
  const double q = std::round(p * 256.0);
  return static_cast<ProbU8>(q < 1.0 ? 1.0 : (q > 255.0 ? 255.0 : q));
}

/// Fixed-point log-odds of probability p (clamped away from 0 and 1).
inline std::int16_t to_log_odds(double p) {
  const double eps = 1e-9;
  const double c = p < eps ? eps : (p > 1.0 - eps ? 1.0 - eps : p);
  const double l = std::round(std::log(c / (1.0 - c)) * kLogOddsScale);
  return static_cast<std::int16_t>(l < -32767.0 ? -32767.0 : (l > 32767.0 ? 32767.0 : l));
}

/// Probability of a fixed-point log-odds value. Queries and tests only: uses exp.
inline double to_probability(std::int16_t l) {
  return 1.0 / (1.0 + std::exp(-static_cast<double>(l) / kLogOddsScale));
}

/// Increment table logit(q / 256) for every ProbU8: 512 bytes, built once at start-up.
class LogOddsTable {
 public:
  LogOddsTable() {
    table_[0] = to_log_odds(1.0 / 256.0);  // q = 0 is treated as the most certain "free"
    for (unsigned q = 1; q < 256; ++q) table_[q] = to_log_odds(q / 256.0);
  }
  std::int16_t operator[](ProbU8 q) const { return table_[q]; }

 private:
  std::array<std::int16_t, 256> table_{};
};

/// The one table of the process (built on first use; the grid and the patches share it).
inline const LogOddsTable& log_odds_table() {
  static const LogOddsTable table;
  return table;
}

/// l + increment clamped to [lo, hi]. Constant time.
inline std::int16_t fuse_log_odds(std::int16_t l, std::int16_t increment, std::int16_t lo,
                                  std::int16_t hi) {
  const int sum = static_cast<int>(l) + static_cast<int>(increment);
  return static_cast<std::int16_t>(sum < lo ? lo : (sum > hi ? hi : sum));
}

}  // namespace fg::grid
