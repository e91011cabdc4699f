// TP/ETP state machines against a FakeClock and FakeCanPorts. This binary also counts heap
// allocations (core/allocation_counter_test_support.h is included here and nowhere else in it).
#include "j1939/transport.h"

#include <gtest/gtest.h>

#include <array>
#include <cstring>
#include <memory>

#include "bus/fake_can_port.h"
#include "core/allocation_counter_test_support.h"
#include "core/clock.h"
#include "j1939/id.h"

namespace fg::j1939 {
namespace {

constexpr std::uint8_t kUs = 0x80;
constexpr std::uint8_t kPeer = 0x26;
constexpr std::uint32_t kPgn = 0xFF10;  // Proprietary B: what the transfers carry
using Port = bus::BasicFakeCanPort<64, 512>;
using Bytes = std::array<std::uint8_t, 8>;

bus::CanFrame frame(std::uint32_t pgn, std::uint8_t src, std::uint8_t dst, const Bytes& d) {
  bus::CanFrame f;
  f.id = encode_id({7, pgn, src, dst});
  f.len = 8;
  std::copy(d.begin(), d.end(), f.data.begin());
  return f;
}
std::uint8_t b0(std::uint32_t v) { return static_cast<std::uint8_t>(v & 0xFF); }
std::uint8_t b1(std::uint32_t v) { return static_cast<std::uint8_t>((v >> 8) & 0xFF); }
std::uint8_t b2(std::uint32_t v) { return static_cast<std::uint8_t>((v >> 16) & 0xFF); }
std::uint8_t b3(std::uint32_t v) { return static_cast<std::uint8_t>((v >> 24) & 0xFF); }

// Frames a peer sends us.
bus::CanFrame rts(std::uint32_t size, std::uint32_t packets, std::uint8_t max = 0xFF,
                  std::uint8_t src = kPeer) {
  return frame(kPgnTpCm, src, kUs,
               {kTpRts, b0(size), b1(size), b0(packets), max, b0(kPgn), b1(kPgn), b2(kPgn)});
}
bus::CanFrame cts(std::uint8_t count, std::uint8_t next, std::uint32_t pgn = kPgn) {
  return frame(kPgnTpCm, kPeer, kUs, {kTpCts, count, next, 0xFF, 0xFF, b0(pgn), b1(pgn), b2(pgn)});
}
bus::CanFrame eoma(std::uint32_t size, std::uint32_t packets) {
  return frame(kPgnTpCm, kPeer, kUs,
               {kTpEoma, b0(size), b1(size), b0(packets), 0xFF, b0(kPgn), b1(kPgn), b2(kPgn)});
}
bus::CanFrame abort_from_peer(std::uint8_t reason, bool etp = false) {
  return frame(etp ? kPgnEtpCm : kPgnTpCm, kPeer, kUs,
               {kCmAbort, reason, 0xFF, 0xFF, 0xFF, b0(kPgn), b1(kPgn), b2(kPgn)});
}
bus::CanFrame bam(std::uint32_t size, std::uint32_t packets, std::uint8_t src = kPeer) {
  return frame(kPgnTpCm, src, kGlobalAddress,
               {kTpBam, b0(size), b1(size), b0(packets), 0xFF, b0(kPgn), b1(kPgn), b2(kPgn)});
}
bus::CanFrame dt(std::uint8_t seq, std::uint8_t dst = kUs, std::uint8_t src = kPeer,
                 bool etp = false) {
  Bytes d{};
  d[0] = seq;
  for (int i = 1; i < 8; ++i) d[i] = static_cast<std::uint8_t>(seq * 7 + i);
  return frame(etp ? kPgnEtpDt : kPgnTpDt, src, dst, d);
}
bus::CanFrame etp_rts(std::uint32_t size) {
  return frame(kPgnEtpCm, kPeer, kUs,
               {kEtpRts, b0(size), b1(size), b2(size), b3(size), b0(kPgn), b1(kPgn), b2(kPgn)});
}
bus::CanFrame etp_cts(std::uint8_t count, std::uint32_t next) {
  return frame(kPgnEtpCm, kPeer, kUs,
               {kEtpCts, count, b0(next), b1(next), b2(next), b0(kPgn), b1(kPgn), b2(kPgn)});
}
bus::CanFrame dpo(std::uint8_t count, std::uint32_t offset, std::uint32_t pgn = kPgn) {
  return frame(kPgnEtpCm, kPeer, kUs,
               {kEtpDpo, count, b0(offset), b1(offset), b2(offset), b0(pgn), b1(pgn), b2(pgn)});
}

std::uint32_t pgn_in(const bus::CanFrame& f) {
  return f.data[5] | (f.data[6] << 8) | (f.data[7] << 16);
}
bool is_abort(const bus::CanFrame& f, std::uint8_t reason, std::uint32_t cm_pgn = kPgnTpCm) {
  const Id id = decode_id(f.id);
  return id.pgn == cm_pgn && f.data[0] == kCmAbort && f.data[1] == reason && pgn_in(f) == kPgn;
}

std::array<std::uint8_t, TransportProtocol::kMaxPayload> pattern() {
  std::array<std::uint8_t, TransportProtocol::kMaxPayload> p{};
  for (std::size_t i = 0; i < p.size(); ++i)
    p[i] = static_cast<std::uint8_t>((i * 31 + i / 251) & 0xFF);
  return p;
}

class TransportTest : public ::testing::Test {
 protected:
  explicit TransportTest(TransportConfig config = {}) : tp(kUs, config) {}
  core::TimeUs now() const { return clock.now_us(); }
  void feed(const bus::CanFrame& f) { tp.on_frame(f, now(), port); }
  void poll() { tp.poll(now(), port); }
  void advance(core::TimeUs us) { clock.advance_us(us); }

  core::FakeClock clock{1'000'000};
  Port port;
  TransportProtocol tp;
  const std::array<std::uint8_t, TransportProtocol::kMaxPayload> data = pattern();
};

// ---- BAM transmit ----------------------------------------------------------------------------

TEST_F(TransportTest, BamTxAnnouncesThenSpacesPacketsFiftyMs) {
  const TxHandle h = tp.send(kPgn, kGlobalAddress, data.data(), 20, now());
  ASSERT_TRUE(h.valid());
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  const bus::CanFrame& cm = port.sent(0);
  const Id id = decode_id(cm.id);
  EXPECT_EQ(id.pgn, kPgnTpCm);
  EXPECT_EQ(id.destination, kGlobalAddress);
  EXPECT_EQ(id.source, kUs);
  EXPECT_EQ(id.priority, 7);
  EXPECT_EQ(cm.len, 8);
  EXPECT_EQ(cm.data[0], kTpBam);
  EXPECT_EQ(cm.data[1], 20);
  EXPECT_EQ(cm.data[2], 0);
  EXPECT_EQ(cm.data[3], 3);
  EXPECT_EQ(cm.data[4], 0xFF);
  EXPECT_EQ(pgn_in(cm), kPgn);
  for (int packet = 1; packet <= 3; ++packet) {
    advance(kBamMinIntervalUs - 1);
    poll();
    EXPECT_EQ(port.sent_count(), static_cast<std::size_t>(packet)) << "too early";
    advance(1);
    poll();
    ASSERT_EQ(port.sent_count(), static_cast<std::size_t>(packet + 1));
    const bus::CanFrame& f = port.last_sent();
    EXPECT_EQ(decode_id(f.id).pgn, kPgnTpDt);
    EXPECT_EQ(decode_id(f.id).destination, kGlobalAddress);
    EXPECT_EQ(f.data[0], packet);
    for (int i = 0; i < 7; ++i) {
      const int at = (packet - 1) * 7 + i;
      EXPECT_EQ(f.data[1 + i], at < 20 ? data[at] : 0xFF) << "byte " << at;
    }
  }
  EXPECT_EQ(tp.outcome(h), TxOutcome::kDone);
  EXPECT_EQ(tp.counters().tx_completed_bam.value(), 1u);
  EXPECT_EQ(tp.counters().late_frames.value(), 0u);
  advance(1'000'000);
  poll();
  EXPECT_EQ(port.sent_count(), 4u);
}

TEST(TransportConfigTest, BamIntervalClampedTo50To200Ms) {
  TransportConfig fast;
  fast.bam_interval_us = 1'000;
  EXPECT_EQ(TransportProtocol(kUs, fast).config().bam_interval_us, kBamMinIntervalUs);
  TransportConfig slow;
  slow.bam_interval_us = 900'000;
  EXPECT_EQ(TransportProtocol(kUs, slow).config().bam_interval_us, kBamMaxIntervalUs);
}

TEST_F(TransportTest, BamTxLateSendIsCounted) {
  tp.send(kPgn, kGlobalAddress, data.data(), 9, now());
  poll();
  advance(kBamMaxIntervalUs + 1);
  poll();
  EXPECT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(tp.counters().late_frames.value(), 1u);
}

// ---- RTS/CTS transmit ------------------------------------------------------------------------

TEST_F(TransportTest, RtsCtsTxHonoursWindowsHoldAndEndOfMsgAck) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());  // 5 packets
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  const bus::CanFrame r = port.sent(0);
  EXPECT_EQ(decode_id(r.id).pgn, kPgnTpCm);
  EXPECT_EQ(decode_id(r.id).destination, kPeer);
  EXPECT_EQ(r.data[0], kTpRts);
  EXPECT_EQ(r.data[1], 30);
  EXPECT_EQ(r.data[2], 0);
  EXPECT_EQ(r.data[3], 5);
  EXPECT_EQ(r.data[4], 0xFF);
  EXPECT_EQ(pgn_in(r), kPgn);
  port.clear_sent();
  poll();
  EXPECT_EQ(port.sent_count(), 0u) << "nothing before a CTS";

