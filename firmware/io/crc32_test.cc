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

TEST(Crc32, ZerosAndPrefixGiveTheCrcOfAnyRange) {
  std::mt19937 rng(11);
  std::vector<std::uint8_t> data(5000);
  for (auto& b : data) b = static_cast<std::uint8_t>(rng());
  // crc32_zeros equals feeding zero bytes (the raw register is ~crc).
  const std::vector<std::uint8_t> zeros(4099, 0);
  for (std::uint32_t reg : {0u, 1u, 0xFFFFFFFFu, 0x12345678u}) {
    for (std::size_t n : {0u, 1u, 3u, 8u, 100u, 4099u}) {
      EXPECT_EQ(crc32_zeros(reg, n), ~crc32(zeros.data(), n, ~reg)) << reg << " " << n;
    }
  }
  // The CRC of [a, b) continued from s, from the prefix registers alone.
  std::vector<std::uint32_t> r(data.size());
  crc32_prefix(data.data(), data.size(), 0x5A5A5A5Au, r.data());
  for (int k = 0; k < 200; ++k) {
    const std::size_t a = rng() % (data.size() - 1);
    const std::size_t b = a + 1 + rng() % (data.size() - a - 1);
    const std::uint32_t s = rng();
    const std::uint32_t want = crc32(data.data() + a + 1, b - a, s);  // bytes a+1 .. b
    EXPECT_EQ(~(r[b] ^ crc32_zeros(r[a] ^ ~s, b - a)), want) << a << " " << b;
  }
}

}  // namespace
}  // namespace fg::io
