// J1939-81 NAME: the 64-bit identity used for address arbitration (lower value wins).
#pragma once

#include <cstdint>

namespace fg::j1939 {

struct NameFields {
  std::uint32_t identity_number = 0;         ///< 21 bits
  std::uint16_t manufacturer_code = 0;       ///< 11 bits
  std::uint8_t ecu_instance = 0;             ///< 3 bits
  std::uint8_t function_instance = 0;        ///< 5 bits
  std::uint8_t function = 0;                 ///< 8 bits
  std::uint8_t vehicle_system = 0;           ///< 7 bits (device class)
  std::uint8_t vehicle_system_instance = 0;  ///< 4 bits
  std::uint8_t industry_group = 2;           ///< 3 bits, 2 = agricultural
  bool arbitrary_address_capable = true;
};

/// Constant time. Fields wider than their bit width are truncated (config validates them).
constexpr std::uint64_t pack_name(const NameFields& f) {
  return (static_cast<std::uint64_t>(f.identity_number) & 0x1FFFFFu) |
         ((static_cast<std::uint64_t>(f.manufacturer_code) & 0x7FFu) << 21) |
         ((static_cast<std::uint64_t>(f.ecu_instance) & 0x7u) << 32) |
         ((static_cast<std::uint64_t>(f.function_instance) & 0x1Fu) << 35) |
         (static_cast<std::uint64_t>(f.function) << 40) |
         ((static_cast<std::uint64_t>(f.vehicle_system) & 0x7Fu) << 49) |
         ((static_cast<std::uint64_t>(f.vehicle_system_instance) & 0xFu) << 56) |
         ((static_cast<std::uint64_t>(f.industry_group) & 0x7u) << 60) |
         (static_cast<std::uint64_t>(f.arbitrary_address_capable ? 1u : 0u) << 63);
}

constexpr bool name_arbitrary_capable(std::uint64_t name) { return (name >> 63) != 0; }

/// Inverse of pack_name. Constant time.
constexpr NameFields unpack_name(std::uint64_t name) {
  NameFields f;
  f.identity_number = static_cast<std::uint32_t>(name & 0x1FFFFFu);
  f.manufacturer_code = static_cast<std::uint16_t>((name >> 21) & 0x7FFu);
  f.ecu_instance = static_cast<std::uint8_t>((name >> 32) & 0x7u);
  f.function_instance = static_cast<std::uint8_t>((name >> 35) & 0x1Fu);
  f.function = static_cast<std::uint8_t>((name >> 40) & 0xFFu);
  f.vehicle_system = static_cast<std::uint8_t>((name >> 49) & 0x7Fu);
  f.vehicle_system_instance = static_cast<std::uint8_t>((name >> 56) & 0xFu);
  f.industry_group = static_cast<std::uint8_t>((name >> 60) & 0x7u);
  f.arbitrary_address_capable = (name >> 63) != 0;
  return f;
}

}  // namespace fg::j1939
