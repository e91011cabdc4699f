// Fuzz target: j1939::TransportProtocol (BAM, RTS/CTS, ETP), receive and transmit.
//
// The input is a program: each operation is one byte followed by its operands. The device under
// test (DUT, address 0x80) gets injected frames (structured TP/ETP frames or raw ones), time
// steps, poll() with random budgets, send() calls, hold toggles, address changes and a failing
// port; a second TransportProtocol (the peer, 0x26) is its real counterpart: `shuttle` carries
// the frames between them, so whole transfers happen and the fuzzer can disturb them anywhere.
//
// Invariants checked after every operation (a violation aborts, i.e. is a finding):
// - no frame from the DUT has source 0xFE / 0xFF, and every one has the DUT's address at the time
//   it was sent (nothing from an old address after set_address()); none goes to 0xFE, and only
//   a BAM (announcement and packets) to 0xFF;
// - poll(budget) sends at most min(budget, max_frames_per_poll) frames, none for 0; on_frame()
//   at most one; send() none;
// - a refused send() returns an invalid handle whose outcome is kUnknown; an accepted one is
//   kInProgress; after an address change no transmit session is active;
// - sessions never exceed the table (kRxSessions, kTxSessions);
// - every frame the DUT sends belongs to a session begun at its current address: a transmitter
//   frame (RTS, BAM, DPO, DT) goes to a destination send() accepted since the last address
//   change, a receiver frame (CTS, EoMA) to a node whose RTS reached that address since then
//   (nothing of an old session from a new address); an abort to either;
// - every message either side delivers from the other has a length of 9..kMaxPayload and its
//   bytes are the pattern both send (or 0xFF padding); exactly the pattern while nothing could
//   have mixed two sessions (no injected frame from the peer's address, no address change, no
//   dropped abort).
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>

#include "bus/fake_can_port.h"
#include "core/clock.h"
#include "fuzz/fuzz_check.h"
#include "j1939/id.h"
#include "j1939/transport.h"

namespace {

using fg::bus::CanFrame;
using fg::j1939::TransportProtocol;
using fg::j1939::TxHandle;
using fg::j1939::TxOutcome;
namespace j = fg::j1939;

constexpr std::uint8_t kDut = 0x80;
constexpr std::uint8_t kPeer = 0x26;
constexpr std::uint8_t kOther = 0x27;
constexpr std::uint32_t kPgn = 0xFF10;
using Port = fg::bus::BasicFakeCanPort<4, 1024>;

std::uint8_t pattern_at(std::size_t i) {
  return static_cast<std::uint8_t>((i * 31 + (i >> 8) * 7) & 0xFF);
}

struct Pattern {
  std::uint8_t bytes[TransportProtocol::kMaxPayload + 64];
  Pattern() {
    for (std::size_t i = 0; i < sizeof bytes; ++i) bytes[i] = pattern_at(i);
  }
};
const Pattern& pattern() {
  static const Pattern p;
  return p;
}

struct Harness {
  fg::core::FakeClock clock{1'000'000};
  std::unique_ptr<TransportProtocol> dut;
  std::unique_ptr<TransportProtocol> peer;
  Port dut_port;
  Port peer_port;
  std::size_t dut_checked = 0;  ///< dut_port frames already checked
  bool mixed = false;           ///< two sessions may have been mixed: exact oracle off
  bool injected_from_peer = false;
  bool sent_to[256] = {};   ///< DUT send() accepted for this destination since the last change
  bool rts_from[256] = {};  ///< an RTS from this node reached the DUT's current address

  Harness() {
    j::TransportConfig c;
    c.window_packets = 16;
    c.max_frames_per_poll = 16;
    dut = std::make_unique<TransportProtocol>(kDut, c);
    peer = std::make_unique<TransportProtocol>(kPeer);
  }

