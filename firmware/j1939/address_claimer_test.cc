#include "j1939/address_claimer.h"

#include <gtest/gtest.h>

#include <set>

#include "bus/fake_can_port.h"
#include "j1939/id.h"
#include "j1939/name.h"

namespace fg::j1939 {
namespace {

using State = AddressClaimer::State;

std::uint64_t make_name(std::uint32_t identity, bool arbitrary = true) {
  NameFields f;
  f.identity_number = identity;
  f.function = 130;
  f.industry_group = 2;
  f.arbitrary_address_capable = arbitrary;
  return pack_name(f);
}

bus::CanFrame request_for_claim(std::uint8_t destination) {
  bus::CanFrame f;
  f.id = encode_id({6, kPgnRequest, 0x26, destination});
  f.len = 3;
  f.data[0] = 0x00;
  f.data[1] = 0xEE;
  f.data[2] = 0x00;
  return f;
}

class ClaimerTest : public ::testing::Test {
 protected:
  /// Runs poll() in 1 ms steps until `until_us`.
  void run_until(AddressClaimer& c, core::TimeUs until_us) {
    while (clock.now_us() < until_us) {
      clock.advance_us(1'000);
      c.poll(clock.now_us(), port);
    }
  }
  core::FakeClock clock{0};
  bus::FakeCanPort port;
};

TEST_F(ClaimerTest, ClaimsPreferredAfterSeededDelayThenSettles) {
  const std::uint64_t name = make_name(7);
  AddressClaimer c(name, 0x80);
  c.start(clock.now_us());
  EXPECT_EQ(c.state(), State::kWaitingToClaim);
  run_until(c, 154'000);  // the delay is at most 255 x 0.6 ms
  ASSERT_EQ(port.sent_count(), 1u);
  const Id id = decode_id(port.sent(0).id);
  EXPECT_EQ(id.pgn, kPgnAddressClaimed);
  EXPECT_EQ(id.source, 0x80);
  EXPECT_EQ(id.destination, kGlobalAddress);
  EXPECT_EQ(AddressClaimer::name_of(port.sent(0)), name);
  EXPECT_EQ(c.state(), State::kClaiming);
  run_until(c, 154'000 + kClaimSettleUs);
  EXPECT_EQ(c.state(), State::kClaimed);
  EXPECT_EQ(c.address(), 0x80);
}

TEST_F(ClaimerTest, DelayIsDeterministicPerNameAndDiffersBetweenNames) {
  auto first_claim_time = [this](std::uint64_t name) {
    bus::FakeCanPort p;
    AddressClaimer c(name, 0x80);
    core::TimeUs t = 0;
    c.start(t);
    while (p.sent_count() == 0) c.poll(t += 100, p);
    return t;
  };
  EXPECT_EQ(first_claim_time(make_name(1)), first_claim_time(make_name(1)));
  std::set<core::TimeUs> distinct;
  for (std::uint32_t i = 1; i <= 8; ++i) distinct.insert(first_claim_time(make_name(i)));
  EXPECT_GT(distinct.size(), 4u);
  // Same serial, different ECU instance / function / manufacturer: different delays too.
  std::set<core::TimeUs> by_other_fields;
  for (std::uint8_t k = 0; k < 8; ++k) {
    NameFields f = unpack_name(make_name(1));
    f.ecu_instance = k;
    by_other_fields.insert(first_claim_time(pack_name(f)));
    f.ecu_instance = 0;
    f.manufacturer_code = static_cast<std::uint16_t>(100 + k);
    by_other_fields.insert(first_claim_time(pack_name(f)));
  }
  EXPECT_GT(by_other_fields.size(), 10u);
  for (core::TimeUs t : distinct) EXPECT_LE(t, 153'100u);
}

TEST_F(ClaimerTest, LowerNameWinsAndWeReassert) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  ASSERT_TRUE(c.claimed());
  port.clear_sent();
  c.on_frame(AddressClaimer::claim_frame(make_name(20), 0x80), clock.now_us(), port);  // higher NAME
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(decode_id(port.sent(0).id).source, 0x80);
  EXPECT_TRUE(c.claimed());
  EXPECT_EQ(c.counters().contentions_won.value(), 1u);
}

TEST_F(ClaimerTest, LosingMovesToNextFreeArbitraryAddress) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  // Another node already sits on 0x81; then a lower NAME takes our 0x80.
  c.on_frame(AddressClaimer::claim_frame(make_name(3), 0x81), clock.now_us(), port);
  port.clear_sent();
  c.on_frame(AddressClaimer::claim_frame(make_name(2), 0x80), clock.now_us(), port);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(decode_id(port.sent(0).id).source, 0x82);
  EXPECT_EQ(c.state(), State::kClaiming);
  run_until(c, clock.now_us() + kClaimSettleUs);
  EXPECT_TRUE(c.claimed());
  EXPECT_EQ(c.address(), 0x82);
  EXPECT_EQ(c.counters().contentions_lost.value(), 1u);
}

TEST_F(ClaimerTest, NotArbitraryCapableSendsCannotClaim) {
  AddressClaimer c(make_name(10, false), 0x80);
  c.start(0);
  run_until(c, 500'000);
  port.clear_sent();
  c.on_frame(AddressClaimer::claim_frame(make_name(2, false), 0x80), clock.now_us(), port);
  EXPECT_EQ(c.state(), State::kCannotClaim);
  EXPECT_EQ(c.address(), kNullAddress);
  run_until(c, clock.now_us() + 160'000);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(decode_id(port.sent(0).id).source, kNullAddress);
  EXPECT_EQ(AddressClaimer::name_of(port.sent(0)), make_name(10, false));
}

TEST_F(ClaimerTest, AllArbitraryAddressesTakenMeansCannotClaim) {
  AddressClaimer c(make_name(500), 0x80);
  c.start(0);
  run_until(c, 500'000);
  for (unsigned a = kArbitraryFirst; a <= kArbitraryLast; ++a) {
    if (a != 0x80) c.on_frame(AddressClaimer::claim_frame(make_name(a), static_cast<std::uint8_t>(a)), 0, port);
  }
  c.on_frame(AddressClaimer::claim_frame(make_name(1), 0x80), clock.now_us(), port);
  EXPECT_EQ(c.state(), State::kCannotClaim);
}

TEST_F(ClaimerTest, AnswersRequestForAddressClaim) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  port.clear_sent();
  c.on_frame(request_for_claim(kGlobalAddress), clock.now_us(), port);
  c.on_frame(request_for_claim(0x80), clock.now_us(), port);
  c.on_frame(request_for_claim(0x42), clock.now_us(), port);  // for someone else
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(decode_id(port.sent(1).id).pgn, kPgnAddressClaimed);
  EXPECT_EQ(c.counters().requests_answered.value(), 2u);
}

TEST_F(ClaimerTest, CannotClaimAnswersRequestAfterRandomDelay) {
  AddressClaimer c(make_name(10, false), 0x80);
  c.start(0);
  run_until(c, 500'000);
  c.on_frame(AddressClaimer::claim_frame(make_name(2, false), 0x80), clock.now_us(), port);
  run_until(c, clock.now_us() + 200'000);
  port.clear_sent();
  c.on_frame(request_for_claim(kGlobalAddress), clock.now_us(), port);
  EXPECT_EQ(port.sent_count(), 0u);  // not at once
  run_until(c, clock.now_us() + 160'000);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(decode_id(port.sent(0).id).source, kNullAddress);
}

TEST_F(ClaimerTest, ContentionWhileClaimingIsResolvedToo) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 154'000);
  ASSERT_EQ(c.state(), State::kClaiming);
  c.on_frame(AddressClaimer::claim_frame(make_name(1), 0x80), clock.now_us(), port);
  EXPECT_EQ(c.address(), 0x81);
  EXPECT_EQ(c.state(), State::kClaiming);
}

TEST_F(ClaimerTest, RefusedClaimIsRetriedAndSettlesOnlyAfterItWentOut) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  port.set_send_fails(true);
  run_until(c, 600'000);  // the port refused everything: never claimed
  EXPECT_EQ(c.state(), State::kClaiming);
  EXPECT_FALSE(c.claimed());
  EXPECT_GT(c.counters().send_retries.value(), 100u);
  port.set_send_fails(false);
  run_until(c, clock.now_us() + 2'000);
  ASSERT_EQ(port.sent_count(), 1u);
  const core::TimeUs sent_at = clock.now_us();
  run_until(c, sent_at + kClaimSettleUs - 5'000);
  EXPECT_FALSE(c.claimed());
  run_until(c, sent_at + kClaimSettleUs + 2'000);
  EXPECT_TRUE(c.claimed());
}

TEST_F(ClaimerTest, VacatedAndBeatableAddressesAreReused) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  c.on_frame(AddressClaimer::claim_frame(make_name(3), 0x81), clock.now_us(), port);
  c.on_frame(AddressClaimer::claim_frame(make_name(3), 0x90), clock.now_us(), port);  // moved on
  c.on_frame(AddressClaimer::claim_frame(make_name(4), 0x82), clock.now_us(), port);
  port.clear_sent();
  c.on_frame(AddressClaimer::claim_frame(make_name(2), 0x80), clock.now_us(), port);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(decode_id(port.sent(0).id).source, 0x81);  // 0x81 was vacated
  // Held by a higher NAME: contestable, so we may take it.
  AddressClaimer d(make_name(10), 0x80);
  d.start(0);
  run_until(d, clock.now_us() + 500'000);
  d.on_frame(AddressClaimer::claim_frame(make_name(99), 0x81), clock.now_us(), port);
  port.clear_sent();
  d.on_frame(AddressClaimer::claim_frame(make_name(2), 0x80), clock.now_us(), port);
  EXPECT_EQ(decode_id(port.sent(0).id).source, 0x81);
}

TEST_F(ClaimerTest, CountsTwinsAndMalformedFrames) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  c.on_frame(AddressClaimer::claim_frame(make_name(10), 0x80), clock.now_us(), port);
  EXPECT_EQ(c.counters().duplicate_name.value(), 1u);
  EXPECT_TRUE(c.claimed());
  bus::CanFrame short_claim = AddressClaimer::claim_frame(make_name(2), 0x80);
  short_claim.len = 7;
  c.on_frame(short_claim, clock.now_us(), port);
  bus::CanFrame short_request = request_for_claim(kGlobalAddress);
  short_request.len = 2;
  c.on_frame(short_request, clock.now_us(), port);
  EXPECT_EQ(c.counters().malformed.value(), 2u);
  EXPECT_TRUE(c.claimed());
  EXPECT_EQ(c.address(), 0x80);
}

}  // namespace
}  // namespace fg::j1939