  feed(cts(2, 1));
  poll();
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(port.sent(0).data[0], 1);
  EXPECT_EQ(port.sent(1).data[0], 2);
  EXPECT_EQ(decode_id(port.sent(1).id).pgn, kPgnTpDt);
  EXPECT_EQ(port.sent(1).data[1], data[7]);
  port.clear_sent();
  poll();
  EXPECT_EQ(port.sent_count(), 0u) << "window of 2 respected";

  feed(cts(0, 3));  // hold
  advance(kT4Us);
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  feed(cts(3, 3));
  poll();
  ASSERT_EQ(port.sent_count(), 3u);
  EXPECT_EQ(port.sent(0).data[0], 3);
  EXPECT_EQ(port.sent(2).data[0], 5);
  EXPECT_EQ(port.sent(2).data[1], data[28]);
  EXPECT_EQ(port.sent(2).data[2], data[29]);
  EXPECT_EQ(port.sent(2).data[3], 0xFF);
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  feed(eoma(30, 5));
  EXPECT_EQ(tp.outcome(h), TxOutcome::kDone);
  EXPECT_EQ(tp.counters().tx_completed_tp.value(), 1u);
}

class TransportBudgetTest : public TransportTest {
 protected:
  static TransportConfig four() {
    TransportConfig c;
    c.max_frames_per_poll = 4;
    return c;
  }
  TransportBudgetTest() : TransportTest(four()) {}
};

TEST_F(TransportBudgetTest, PollSendsAtMostMaxFramesPerPoll) {
  tp.send(kPgn, kPeer, data.data(), 16 * 7, now());
  poll();
  port.clear_sent();
  feed(cts(16, 1));
  for (int k = 0; k < 4; ++k) {
    poll();
    EXPECT_EQ(port.sent_count(), 4u * (k + 1));
  }
  poll();
  EXPECT_EQ(port.sent_count(), 16u);
}

TEST_F(TransportTest, CtsAskingAgainRetransmits) {
  tp.send(kPgn, kPeer, data.data(), 21, now());  // 3 packets
  poll();
  feed(cts(3, 1));
  poll();
  port.clear_sent();
  feed(cts(2, 2));  // receiver lost 2 and 3
  poll();
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(port.sent(0).data[0], 2);
  EXPECT_EQ(tp.counters().tx_retransmits.value(), 1u);
}

TEST_F(TransportTest, TxT3AfterRtsJustBelowAndAbove) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  port.clear_sent();
  advance(kT3Us);
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  advance(1);
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_abort(port.sent(0), abort_reason::kTimeout));
  EXPECT_EQ(decode_id(port.sent(0).id).destination, kPeer);
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
  EXPECT_EQ(tp.abort_reason_of(h), abort_reason::kTimeout);
  EXPECT_EQ(tp.counters().tx_timeout_t3.value(), 1u);
  EXPECT_EQ(tp.counters().aborts_sent[abort_reason::kTimeout].value(), 1u);
}

TEST_F(TransportTest, TxT3AfterWindowWaitingForNextCts) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  feed(cts(2, 1));
  poll();
  advance(kT3Us);
  poll();
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  advance(1);
  poll();
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kTimeout));
}

TEST_F(TransportTest, TxT3WaitingForEndOfMsgAck) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 14, now());
  poll();
  feed(cts(2, 1));
  poll();
  advance(kT3Us);
  poll();
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  advance(1);
  poll();
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
  EXPECT_EQ(tp.counters().tx_timeout_t3.value(), 1u);
}

TEST_F(TransportTest, TxT4AfterHoldJustBelowAndAbove) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  feed(cts(0, 1));
  port.clear_sent();
  advance(kT4Us);
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  feed(cts(0, 1));  // a repeated hold restarts T4
  advance(kT4Us);
  poll();
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  advance(1);
  poll();
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_abort(port.sent(0), abort_reason::kTimeout));
  EXPECT_EQ(tp.counters().tx_timeout_t4.value(), 1u);
}

TEST_F(TransportBudgetTest, CtsWhileSendingAbortsWithReason4) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 70, now());
  poll();
  feed(cts(10, 1));
  poll();  // 4 of 10 sent
  port.clear_sent();
  feed(cts(10, 1));
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_abort(port.sent(0), abort_reason::kCtsWhileSending));
  EXPECT_EQ(tp.abort_reason_of(h), abort_reason::kCtsWhileSending);
  EXPECT_EQ(tp.counters().tx_cts_while_sending.value(), 1u);
}

TEST_F(TransportTest, CtsBeyondMessageAborts) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  feed(cts(4, 3));  // 3..6 of 5
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kOther));
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
  EXPECT_EQ(tp.counters().tx_bad_cts.value(), 1u);
}

TEST_F(TransportTest, EtpTxSendsDpoBeforeEachWindow) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 1800, now());  // 258 packets
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  const bus::CanFrame r = port.sent(0);
  EXPECT_EQ(decode_id(r.id).pgn, kPgnEtpCm);
  EXPECT_EQ(r.data[0], kEtpRts);
  EXPECT_EQ(r.data[1] | (r.data[2] << 8) | (r.data[3] << 16) | (r.data[4] << 24), 1800);
  EXPECT_EQ(pgn_in(r), kPgn);
  port.clear_sent();
  feed(etp_cts(3, 1));
  poll();
  ASSERT_EQ(port.sent_count(), 4u);
  EXPECT_EQ(port.sent(0).data[0], kEtpDpo);
  EXPECT_EQ(port.sent(0).data[1], 3);
  EXPECT_EQ(port.sent(0).data[2], 0);
  EXPECT_EQ(pgn_in(port.sent(0)), kPgn);
  EXPECT_EQ(decode_id(port.sent(1).id).pgn, kPgnEtpDt);
  EXPECT_EQ(port.sent(1).data[0], 1);
  EXPECT_EQ(port.sent(3).data[0], 3);
  port.clear_sent();
  feed(etp_cts(2, 257));  // the last two packets: offset 256, relative sequences 1, 2
  poll();
  ASSERT_EQ(port.sent_count(), 3u);
  EXPECT_EQ(port.sent(0).data[2] | (port.sent(0).data[3] << 8), 256);
  EXPECT_EQ(port.sent(1).data[0], 1);
  EXPECT_EQ(port.sent(1).data[1], data[256 * 7]);
  EXPECT_EQ(port.sent(2).data[0], 2);
  EXPECT_EQ(port.sent(2).data[1], data[1799]);  // packet 258 carries the last byte only
  EXPECT_EQ(port.sent(2).data[2], 0xFF);
  feed(frame(kPgnEtpCm, kPeer, kUs,
             {kEtpEoma, b0(1800), b1(1800), 0, 0, b0(kPgn), b1(kPgn), b2(kPgn)}));
  EXPECT_EQ(tp.outcome(h), TxOutcome::kDone);
  EXPECT_EQ(tp.counters().tx_completed_etp.value(), 1u);
}

