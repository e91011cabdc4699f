#include "j1939/id.h"

#include <gtest/gtest.h>

#include "j1939/name.h"

namespace fg::j1939 {
namespace {

TEST(J1939Id, Pdu2KeepsGroupExtension) {
  const std::uint32_t raw = encode_id({3, 0xFE48, 0xF0, kGlobalAddress});
  EXPECT_EQ(raw, 0x0CFE48F0u);
  const Id id = decode_id(raw);
  EXPECT_EQ(id.priority, 3);
  EXPECT_EQ(id.pgn, 0xFE48u);
  EXPECT_EQ(id.source, 0xF0);
  EXPECT_EQ(id.destination, kGlobalAddress);
}

TEST(J1939Id, Pdu1CarriesDestination) {
  const std::uint32_t raw = encode_id({6, kPgnRequest, 0x80, 0x26});
  EXPECT_EQ(raw, 0x18EA2680u);
  const Id id = decode_id(raw);
  EXPECT_EQ(id.pgn, kPgnRequest);
  EXPECT_EQ(id.destination, 0x26);
}

TEST(J1939Id, DataPageAndNmea2000Pgn) {
  const std::uint32_t raw = encode_id({2, 0x1F112, 0x1C, kGlobalAddress});
  EXPECT_EQ(raw, 0x09F1121Cu);
  EXPECT_EQ(decode_id(raw).pgn, 0x1F112u);
}

TEST(J1939Id, RoundTripsEveryPduFormat) {
  for (std::uint32_t pf = 0; pf < 256; ++pf) {
    const std::uint32_t pgn = (1u << 16) | (pf << 8) | (pf >= 240 ? 0x5Au : 0u);
    const Id in{5, pgn, 0x33, 0x44};
    const Id out = decode_id(encode_id(in));
    EXPECT_EQ(out.pgn, pgn);
    EXPECT_EQ(out.source, 0x33);
    EXPECT_EQ(out.destination, pf < 240 ? 0x44 : kGlobalAddress);
  }
}

TEST(J1939Name, PackUnpackRoundTrip) {
  NameFields f;
  f.identity_number = 0x1ABCDE;
  f.manufacturer_code = 0x7F1;
  f.ecu_instance = 5;
  f.function_instance = 17;
  f.function = 130;
  f.vehicle_system = 99;
  f.vehicle_system_instance = 9;
  f.industry_group = 2;
  f.arbitrary_address_capable = true;
  const std::uint64_t name = pack_name(f);
  EXPECT_TRUE(name_arbitrary_capable(name));
  EXPECT_EQ(name >> 60, 0xAu);  // AAC bit + industry group 2
  const NameFields g = unpack_name(name);
  EXPECT_EQ(g.identity_number, f.identity_number);
  EXPECT_EQ(g.manufacturer_code, f.manufacturer_code);
  EXPECT_EQ(g.function_instance, f.function_instance);
  EXPECT_EQ(g.vehicle_system, f.vehicle_system);
  EXPECT_EQ(pack_name(g), name);
}

TEST(J1939Request, ParsesThreeBytePgn) {
  const std::uint8_t data[3] = {0x00, 0xEE, 0x00};
  std::uint32_t pgn = 0;
  EXPECT_TRUE(parse_request(data, 3, pgn));
  EXPECT_EQ(pgn, kPgnAddressClaimed);
  EXPECT_FALSE(parse_request(data, 2, pgn));
}

}  // namespace
}  // namespace fg::j1939
