// J1939-21 29-bit identifier codec: priority(3) EDP DP PF(8) PS(8) SA(8).
#pragma once

#include <cstdint>

namespace fg::j1939 {

inline constexpr std::uint8_t kGlobalAddress = 0xFF;
inline constexpr std::uint8_t kNullAddress = 0xFE;  ///< Source of "cannot claim".

inline constexpr std::uint32_t kPgnAddressClaimed = 0xEE00;
inline constexpr std::uint32_t kPgnRequest = 0xEA00;
inline constexpr std::uint32_t kPgnHeartbeat = 0xF0E4;

/// PDU1 (PF < 240) carries a destination in PS; PDU2 carries a group extension.
constexpr bool is_pdu1(std::uint32_t pgn) { return ((pgn >> 8) & 0xFFu) < 240u; }

struct Id {
  std::uint8_t priority = 6;
  std::uint32_t pgn = 0;  ///< 18 bits; for PDU1 the PS byte is 0.
  std::uint8_t source = kNullAddress;
  std::uint8_t destination = kGlobalAddress;  ///< Meaningful for PDU1 only (else global).
};

/// Constant time.
constexpr std::uint32_t encode_id(const Id& id) {
  const std::uint32_t pgn = id.pgn & 0x3FFFFu;
  const std::uint32_t ps = is_pdu1(pgn) ? id.destination : (pgn & 0xFFu);
  return (static_cast<std::uint32_t>(id.priority & 0x7u) << 26) | ((pgn & 0x3FF00u) << 8) |
         (ps << 8) | id.source;
}

/// Constant time.
constexpr Id decode_id(std::uint32_t raw) {
  Id id;
  id.priority = static_cast<std::uint8_t>((raw >> 26) & 0x7u);
  id.source = static_cast<std::uint8_t>(raw & 0xFFu);
  const std::uint32_t pf = (raw >> 16) & 0xFFu;
  if (pf < 240u) {
    id.pgn = (raw >> 8) & 0x3FF00u;
    id.destination = static_cast<std::uint8_t>((raw >> 8) & 0xFFu);
  } else {
    id.pgn = (raw >> 8) & 0x3FFFFu;
    id.destination = kGlobalAddress;
  }
  return id;
}

/// The PGN a request (0xEA00) asks for: 3 bytes little-endian. False if too short.
/// Constant time.
constexpr bool parse_request(const std::uint8_t* data, std::uint8_t len, std::uint32_t& pgn) {
  if (len < 3) return false;
  pgn = static_cast<std::uint32_t>(data[0]) | (static_cast<std::uint32_t>(data[1]) << 8) |
        (static_cast<std::uint32_t>(data[2]) << 16);
  return true;
}

}  // namespace fg::j1939
