#include "grid/log_odds.h"

#include <gtest/gtest.h>

namespace fg::grid {
namespace {

TEST(LogOdds, HalfIsExactlyNoInformation) {
  const LogOddsTable t;
  EXPECT_EQ(t[kProbUnknown], 0);
  EXPECT_EQ(to_prob_u8(0.5), kProbUnknown);
  EXPECT_EQ(fuse_log_odds(1234, t[kProbUnknown], -3000, 3000), 1234);
}

TEST(LogOdds, TableMatchesLogitWithinQuantisation) {
  const LogOddsTable t;
  for (unsigned q = 1; q < 256; ++q) {
    const double p = q / 256.0;
    EXPECT_NEAR(t[static_cast<ProbU8>(q)] / kLogOddsScale, std::log(p / (1 - p)),
                0.5 / kLogOddsScale);
  }
  // Antisymmetric around 0.5: p and 1 - p cancel exactly.
  for (unsigned q = 1; q < 128; ++q)
    EXPECT_EQ(t[static_cast<ProbU8>(q)], -t[static_cast<ProbU8>(256 - q)]);
}

TEST(LogOdds, ClampsAndRoundTrips) {
  EXPECT_EQ(fuse_log_odds(2900, 500, -3000, 3000), 3000);
  EXPECT_EQ(fuse_log_odds(-2900, -500, -3000, 3000), -3000);
  for (double p : {0.12, 0.3, 0.5, 0.7, 0.97}) EXPECT_NEAR(to_probability(to_log_odds(p)), p, 1e-3);
}

}  // namespace
}  // namespace fg::grid