TEST_F(TransportTest, EtpCtsBeyondMessageAbortsWithReason15) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 2000, now());  // 286 packets
  poll();
  EXPECT_EQ(port.last_sent().data[0], kEtpRts);
  feed(etp_cts(10, 280));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kEtpCtsBeyondMessage, kPgnEtpCm));
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
}

TEST_F(TransportTest, TxAbortedByPeer) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  feed(abort_from_peer(abort_reason::kResources));
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
  EXPECT_EQ(tp.abort_reason_of(h), abort_reason::kResources);
  EXPECT_EQ(tp.counters().tx_aborted_by_peer.value(), 1u);
  EXPECT_EQ(tp.counters().aborts_received[abort_reason::kResources].value(), 1u);
  port.clear_sent();
  advance(kT3Us * 2);
  poll();
  EXPECT_EQ(port.sent_count(), 0u) << "no abort back";
}

TEST_F(TransportTest, StrayCtsAndEomaIgnored) {
  feed(cts(2, 1));
  feed(eoma(30, 5));
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_EQ(tp.counters().tx_unexpected_cm.value(), 2u);
}

TEST_F(TransportTest, SendRefusals) {
  EXPECT_FALSE(tp.send(kPgn, kPeer, data.data(), 8, now()).valid());
  EXPECT_FALSE(
      tp.send(kPgn, kPeer, data.data(), TransportProtocol::kMaxPayload + 1, now()).valid());
  EXPECT_FALSE(tp.send(kPgn, kGlobalAddress, data.data(), kTpMaxPayload + 1, now()).valid());
  EXPECT_EQ(tp.counters().tx_refused_length.value(), 3u);
  const TxHandle a = tp.send(kPgn, kPeer, data.data(), 9, now());
  ASSERT_TRUE(a.valid());
  EXPECT_FALSE(tp.send(kPgn, kPeer, data.data(), 9, now()).valid());
  EXPECT_EQ(tp.counters().tx_refused_busy.value(), 1u);
  ASSERT_TRUE(tp.send(kPgn, kGlobalAddress, data.data(), 9, now()).valid());
  EXPECT_FALSE(tp.send(kPgn, 0x30, data.data(), 9, now()).valid());
  EXPECT_EQ(tp.counters().tx_refused_no_slot.value(), 1u);
  EXPECT_EQ(tp.active_tx_sessions(), TransportProtocol::kTxSessions);
  // An aborted slot is reusable; its old handle then reports kUnknown.
  poll();
  feed(abort_from_peer(abort_reason::kTimeout));
  EXPECT_EQ(tp.outcome(a), TxOutcome::kAborted);
  const TxHandle c = tp.send(kPgn, 0x30, data.data(), 9, now());
  EXPECT_TRUE(c.valid());
  EXPECT_EQ(tp.outcome(a), TxOutcome::kUnknown);
}

TEST_F(TransportTest, RefusedFrameIsRetriedNextPoll) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 9, now());
  port.set_send_fails(true);
  poll();
  EXPECT_EQ(tp.counters().port_refused.value(), 1u);
  port.set_send_fails(false);
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.sent(0).data[0], kTpRts);
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
}

TEST_F(TransportTest, DeadPortDropsTransmitSessionsAfterT3) {
  port.set_send_fails(true);
  const TxHandle b = tp.send(kPgn, kGlobalAddress, data.data(), 20, now());
  const TxHandle r = tp.send(kPgn, kPeer, data.data(), 20, now());
  poll();
  advance(kT3Us);
  poll();
  EXPECT_EQ(tp.outcome(b), TxOutcome::kInProgress);
  EXPECT_EQ(tp.outcome(r), TxOutcome::kInProgress);
  advance(1);
  poll();
  EXPECT_EQ(tp.outcome(b), TxOutcome::kAborted);
  EXPECT_EQ(tp.outcome(r), TxOutcome::kAborted);
  EXPECT_EQ(tp.counters().tx_stalled.value(), 2u);
  EXPECT_TRUE(tp.send(kPgn, kPeer, data.data(), 20, now()).valid()) << "slots given back";
}

TEST_F(TransportTest, PortRefusingUpToT3MidWindowKeepsSession) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  feed(cts(5, 1));
  port.set_send_fails(true);
  poll();
  advance(kT3Us);
  poll();
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  port.set_send_fails(false);
  poll();  // progress restarts the guard
  EXPECT_EQ(tp.outcome(h), TxOutcome::kInProgress);
  EXPECT_EQ(port.sent_count(), 6u);  // RTS + 5 DT
  EXPECT_EQ(tp.counters().tx_stalled.value(), 0u);
}

TEST_F(TransportTest, HeldReceiverWithDeadPortFreesItsSlotAfterT2) {
  tp.set_receive_hold(true);
  feed(rts(30, 5));
  port.set_send_fails(true);
  advance(kThUs);
  poll();  // the CTS(0) repeat is refused
  advance(kT2Us);
  poll();
  EXPECT_EQ(tp.active_rx_sessions(), 1u);
  advance(1);
  poll();
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_EQ(tp.counters().rx_timeout_t2.value(), 1u);
}

// ---- BAM receive -----------------------------------------------------------------------------

TEST_F(TransportTest, BamRxReassembles) {
  feed(bam(20, 3));
  feed(dt(1, kGlobalAddress));
  feed(dt(2, kGlobalAddress));
  EXPECT_EQ(tp.front_message(), nullptr);
  EXPECT_EQ(tp.active_rx_sessions(), 1u);
  feed(dt(3, kGlobalAddress));
  EXPECT_EQ(port.sent_count(), 0u) << "a broadcast is never answered";
  const TransportMessage* m = tp.front_message();
  ASSERT_NE(m, nullptr);
  EXPECT_EQ(m->pgn, kPgn);
  EXPECT_EQ(m->source, kPeer);
  EXPECT_EQ(m->destination, kGlobalAddress);
  EXPECT_EQ(m->len, 20u);
  EXPECT_EQ(m->data[0], dt(1).data[1]);
  EXPECT_EQ(m->data[19], dt(3).data[6]);
  EXPECT_EQ(tp.counters().rx_completed_bam.value(), 1u);
  tp.pop_message();
  EXPECT_EQ(tp.front_message(), nullptr);
}

