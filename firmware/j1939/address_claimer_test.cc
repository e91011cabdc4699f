#include "j1939/address_claimer.h"

#include <gtest/gtest.h>

#include <set>
#include <vector>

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
  c.on_frame(AddressClaimer::claim_frame(make_name(20), 0x80), clock.now_us(),
             port);  // higher NAME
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
    if (a != 0x80)
      c.on_frame(AddressClaimer::claim_frame(make_name(a), static_cast<std::uint8_t>(a)), 0, port);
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
  ASSERT_EQ(port.sent_count(), 1u) << "at once";
  run_until(c, clock.now_us() + kClaimAnswerGapUs);  // answers closer together are merged
  c.on_frame(request_for_claim(0x80), clock.now_us(), port);
  c.on_frame(request_for_claim(0x42), clock.now_us(), port);  // for someone else
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(decode_id(port.sent(1).id).pgn, kPgnAddressClaimed);
  EXPECT_EQ(c.counters().requests_answered.value(), 2u);
}

TEST_F(ClaimerTest, FloodOfRequestsOrClaimsIsAnsweredAtMostTenTimesASecond) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  ASSERT_TRUE(c.claimed());
  port.clear_sent();
  // 1000 requests a second for 2 s, and as many claims for our address from a higher NAME.
  std::vector<core::TimeUs> at;
  const core::TimeUs start = clock.now_us();
  for (int k = 0; k < 2'000; ++k) {
    c.on_frame(request_for_claim(kGlobalAddress), clock.now_us(), port);
    c.on_frame(AddressClaimer::claim_frame(make_name(20), 0x80), clock.now_us(), port);
    c.poll(clock.now_us(), port);
    while (at.size() < port.sent_count()) at.push_back(clock.now_us());
    clock.advance_us(1'000);
  }
  ASSERT_EQ(at.size(), 20u) << "one every 100 ms";
  EXPECT_EQ(at[0], start) << "the first at once";
  for (std::size_t i = 1; i < at.size(); ++i) EXPECT_EQ(at[i] - at[i - 1], kClaimAnswerGapUs);
  for (std::size_t i = 0; i < port.sent_count(); ++i) {
    EXPECT_EQ(decode_id(port.sent(i).id).source, 0x80);
    EXPECT_EQ(AddressClaimer::name_of(port.sent(i)), make_name(10));
  }
  EXPECT_TRUE(c.claimed());
  EXPECT_EQ(c.counters().requests_answered.value(), 2'000u);
  EXPECT_EQ(c.counters().contentions_won.value(), 2'000u);
  // 21 owed answers (20 sent, the last still waiting for its gap), the rest merged into them.
  EXPECT_EQ(c.counters().answers_merged.value(), 4'000u - 21u);
  ASSERT_EQ(clock.now_us(), at.back() + kClaimAnswerGapUs);
  c.poll(clock.now_us(), port);
  EXPECT_EQ(port.sent_count(), 21u) << "the owed one, when its gap is over";
  run_until(c, clock.now_us() + 1'000'000);
  EXPECT_EQ(port.sent_count(), 21u);
}

TEST_F(ClaimerTest, CannotClaimAnswerIsNotPostponedByAFlood) {
  AddressClaimer c(make_name(10, false), 0x80);
  c.start(0);
  run_until(c, 500'000);
  c.on_frame(AddressClaimer::claim_frame(make_name(2, false), 0x80), clock.now_us(), port);
  run_until(c, clock.now_us() + 200'000);
  port.clear_sent();
  // A request every millisecond for 2 s: each answer within the random delay (<= 153 ms) of
  // the first request after the previous answer, never postponed by the requests after it.
  std::vector<core::TimeUs> at;
  const core::TimeUs start = clock.now_us();
  for (int k = 0; k < 2'000; ++k) {
    c.on_frame(request_for_claim(kGlobalAddress), clock.now_us(), port);
    clock.advance_us(1'000);
    c.poll(clock.now_us(), port);
    while (at.size() < port.sent_count()) at.push_back(clock.now_us());
  }
  ASSERT_GE(at.size(), 2'000'000u / 155'000u);
  EXPECT_LE(at[0] - start, 155'000u);
  for (std::size_t i = 1; i < at.size(); ++i) EXPECT_LE(at[i] - at[i - 1], 155'000u) << i;
  for (std::size_t i = 0; i < port.sent_count(); ++i) {
    EXPECT_EQ(decode_id(port.sent(i).id).source, kNullAddress);
  }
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

// ---- the Request for Address Claimed after settling -----------------------------------------

bool is_request_for_claim(const bus::CanFrame& f, std::uint8_t source) {
  const Id id = decode_id(f.id);
  return id.pgn == kPgnRequest && id.source == source && id.destination == kGlobalAddress &&
         id.priority == 6 && f.len == 3 && f.data[0] == 0x00 && f.data[1] == 0xEE &&
         f.data[2] == 0x00;
}

TEST_F(ClaimerTest, SettledClaimIsFollowedByOneRequestForAddressClaimed) {
  AddressClaimer c(make_name(7), 0x80);
  c.start(clock.now_us());
  run_until(c, 154'000);
  ASSERT_EQ(port.sent_count(), 1u);
  const core::TimeUs claimed_at = clock.now_us();
  while (!c.claimed()) {
    clock.advance_us(1'000);
    c.poll(clock.now_us(), port);
  }
  EXPECT_LE(clock.now_us(), claimed_at + kClaimSettleUs);
  run_until(c, clock.now_us() + 5'000'000);
  ASSERT_EQ(port.sent_count(), 3u) << "the request goes out in the poll that settles, once";
  EXPECT_TRUE(is_request_for_claim(port.sent(1), 0x80));
  // We answer our own global request as every other node does (J1939-81).
  EXPECT_EQ(decode_id(port.sent(2).id).pgn, kPgnAddressClaimed);
  EXPECT_EQ(decode_id(port.sent(2).id).source, 0x80);
  // That answer holds back no answer to others: a contention right after it is answered at once.
  {
    AddressClaimer d(make_name(7), 0x80);
    bus::FakeCanPort p;
    d.start(clock.now_us());
    while (!d.claimed() || p.sent_count() < 3) {
      clock.advance_us(1'000);
      d.poll(clock.now_us(), p);
    }
    d.on_frame(AddressClaimer::claim_frame(make_name(9), 0x80), clock.now_us(), p);
    ASSERT_EQ(p.sent_count(), 4u) << "re-asserted in the same call";
    EXPECT_EQ(decode_id(p.sent(3).id).pgn, kPgnAddressClaimed);
  }
  EXPECT_EQ(c.counters().claim_requests_sent.value(), 1u);
  // The answers fill the table.
  c.on_frame(AddressClaimer::claim_frame(make_name(3), 0x81), clock.now_us(), port);
  c.on_frame(AddressClaimer::claim_frame(make_name(4), 0x1C), clock.now_us(), port);
  EXPECT_EQ(c.name_at(0x81), make_name(3));
  EXPECT_EQ(c.name_at(0x1C), make_name(4));
  // A claim lost and settled again at another address: a request from the new one.
  port.clear_sent();
  c.on_frame(AddressClaimer::claim_frame(make_name(1), 0x80), clock.now_us(), port);
  run_until(c, clock.now_us() + kClaimSettleUs + 2'000);
  ASSERT_TRUE(c.claimed());
  ASSERT_EQ(port.sent_count(), 3u);
  EXPECT_EQ(decode_id(port.sent(0).id).pgn, kPgnAddressClaimed);
  EXPECT_TRUE(is_request_for_claim(port.sent(1), 0x82));
  EXPECT_EQ(decode_id(port.sent(2).id).source, 0x82);
}

TEST_F(ClaimerTest, RequestAfterSettlingCanBeSwitchedOffAndIsRetried) {
  AddressClaimer off(make_name(7), 0x80, false);
  off.start(clock.now_us());
  run_until(off, 1'000'000);
  ASSERT_TRUE(off.claimed());
  EXPECT_EQ(port.sent_count(), 1u) << "only the claim";
  AddressClaimer on(make_name(8), 0x90);
  bus::FakeCanPort p;
  on.start(clock.now_us());
  while (!on.claimed()) {
    clock.advance_us(1'000);
    if (on.state() == State::kClaiming && p.sent_count() == 1) p.set_send_fails(true);
    on.poll(clock.now_us(), p);
  }
  EXPECT_EQ(p.sent_count(), 1u) << "the request was refused";
  p.set_send_fails(false);
  clock.advance_us(10'000);
  on.poll(clock.now_us(), p);
  ASSERT_EQ(p.sent_count(), 3u);
  EXPECT_TRUE(is_request_for_claim(p.sent(1), 0x90));
  EXPECT_EQ(decode_id(p.sent(2).id).pgn, kPgnAddressClaimed) << "and its own answer";
}

// ---- the address table ------------------------------------------------------------------------

TEST_F(ClaimerTest, AddressTableNamesEveryClaimAndForgetsCannotClaim) {
  AddressClaimer c(make_name(10), 0x80);
  EXPECT_EQ(c.address_of(make_name(10)), kNullAddress) << "not claiming yet";
  c.start(0);
  run_until(c, 500'000);
  EXPECT_EQ(c.name_at(0x80), make_name(10));
  EXPECT_EQ(c.address_of(make_name(10)), 0x80);
  EXPECT_EQ(c.name_at(0x30), 0u);
  EXPECT_EQ(c.address_of(make_name(3)), kNullAddress);
  c.on_frame(AddressClaimer::claim_frame(make_name(3), 0x30), clock.now_us(), port);
  c.on_frame(AddressClaimer::claim_frame(make_name(4), 0x00), clock.now_us(), port);
  c.on_frame(AddressClaimer::claim_frame(make_name(5), 0xFD), clock.now_us(), port);
  EXPECT_EQ(c.name_at(0x30), make_name(3));
  EXPECT_EQ(c.address_of(make_name(3)), 0x30);
  EXPECT_EQ(c.address_of(make_name(4)), 0x00);
  EXPECT_EQ(c.address_of(make_name(5)), 0xFD);
  c.on_frame(AddressClaimer::claim_frame(make_name(3), 0x31), clock.now_us(), port);  // moved
  EXPECT_EQ(c.name_at(0x30), 0u);
  EXPECT_EQ(c.address_of(make_name(3)), 0x31);
  c.on_frame(AddressClaimer::claim_frame(make_name(3), kNullAddress), clock.now_us(), port);
  EXPECT_EQ(c.name_at(0x31), 0u) << "cannot claim releases the NAME";
  EXPECT_EQ(c.address_of(make_name(3)), kNullAddress);
  c.on_frame(AddressClaimer::claim_frame(make_name(6), kGlobalAddress), clock.now_us(), port);
  EXPECT_EQ(c.counters().malformed.value(), 1u) << "no node claims 0xFF";
  EXPECT_EQ(c.address_of(make_name(6)), kNullAddress);
  EXPECT_EQ(c.name_at(kNullAddress), 0u);
  EXPECT_EQ(c.name_at(kGlobalAddress), 0u);
  EXPECT_EQ(c.address_of(0), kNullAddress);
  EXPECT_EQ(c.address_of(make_name(4)), 0x00);
}

// ---- address violations (ISO 11783-5 4.4.4.3) -------------------------------------------------

TEST_F(ClaimerTest, AddressViolationReclaimsAtMostOncePerSecond) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  ASSERT_TRUE(c.claimed());
  port.clear_sent();
  EXPECT_FALSE(c.violation_recent(clock.now_us()));
  c.on_address_violation(clock.now_us());
  EXPECT_EQ(port.sent_count(), 0u) << "sent by poll(), not at once";
  EXPECT_TRUE(c.violation_recent(clock.now_us()));
  const core::TimeUs first = clock.now_us();
  // A flood: a violating frame every millisecond for 3.5 s, polled every millisecond.
  std::vector<core::TimeUs> claims;
  for (int k = 0; k < 3'500; ++k) {
    c.poll(clock.now_us(), port);
    while (claims.size() < port.sent_count()) claims.push_back(clock.now_us());
    clock.advance_us(1'000);
    c.on_address_violation(clock.now_us());
  }
  ASSERT_EQ(claims.size(), 4u);  // at 0, 1, 2 and 3 s
  for (std::size_t i = 0; i < claims.size(); ++i) {
    EXPECT_EQ(claims[i], first + i * kViolationClaimIntervalUs);
    const bus::CanFrame& f = port.sent(i);
    EXPECT_EQ(decode_id(f.id).pgn, kPgnAddressClaimed);
    EXPECT_EQ(decode_id(f.id).source, 0x80);
    EXPECT_EQ(AddressClaimer::name_of(f), make_name(10));
  }
  EXPECT_EQ(c.counters().address_violations.value(), 3'501u);
  EXPECT_EQ(c.counters().violation_claims.value(), 4u);
  // The last violation (owed a claim) is answered one second after the previous claim.
  const core::TimeUs last = clock.now_us();
  run_until(c, first + 4 * kViolationClaimIntervalUs + 1'000);
  EXPECT_EQ(port.sent_count(), 5u);
  EXPECT_TRUE(c.violation_recent(last + kViolationRecentUs - 1));
  EXPECT_FALSE(c.violation_recent(last + kViolationRecentUs));
  run_until(c, last + 10'000'000);
  EXPECT_EQ(port.sent_count(), 5u) << "nothing more without a violation";
}

TEST_F(ClaimerTest, AddressViolationIgnoredUntilClaimedAndForgottenWithTheAddress) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  c.on_address_violation(0);
  run_until(c, 154'000);
  ASSERT_EQ(c.state(), State::kClaiming);
  c.on_address_violation(clock.now_us());
  EXPECT_EQ(c.counters().address_violations.value(), 0u);
  EXPECT_FALSE(c.violation_recent(clock.now_us()));
  run_until(c, 500'000);
  ASSERT_TRUE(c.claimed());
  c.on_address_violation(clock.now_us());
  EXPECT_TRUE(c.violation_recent(clock.now_us()));
  // Losing the address to a lower NAME: the violation was of the old address.
  c.on_frame(AddressClaimer::claim_frame(make_name(1), 0x80), clock.now_us(), port);
  EXPECT_EQ(c.address(), 0x81);
  EXPECT_FALSE(c.violation_recent(clock.now_us()));
  port.clear_sent();
  run_until(c, clock.now_us() + kClaimSettleUs + 2'000);
  ASSERT_TRUE(c.claimed());
  // The request and our own answer to it; no re-claim owed from the violation.
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(decode_id(port.sent(0).id).pgn, kPgnRequest);
  EXPECT_EQ(decode_id(port.sent(1).id).pgn, kPgnAddressClaimed);
  EXPECT_EQ(c.counters().violation_claims.value(), 0u);
}

TEST_F(ClaimerTest, ViolationClaimsStayASecondApartAcrossAnAddressChange) {
  // Found by fuzzing (corpus j1939_network/regress_violation_claim_after_move).
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  c.on_address_violation(clock.now_us());
  c.poll(clock.now_us(), port);
  ASSERT_EQ(c.counters().violation_claims.value(), 1u);
  const core::TimeUs first = clock.now_us();
  c.on_frame(AddressClaimer::claim_frame(make_name(1), 0x80), clock.now_us(), port);  // lost
  run_until(c, clock.now_us() + kClaimSettleUs + 2'000);
  ASSERT_TRUE(c.claimed());
  ASSERT_EQ(c.address(), 0x81);
  c.on_address_violation(clock.now_us());
  run_until(c, first + kViolationClaimIntervalUs - 1'000);
  EXPECT_EQ(c.counters().violation_claims.value(), 1u) << "not within the second";
  run_until(c, first + kViolationClaimIntervalUs);
  EXPECT_EQ(c.counters().violation_claims.value(), 2u);
  EXPECT_EQ(decode_id(port.last_sent().id).source, 0x81);
}

// ---- requests the claimer answers ------------------------------------------------------------

TEST_F(ClaimerTest, PaddedFdAndNullSourceRequests) {
  AddressClaimer c(make_name(10), 0x80);
  c.start(0);
  run_until(c, 500'000);
  port.clear_sent();
  bus::CanFrame padded = request_for_claim(0x80);
  padded.len = 8;
  for (std::size_t i = 3; i < 8; ++i) padded.data[i] = 0xFF;
  c.on_frame(padded, clock.now_us(), port);
  EXPECT_EQ(port.sent_count(), 1u) << "padded to 8 bytes: answered";
  bus::CanFrame fd = request_for_claim(kGlobalAddress);
  fd.fd = true;
  c.on_frame(fd, clock.now_us(), port);
  EXPECT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(c.counters().malformed.value(), 1u);
  bus::CanFrame from_null = request_for_claim(kGlobalAddress);
  from_null.id = encode_id({6, kPgnRequest, kNullAddress, kGlobalAddress});
  run_until(c, clock.now_us() + kClaimAnswerGapUs);
  c.on_frame(from_null, clock.now_us(), port);
  EXPECT_EQ(port.sent_count(), 2u) << "J1939-81: a node without an address may ask";
  EXPECT_EQ(c.counters().requests_answered.value(), 2u);
}

}  // namespace
}  // namespace fg::j1939
