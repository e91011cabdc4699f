// Test support shared by the VT and TC client tests: a peer's 8-byte frame, and the ECU's end
// of a scripted bus (its transport and ports, the time) with the cycle that carries the traffic
// between a client and a scripted peer (FakeVt, vt_test_support.h; FakeTc, tc_test_support.h).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "bus/can_frame.h"
#include "core/clock.h"
#include "j1939/id.h"
#include "j1939/transport.h"

namespace fg::isobus::testing {

/// An 8-byte frame of `pgn` (priority 5) from `source` to `destination`.
inline bus::CanFrame frame(std::uint32_t pgn, std::uint8_t source, std::uint8_t destination,
                           const std::array<std::uint8_t, 8>& data) {
  bus::CanFrame f;
  j1939::Id id;
  id.priority = 5;
  id.pgn = pgn;
  id.source = source;
  id.destination = destination;
  f.id = j1939::encode_id(id);
  f.len = 8;
  std::memcpy(f.data.data(), data.data(), 8);
  return f;
}

/// The ECU's end of a scripted bus, the base of a test's rig `Rig` (CRTP): `Rig` has
/// `client` (a pointer to the VtClient / TcClient), `cycle()` (which calls step() with its
/// peer) and kMaxCycles (how long run_until() waits by default).
template <class Rig, class Port>
struct ScriptedBus {
  static constexpr core::TimeUs kCycleUs = 10'000;

  j1939::TransportProtocol tp;
  Port in, out;
  core::TimeUs now = 1'000'000;
  core::TimeUs next_status = 0;

  explicit ScriptedBus(std::uint8_t ecu) : tp(ecu) {}

  /// One 10 ms cycle: the peer's status every `status_period_us` and its transport's frames
  /// (CTS, EoMA, its own transfers) in; each frame received to the client (those of `pgn`) and
  /// the ECU's transport, each reassembled message to the client; `poll` (the client's poll),
  /// the ECU's transport; then the peer hears the ECU. A peer that is off is neither heard nor
  /// hears.
  template <class Peer, class Poll>
  void step(Peer& peer, bool peer_on, core::TimeUs status_period_us, std::uint32_t pgn, Poll poll) {
    auto& client = *static_cast<Rig*>(this)->client;
    now += kCycleUs;
    if (peer_on && now >= next_status) {
      peer.status();
      next_status = now + status_period_us;
    }
    peer.tp.poll(now, peer.tp_out);
    for (std::size_t i = 0; i < peer.tp_out.sent_count(); ++i) in.inject(peer.tp_out.sent(i));
    peer.tp_out.clear_sent();
    bus::CanFrame f;
    while (in.receive(f)) {
      if (!peer_on) continue;
      const j1939::Id id = j1939::decode_id(f.id);
      if (id.pgn == pgn) client.on_frame(f, id.source, id.destination, now);
      tp.on_frame(f, now, out);
    }
    while (const j1939::TransportMessage* m = tp.front_message()) {
      client.on_message(*m, tp.address(), now);
      tp.pop_message();
    }
    poll();
    tp.poll(now, out);
    if (peer_on) peer.hear(out, now);
    out.clear_sent();
  }
  template <class State>
  bool run_until(State s, int max_cycles = Rig::kMaxCycles) {
    Rig& rig = *static_cast<Rig*>(this);
    for (int k = 0; k < max_cycles && rig.client->state() != s; ++k) rig.cycle();
    return rig.client->state() == s;
  }
  void run(int cycles) {
    for (int k = 0; k < cycles; ++k) static_cast<Rig*>(this)->cycle();
  }
};

}  // namespace fg::isobus::testing