TEST_F(TransportTest, BamRxDuplicateDiscardedOutOfOrderDropped) {
  feed(bam(20, 3));
  feed(dt(1, kGlobalAddress));
  feed(dt(1, kGlobalAddress));
  EXPECT_EQ(tp.counters().rx_bam_duplicate.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 1u);
  feed(dt(3, kGlobalAddress));
  EXPECT_EQ(tp.counters().rx_bam_bad_sequence.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  feed(dt(2, kGlobalAddress));
  EXPECT_EQ(tp.counters().rx_orphan_dt.value(), 1u);
  EXPECT_EQ(port.sent_count(), 0u);
}

TEST_F(TransportTest, BamRxT1JustBelowAndAbove) {
  feed(bam(20, 3));
  advance(kT1Us);
  poll();
  feed(dt(1, kGlobalAddress));
  advance(kT1Us);
  poll();
  EXPECT_EQ(tp.active_rx_sessions(), 1u);
  advance(1);
  poll();
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_EQ(tp.counters().rx_bam_timeout.value(), 1u);
  EXPECT_EQ(port.sent_count(), 0u);
}

TEST_F(TransportTest, BamRxTooLargeMalformedAndRestart) {
  feed(bam(1786, 255));
  EXPECT_EQ(tp.counters().rx_refused_too_large.value(), 1u);
  feed(bam(20, 4));
  EXPECT_EQ(tp.counters().rx_refused_malformed.value(), 1u);
  feed(bam(20, 3));
  feed(dt(1, kGlobalAddress));
  feed(bam(9, 2));
  EXPECT_EQ(tp.counters().rx_bam_restarted.value(), 1u);
  feed(dt(1, kGlobalAddress));
  feed(dt(2, kGlobalAddress));
  ASSERT_NE(tp.front_message(), nullptr);
  EXPECT_EQ(tp.front_message()->len, 9u);
  EXPECT_EQ(port.sent_count(), 0u);
}

// ---- RTS/CTS receive -------------------------------------------------------------------------

class TransportWindowTest : public TransportTest {
 protected:
  static TransportConfig window4() {
    TransportConfig c;
    c.window_packets = 4;
    return c;
  }
  TransportWindowTest() : TransportTest(window4()) {}
};

TEST_F(TransportWindowTest, RtsAnsweredAtOnceWithConfiguredWindowThenEndOfMsgAck) {
  feed(rts(40, 6));
  ASSERT_EQ(port.sent_count(), 1u) << "CTS within Tr: in the same call";
  bus::CanFrame c = port.sent(0);
  EXPECT_EQ(decode_id(c.id).pgn, kPgnTpCm);
  EXPECT_EQ(decode_id(c.id).destination, kPeer);
  EXPECT_EQ(decode_id(c.id).source, kUs);
  EXPECT_EQ(c.data[0], kTpCts);
  EXPECT_EQ(c.data[1], 4);
  EXPECT_EQ(c.data[2], 1);
  EXPECT_EQ(pgn_in(c), kPgn);
  for (std::uint8_t s = 1; s <= 4; ++s) feed(dt(s));
  ASSERT_EQ(port.sent_count(), 2u);
  c = port.sent(1);
  EXPECT_EQ(c.data[0], kTpCts);
  EXPECT_EQ(c.data[1], 2);
  EXPECT_EQ(c.data[2], 5);
  feed(dt(5));
  EXPECT_EQ(tp.front_message(), nullptr);
  feed(dt(6));
  ASSERT_EQ(port.sent_count(), 3u);
  const bus::CanFrame& e = port.sent(2);
  EXPECT_EQ(e.data[0], kTpEoma);
  EXPECT_EQ(e.data[1], 40);
  EXPECT_EQ(e.data[2], 0);
  EXPECT_EQ(e.data[3], 6);
  EXPECT_EQ(pgn_in(e), kPgn);
  const TransportMessage* m = tp.front_message();
  ASSERT_NE(m, nullptr);
  EXPECT_EQ(m->destination, kUs);
  EXPECT_EQ(m->source, kPeer);
  EXPECT_EQ(m->len, 40u);
  EXPECT_EQ(m->data[35], dt(6).data[1]);
  EXPECT_EQ(m->data[39], dt(6).data[5]);
  EXPECT_EQ(tp.counters().rx_completed_tp.value(), 1u);
  EXPECT_EQ(tp.counters().late_frames.value(), 0u);
}

TEST_F(TransportTest, RtsMaxPacketsPerCtsRespected) {
  feed(rts(100, 15, 3));
  EXPECT_EQ(port.last_sent().data[1], 3);
}

TEST_F(TransportTest, OtherNodesConnectionsIgnored) {
  bus::CanFrame r = rts(30, 5);
  r.id = encode_id({7, kPgnTpCm, kPeer, 0x55});
  feed(r);
  feed(dt(1, 0x55));
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
}

TEST_F(TransportTest, RxT2AfterCtsJustBelowAndAbove) {
  feed(rts(30, 5));
  port.clear_sent();
  advance(kT2Us);
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  advance(1);
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_abort(port.sent(0), abort_reason::kTimeout));
  EXPECT_EQ(tp.counters().rx_timeout_t2.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
}

TEST_F(TransportTest, RxT1BetweenPacketsJustBelowAndAbove) {
  feed(rts(30, 5));
  feed(dt(1));
  port.clear_sent();
  advance(kT1Us);
  poll();
  feed(dt(2));
  advance(kT1Us);
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  advance(1);
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_abort(port.sent(0), abort_reason::kTimeout));
  EXPECT_EQ(tp.counters().rx_timeout_t1.value(), 1u);
  EXPECT_EQ(tp.counters().rx_timeout_t2.value(), 0u);
}

TEST_F(TransportTest, RxDuplicateSequenceAbortsWithReason8) {
  feed(rts(30, 5));
  feed(dt(1));
  feed(dt(2));
  feed(dt(2));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kDuplicateSequence));
  EXPECT_EQ(tp.counters().rx_duplicate_sequence.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
}

TEST_F(TransportTest, RxOutOfOrderSequenceAbortsWithReason7) {
  feed(rts(30, 5));
  feed(dt(1));
  feed(dt(3));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kBadSequence));
  EXPECT_EQ(tp.counters().rx_bad_sequence.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  feed(dt(4));
  EXPECT_EQ(tp.counters().rx_orphan_dt.value(), 1u);
}

TEST_F(TransportTest, RxTooLargeRtsRefused) {
  feed(rts(1786, 0xFF));
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_abort(port.sent(0), abort_reason::kTpTooLarge));
  feed(etp_rts(TransportProtocol::kMaxPayload + 1));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kResources, kPgnEtpCm));
  EXPECT_EQ(tp.counters().rx_refused_too_large.value(), 2u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_EQ(tp.counters().aborts_sent[abort_reason::kTpTooLarge].value(), 1u);
}

TEST_F(TransportTest, RxMalformedRtsRefused) {
  feed(rts(30, 4));  // 30 bytes need 5 packets
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kOther));
  feed(rts(8, 2));
  EXPECT_EQ(tp.counters().rx_refused_malformed.value(), 2u);
  EXPECT_EQ(tp.counters().aborts_sent[kAbortSlotOther].value(), 2u);
  bus::CanFrame short_cm = rts(30, 5);
  short_cm.len = 7;
  feed(short_cm);
  EXPECT_EQ(tp.counters().malformed.value(), 1u);
}

TEST_F(TransportTest, RxSecondRtsFromSamePeerAlreadyInSession) {
  feed(rts(30, 5));
  feed(rts(30, 5));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kAlreadyInSession));
  EXPECT_EQ(tp.counters().rx_refused_busy.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 1u);
  for (std::uint8_t s = 1; s <= 5; ++s) feed(dt(s));
  EXPECT_NE(tp.front_message(), nullptr) << "the first session is unharmed";
}

TEST_F(TransportTest, RxSessionsBeyondTheTableRefusedWithResources) {
  for (std::uint8_t k = 0; k < TransportProtocol::kRxSessions; ++k) {
    feed(rts(30, 5, 0xFF, static_cast<std::uint8_t>(0x10 + k)));
    EXPECT_EQ(port.last_sent().data[0], kTpCts);
  }
  EXPECT_EQ(tp.active_rx_sessions(), TransportProtocol::kRxSessions);
  feed(rts(30, 5, 0xFF, 0x40));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kResources));
  EXPECT_EQ(decode_id(port.last_sent().id).destination, 0x40);
  feed(bam(20, 3, 0x41));
  EXPECT_EQ(tp.counters().rx_refused_no_slot.value(), 2u);
  EXPECT_EQ(tp.counters().aborts_sent[abort_reason::kResources].value(), 1u);
  // A completed but unread message keeps its slot until pop_message().
  for (std::uint8_t s = 1; s <= 5; ++s) feed(dt(s, kUs, 0x10));
  feed(rts(30, 5, 0xFF, 0x40));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kResources));
  tp.pop_message();
  feed(rts(30, 5, 0xFF, 0x40));
  EXPECT_EQ(port.last_sent().data[0], kTpCts);
}

