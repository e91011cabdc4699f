#include "io/crc32.h"

#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <vector>

namespace fg::io {
namespace {

TEST(Crc32, CheckValue) {
  const char* s = "123456789";
  EXPECT_EQ(crc32(s, std::strlen(s)), 0xCBF43926u);  // the catalogue's check value
  EXPECT_EQ(crc32(s, 0), 0u);
}

TEST(Crc32, IncrementalEqualsWholeAndMatchesBitwiseReference) {
  std::mt19937 rng(7);
  std::vector<std::uint8_t> data(1000);
  for (auto& b : data) b = static_cast<std::uint8_t>(rng());
  std::uint32_t ref = 0xFFFFFFFFu;
  for (std::uint8_t b : data) {
    ref ^= b;
    for (int k = 0; k < 8; ++k) ref = (ref & 1u) ? 0xEDB88320u ^ (ref >> 1) : ref >> 1;
  }
  ref = ~ref;
  EXPECT_EQ(crc32(data.data(), data.size()), ref);
  for (std::size_t cut : {0u, 1u, 7u, 8u, 9u, 500u, 999u}) {
    EXPECT_EQ(crc32(data.data() + cut, data.size() - cut, crc32(data.data(), cut)), ref) << cut;
  }
}

}  // namespace
}  // namespace fg::io
