// Request decoding, acknowledgement frames byte by byte, the NACK rule and the pending queue.
// This binary also counts heap allocations (core/allocation_counter_for_tests.h, only here).
#include "j1939/request.h"

#include <gtest/gtest.h>

#include <array>
#include <vector>

#include "core/allocation_counter_for_tests.h"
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

TEST(DecodeRequest, MalformedLengthsFdAndPgn) {
  Request r;
  r.pgn = 0x1234;
  for (std::uint8_t len : {0, 1, 2, 4, 8}) {
    std::vector<std::uint8_t> d(len, 0x00);
    EXPECT_EQ(decode_request(request_frame(0x18EA8026, d), kUs, r), RequestStatus::kMalformed)
        << int(len);
  }
  auto fd = request_frame(0x18EA8026, {0xCA, 0xFE, 0});
  fd.fd = true;
  EXPECT_EQ(decode_request(fd, kUs, r), RequestStatus::kMalformed);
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
  for (std::uint32_t pgn : {0xEE00u, 0xFECAu, 0xEF00u, 0xFF10u, 0xFF13u, 0xFF16u, 0xFF18u}) {
    EXPECT_TRUE(fieldgridd_serves(pgn)) << std::hex << pgn;
  }
  for (std::uint32_t pgn : {0xFF0Fu, 0xFF19u, 0xEA00u, 0xE800u, 0xFECBu, 0xF0E4u, 0x1FECAu}) {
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
  ASSERT_TRUE(q.push(pending(0xFECA, 0x27, 30)));                       // other requester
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

TEST(RequestNoHeap, DecodeAckQueueAllocateNothing) {
  const auto f = request_frame(0x18EA8026, {0xCA, 0xFE, 0x00});
  RequestQueue q;
  Request r;
  bus::CanFrame ack;
  std::array<PendingResponse, 4> out{};
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (core::TimeUs now = 0; now < 1'000'000; now += 1'000) {
    if (decode_request(f, kUs, r) == RequestStatus::kOk) {
      q.push({r.pgn + static_cast<std::uint32_t>(now % 16), r.requester, RequestAction::kNack, now});
    }
    for (std::size_t i = 0, n = q.take(now, out.data(), 2); i < n; ++i) {
      make_ack(AckControl::kNack, out[i].pgn, out[i].requester, kUs, ack);
    }
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
}

}  // namespace
}  // namespace fg::j1939
