// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320; the zlib/PNG/gzip checksum).
#pragma once

#include <cstddef>
#include <cstdint>

namespace fg::io {

/// Continues a CRC-32 over `n` bytes: crc32(b, crc32(a)) == crc32(a ++ b). Start with 0.
/// Cost: linear in n (slicing-by-8, ~1 byte per cycle); no allocation, static tables only.
std::uint32_t crc32(const void* data, std::size_t n, std::uint32_t crc = 0);

}  // namespace fg::io