TEST_F(TransportTest, RxHoldRepeatsEveryThThenReleases) {
  tp.set_receive_hold(true);
  feed(rts(30, 5));
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.sent(0).data[0], kTpCts);
  EXPECT_EQ(port.sent(0).data[1], 0);
  for (int k = 0; k < 3; ++k) {
    advance(kThUs - 1);
    poll();
    EXPECT_EQ(port.sent_count(), static_cast<std::size_t>(k + 1));
    advance(1);
    poll();
    ASSERT_EQ(port.sent_count(), static_cast<std::size_t>(k + 2));
    EXPECT_EQ(port.last_sent().data[1], 0);
  }
  EXPECT_EQ(tp.counters().rx_holds_sent.value(), 4u);
  tp.set_receive_hold(false);
  poll();
  EXPECT_EQ(port.last_sent().data[1], 5);
  EXPECT_EQ(port.last_sent().data[2], 1);
  for (std::uint8_t s = 1; s <= 5; ++s) feed(dt(s));
  EXPECT_NE(tp.front_message(), nullptr);
}

TEST_F(TransportTest, RxDtWhileHoldingAbortsWithReason6) {
  tp.set_receive_hold(true);
  feed(rts(30, 5));
  feed(dt(1));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kUnexpectedDt));
  EXPECT_EQ(tp.counters().rx_unexpected_dt.value(), 1u);
}

TEST_F(TransportTest, RxAbortedByPeerFreesSession) {
  feed(rts(30, 5));
  feed(dt(1));
  feed(abort_from_peer(abort_reason::kTimeout));
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_EQ(tp.counters().rx_aborted_by_peer.value(), 1u);
  EXPECT_EQ(tp.counters().aborts_received[abort_reason::kTimeout].value(), 1u);
}

TEST_F(TransportTest, RxCtsRefusedByPortRetriedAndCountedLate) {
  port.set_send_fails(true);
  feed(rts(30, 5));
  advance(kTrUs + 1);
  poll();
  EXPECT_EQ(tp.counters().port_refused.value(), 2u);
  port.set_send_fails(false);
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.sent(0).data[0], kTpCts);
  EXPECT_EQ(tp.counters().late_frames.value(), 1u);
}

TEST_F(TransportTest, RxCtsRetriedWithinTrIsNotLate) {
  port.set_send_fails(true);
  feed(rts(30, 5));
  advance(kTrUs);
  port.set_send_fails(false);
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(tp.counters().late_frames.value(), 0u);
}

TEST_F(TransportTest, MessagesQueuedInCompletionOrder) {
  feed(rts(9, 2, 0xFF, 0x11));
  feed(bam(9, 2, 0x12));
  feed(dt(1, kGlobalAddress, 0x12));
  feed(dt(2, kGlobalAddress, 0x12));
  feed(dt(1, kUs, 0x11));
  feed(dt(2, kUs, 0x11));
  ASSERT_NE(tp.front_message(), nullptr);
  EXPECT_EQ(tp.front_message()->source, 0x12);
  tp.pop_message();
  ASSERT_NE(tp.front_message(), nullptr);
  EXPECT_EQ(tp.front_message()->source, 0x11);
  tp.pop_message();
  EXPECT_EQ(tp.front_message(), nullptr);
}

// ---- ETP receive -----------------------------------------------------------------------------

TEST_F(TransportTest, EtpRxCtsDpoAndAborts) {
  feed(etp_rts(2000));
  ASSERT_EQ(port.sent_count(), 1u);
  const bus::CanFrame c = port.sent(0);
  EXPECT_EQ(decode_id(c.id).pgn, kPgnEtpCm);
  EXPECT_EQ(c.data[0], kEtpCts);
  EXPECT_EQ(c.data[1], 16);
  EXPECT_EQ(c.data[2], 1);
  EXPECT_EQ(c.data[3], 0);
  EXPECT_EQ(c.data[4], 0);
  feed(dt(1, kUs, kPeer, true));  // before the DPO
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kUnexpectedDt, kPgnEtpCm));

  feed(etp_rts(2000));
  feed(dpo(16, 5));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kEtpBadDpoOffset, kPgnEtpCm));
  feed(etp_rts(2000));
  feed(dpo(17, 0));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kEtpDpoPacketsOverCts, kPgnEtpCm));
  feed(etp_rts(2000));
  feed(dpo(16, 0, 0xFF11));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kEtpDpoPgnMismatch, kPgnEtpCm));
  EXPECT_EQ(tp.counters().rx_bad_dpo.value(), 3u);
  feed(etp_rts(2000));
  feed(dpo(16, 0));
  feed(dpo(16, 0));  // a second DPO for the same window, before any of its packets
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kEtpUnexpectedDpo, kPgnEtpCm));
  EXPECT_EQ(tp.counters().rx_bad_dpo.value(), 4u);

  feed(etp_rts(2000));
  feed(dpo(2, 0));  // fewer than allowed: a new CTS after two packets
  feed(dt(1, kUs, kPeer, true));
  feed(dt(2, kUs, kPeer, true));
  EXPECT_EQ(port.last_sent().data[0], kEtpCts);
  EXPECT_EQ(port.last_sent().data[2], 3);
  feed(dpo(16, 2));
  feed(dt(1, kUs, kPeer, true));
  feed(dt(1, kUs, kPeer, true));
  EXPECT_TRUE(is_abort(port.last_sent(), abort_reason::kDuplicateSequence, kPgnEtpCm));
}

// ---- the poll budget (found by fuzzing: a budget of 0 still sent control frames) ----------

TEST_F(TransportTest, ZeroBudgetSendsNoAnnouncementRtsOrDpo) {
  const TxHandle b = tp.send(kPgn, kGlobalAddress, data.data(), 20, now());
  const TxHandle r = tp.send(kPgn, kPeer, data.data(), 1800, now());  // ETP
  for (int k = 0; k < 3; ++k) {
    tp.poll(now(), port, 0);
    advance(kBamMinIntervalUs);
  }
  EXPECT_EQ(port.sent_count(), 0u) << "no BAM announcement, no RTS with a budget of 0";
  EXPECT_EQ(tp.outcome(b), TxOutcome::kInProgress);
  EXPECT_EQ(tp.outcome(r), TxOutcome::kInProgress);
  tp.poll(now(), port, 1);
  ASSERT_EQ(port.sent_count(), 1u) << "one frame: the budget";
  tp.poll(now(), port, 1);
  ASSERT_EQ(port.sent_count(), 2u);
  // Both announcements are out, one per poll, whichever session came first.
  const std::uint8_t first = port.sent(0).data[0];
  const std::uint8_t second = port.sent(1).data[0];
  EXPECT_TRUE((first == kTpBam && second == kEtpRts) || (first == kEtpRts && second == kTpBam));
  port.clear_sent();
  feed(etp_cts(3, 1));
  EXPECT_EQ(port.sent_count(), 0u);
  tp.poll(now(), port, 0);
  EXPECT_EQ(port.sent_count(), 0u) << "no DPO with a budget of 0";
  advance(kBamMinIntervalUs);
  tp.poll(now(), port, 0);
  EXPECT_EQ(port.sent_count(), 0u) << "no BAM packet with a budget of 0";
}

TEST_F(TransportTest, DpoAndEveryPacketCountAgainstTheBudget) {
  tp.send(kPgn, kPeer, data.data(), 1800, now());
  poll();
  port.clear_sent();
  feed(etp_cts(3, 1));
  tp.poll(now(), port, 2);
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(port.sent(0).data[0], kEtpDpo);
  EXPECT_EQ(decode_id(port.sent(1).id).pgn, kPgnEtpDt);
  EXPECT_EQ(port.sent(1).data[0], 1);
  tp.poll(now(), port, 1);
  ASSERT_EQ(port.sent_count(), 3u);
  EXPECT_EQ(port.sent(2).data[0], 2);
}

