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

}  // namespace
}  // namespace fg::j1939