  /// Every frame the DUT sent since the last check came from `address` (its address now).
  void check_dut_frames() {
    const std::uint8_t address = dut->address();
    for (std::size_t i = dut_checked; i < dut_port.sent_count(); ++i) {
      const CanFrame& f = dut_port.sent(i);
      const j::Id id = j::decode_id(f.id);
      FUZZ_CHECK(id.source < j::kNullAddress);
      FUZZ_CHECK(id.source == address);
      FUZZ_CHECK(id.destination != j::kNullAddress);
      FUZZ_CHECK(id.destination != address);
      FUZZ_CHECK(f.extended && !f.fd && f.len == 8);
      // Only a broadcast goes to everyone: its announcement and its packets.
      if (id.destination == j::kGlobalAddress) {
        FUZZ_CHECK((id.pgn == j::kPgnTpCm && f.data[0] == j::kTpBam) || id.pgn == j::kPgnTpDt);
      }
      const bool tx_role_ok = sent_to[id.destination];
      const bool rx_role_ok = rts_from[id.destination];
      if (id.pgn == j::kPgnTpDt || id.pgn == j::kPgnEtpDt) {
        FUZZ_CHECK(tx_role_ok);
      } else if (id.pgn == j::kPgnTpCm || id.pgn == j::kPgnEtpCm) {
        switch (f.data[0]) {
          case j::kTpRts:
          case j::kTpBam:
          case j::kEtpRts:
          case j::kEtpDpo: FUZZ_CHECK(tx_role_ok); break;
          case j::kTpCts:
          case j::kTpEoma:
          case j::kEtpCts:
          case j::kEtpEoma: FUZZ_CHECK(rx_role_ok); break;
          case j::kCmAbort: FUZZ_CHECK(tx_role_ok || rx_role_ok); break;
          default: FUZZ_CHECK(!"unknown control byte sent");
        }
      }
    }
    dut_checked = dut_port.sent_count();
  }
  std::size_t dut_sent() const { return dut_port.sent_count(); }
  void check_tables() const {
    FUZZ_CHECK(dut->active_rx_sessions() <= TransportProtocol::kRxSessions);
    FUZZ_CHECK(dut->active_tx_sessions() <= TransportProtocol::kTxSessions);
    FUZZ_CHECK(peer->active_rx_sessions() <= TransportProtocol::kRxSessions);
    FUZZ_CHECK(peer->active_tx_sessions() <= TransportProtocol::kTxSessions);
  }
  void note_drops() {
    const auto& a = dut->counters();
    const auto& b = peer->counters();
    if (a.aborts_dropped.value() + b.aborts_dropped.value() + a.tx_stalled.value() +
            b.tx_stalled.value() >
        0) {
      mixed = true;
    }
  }

  void feed_dut(const CanFrame& f) {
    if (f.extended && f.len >= 1) {
      const j::Id id = j::decode_id(f.id);
      const bool rts = (id.pgn == j::kPgnTpCm && f.data[0] == j::kTpRts) ||
                       (id.pgn == j::kPgnEtpCm && f.data[0] == j::kEtpRts);
      if (rts && id.destination == dut->address()) rts_from[id.source] = true;
    }
    const std::size_t before = dut_sent();
    dut->on_frame(f, clock.now_us(), dut_port);
    FUZZ_CHECK(dut_sent() - before <= 1);
    check_dut_frames();
  }

  /// Checks a delivered message of `rx` that came from its counterpart.
  static void check_message(const j::TransportMessage& m, bool exact) {
    FUZZ_CHECK(m.data != nullptr);
    FUZZ_CHECK(m.len >= j::kTpMinPayload && m.len <= TransportProtocol::kMaxPayload);
    for (std::size_t i = 0; i < m.len; ++i) {
      const std::uint8_t want = pattern().bytes[i];
      if (exact) {
        FUZZ_CHECK(m.data[i] == want);
      } else {
        FUZZ_CHECK(m.data[i] == want || m.data[i] == 0xFF);
      }
    }
  }
  void drain_messages() {
    note_drops();
    while (const j::TransportMessage* m = dut->front_message()) {
      FUZZ_CHECK(m->source < j::kNullAddress);
      if (m->source == kPeer && !injected_from_peer) check_message(*m, !mixed);
      dut->pop_message();
    }
    while (const j::TransportMessage* m = peer->front_message()) {
      FUZZ_CHECK(m->source < j::kNullAddress);
      // The peer hears only the DUT (through shuttle): every message is the DUT's.
      check_message(*m, !mixed && !injected_from_peer);
      peer->pop_message();
    }
  }

