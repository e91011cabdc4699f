#include "io/spsc_ring.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <thread>

namespace fg::io {
namespace {

TEST(SpscRing, FifoAndFull) {
  SpscRing<std::uint64_t> r(4);
  std::uint64_t v = 0;
  EXPECT_FALSE(r.pop(v));
  for (std::uint64_t k = 0; k < 4; ++k) EXPECT_TRUE(r.push(k));
  EXPECT_FALSE(r.push(99));
  EXPECT_EQ(r.free_slots(), 0u);
  for (std::uint64_t k = 0; k < 4; ++k) {
    ASSERT_TRUE(r.pop(v));
    EXPECT_EQ(v, k);
  }
  EXPECT_FALSE(r.pop(v));
  EXPECT_EQ(r.free_slots(), 4u);
}

TEST(SpscRing, TwoThreadsSeeEveryItemInOrder) {
  SpscRing<std::uint64_t> r(256);
#ifdef NDEBUG
  constexpr std::uint64_t kN = 2'000'000;
#else
  constexpr std::uint64_t kN = 200'000;  // sanitizer builds: ~10x slower per item
#endif
  // Yield on an empty / full ring: on a loaded 2-core machine a spinning peer would otherwise
  // starve the other thread for whole time slices.
  std::thread consumer([&] {
    std::uint64_t expect = 0, v = 0;
    while (expect < kN) {
      if (r.pop(v)) {
        ASSERT_EQ(v, expect);
        ++expect;
      } else {
        std::this_thread::yield();
      }
    }
  });
  for (std::uint64_t k = 0; k < kN;) {
    if (r.push(k)) {
      ++k;
    } else {
      std::this_thread::yield();
    }
  }
  consumer.join();
}

}  // namespace
}  // namespace fg::io
