#include "core/counter.h"

#include <gtest/gtest.h>

namespace fg::core {
namespace {

TEST(Counter, CountsAndSaturates) {
  Counter c;
  c.inc();
  c.inc(41);
  EXPECT_EQ(c.value(), 42u);
  c.inc(0xFFFFFFF0u);
  EXPECT_EQ(c.value(), 0xFFFFFFFFu);
  c.inc();
  EXPECT_EQ(c.value(), 0xFFFFFFFFu);
}

TEST(Counter, SaturatesToFieldWidth) {
  EXPECT_EQ(saturate_to_bits(70000, 16), 0xFFFFu);
  EXPECT_EQ(saturate_to_bits(12, 8), 12u);
  EXPECT_EQ(saturate_to_bits(300, 8), 255u);
}

}  // namespace
}  // namespace fg::core
