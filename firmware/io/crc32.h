// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320; the zlib/PNG/gzip checksum).
#pragma once

#include <cstddef>
#include <cstdint>

namespace fg::io {

/// Continues a CRC-32 over `n` bytes: crc32(b, crc32(a)) == crc32(a ++ b). Start with 0.
/// Cost: linear in n (slicing-by-8, ~1 byte per cycle); no allocation, static tables only.
std::uint32_t crc32(const void* data, std::size_t n, std::uint32_t crc = 0);

// The raw register (the running value before the final inversion; crc32() starts it at
// 0xFFFFFFFF) is linear over GF(2): reg(s, D) = reg(0, D) ^ crc32_zeros(s, |D|). With the raw
// registers R_a, R_b of one stream at offsets a < b, the CRC of any range [a, b) continued from
// any start s is R_b ^ crc32_zeros(R_a ^ s, b - a): the journal scan checks a candidate block in
// O(log n) instead of re-reading its bytes.

/// The raw register `reg` advanced over `n` zero bytes (reg * x^(8n) mod P). Cost: at most
/// 64 carry-less multiplications of 32 steps each; no allocation.
std::uint32_t crc32_zeros(std::uint32_t reg, std::uint64_t n);

/// Raw registers of a stream: out[k] = the register after data[0..k] (k < n), starting from
/// `reg`. Cost: one table step per byte; no allocation.
void crc32_prefix(const void* data, std::size_t n, std::uint32_t reg, std::uint32_t* out);

}  // namespace fg::io
