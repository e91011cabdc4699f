// The connection-step machinery on its own: a request owed until sent, the response timeout,
// asking again and starting over after three tries (timeouts and upload failures alike), and a
// pool upload driven through a real transport to its outcome (done, aborted, refused).
#include "isobus/connection_steps.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "bus/fake_can_port.h"

namespace fg::isobus {
namespace {

using Next = ConnectionStep::Next;
using Outcome = TransportUpload::Outcome;
constexpr core::TimeUs kTimeout = ConnectionStep::kResponseTimeoutUs;

TEST(ConnectionStep, OwesItsRequestUntilSentThenWaitsForTheResponse) {
  ConnectionStep step;
  core::Counter timeouts;
  step.begin(true, 1'000);
  EXPECT_FALSE(step.awaiting());
  // Not sent (the port was full): still owed, and no timeout runs however long it takes.
  EXPECT_EQ(step.poll(1'000 + 10 * kTimeout, timeouts), Next::kSend);
  step.sent(5'000);
  EXPECT_TRUE(step.awaiting());
  EXPECT_EQ(step.poll(5'000 + kTimeout, timeouts), Next::kWait) << "2 s exactly is in time";
  EXPECT_EQ(timeouts.value(), 0u);
}

TEST(ConnectionStep, AsksAgainOnATimeoutAndStartsOverAfterThreeTries) {
  ConnectionStep step;
  core::Counter timeouts;
  core::TimeUs now = 0;
  step.begin(true, now);
  for (int attempt = 1; attempt < ConnectionStep::kTries; ++attempt) {
    ASSERT_EQ(step.poll(now, timeouts), Next::kSend);
    step.sent(now);
    now += kTimeout + 1;
    EXPECT_EQ(step.poll(now, timeouts), Next::kSendAgain) << attempt;
    EXPECT_EQ(timeouts.value(), static_cast<std::uint32_t>(attempt));
    EXPECT_FALSE(step.awaiting()) << "the request is owed again";
  }
  ASSERT_EQ(step.poll(now, timeouts), Next::kSend);
  step.sent(now);
  now += kTimeout + 1;
  EXPECT_EQ(step.poll(now, timeouts), Next::kStartOver);
  EXPECT_EQ(timeouts.value(), 3u);
}

TEST(ConnectionStep, AStepWithoutARequestTimesOutFromItsBeginning) {
  ConnectionStep step;
  core::Counter timeouts;
  step.begin(false, 100);
  EXPECT_TRUE(step.awaiting());
  EXPECT_EQ(step.poll(100 + kTimeout, timeouts), Next::kWait);
  // The client decides what a missing response means (the TC starts over at once).
  EXPECT_EQ(step.poll(101 + kTimeout, timeouts), Next::kSendAgain);
  EXPECT_EQ(timeouts.value(), 1u);
}

TEST(ConnectionStep, TimeoutsAndFailuresShareTheTriesAndANewStepHasAllAgain) {
  ConnectionStep step;
  core::Counter timeouts, failures;
  step.begin(false, 0);
  EXPECT_EQ(step.poll(kTimeout + 1, timeouts), Next::kSendAgain);
  EXPECT_FALSE(step.failed(failures));
  EXPECT_TRUE(step.failed(failures)) << "the third try";
  EXPECT_EQ(failures.value(), 2u);

  step.begin(false, 0);
  EXPECT_FALSE(step.failed(failures));
  EXPECT_FALSE(step.failed(failures));
  EXPECT_TRUE(step.failed(failures));
  EXPECT_EQ(failures.value(), 5u);
}

constexpr std::uint8_t kUs = 0x80, kPeer = 0x26;
constexpr std::uint32_t kPgn = 0xE700;
using Port = bus::BasicFakeCanPort<64, 64>;

/// Our transport and, when `peer_on`, the receiver's, passing each other's frames.
struct Link {
  j1939::TransportProtocol tp{kUs};
  j1939::TransportProtocol peer{kPeer};
  Port out, peer_out;
  bool peer_on = true;
  core::TimeUs now = 1'000'000;

  void cycle() {
    now += 10'000;
    tp.poll(now, out);
    peer.poll(now, peer_out);
    for (std::size_t i = 0; i < out.sent_count(); ++i)
      if (peer_on) peer.on_frame(out.sent(i), now, peer_out);
    out.clear_sent();
    for (std::size_t i = 0; i < peer_out.sent_count(); ++i) tp.on_frame(peer_out.sent(i), now, out);
    peer_out.clear_sent();
  }
};

std::vector<std::uint8_t> ramp(std::size_t n) {
  std::vector<std::uint8_t> v(n);
  for (std::size_t k = 0; k < n; ++k) v[k] = static_cast<std::uint8_t>(k * 7);
  return v;
}

TEST(TransportUpload, StartsOnceAndReportsDoneWhenTheReceiverHasItAll) {
  for (std::size_t len : {100u, 5000u}) {  // TP, ETP
    Link link;
    TransportUpload upload;
    const std::vector<std::uint8_t> data = ramp(len);
    EXPECT_EQ(upload.poll(link.tp, kPgn, kPeer, data.data(), len, link.now), Outcome::kUnderWay);
    EXPECT_TRUE(upload.started());
    Outcome o = Outcome::kUnderWay;
    for (int k = 0; k < 1000 && o == Outcome::kUnderWay; ++k) {
      link.cycle();
      o = upload.poll(link.tp, kPgn, kPeer, data.data(), len, link.now);
    }
    EXPECT_EQ(o, Outcome::kDone) << len;
    EXPECT_FALSE(upload.started());
    EXPECT_EQ(link.tp.counters().tx_started_tp.value() + link.tp.counters().tx_started_etp.value(),
              1u)
        << "one transfer";
    const j1939::TransportMessage* m = link.peer.front_message();
    ASSERT_NE(m, nullptr);
    EXPECT_EQ(std::vector<std::uint8_t>(m->data, m->data + m->len), data);
  }
}

TEST(TransportUpload, ReportsAnAbortedTransferAndSendsItAnewOnTheNextPoll) {
  Link link;
  link.peer_on = false;  // no CTS: the transport gives up after T3
  TransportUpload upload;
  const std::vector<std::uint8_t> data = ramp(100);
  ASSERT_EQ(upload.poll(link.tp, kPgn, kPeer, data.data(), data.size(), link.now),
            Outcome::kUnderWay);
  Outcome o = Outcome::kUnderWay;
  for (int k = 0; k < 500 && o == Outcome::kUnderWay; ++k) {
    link.cycle();
    o = upload.poll(link.tp, kPgn, kPeer, data.data(), data.size(), link.now);
  }
  EXPECT_EQ(o, Outcome::kFailed);
  EXPECT_FALSE(upload.started());
  EXPECT_EQ(link.tp.counters().tx_timeout_t3.value(), 1u);
  EXPECT_EQ(upload.poll(link.tp, kPgn, kPeer, data.data(), data.size(), link.now),
            Outcome::kUnderWay);
  EXPECT_TRUE(upload.started()) << "a second transfer";
}

TEST(TransportUpload, ARefusedSendIsTriedAgainAndAForgottenOneIsNotFollowed) {
  Link link;
  TransportUpload upload;
  const std::vector<std::uint8_t> data = ramp(100);
  // No destination yet (0xFE): the transport refuses; nothing is under way.
  EXPECT_EQ(upload.poll(link.tp, kPgn, 0xFE, data.data(), data.size(), link.now),
            Outcome::kUnderWay);
  EXPECT_FALSE(upload.started());
  EXPECT_EQ(link.tp.counters().tx_refused_address.value(), 1u);
  EXPECT_EQ(upload.poll(link.tp, kPgn, kPeer, data.data(), data.size(), link.now),
            Outcome::kUnderWay);
  EXPECT_TRUE(upload.started());
  upload.forget();
  EXPECT_FALSE(upload.started());
}

}  // namespace
}  // namespace fg::isobus
