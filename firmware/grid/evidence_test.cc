#include "grid/evidence.h"

#include <gtest/gtest.h>

#include <random>

namespace fg::grid {
namespace {

struct RefMass {
  double o, f, t;
};

/// Double-precision Dempster's rule, the reference the fixed point is held against.
RefMass reference(const RefMass& a, const RefMass& b, double& k) {
  k = a.o * b.f + a.f * b.o;
  const double n = 1.0 - k;
  return {(a.o * b.o + a.o * b.t + a.t * b.o) / n, (a.f * b.f + a.f * b.t + a.t * b.f) / n,
          a.t * b.t / n};
}

RefMass to_ref(const Mass& m) {
  return {m.o / double(kMassOne), m.f / double(kMassOne), m.theta() / double(kMassOne)};
}

Mass random_mass(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double o = u(rng), f = u(rng) * (1.0 - o);
  return to_mass(o, f);
}

TEST(Dempster, MatchesDoubleReferenceWithinQuantisation) {
  std::mt19937 rng(3);
  for (int n = 0; n < 20000; ++n) {
    const Mass a = random_mass(rng), b = random_mass(rng);
    double k_ref = 0;
    const RefMass want = reference(to_ref(a), to_ref(b), k_ref);
    if (k_ref > 0.999) continue;  // near-total conflict amplifies quantisation: tested below
    std::uint16_t k = 0;
    const Mass got = combine(a, b, k);
    const RefMass g = to_ref(got);
    // The inputs are exact fixed-point values, so the only error is the final rounding down:
    // less than one unit (measured: at most 1.000 over the whole range of K).
    const double tol = 1.0 / kMassOne + 1e-12;
    ASSERT_NEAR(g.o, want.o, tol);
    ASSERT_NEAR(g.f, want.f, tol);
    ASSERT_NEAR(k / double(kMassOne), k_ref, 1.0 / kMassOne);
    ASSERT_LE(std::uint32_t{got.o} + got.f, kMassOne);
  }
}

TEST(Dempster, ConflictIsInTheUnitIntervalAndTracksRecentCombinations) {
  std::mt19937 rng(4);
  EvidenceCell cell;
  for (int n = 0; n < 5000; ++n) {
    const Mass b = random_mass(rng);
    const EvidenceCell before = cell;
    std::uint16_t k = 0;
    combine(before.m, b, k);
    combine_into(cell, b);
    // K of each combination against the reference, so K in [0, 1] is checked, not assumed.
    double k_ref = 0;
    reference(to_ref(before.m), to_ref(b), k_ref);
    ASSERT_GE(k_ref, -1e-12);
    ASSERT_LE(k_ref, 1.0 + 1e-12);
    ASSERT_NEAR(k / double(kMassOne), k_ref, 1.0 / kMassOne);
    // The recent conflict moves towards K and never past it.
    ASSERT_LE(std::min(before.k, k), cell.k);
    ASSERT_GE(std::max(before.k, k), cell.k);
    ASSERT_LE(std::uint32_t{cell.m.o} + cell.m.f, kMassOne);
  }
  // Everyday small conflicts do not add up: 200 combinations with K ~ 0.05 stay near 0.05.
  EvidenceCell quiet;
  for (int n = 0; n < 200; ++n) {
    combine_into(quiet, to_mass(0.25, 0.0));
    combine_into(quiet, to_mass(0.0, 0.2));
  }
  EXPECT_LT(quiet.k / double(kMassOne), 0.2);
}

TEST(Dempster, VacuousMassIsTheIdentity) {
  std::mt19937 rng(5);
  for (int n = 0; n < 5000; ++n) {
    const Mass a = random_mass(rng);
    std::uint16_t k = 1;
    const Mass left = combine(a, kVacuous, k);
    EXPECT_EQ(k, 0);
    const Mass right = combine(kVacuous, a, k);
    ASSERT_EQ(left.o, a.o);
    ASSERT_EQ(left.f, a.f);
    ASSERT_EQ(right.o, a.o);
    ASSERT_EQ(right.f, a.f);
  }
}

TEST(Dempster, TotalConflictKeepsCellAndReportsOne) {
  const Mass occupied{static_cast<std::uint16_t>(kMassOne), 0};
  const Mass free{0, static_cast<std::uint16_t>(kMassOne)};
  std::uint16_t k = 0;
  const Mass m = combine(occupied, free, k);
  EXPECT_EQ(k, kMassOne);
  EXPECT_EQ(m.o, occupied.o);
  EvidenceCell cell{occupied, 0};
  combine_into(cell, free);
  EXPECT_EQ(cell.k, (kMassOne + 7) / 8);  // one eighth of the way to K = 1
  for (int n = 0; n < 200; ++n) combine_into(cell, free);
  EXPECT_EQ(cell.k, kMassOne);  // a constant K is reached exactly
  EXPECT_EQ(cell.m.o, occupied.o);
}

TEST(Dempster, ContradictingSourcesRaiseConflict) {
  // Ground-plane ISM says occupied, crop-plane ISM says free (a tramline, Fig. 9).
  EvidenceCell cell;
  for (int n = 0; n < 40; ++n) {  // the two ISMs keep disagreeing: conflict settles high
    combine_into(cell, to_mass(0.7, 0.0));
    combine_into(cell, to_mass(0.0, 0.7));
  }
  EvidenceCell agreeing;  // both planes say occupied: no conflict
  for (int n = 0; n < 40; ++n) {
    combine_into(agreeing, to_mass(0.7, 0.0));
    combine_into(agreeing, to_mass(0.6, 0.0));
  }
  EXPECT_GT(cell.k / double(kMassOne), 0.4);
  EXPECT_EQ(agreeing.k, 0);
  EXPECT_NEAR(pignistic_occupied(cell.m), 0.5, 0.05);
}

}  // namespace
}  // namespace fg::grid
