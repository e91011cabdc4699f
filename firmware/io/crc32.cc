#include "io/crc32.h"

#include <array>

namespace fg::io {
namespace {

using Tables = std::array<std::array<std::uint32_t, 256>, 8>;

constexpr Tables make_tables() {
  Tables t{};
  for (std::uint32_t b = 0; b < 256; ++b) {
    std::uint32_t c = b;
    for (int k = 0; k < 8; ++k) c = (c & 1u) != 0 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    t[0][b] = c;
  }
  for (std::size_t b = 0; b < 256; ++b) {
    for (std::size_t s = 1; s < 8; ++s) t[s][b] = (t[s - 1][b] >> 8) ^ t[0][t[s - 1][b] & 0xFFu];
  }
  return t;
}

constexpr Tables kTables = make_tables();

constexpr std::uint32_t kPoly = 0xEDB88320u;

// a * b mod P, bit-reflected (bit 31 is x^0), as zlib's multmodp.
constexpr std::uint32_t multmodp(std::uint32_t a, std::uint32_t b) {
  std::uint32_t m = 1u << 31, p = 0;
  for (;;) {
    if ((a & m) != 0) {
      p ^= b;
      if ((a & (m - 1)) == 0) break;
    }
    m >>= 1;
    b = (b & 1u) != 0 ? (b >> 1) ^ kPoly : b >> 1;
  }
  return p;
}

// kX2n[k] = x^(2^k) mod P. The powers cycle (the field is finite), 64 cover any 64-bit length.
constexpr std::array<std::uint32_t, 64> make_powers() {
  std::array<std::uint32_t, 64> v{};
  std::uint32_t p = 1u << 30;  // x^1
  for (auto& e : v) {
    e = p;
    p = multmodp(p, p);
  }
  return v;
}

constexpr std::array<std::uint32_t, 64> kX2n = make_powers();

}  // namespace

std::uint32_t crc32(const void* data, std::size_t n, std::uint32_t crc) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  std::uint32_t c = ~crc;
  while (n >= 8) {
    const std::uint32_t lo =
        c ^ (static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
             static_cast<std::uint32_t>(p[2]) << 16 | static_cast<std::uint32_t>(p[3]) << 24);
    c = kTables[7][lo & 0xFFu] ^ kTables[6][(lo >> 8) & 0xFFu] ^ kTables[5][(lo >> 16) & 0xFFu] ^
        kTables[4][lo >> 24] ^ kTables[3][p[4]] ^ kTables[2][p[5]] ^ kTables[1][p[6]] ^
        kTables[0][p[7]];
    p += 8;
    n -= 8;
  }
  while (n-- > 0) c = kTables[0][(c ^ *p++) & 0xFFu] ^ (c >> 8);
  return ~c;
}

std::uint32_t crc32_zeros(std::uint32_t reg, std::uint64_t n) {
  // x^(8n) = product of x^(2^(k+3)) over the set bits k of n.
  for (unsigned k = 3; n != 0 && k < 64; ++k, n >>= 1) {
    if ((n & 1u) != 0) reg = multmodp(kX2n[k], reg);
  }
  return reg;
}

void crc32_prefix(const void* data, std::size_t n, std::uint32_t reg, std::uint32_t* out) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  for (std::size_t k = 0; k < n; ++k) {
    reg = kTables[0][(reg ^ p[k]) & 0xFFu] ^ (reg >> 8);
    out[k] = reg;
  }
}

}  // namespace fg::io
