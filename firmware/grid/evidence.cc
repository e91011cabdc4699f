#include "grid/evidence.h"

#include <cmath>

namespace fg::grid {

Mass to_mass(double o, double f) {
  auto q = [](double v) {
    const double r = std::round((v < 0.0 ? 0.0 : (v > 1.0 ? 1.0 : v)) * kMassOne);
    return static_cast<std::uint32_t>(r);
  };
  std::uint32_t mo = q(o);
  std::uint32_t mf = q(f);
  if (mo + mf > kMassOne) mf = kMassOne - mo;
  return {static_cast<std::uint16_t>(mo), static_cast<std::uint16_t>(mf)};
}

Mass combine(const Mass& a, const Mass& b, std::uint16_t& conflict) {
  const std::uint64_t ao = a.o, af = a.f, at = a.theta();
  const std::uint64_t bo = b.o, bf = b.f, bt = b.theta();
  const std::uint64_t clash = ao * bf + af * bo;  // units of 1/65535^2
  const std::uint64_t num_o = ao * bo + ao * bt + at * bo;
  const std::uint64_t num_f = af * bf + af * bt + at * bf;
  const std::uint64_t denom = num_o + num_f + at * bt;  // = 65535^2 - clash
  conflict = static_cast<std::uint16_t>((clash + kMassOne / 2) / kMassOne);
  if (denom == 0) {
    conflict = static_cast<std::uint16_t>(kMassOne);
    return a;
  }
  return {static_cast<std::uint16_t>(num_o * kMassOne / denom),
          static_cast<std::uint16_t>(num_f * kMassOne / denom)};
}

void combine_into(EvidenceCell& cell, const Mass& b) {
  std::uint16_t conflict = 0;
  cell.m = combine(cell.m, b, conflict);
  // k' = k + (K - k) / 8, rounded towards K so a constant K is reached exactly.
  const int k = cell.k;
  const int delta = static_cast<int>(conflict) - k;
  const int step = delta >= 0 ? (delta + 7) / 8 : -((-delta + 7) / 8);
  cell.k = static_cast<std::uint16_t>(k + step);
}

}  // namespace fg::grid
