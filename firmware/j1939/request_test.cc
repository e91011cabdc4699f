// Request decoding, acknowledgement frames byte by byte, the NACK rule and the pending queue.
// This binary also counts heap allocations (core/allocation_counter_test_support.h, only here).
#include "j1939/request.h"

#include <gtest/gtest.h>

#include <array>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "j1939/id.h"

namespace fg::j1939 {
namespace {

constexpr std::uint8_t kUs = 0x80;
constexpr std::uint8_t kPeer = 0x26;

bus::CanFrame request_frame(std::uint32_t raw_id, std::vector<std::uint8_t> data) {
  bus::CanFrame f;
  f.id = raw_id;
  f.len = static_cast<std::uint8_t>(data.size());
  for (std::size_t i = 0; i < data.size(); ++i) f.data[i] = data[i];
  return f;
}

TEST(DecodeRequest, DestinationSpecific) {
  // Priority 6, PF 0xEA, PS = 0x80 (us), SA 0x26; asks for 0xFECA (DM1).
  const auto f = request_frame(0x18EA8026, {0xCA, 0xFE, 0x00});
  Request r;
  ASSERT_EQ(decode_request(f, kUs, r), RequestStatus::kOk);
  EXPECT_EQ(r.pgn, 0xFECAu);
  EXPECT_EQ(r.requester, kPeer);
  EXPECT_EQ(r.destination, kUs);
  EXPECT_FALSE(r.global());
}

TEST(DecodeRequest, Global) {
  const auto f = request_frame(0x18EAFF26, {0x00, 0xEE, 0x00});  // address claimed, to all
  Request r;
  ASSERT_EQ(decode_request(f, kUs, r), RequestStatus::kOk);
  EXPECT_EQ(r.pgn, 0xEE00u);
  EXPECT_EQ(r.requester, kPeer);
  EXPECT_TRUE(r.global());
}

TEST(DecodeRequest, ThirdByteIsTheDataPage) {
  const auto f = request_frame(0x18EA8026, {0x00, 0xF0, 0x01});
  Request r;
  ASSERT_EQ(decode_request(f, kUs, r), RequestStatus::kOk);
  EXPECT_EQ(r.pgn, 0x1F000u);
}

TEST(DecodeRequest, OtherNodeAndOtherPgns) {
  Request r;
  r.pgn = 0x1234;
  EXPECT_EQ(decode_request(request_frame(0x18EA8126, {0xCA, 0xFE, 0}), kUs, r),
            RequestStatus::kOtherNode);
  EXPECT_EQ(decode_request(request_frame(0x18EB8026, {0xCA, 0xFE, 0}), kUs, r),
            RequestStatus::kNotRequest);  // TP.DT
  EXPECT_EQ(decode_request(request_frame(0x18FECA26, {0xCA, 0xFE, 0}), kUs, r),
            RequestStatus::kNotRequest);
  auto standard = request_frame(0x0EA, {0xCA, 0xFE, 0});
  standard.extended = false;
  EXPECT_EQ(decode_request(standard, kUs, r), RequestStatus::kNotRequest);
  EXPECT_EQ(r.pgn, 0x1234u);  // untouched
}

TEST(DecodeRequest, WithoutAnAddressOnlyGlobal) {
  Request r;
  EXPECT_EQ(decode_request(request_frame(0x18EAFE26, {0xCA, 0xFE, 0}), kNullAddress, r),
            RequestStatus::kOtherNode);
  EXPECT_EQ(decode_request(request_frame(0x18EAFF26, {0xCA, 0xFE, 0}), kNullAddress, r),
            RequestStatus::kOk);
}

TEST(DecodeRequest, PaddedUpToEightBytesAccepted) {
  // Many nodes send the 3 PGN bytes padded to 8 with 0xFF; whatever follows byte 2 is ignored.
  for (std::uint8_t len = 3; len <= 8; ++len) {
    std::vector<std::uint8_t> d{0xCA, 0xFE, 0x00};
    while (d.size() < len) d.push_back(d.size() == 5 ? 0x12 : 0xFF);
    Request r;
    ASSERT_EQ(decode_request(request_frame(0x18EA8026, d), kUs, r), RequestStatus::kOk) << int(len);
    EXPECT_EQ(r.pgn, 0xFECAu);
    EXPECT_EQ(r.requester, kPeer);
  }
}

TEST(DecodeRequest, NullSourceOnlyForAddressClaimed) {
  Request r;
  r.pgn = 0x1234;
  EXPECT_EQ(decode_request(request_frame(0x18EAFFFE, {0xCA, 0xFE, 0}), kUs, r),
            RequestStatus::kMalformed);  // DM1 from a node without an address
  EXPECT_EQ(decode_request(request_frame(0x18EA80FE, {0x10, 0xFF, 0}), kUs, r),
            RequestStatus::kMalformed);
  EXPECT_EQ(r.pgn, 0x1234u);
  // J1939-81: a node that has not claimed yet may ask everyone (or us) for their claims.
  const auto claims = request_frame(0x18EAFFFE, {0x00, 0xEE, 0x00, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF});
  ASSERT_EQ(decode_request(claims, kUs, r), RequestStatus::kOk);
  EXPECT_EQ(r.pgn, 0xEE00u);
  EXPECT_EQ(r.requester, kNullAddress);
}

TEST(DecodeRequest, MalformedLengthsFdAndPgn) {
  Request r;
  r.pgn = 0x1234;
  for (std::uint8_t len : {0, 1, 2}) {
    std::vector<std::uint8_t> d(len, 0x00);
    EXPECT_EQ(decode_request(request_frame(0x18EA8026, d), kUs, r), RequestStatus::kMalformed)
        << int(len);
  }
  auto fd = request_frame(0x18EA8026, {0xCA, 0xFE, 0});
  fd.fd = true;
  EXPECT_EQ(decode_request(fd, kUs, r), RequestStatus::kMalformed);
  auto fd12 = request_frame(0x18EA8026,
                            {0xCA, 0xFE, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF});
  fd12.fd = true;
  EXPECT_EQ(decode_request(fd12, kUs, r), RequestStatus::kMalformed);
  EXPECT_EQ(decode_request(request_frame(0x18EA8026, {0xCA, 0xFE, 0x04}), kUs, r),
            RequestStatus::kMalformed);  // 0x4FECA: over 18 bits
  EXPECT_EQ(decode_request(request_frame(0x18EA80FF, {0xCA, 0xFE, 0}), kUs, r),
            RequestStatus::kMalformed);  // source 0xFF
  EXPECT_EQ(r.pgn, 0x1234u);
}

TEST(MakeAck, NackBytes) {
  bus::CanFrame f;
  make_ack(AckControl::kNack, 0xFECA, kPeer, kUs, f);
  EXPECT_EQ(f.id, 0x18E8FF80u);  // priority 6, PF 0xE8, to global, SA 0x80
  EXPECT_TRUE(f.extended);
  EXPECT_FALSE(f.fd);
  EXPECT_EQ(f.len, 8);
  EXPECT_EQ((std::array<std::uint8_t, 8>{f.data[0], f.data[1], f.data[2], f.data[3], f.data[4],
                                         f.data[5], f.data[6], f.data[7]}),
            (std::array<std::uint8_t, 8>{0x01, 0xFF, 0xFF, 0xFF, 0x26, 0xCA, 0xFE, 0x00}));
  const Id id = decode_id(f.id);
  EXPECT_EQ(id.pgn, kPgnAcknowledgement);
  EXPECT_EQ(id.destination, kGlobalAddress);
  EXPECT_EQ(id.priority, 6);
}

TEST(MakeAck, ControlBytesAndDataPage) {
  bus::CanFrame f;
  const std::array<std::pair<AckControl, std::uint8_t>, 4> cases{{{AckControl::kAck, 0},
                                                                  {AckControl::kNack, 1},
                                                                  {AckControl::kAccessDenied, 2},
                                                                  {AckControl::kCannotRespond, 3}}};
  for (const auto& [control, byte] : cases) {
    make_ack(control, 0x1EF00, 0x11, 0x90, f);
    EXPECT_EQ(f.data[0], byte);
    EXPECT_EQ(f.data[4], 0x11);
    EXPECT_EQ(f.data[5], 0x00);
    EXPECT_EQ(f.data[6], 0xEF);
    EXPECT_EQ(f.data[7], 0x01);
    EXPECT_EQ(f.id, 0x18E8FF90u);
  }
}

TEST(RequestRule, NackOnlyDestinationSpecificUnserved) {
  EXPECT_EQ(request_action(true, true), RequestAction::kRespond);
  EXPECT_EQ(request_action(false, true), RequestAction::kRespond);
  EXPECT_EQ(request_action(true, false), RequestAction::kNack);
  EXPECT_EQ(request_action(false, false), RequestAction::kIgnore);

  // End to end: a decoded request and fieldgridd's table.
  Request r;
  ASSERT_EQ(decode_request(request_frame(0x18EA8026, {0x00, 0xFD, 0x00}), kUs, r),
            RequestStatus::kOk);  // 0xFD00: not ours, to us
  EXPECT_EQ(request_action(!r.global(), fieldgridd_serves(r.pgn)), RequestAction::kNack);
  ASSERT_EQ(decode_request(request_frame(0x18EAFF26, {0x00, 0xFD, 0x00}), kUs, r),
            RequestStatus::kOk);  // same, global
  EXPECT_EQ(request_action(!r.global(), fieldgridd_serves(r.pgn)), RequestAction::kIgnore);
}

TEST(RequestRule, ServedTable) {
  for (std::uint32_t pgn :
       {0xEE00u, 0xFECAu, 0xFECBu, 0xFECCu, 0xEF00u, 0xFF10u, 0xFF13u, 0xFF16u, 0xFF18u}) {
    EXPECT_TRUE(fieldgridd_serves(pgn)) << std::hex << pgn;
  }
  for (std::uint32_t pgn : {0xFF0Fu, 0xFF19u, 0xEA00u, 0xE800u, 0xFECDu, 0xF0E4u, 0x1FECAu}) {
    EXPECT_FALSE(fieldgridd_serves(pgn)) << std::hex << pgn;
  }
}

PendingResponse pending(std::uint32_t pgn, std::uint8_t requester, core::TimeUs t,
                        RequestAction a = RequestAction::kRespond) {
  return {pgn, requester, a, t};
}

TEST(RequestQueue, FifoAndBoundedDrain) {
  RequestQueue q;
  for (std::uint8_t i = 0; i < 5; ++i) ASSERT_TRUE(q.push(pending(0xFF10u + i, i, 100)));
  std::array<PendingResponse, 8> out{};
  EXPECT_EQ(q.take(200, out.data(), 2), 2u);  // the daemon's per-cycle bound
  EXPECT_EQ(out[0].pgn, 0xFF10u);
  EXPECT_EQ(out[1].pgn, 0xFF11u);
  EXPECT_EQ(q.size(), 3u);
  EXPECT_EQ(q.take(200, out.data(), 8), 3u);
  EXPECT_EQ(out[0].pgn, 0xFF12u);
  EXPECT_EQ(out[2].pgn, 0xFF14u);
  EXPECT_EQ(out[2].requester, 4);
  EXPECT_TRUE(q.empty());
  EXPECT_EQ(q.take(200, out.data(), 8), 0u);
  EXPECT_EQ(q.counters().popped.value(), 5u);
}

TEST(RequestQueue, OverflowCountedAndWrapAround) {
  RequestQueue q;
  for (std::uint8_t i = 0; i < RequestQueue::kCapacity; ++i) {
    ASSERT_TRUE(q.push(pending(0xFF10, i, 0)));
  }
  EXPECT_FALSE(q.push(pending(0xFF10, 0x40, 0)));
  EXPECT_FALSE(q.push(pending(0xFECA, 0x41, 0)));
  EXPECT_EQ(q.counters().overflow.value(), 2u);
  EXPECT_EQ(q.size(), RequestQueue::kCapacity);
  PendingResponse r;
  ASSERT_TRUE(q.pop(1, r));
  EXPECT_EQ(r.requester, 0);
  ASSERT_TRUE(q.push(pending(0xFECA, 0x42, 1)));  // into the freed slot, behind the others
  for (std::uint8_t i = 1; i < RequestQueue::kCapacity; ++i) {
    ASSERT_TRUE(q.pop(1, r));
    EXPECT_EQ(r.requester, i);
  }
  ASSERT_TRUE(q.pop(1, r));
  EXPECT_EQ(r.requester, 0x42);
  EXPECT_EQ(r.pgn, 0xFECAu);
  EXPECT_FALSE(q.pop(1, r));
  EXPECT_EQ(q.counters().pushed.value(), RequestQueue::kCapacity + 1);
}

TEST(RequestQueue, RepeatedRequestIsMerged) {
  RequestQueue q;
  ASSERT_TRUE(q.push(pending(0xFECA, kPeer, 10)));
  ASSERT_TRUE(q.push(pending(0xFECA, kPeer, 20)));
  ASSERT_TRUE(q.push(pending(0xFECA, 0x27, 30)));                         // other requester
  ASSERT_TRUE(q.push(pending(0xFECA, kPeer, 40, RequestAction::kNack)));  // other action
  EXPECT_EQ(q.size(), 3u);
  EXPECT_EQ(q.counters().merged.value(), 1u);
  PendingResponse r;
  ASSERT_TRUE(q.pop(50, r));
  EXPECT_EQ(r.received_us, 10u);  // the first keeps its place and its age
}

TEST(RequestQueue, StaleEntriesDropped) {
  RequestQueue q(1'000'000);
  ASSERT_TRUE(q.push(pending(0xFF10, 1, 0)));
  ASSERT_TRUE(q.push(pending(0xFF11, 2, 500'000)));
  ASSERT_TRUE(q.push(pending(0xFF12, 3, 1'400'000)));
  std::array<PendingResponse, 8> out{};
  EXPECT_EQ(q.take(1'500'001, out.data(), 8), 1u);  // first two are over 1 s old
  EXPECT_EQ(out[0].pgn, 0xFF12u);
  EXPECT_EQ(q.counters().expired.value(), 2u);
  ASSERT_TRUE(q.push(pending(0xFF13, 4, 2'000'000)));
  PendingResponse r;
  ASSERT_TRUE(q.pop(3'000'000, r));  // exactly max_age old: still answered
  EXPECT_EQ(r.pgn, 0xFF13u);
}

// ---- the answer limiter ----------------------------------------------------------------------

TEST(RequestAnswerLimiter, FloodOfThousandPerSecondForTenSeconds) {
  // Before the limiter every owed answer went out: 4 per 10 ms cycle (27 % of 250 kbit/s).
  RequestAnswerLimiter lim;  // 20 answers/s burst 10, 5 busy NACKs/s burst 5
  std::uint32_t answers = 0;
  std::uint32_t nacks = 0;
  std::uint32_t drops = 0;
  for (core::TimeUs t = 0; t < 10'000'000; t += 1'000) {
    switch (lim.decide(true, t)) {
      case AnswerDecision::kAnswer: ++answers; break;
      case AnswerDecision::kBusyNack: ++nacks; break;
      case AnswerDecision::kDrop: ++drops; break;
    }
  }
  EXPECT_LE(answers, 10u + 20u * 10u);
  EXPECT_GE(answers, 10u + 20u * 10u - 1u);  // the last token arrives at exactly 10 s
  EXPECT_LE(nacks, 5u + 5u * 10u);
  EXPECT_GE(nacks, 5u + 5u * 10u - 1u);
  EXPECT_EQ(answers + nacks + drops, 10'000u);
  EXPECT_EQ(lim.counters().answered.value(), answers);
  EXPECT_EQ(lim.counters().busy_nacked.value(), nacks);
  EXPECT_EQ(lim.counters().dropped.value(), drops);
  // Frames on the bus: at most (210 + 55) / 10 s x 160 bits = 4240 bit/s, 1.7 % of 250 kbit/s.
  EXPECT_LE((answers + nacks) * 160u / 10u, 250'000u * 2u / 100u);
}

TEST(RequestAnswerLimiter, BurstThenRateAndGlobalRequestsAreNeverNacked) {
  RequestAnswerLimiter lim({20, 10, 5, 5});
  for (int k = 0; k < 10; ++k) EXPECT_EQ(lim.decide(false, 0), AnswerDecision::kAnswer) << k;
  EXPECT_EQ(lim.decide(false, 0), AnswerDecision::kDrop) << "global: dropped, never NACKed";
  for (int k = 0; k < 5; ++k) EXPECT_EQ(lim.decide(true, 0), AnswerDecision::kBusyNack) << k;
  EXPECT_EQ(lim.decide(true, 0), AnswerDecision::kDrop);
  // 20/s: one answer every 50 ms, exactly.
  EXPECT_EQ(lim.decide(false, 49'999), AnswerDecision::kDrop);
  EXPECT_EQ(lim.decide(false, 50'000), AnswerDecision::kAnswer);
  EXPECT_EQ(lim.decide(false, 50'000), AnswerDecision::kDrop);
  // 5/s: one busy NACK every 200 ms (answers off here, so that only the busy bucket counts).
  RequestAnswerLimiter busy({0, 0, 5, 5});
  for (int k = 0; k < 5; ++k) EXPECT_EQ(busy.decide(true, 0), AnswerDecision::kBusyNack) << k;
  EXPECT_EQ(busy.decide(true, 199'999), AnswerDecision::kDrop);
  EXPECT_EQ(busy.decide(true, 200'000), AnswerDecision::kBusyNack);
  EXPECT_EQ(busy.decide(true, 200'000), AnswerDecision::kDrop);
  // A long quiet spell fills the buckets to their bursts, no more.
  int burst = 0;
  for (int k = 0; k < 20; ++k) burst += lim.decide(false, 100'000'000) == AnswerDecision::kAnswer;
  EXPECT_EQ(burst, 10);
}

TEST(RequestAnswerLimiter, QueuedEntriesAndDisabledNacks) {
  RequestAnswerLimiter lim({1, 1, 0, 0});  // no busy NACKs at all
  PendingResponse nack{0xFD00, kPeer, RequestAction::kNack, 0};
  PendingResponse global{0xFECA, kPeer, RequestAction::kRespond, 0};
  EXPECT_EQ(lim.decide(global, 0), AnswerDecision::kAnswer);
  EXPECT_EQ(lim.decide(nack, 0), AnswerDecision::kDrop);
  RequestAnswerLimiter two({0, 0, 1, 1});  // answers off: only busy NACKs
  EXPECT_EQ(two.decide(global, 0), AnswerDecision::kDrop) << "a global request: never NACKed";
  EXPECT_EQ(two.decide(nack, 0), AnswerDecision::kBusyNack) << "owed a NACK: destination specific";
  PendingResponse to_us{0xFECA, kPeer, RequestAction::kRespond, 0, true};
  EXPECT_EQ(two.decide(to_us, 1'000'000), AnswerDecision::kBusyNack);
  EXPECT_EQ(two.decide(to_us, 1'000'000), AnswerDecision::kDrop);
  EXPECT_EQ(two.decide(to_us, 500'000), AnswerDecision::kDrop)
      << "time stepping back refills nothing";
}

TEST(RequestNoHeap, DecodeAckQueueAllocateNothing) {
  const auto f = request_frame(0x18EA8026, {0xCA, 0xFE, 0x00});
  RequestQueue q;
  Request r;
  bus::CanFrame ack;
  std::array<PendingResponse, 4> out{};
  RequestAnswerLimiter lim;
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (core::TimeUs now = 0; now < 1'000'000; now += 1'000) {
    if (decode_request(f, kUs, r) == RequestStatus::kOk) {
      q.push(
          {r.pgn + static_cast<std::uint32_t>(now % 16), r.requester, RequestAction::kNack, now});
    }
    for (std::size_t i = 0, n = q.take(now, out.data(), 2); i < n; ++i) {
      if (lim.decide(out[i], now) != AnswerDecision::kDrop) {
        make_ack(AckControl::kNack, out[i].pgn, out[i].requester, kUs, ack);
      }
    }
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
}

}  // namespace
}  // namespace fg::j1939
