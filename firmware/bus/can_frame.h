// A classic or FD CAN frame in fixed storage, as every CanPort backend hands it over.
#pragma once

#include <array>
#include <cstdint>

#include "core/clock.h"

namespace fg::bus {

inline constexpr std::uint8_t kClassicMaxLen = 8;
inline constexpr std::uint8_t kFdMaxLen = 64;

struct CanFrame {
  std::uint32_t id = 0;           ///< 29-bit (extended) or 11-bit identifier, no flag bits.
  std::uint8_t len = 0;           ///< Payload bytes, 0..8 classic, 0..64 FD (a valid FD length).
  bool extended = true;           ///< 29-bit identifier.
  bool fd = false;                ///< CAN FD frame.
  bool brs = false;               ///< FD bit-rate switch.
  core::TimeUs timestamp_us = 0;  ///< Monotonic receive time (0 on transmit).
  std::array<std::uint8_t, kFdMaxLen> data{};
};

/// True for the lengths a CAN FD data field can have (0..8, 12, 16, 20, 24, 32, 48, 64).
constexpr bool is_valid_fd_len(std::uint8_t len) {
  return len <= 8 || len == 12 || len == 16 || len == 20 || len == 24 || len == 32 || len == 48 ||
         len == 64;
}

/// Kernel-style acceptance filter: a frame passes when (frame.id & mask) == (id & mask) and
/// the frame's id width matches `extended`.
struct CanFilter {
  std::uint32_t id = 0;
  std::uint32_t mask = 0;
  bool extended = true;
};

}  // namespace fg::bus
