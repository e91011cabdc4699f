// Dempster-Shafer evidence on the frame {Occupied, Free} in fixed point, with the conflict K of
// each combination (the channel that shows contradicting ISMs, Fig. 9 of the paper).
#pragma once

#include <cstdint>

namespace fg::grid {

/// Masses in units of 1/65535: m(O) = o, m(F) = f, m(Theta) = kMassOne - o - f (implicit).
inline constexpr std::uint32_t kMassOne = 65535;

struct Mass {
  std::uint16_t o = 0;
  std::uint16_t f = 0;
  constexpr std::uint32_t theta() const { return kMassOne - o - f; }
};

/// A cell of an evidence layer: its masses and its recent conflict, an exponential average of
/// the conflict K of its combinations, k' = k + (K - k) / 8, also in units of 1/65535: a cell
/// where two ISMs keep contradicting each other (a tramline, Fig. 9) settles near their K,
/// while everyday noise (small K) keeps it low instead of adding up over time.
struct EvidenceCell {
  Mass m;
  std::uint16_t k = 0;
};

/// The vacuous mass (total ignorance, m(Theta) = 1): combining with it changes nothing.
inline constexpr Mass kVacuous{0, 0};

/// Nearest fixed-point mass to (o, f) in [0, 1] with o + f <= 1. ISM side, not per cell.
Mass to_mass(double o, double f);

/// Dempster's rule m = a (+) b. `conflict` receives K = m_a(O) m_b(F) + m_a(F) m_b(O).
/// Masses are rounded down so o + f never exceeds one; error <= 1/65535 each. With total
/// conflict (K = 1) the rule is undefined: `a` is returned unchanged and K reported as 1.
/// Constant time, integer only.
Mass combine(const Mass& a, const Mass& b, std::uint16_t& conflict);

/// Combines b into a cell and updates its recent conflict. Constant time.
void combine_into(EvidenceCell& cell, const Mass& b);

/// Pignistic probability of Occupied: BetP(O) = m(O) + m(Theta) / 2, in [0, 1].
inline double pignistic_occupied(const Mass& m) {
  return (static_cast<double>(m.o) + 0.5 * static_cast<double>(m.theta())) / kMassOne;
}

}  // namespace fg::grid