  /// Carries the frames of both sides to the other until the bus is quiet (bounded).
  void shuttle() {
    static CanFrame buf[1024];
    for (int round = 0; round < 16; ++round) {
      check_dut_frames();
      const std::size_t n = dut_port.sent_count();
      for (std::size_t i = 0; i < n; ++i) buf[i] = dut_port.sent(i);
      dut_port.clear_sent();
      dut_checked = 0;
      for (std::size_t i = 0; i < n; ++i) {
        const std::size_t before = peer_port.sent_count();
        peer->on_frame(buf[i], clock.now_us(), peer_port);
        FUZZ_CHECK(peer_port.sent_count() - before <= 1);
      }
      const std::size_t m = peer_port.sent_count();
      for (std::size_t i = 0; i < m; ++i) buf[i] = peer_port.sent(i);
      peer_port.clear_sent();
      for (std::size_t i = 0; i < m; ++i) feed_dut(buf[i]);
      if (n == 0 && m == 0) break;
    }
    drain_messages();
  }

  std::uint8_t pick_address(fg::fuzz::Input& in) {
    switch (in.u8() % 8) {
      case 0: return kPeer;
      case 1: return kOther;
      case 2: return dut->address();
      case 3: return j::kNullAddress;
      case 4: return j::kGlobalAddress;
      case 5: return 0x55;
      case 6: return kPeer;
      default: return in.u8();
    }
  }

  /// A TP/ETP-shaped frame: most fields from small sets, so whole sessions are reachable.
  CanFrame structured_frame(fg::fuzz::Input& in) {
    const std::uint8_t sel = in.u8();
    static constexpr std::uint32_t kPgns[] = {j::kPgnTpCm, j::kPgnTpDt, j::kPgnEtpCm, j::kPgnEtpDt,
                                              j::kPgnTpCm, j::kPgnTpDt, 0xEA00,       0xFECA};
    const std::uint32_t pgn = kPgns[sel % 8];
    const std::uint8_t source = pick_address(in);
    std::uint8_t destination = pick_address(in);
    if (destination == kPeer) destination = dut->address();  // mostly to the DUT
    CanFrame f;
    f.id = j::encode_id({static_cast<std::uint8_t>(in.u8() & 7), pgn, source, destination});
    f.len = (sel & 0x80) != 0 ? static_cast<std::uint8_t>(in.u8() % 9) : 8;
    f.fd = (sel & 0x40) != 0 && (sel & 0x20) != 0;
    if (f.fd) f.len = 12;
    for (std::size_t i = 0; i < 8; ++i) f.data[i] = in.u8();
    if ((sel & 0x10) != 0) {  // the PGN everyone transfers
      f.data[5] = static_cast<std::uint8_t>(kPgn);
      f.data[6] = static_cast<std::uint8_t>(kPgn >> 8);
      f.data[7] = 0;
    }
    return f;
  }

  CanFrame raw_frame(fg::fuzz::Input& in) {
    CanFrame f;
    f.id = in.u32() & 0x1FFFFFFFu;
    const std::uint8_t flags = in.u8();
    f.extended = (flags & 1) == 0;
    f.fd = (flags & 2) != 0;
    f.len = static_cast<std::uint8_t>(in.u8() % (f.fd ? 65 : 9));
    for (std::size_t i = 0; i < f.len; ++i) f.data[i] = in.u8();
    return f;
  }

  void inject(const CanFrame& f) {
    if (f.extended && j::decode_id(f.id).source == kPeer) injected_from_peer = true;
    feed_dut(f);
  }

  void poll_dut(std::size_t budget) {
    check_dut_frames();
    const std::size_t before = dut_sent();
    dut->poll(clock.now_us(), dut_port, budget);
    const std::size_t sent = dut_sent() - before;
    const std::size_t cap = dut->config().max_frames_per_poll;
    FUZZ_CHECK(sent <= (budget < cap ? budget : cap));
    if (budget == 0) FUZZ_CHECK(sent == 0);
    check_dut_frames();
  }