TEST_F(TransportTest, ZeroBudgetExpiresTimeoutsAndOwesTheAbort) {
  // Transmitter: T3 after the RTS.
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  // Receiver: T2 after our CTS (sent at once by on_frame, outside the budget).
  feed(rts(30, 5, 0xFF, 0x27));
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_EQ(port.sent(1).data[0], kTpCts);
  port.clear_sent();
  advance(kT3Us + 1);
  tp.poll(now(), port, 0);
  EXPECT_EQ(port.sent_count(), 0u) << "timeouts expire, their aborts wait for budget";
  EXPECT_EQ(tp.outcome(h), TxOutcome::kAborted);
  EXPECT_EQ(tp.counters().tx_timeout_t3.value(), 1u);
  EXPECT_EQ(tp.counters().rx_timeout_t2.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_EQ(tp.active_tx_sessions(), 0u);
  tp.poll(now(), port, 1);
  ASSERT_EQ(port.sent_count(), 1u);
  tp.poll(now(), port, 1);
  ASSERT_EQ(port.sent_count(), 2u);
  bool to_peer = false;
  bool to_sender = false;
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_TRUE(is_abort(port.sent(i), abort_reason::kTimeout));
    to_peer = to_peer || decode_id(port.sent(i).id).destination == kPeer;
    to_sender = to_sender || decode_id(port.sent(i).id).destination == 0x27;
  }
  EXPECT_TRUE(to_peer && to_sender);
  EXPECT_EQ(tp.counters().aborts_sent[abort_reason::kTimeout].value(), 2u);
  tp.poll(now(), port);
  EXPECT_EQ(port.sent_count(), 2u) << "each abort once";
}

TEST_F(TransportTest, OwedAbortGivenUpAfterT3WithoutBudget) {
  feed(rts(30, 5));
  feed(dt(1));
  port.clear_sent();
  advance(kT1Us + 1);
  tp.poll(now(), port, 0);
  EXPECT_EQ(tp.counters().rx_timeout_t1.value(), 1u);
  advance(kT3Us);
  tp.poll(now(), port, 0);
  EXPECT_EQ(tp.counters().aborts_dropped.value(), 0u);
  advance(1);
  tp.poll(now(), port, 0);
  EXPECT_EQ(tp.counters().aborts_dropped.value(), 1u);
  poll();
  EXPECT_EQ(port.sent_count(), 0u) << "too late to be of use";
  // The slot is free again: four new sessions fit.
  for (std::uint8_t k = 0; k < TransportProtocol::kRxSessions; ++k) {
    feed(rts(30, 5, 0xFF, static_cast<std::uint8_t>(0x10 + k)));
    EXPECT_EQ(port.last_sent().data[0], kTpCts);
  }
}

TEST_F(TransportTest, TxOwedAbortGivenUpAfterT3WithoutBudget) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  port.clear_sent();
  advance(kT3Us + 1);
  tp.poll(now(), port, 0);  // T3: aborted, the abort owed
  ASSERT_EQ(tp.outcome(h), TxOutcome::kAborted);
  EXPECT_FALSE(tp.send(kPgn, kPeer, data.data(), 30, now()).valid()) << "owes the peer its abort";
  advance(kT3Us);
  tp.poll(now(), port, 0);
  EXPECT_EQ(tp.counters().aborts_dropped.value(), 0u);
  advance(1);
  tp.poll(now(), port, 0);
  EXPECT_EQ(tp.counters().aborts_dropped.value(), 1u);
  EXPECT_EQ(tp.counters().tx_stalled.value(), 0u) << "the port never refused anything";
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_TRUE(tp.send(kPgn, kPeer, data.data(), 30, now()).valid()) << "the slot is free";
}

TEST_F(TransportTest, RefusedAbortFromOnFrameIsRetriedByPoll) {
  feed(rts(30, 5));
  port.set_send_fails(true);
  feed(dt(3));  // out of order: Abort(7), refused by the port
  EXPECT_EQ(tp.counters().rx_bad_sequence.value(), 1u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  port.set_send_fails(false);
  port.clear_sent();
  feed(dt(4));
  EXPECT_EQ(tp.counters().rx_orphan_dt.value(), 1u) << "the session is over";
  tp.poll(now(), port, 0);
  EXPECT_EQ(port.sent_count(), 0u);
  tp.poll(now(), port, 1);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_abort(port.sent(0), abort_reason::kBadSequence));
}

TEST_F(TransportTest, NewRtsSupersedesAnOwedAbort) {
  feed(rts(30, 5));
  port.set_send_fails(true);
  feed(dt(3));  // Abort(7) owed
  port.set_send_fails(false);
  feed(rts(30, 5));  // the peer starts over
  EXPECT_EQ(port.last_sent().data[0], kTpCts);
  EXPECT_EQ(tp.counters().aborts_dropped.value(), 1u);
  port.clear_sent();
  poll();
  EXPECT_EQ(port.sent_count(), 0u) << "no abort that would end the new session";
  for (std::uint8_t s = 1; s <= 5; ++s) feed(dt(s));
  EXPECT_NE(tp.front_message(), nullptr);
}

TEST_F(TransportBudgetTest, OwedCtsCountsAgainstTheBudget) {
  port.set_send_fails(true);
  feed(rts(30, 5, 0xFF, 0x11));  // CTS refused: owed to poll
  port.set_send_fails(false);
  tp.send(kPgn, kGlobalAddress, data.data(), 20, now());
  tp.send(kPgn, kPeer, data.data(), 30, now());
  tp.poll(now(), port, 1);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.sent(0).data[0], kTpCts);
  tp.poll(now(), port, 2);
  EXPECT_EQ(port.sent_count(), 3u);
}

// ---- send() refusals (found by fuzzing: a busy refusal returned a valid handle) ------------

TEST_F(TransportTest, EveryRefusalReturnsAnInvalidHandle) {
  // Slot 0 holds a finished BAM (reusable), slot 1 a transfer to kPeer.
  const TxHandle b = tp.send(kPgn, kGlobalAddress, data.data(), 9, now());
  const TxHandle r = tp.send(kPgn, kPeer, data.data(), 9, now());
  ASSERT_TRUE(b.valid() && r.valid());
  for (int k = 0; k < 4; ++k) {
    poll();
    advance(kBamMinIntervalUs);
  }
  ASSERT_EQ(tp.outcome(b), TxOutcome::kDone);
  const TxHandle busy = tp.send(kPgn, kPeer, data.data(), 9, now());
  EXPECT_FALSE(busy.valid()) << "refused (destination busy) although slot 0 was free";
  EXPECT_EQ(busy.slot, 0xFF);
  EXPECT_EQ(tp.outcome(busy), TxOutcome::kUnknown);
  EXPECT_EQ(tp.abort_reason_of(busy), 0);
  EXPECT_EQ(tp.counters().tx_refused_busy.value(), 1u);
  EXPECT_EQ(tp.outcome(b), TxOutcome::kDone) << "the refusal did not touch slot 0";
  EXPECT_FALSE(tp.send(kPgn, kNullAddress, data.data(), 9, now()).valid());
  EXPECT_FALSE(tp.send(kPgn, kUs, data.data(), 9, now()).valid());
  EXPECT_EQ(tp.counters().tx_refused_address.value(), 2u);
  EXPECT_FALSE(tp.send(kPgn, 0x30, nullptr, 9, now()).valid());
  EXPECT_EQ(tp.counters().tx_refused_length.value(), 1u);
  EXPECT_EQ(tp.outcome(TxHandle{}), TxOutcome::kUnknown);
  TxHandle forged;
  forged.slot = 0;  // a slot without a generation is no handle either
  EXPECT_FALSE(forged.valid());
  EXPECT_EQ(tp.outcome(forged), TxOutcome::kUnknown);
}