  void send_from(TransportProtocol& tp, Port& port, std::uint8_t destination, std::size_t len) {
    const std::size_t before = port.sent_count();
    const TxHandle h = tp.send(kPgn, destination, pattern().bytes, len, clock.now_us());
    FUZZ_CHECK(port.sent_count() == before);
    if (&tp == dut.get() && h.valid()) sent_to[destination] = true;
    if (h.valid()) {
      FUZZ_CHECK(tp.outcome(h) == TxOutcome::kInProgress);
    } else {
      FUZZ_CHECK(tp.outcome(h) == TxOutcome::kUnknown);
      FUZZ_CHECK(tp.abort_reason_of(h) == 0);
    }
  }

  void step(fg::fuzz::Input& in) {
    switch (in.u8() % 13) {
      case 0:
      case 1: inject(structured_frame(in)); break;
      case 2: inject(raw_frame(in)); break;
      case 3: {  // time: fine steps near the timers or long jumps
        const std::uint8_t sel = in.u8();
        const fg::core::TimeUs us = (sel & 1) != 0 ? in.u16() * 50u : in.u8() * 1'000u;
        clock.advance_us(us);
        break;
      }
      case 4: poll_dut(in.u8() % 20); break;
      case 5: {
        const std::uint8_t sel = in.u8();
        const std::uint8_t destination = (sel & 3) == 0   ? j::kGlobalAddress
                                         : (sel & 3) == 1 ? kOther
                                         : (sel & 3) == 2 ? kPeer
                                                          : in.u8();
        send_from(*dut, dut_port, destination, in.u16() % (TransportProtocol::kMaxPayload + 64));
        break;
      }
      case 6: {
        const std::uint8_t sel = in.u8();
        send_from(*peer, peer_port, (sel & 1) != 0 ? j::kGlobalAddress : dut->address(),
                  (sel & 2) != 0 ? in.u16() % (TransportProtocol::kMaxPayload + 64) : in.u8());
        break;
      }
      case 7:
      case 8:
        poll_dut(16);
        peer->poll(clock.now_us(), peer_port);
        shuttle();
        clock.advance_us(10'000);
        break;
      case 9: dut->set_receive_hold((in.u8() & 1) != 0); break;
      case 10: {
        const std::uint8_t sel = in.u8();
        const std::uint8_t address = (sel & 3) == 0   ? 0x81
                                     : (sel & 3) == 1 ? kDut
                                     : (sel & 3) == 2 ? j::kNullAddress
                                                      : in.u8();
        check_dut_frames();
        const std::uint8_t old = dut->address();
        dut->set_address(address);
        if (address != old) {
          mixed = true;
          FUZZ_CHECK(dut->active_tx_sessions() == 0);
          std::memset(sent_to, 0, sizeof sent_to);
          std::memset(rts_from, 0, sizeof rts_from);
        }
        break;
      }
      case 11: dut_port.set_send_fails((in.u8() & 1) != 0); break;
      case 12: drain_messages(); break;
    }
    check_tables();
  }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size > 8192) return 0;  // long programs only repeat themselves; keep runs fast
  Harness h;
  fg::fuzz::Input in(data, size);
  while (!in.empty()) h.step(in);
  // Let everything run out: every session ends by completion or timeout (a held receiver
  // would hold for ever, so the hold is released; a full BAM takes 255 x 50 ms).
  h.dut_port.set_send_fails(false);
  h.dut->set_receive_hold(false);
  for (int k = 0; k < 2'000; ++k) {
    h.poll_dut(16);
    h.peer->poll(h.clock.now_us(), h.peer_port);
    h.shuttle();
    h.clock.advance_us(10'000);
    if (k > 200 && h.dut->active_tx_sessions() + h.peer->active_tx_sessions() +
                           h.dut->active_rx_sessions() + h.peer->active_rx_sessions() ==
                       0) {
      break;
    }
  }
  h.check_tables();
  FUZZ_CHECK(h.dut->active_tx_sessions() == 0);
  FUZZ_CHECK(h.peer->active_tx_sessions() == 0);
  FUZZ_CHECK(h.dut->active_rx_sessions() == 0);
  FUZZ_CHECK(h.peer->active_rx_sessions() == 0);
  return 0;
}