TEST_F(TransportTest, WithoutAnAddressOnlyBroadcastsAreReceived) {
  TransportProtocol none(kNullAddress);
  EXPECT_FALSE(none.send(kPgn, kPeer, data.data(), 20, now()).valid());
  EXPECT_FALSE(none.send(kPgn, kGlobalAddress, data.data(), 20, now()).valid());
  EXPECT_EQ(none.counters().tx_refused_address.value(), 2u);
  bus::CanFrame r = rts(30, 5);
  r.id = encode_id({7, kPgnTpCm, kPeer, kNullAddress});
  none.on_frame(r, now(), port);
  none.poll(now(), port);
  EXPECT_EQ(port.sent_count(), 0u) << "nothing answered from 0xFE";
  EXPECT_EQ(none.active_rx_sessions(), 0u);
  none.on_frame(bam(9, 2), now(), port);
  none.on_frame(dt(1, kGlobalAddress), now(), port);
  none.on_frame(dt(2, kGlobalAddress), now(), port);
  ASSERT_NE(none.front_message(), nullptr);
  EXPECT_EQ(none.front_message()->len, 9u);
}

// ---- sources 0xFE / 0xFF (found by fuzzing: sessions answered to the global address) -------

TEST_F(TransportTest, NullAndGlobalSourcesAreMalformed) {
  for (const std::uint8_t src : {kNullAddress, kGlobalAddress}) {
    feed(rts(30, 5, 0xFF, src));
    feed(bam(20, 3, src));
    feed(dt(1, kUs, src));
    feed(dt(1, kGlobalAddress, src));
    bus::CanFrame e = etp_rts(2000);
    e.id = encode_id({7, kPgnEtpCm, src, kUs});
    feed(e);
    bus::CanFrame c = cts(2, 1);
    c.id = encode_id({7, kPgnTpCm, src, kUs});
    feed(c);
  }
  poll();
  EXPECT_EQ(port.sent_count(), 0u) << "nothing answered, least of all to the global address";
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_EQ(tp.front_message(), nullptr);
  EXPECT_EQ(tp.counters().malformed.value(), 12u);
  EXPECT_EQ(tp.counters().rx_orphan_dt.value(), 0u);
  EXPECT_EQ(tp.counters().tx_unexpected_cm.value(), 0u);
}

TEST_F(TransportTest, FdTransportFramesAreMalformed) {
  bus::CanFrame r = rts(30, 5);
  r.fd = true;
  r.len = 12;
  feed(r);
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_EQ(tp.counters().malformed.value(), 1u);
}

// ---- set_address() (found by fuzzing: sessions went on from the new address) ---------------

TEST_F(TransportTest, AddressChangeDropsReceiveSessionsToTheOldAddress) {
  feed(rts(30, 5, 0xFF, 0x11));
  feed(dt(1, kUs, 0x11));
  tp.set_receive_hold(true);
  feed(rts(30, 5, 0xFF, 0x12));  // held: CTS(0), repeated every Th
  feed(bam(20, 3, 0x13));
  ASSERT_EQ(tp.active_rx_sessions(), 3u);
  port.clear_sent();
  tp.set_address(0x81);
  EXPECT_EQ(tp.address(), 0x81);
  EXPECT_EQ(tp.active_rx_sessions(), 1u) << "only the broadcast is left";
  EXPECT_EQ(tp.counters().dropped_address_change.value(), 2u);
  EXPECT_EQ(tp.counters().address_changes.value(), 1u);
  feed(dt(2, kUs, 0x11));  // to the old address: another node's now
  tp.set_receive_hold(false);
  for (int k = 0; k < 4; ++k) {
    advance(kThUs);
    poll();
  }
  EXPECT_EQ(port.sent_count(), 0u) << "no CTS, hold or abort from either address";
  EXPECT_EQ(tp.counters().rx_orphan_dt.value(), 0u);
  // The broadcast completes, and a new session to the new address is answered from it.
  tp.set_address(0x81);  // the same address again: nothing changes
  EXPECT_EQ(tp.counters().address_changes.value(), 1u);
  feed(bam(9, 2, 0x13));
  feed(dt(1, kGlobalAddress, 0x13));
  feed(dt(2, kGlobalAddress, 0x13));
  ASSERT_NE(tp.front_message(), nullptr);
  EXPECT_EQ(tp.front_message()->source, 0x13);
  tp.pop_message();
  bus::CanFrame r = rts(30, 5, 0xFF, 0x11);
  r.id = encode_id({7, kPgnTpCm, 0x11, 0x81});
  feed(r);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(decode_id(port.sent(0).id).source, 0x81);
  EXPECT_EQ(port.sent(0).data[0], kTpCts);
}

TEST_F(TransportTest, AddressChangeDropsAnUnacknowledgedMessage) {
  port.set_send_fails(true);
  feed(rts(9, 2));
  port.set_send_fails(false);
  poll();  // the CTS goes out late
  feed(dt(1));
  port.set_send_fails(true);
  feed(dt(2));  // complete, EoMA refused: owed
  port.set_send_fails(false);
  port.clear_sent();
  ASSERT_NE(tp.front_message(), nullptr);
  tp.set_address(0x81);
  EXPECT_EQ(tp.front_message(), nullptr) << "the sender will not see it acknowledged";
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  // An acknowledged message stays.
  feed(bam(9, 2));
  feed(dt(1, kGlobalAddress));
  feed(dt(2, kGlobalAddress));
  tp.set_address(0x82);
  EXPECT_NE(tp.front_message(), nullptr);
}

TEST_F(TransportTest, AddressChangeEndsTransmitSessionsSilently) {
  const TxHandle b = tp.send(kPgn, kGlobalAddress, data.data(), 20, now());
  const TxHandle r = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  feed(cts(2, 1));
  ASSERT_EQ(port.sent_count(), 2u);  // BAM + RTS
  port.clear_sent();
  tp.set_address(0x81);
  EXPECT_EQ(tp.outcome(b), TxOutcome::kAborted);
  EXPECT_EQ(tp.outcome(r), TxOutcome::kAborted);
  EXPECT_EQ(tp.abort_reason_of(b), abort_reason::kAddressChanged);
  EXPECT_EQ(tp.abort_reason_of(r), abort_reason::kAddressChanged);
  EXPECT_EQ(tp.active_tx_sessions(), 0u);
  EXPECT_EQ(tp.counters().dropped_address_change.value(), 2u);
  bus::CanFrame c = cts(2, 1);
  c.id = encode_id({7, kPgnTpCm, kPeer, 0x81});  // the peer's CTS finds us at the new address
  feed(c);
  for (int k = 0; k < 30; ++k) {
    advance(kBamMinIntervalUs);
    poll();
  }
  EXPECT_EQ(port.sent_count(), 0u) << "no DT, BAM packet or abort from either address";
  for (const auto& n : tp.counters().aborts_sent) EXPECT_EQ(n.value(), 0u);
  // The slots are free for transfers from the new address.
  const TxHandle again = tp.send(kPgn, kPeer, data.data(), 30, now());
  ASSERT_TRUE(again.valid());
  poll();
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(decode_id(port.sent(0).id).source, 0x81);
  EXPECT_EQ(port.sent(0).data[0], kTpRts);
}

TEST_F(TransportTest, AddressChangeForgetsAnOwedAbort) {
  const TxHandle h = tp.send(kPgn, kPeer, data.data(), 30, now());
  poll();
  port.clear_sent();
  advance(kT3Us + 1);
  tp.poll(now(), port, 0);  // T3: the abort is owed
  ASSERT_EQ(tp.outcome(h), TxOutcome::kAborted);
  tp.set_address(0x81);
  poll();
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_EQ(tp.counters().aborts_dropped.value(), 1u);
  EXPECT_EQ(tp.abort_reason_of(h), abort_reason::kTimeout) << "it ended by T3 before";
}

TEST_F(TransportTest, LosingTheAddressEndsEverythingAndRefusesSends) {
  tp.send(kPgn, kPeer, data.data(), 30, now());
  feed(rts(30, 5, 0xFF, 0x11));
  port.clear_sent();
  tp.set_address(kNullAddress);
  EXPECT_EQ(tp.active_tx_sessions(), 0u);
  EXPECT_EQ(tp.active_rx_sessions(), 0u);
  EXPECT_FALSE(tp.send(kPgn, kPeer, data.data(), 30, now()).valid());
  for (int k = 0; k < 5; ++k) {
    advance(kT3Us);
    poll();
  }
  EXPECT_EQ(port.sent_count(), 0u);
}

// ---- two instances through fake ports --------------------------------------------------------

struct Link {
  core::FakeClock clock{2'000'000};
  Port port_a;
  Port port_b;
  std::unique_ptr<TransportProtocol> a = std::make_unique<TransportProtocol>(kUs);
  std::unique_ptr<TransportProtocol> b = std::make_unique<TransportProtocol>(kPeer);

  static void shuttle(Port& from, TransportProtocol& to, Port& to_port, core::TimeUs now) {
    std::array<bus::CanFrame, 64> buf;
    const std::size_t n = from.sent_count();
    for (std::size_t i = 0; i < n; ++i) buf[i] = from.sent(i);
    from.clear_sent();
    for (std::size_t i = 0; i < n; ++i) to.on_frame(buf[i], now, to_port);
  }
  /// One 10 ms cycle of both nodes; frames cross the "bus" until it is quiet.
  void step() {
    clock.advance_us(10'000);
    a->poll(clock.now_us(), port_a);
    b->poll(clock.now_us(), port_b);
    while (port_a.sent_count() > 0 || port_b.sent_count() > 0) {
      shuttle(port_a, *b, port_b, clock.now_us());
      shuttle(port_b, *a, port_a, clock.now_us());
    }
  }
  /// Steps until `h` of `a` is no longer in progress (or `max_steps`).
  int run(TxHandle h, int max_steps) {
    int k = 0;
    while (k < max_steps && a->outcome(h) == TxOutcome::kInProgress) {
      step();
      ++k;
    }
    return k;
  }
};

void expect_delivered(TransportProtocol& rx, std::uint8_t source, std::uint8_t destination,
                      const std::uint8_t* data, std::size_t len) {
  const TransportMessage* m = rx.front_message();
  ASSERT_NE(m, nullptr) << "len " << len;
  EXPECT_EQ(m->pgn, kPgn);
  EXPECT_EQ(m->source, source);
  EXPECT_EQ(m->destination, destination);
  ASSERT_EQ(m->len, len);
  EXPECT_EQ(std::memcmp(m->data, data, len), 0) << "len " << len;
  rx.pop_message();
}

TEST(TransportLink, EtpRoundTrip5000Bytes) {
  Link link;
  const auto data = pattern();
  const TxHandle h = link.a->send(kPgn, kPeer, data.data(), 5000, link.clock.now_us());
  link.run(h, 2'000);
  ASSERT_EQ(link.a->outcome(h), TxOutcome::kDone);
  expect_delivered(*link.b, kUs, kPeer, data.data(), 5000);
  EXPECT_EQ(link.a->counters().tx_completed_etp.value(), 1u);
  EXPECT_EQ(link.b->counters().rx_completed_etp.value(), 1u);
  // And back.
  const TxHandle back = link.b->send(kPgn, kUs, data.data() + 7, 5000, link.clock.now_us());
  for (int k = 0; k < 2'000 && link.b->outcome(back) == TxOutcome::kInProgress; ++k) link.step();
  ASSERT_EQ(link.b->outcome(back), TxOutcome::kDone);
  expect_delivered(*link.a, kPeer, kUs, data.data() + 7, 5000);
}

TEST(TransportLink, LoopbackLengthsAcrossTpEtpAndTheCap) {
  Link link;
  const auto data = pattern();
  for (const std::size_t len :
       {std::size_t{9}, kTpMaxPayload, kTpMaxPayload + 1, TransportProtocol::kMaxPayload}) {
    const TxHandle h = link.a->send(kPgn, kPeer, data.data(), len, link.clock.now_us());
    ASSERT_TRUE(h.valid());
    link.run(h, 5'000);
    ASSERT_EQ(link.a->outcome(h), TxOutcome::kDone) << len;
    expect_delivered(*link.b, kUs, kPeer, data.data(), len);
  }
  for (const std::size_t len : {std::size_t{9}, kTpMaxPayload}) {
    const TxHandle h = link.a->send(kPgn, kGlobalAddress, data.data(), len, link.clock.now_us());
    link.run(h, 5'000);
    ASSERT_EQ(link.a->outcome(h), TxOutcome::kDone) << len;
    expect_delivered(*link.b, kUs, kGlobalAddress, data.data(), len);
  }
  const auto& c = link.b->counters();
  EXPECT_EQ(c.rx_completed_tp.value(), 2u);
  EXPECT_EQ(c.rx_completed_etp.value(), 2u);
  EXPECT_EQ(c.rx_completed_bam.value(), 2u);
  for (const auto& n : c.aborts_sent) EXPECT_EQ(n.value(), 0u);
  for (const auto& n : link.a->counters().aborts_received) EXPECT_EQ(n.value(), 0u);
}

TEST(TransportLink, BothDirectionsAndBamAtOnce) {
  Link link;
  const auto data = pattern();
  const TxHandle ab = link.a->send(kPgn, kPeer, data.data(), 3000, link.clock.now_us());
  const TxHandle bam_a =
      link.a->send(kPgn, kGlobalAddress, data.data() + 1, 100, link.clock.now_us());
  const TxHandle ba = link.b->send(kPgn, kUs, data.data() + 2, 1000, link.clock.now_us());
  for (int k = 0; k < 3'000; ++k) link.step();
  EXPECT_EQ(link.a->outcome(ab), TxOutcome::kDone);
  EXPECT_EQ(link.a->outcome(bam_a), TxOutcome::kDone);
  EXPECT_EQ(link.b->outcome(ba), TxOutcome::kDone);
  expect_delivered(*link.a, kPeer, kUs, data.data() + 2, 1000);
  // The ETP message (windows back to back) completes before the BAM (15 packets x 50 ms).
  expect_delivered(*link.b, kUs, kPeer, data.data(), 3000);
  expect_delivered(*link.b, kUs, kGlobalAddress, data.data() + 1, 100);
}

TEST(TransportLink, PollAndOnFrameAllocateNothing) {
  Link link;
  const auto data = pattern();
  for (int round = 0; round < 3; ++round) {
    fg::testing::allocations_reset();
    fg::testing::allocations_arm(true);
    const TxHandle h = link.a->send(kPgn, kPeer, data.data(), 5000, link.clock.now_us());
    const TxHandle g = link.b->send(kPgn, kGlobalAddress, data.data(), 200, link.clock.now_us());
    for (int k = 0; k < 600; ++k) {
      link.step();
      if (link.b->front_message() != nullptr) link.b->pop_message();
      if (link.a->front_message() != nullptr) link.a->pop_message();
    }
    link.a->on_frame(rts(1786, 0xFF, 0xFF, kPeer), link.clock.now_us(), link.port_a);  // refused
    link.a->on_frame(dt(9), link.clock.now_us(), link.port_a);                         // orphan
    fg::testing::allocations_arm(false);
    EXPECT_EQ(fg::testing::allocations(), 0) << "round " << round;
    EXPECT_EQ(link.a->outcome(h), TxOutcome::kDone);
    EXPECT_EQ(link.b->outcome(g), TxOutcome::kDone);
    link.port_a.clear_sent();
  }
  EXPECT_EQ(link.b->counters().rx_completed_etp.value(), 3u);
  EXPECT_EQ(link.a->counters().rx_completed_bam.value(), 3u);
}

}  // namespace
}  // namespace fg::j1939
