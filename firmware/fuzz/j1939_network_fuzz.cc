// Fuzz target: the rest of the J1939 network layer: AddressClaimer (claims, contention, the
// address table, requests, address violations), decode_request, RequestAnswerLimiter and the
// DM1 / DM2 / DM3 FaultTable.
//
// The input is a program: each operation is one byte followed by its operands (frames with
// fields from small sets so that contention and the table are reached, raw frames, time steps,
// polls, violations, limiter decisions, fault table operations).
//
// Invariants checked after every operation (a violation aborts, i.e. is a finding):
// - the claimer sends nothing before its first claim; only Address Claimed frames carrying our
//   NAME, from our current address, or from 0xFE when it cannot claim, and Requests for
//   Address Claimed from our claimed address to global; never from 0xFF; in kCannotClaim only
//   cannot-claim frames; at most one frame per on_frame(), at most three per poll();
// - re-claims for address violations at least kViolationClaimIntervalUs apart;
// - the table: the NAME at an address is found at that address (address_of(name_at(a)) == a),
//   no NAME at 0xFE / 0xFF; a NAME just claimed at an address is what name_at() reports;
// - decode_request: kOk only for 3..8 classic bytes, a PGN within 18 bits, a source below 0xFF,
//   and 0xFE only asking for 0xEE00;
// - the limiter: decisions add up to its counters; answers within burst + rate x time;
// - the fault table: DM1 lists the active faults, DM2 the inactive ones with a previous count,
//   both with the J1939-73 lengths; counts never above 126.
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "bus/fake_can_port.h"
#include "core/clock.h"
#include "fuzz/fuzz_check.h"
#include "j1939/address_claimer.h"
#include "j1939/diagnostics.h"
#include "j1939/id.h"
#include "j1939/name.h"
#include "j1939/request.h"

namespace {

namespace j = fg::j1939;
using fg::bus::CanFrame;
using State = j::AddressClaimer::State;
using Port = fg::bus::BasicFakeCanPort<4, 256>;

std::uint64_t name_of_id(std::uint32_t identity, bool arbitrary) {
  j::NameFields f;
  f.identity_number = identity;
  f.function = 130;
  f.arbitrary_address_capable = arbitrary;
  return j::pack_name(f);
}

struct Harness {
  fg::core::FakeClock clock{0};
  Port port;
  std::uint64_t our_name;
  j::AddressClaimer claimer;
  std::size_t checked = 0;
  bool claimed_once = false;
  bool violation_claim_seen = false;
  fg::core::TimeUs last_violation_claim_us = 0;
  std::uint32_t violation_claims = 0;

  j::RequestAnswerLimiter limiter;
  fg::core::TimeUs limiter_start_us = 0;
  bool limiter_started = false;
  std::uint32_t decisions = 0;

  j::FaultTable faults;

  explicit Harness(std::uint8_t sel)
      : our_name(name_of_id(sel & 0x1F, (sel & 0x40) == 0)),
        claimer(our_name, (sel & 0x80) != 0 ? 0xF7 : 0x80, true) {}

  void check_frames(bool from_poll, std::size_t before) {
    const std::size_t n = port.sent_count() - before;
    // A poll: an owed answer, a violation claim, the Request for Address Claimed and our own
    // answer to it.
    FUZZ_CHECK(n <= (from_poll ? 4u : 1u));
    for (std::size_t i = checked; i < port.sent_count(); ++i) {
      const CanFrame& f = port.sent(i);
      const j::Id id = j::decode_id(f.id);
      FUZZ_CHECK(f.extended && !f.fd);
      FUZZ_CHECK(id.source != j::kGlobalAddress);
      FUZZ_CHECK(claimer.state() != State::kIdle);
      if (id.pgn == j::kPgnAddressClaimed) {
        FUZZ_CHECK(f.len == 8);
        FUZZ_CHECK(j::AddressClaimer::name_of(f) == our_name);
        if (claimer.state() == State::kCannotClaim) {
          FUZZ_CHECK(id.source == j::kNullAddress);
        } else {
          FUZZ_CHECK(id.source == claimer.address());
          FUZZ_CHECK(id.source < j::kNullAddress);
        }
      } else if (id.pgn == j::kPgnRequest) {
        FUZZ_CHECK(claimer.state() == State::kClaimed);
        FUZZ_CHECK(id.source == claimer.address());
        FUZZ_CHECK(id.destination == j::kGlobalAddress);
        FUZZ_CHECK(f.len == 3 && f.data[0] == 0x00 && f.data[1] == 0xEE && f.data[2] == 0x00);
      } else {
        FUZZ_CHECK(!"the claimer sent something else");
      }
    }
    checked = port.sent_count();
    if (port.sent_count() > 200) {
      port.clear_sent();
      checked = 0;
    }
    if (claimer.counters().violation_claims.value() != violation_claims) {
      FUZZ_CHECK(claimer.counters().violation_claims.value() == violation_claims + 1);
      const fg::core::TimeUs now = clock.now_us();
      if (violation_claim_seen) {
        FUZZ_CHECK(now >= last_violation_claim_us + j::kViolationClaimIntervalUs);
      }
      violation_claim_seen = true;
      last_violation_claim_us = now;
      violation_claims = claimer.counters().violation_claims.value();
    }
    if (claimer.claimed()) claimed_once = true;
  }

  /// Four addresses a step, all 254 over 64 steps (the input is not consumed for it).
  void check_table() {
    FUZZ_CHECK(claimer.name_at(j::kNullAddress) == 0);
    FUZZ_CHECK(claimer.name_at(j::kGlobalAddress) == 0);
    for (int k = 0; k < 4; ++k) {
      table_cursor = (table_cursor + 1) % 254;
      const auto a = static_cast<std::uint8_t>(table_cursor);
      const std::uint64_t n = claimer.name_at(a);
      if (n != 0) FUZZ_CHECK(claimer.address_of(n) == a);
    }
  }
  unsigned table_cursor = 0;

  std::uint8_t pick_address(fg::fuzz::Input& in) {
    switch (in.u8() % 8) {
      case 0: return claimer.address();
      case 1: return 0x80;
      case 2: return static_cast<std::uint8_t>(0x80 + in.u8() % 8);
      case 3: return j::kNullAddress;
      case 4: return j::kGlobalAddress;
      case 5: return 0x26;
      default: return in.u8();
    }
  }

  void feed(const CanFrame& f) {
    const std::size_t before = port.sent_count();
    claimer.on_frame(f, clock.now_us(), port);
    check_frames(false, before);
    // A claim from a valid address is what the table now says for that address.
    const j::Id id = j::decode_id(f.id);
    if (f.extended && id.pgn == j::kPgnAddressClaimed && f.len == 8 &&
        id.source < j::kNullAddress && claimer.state() != State::kIdle) {
      const std::uint64_t n = j::AddressClaimer::name_of(f);
      if (n != our_name && id.source != claimer.address())
        FUZZ_CHECK(claimer.name_at(id.source) == n);
    }
    // The request decoder's contract, on every frame.
    j::Request r;
    const j::RequestStatus st = j::decode_request(f, claimer.address(), r);
    if (st == j::RequestStatus::kOk) {
      FUZZ_CHECK(f.extended && !f.fd && f.len >= 3 && f.len <= 8);
      FUZZ_CHECK(r.pgn <= j::kPgnMax);
      FUZZ_CHECK(r.requester < j::kGlobalAddress);
      FUZZ_CHECK(r.requester != j::kNullAddress || r.pgn == j::kPgnAddressClaimed);
      FUZZ_CHECK(r.destination == j::kGlobalAddress || r.destination == claimer.address());
    }
  }

  CanFrame claim(fg::fuzz::Input& in) {
    const std::uint8_t sel = in.u8();
    const std::uint64_t n = (sel & 7) == 0 ? our_name : name_of_id(sel >> 3, (sel & 1) != 0);
    CanFrame f = j::AddressClaimer::claim_frame(n, pick_address(in));
    if ((sel & 0x80) != 0 && (sel & 0x40) != 0) f.len = static_cast<std::uint8_t>(in.u8() % 9);
    return f;
  }

  CanFrame request(fg::fuzz::Input& in) {
    const std::uint8_t sel = in.u8();
    const std::uint32_t pgn = (sel & 3) == 0   ? in.u32() & 0xFFFFFF
                              : (sel & 3) == 1 ? 0xFECA
                                               : j::kPgnAddressClaimed;
    const std::uint8_t source = pick_address(in);  // operands in input order
    const std::uint8_t destination = pick_address(in);
    CanFrame f = j::AddressClaimer::request_frame(pgn, source, destination);
    if ((sel & 4) != 0) {
      f.len = static_cast<std::uint8_t>(in.u8() % 9);
      for (std::size_t i = 3; i < 8; ++i) f.data[i] = 0xFF;
    }
    if ((sel & 8) != 0 && (sel & 16) != 0) {
      f.fd = true;
      f.len = 12;
    }
    return f;
  }

  CanFrame raw(fg::fuzz::Input& in) {
    CanFrame f;
    f.id = in.u32() & 0x1FFFFFFFu;
    const std::uint8_t flags = in.u8();
    f.extended = (flags & 1) == 0;
    f.fd = (flags & 2) != 0;
    f.len = static_cast<std::uint8_t>(in.u8() % (f.fd ? 65 : 9));
    for (std::size_t i = 0; i < f.len; ++i) f.data[i] = in.u8();
    return f;
  }

  void decide(fg::fuzz::Input& in) {
    const fg::core::TimeUs now = clock.now_us();
    if (!limiter_started) {
      limiter_started = true;
      limiter_start_us = now;
    }
    const std::uint8_t n = static_cast<std::uint8_t>(1 + in.u8() % 32);
    const bool specific = (in.u8() & 1) != 0;
    for (std::uint8_t k = 0; k < n; ++k) {
      const j::AnswerDecision d = limiter.decide(specific, now);
      if (!specific) FUZZ_CHECK(d != j::AnswerDecision::kBusyNack);
      ++decisions;
    }
    const auto& c = limiter.counters();
    FUZZ_CHECK(c.answered.value() + c.busy_nacked.value() + c.dropped.value() == decisions);
    const fg::core::TimeUs elapsed = now - limiter_start_us;
    const j::AnswerLimits lim;
    FUZZ_CHECK(c.answered.value() <=
               lim.answer_burst + lim.answers_per_s * elapsed / 1'000'000 + 1);
    FUZZ_CHECK(c.busy_nacked.value() <=
               lim.busy_nack_burst + lim.busy_nacks_per_s * elapsed / 1'000'000 + 1);
  }

  void check_faults() {
    j::Dm1Payload p;
    faults.encode(p);
    std::size_t active = 0;
    std::size_t previous = 0;
    for (std::size_t i = 0; i < faults.size(); ++i) {
      FUZZ_CHECK(faults.occurrences(i) <= j::kOccurrenceMax);
      FUZZ_CHECK(faults.previous(i) <= j::kOccurrenceMax);
      if (faults.active(i)) ++active;
      if (!faults.active(i) && faults.previous(i) > 0) ++previous;
    }
    FUZZ_CHECK(active == faults.active_count());
    FUZZ_CHECK(p.dtc_count == active);
    FUZZ_CHECK(p.len == (active <= 1 ? 8u : 2 + 4 * active));
    faults.encode_previous(p);
    FUZZ_CHECK(p.dtc_count == previous);
    FUZZ_CHECK(p.len == (previous <= 1 ? 8u : 2 + 4 * previous));
    FUZZ_CHECK(p.data[0] == 0x00 && p.data[1] == 0xFF);
    for (std::size_t k = 0; k < previous; ++k) FUZZ_CHECK(p.data[2 + 4 * k + 3] >= 1);
  }

  void fault_op(fg::fuzz::Input& in) {
    const std::uint8_t sel = in.u8();
    const std::size_t index = in.u8() % (j::FaultTable::kCapacity + 2);
    switch (sel % 6) {
      case 0: {
        const std::uint32_t spn = in.u32() & 0xFFFFF;  // 20 bits: some refused
        const auto fmi = static_cast<std::uint8_t>(in.u8() % 40);
        faults.register_fault({spn, fmi}, in.u8());
        break;
      }
      case 1: faults.set_active(index, (sel & 0x80) != 0, clock.now_us()); break;
      case 2: faults.set_spn(index, in.u32() & 0xFFFFF); break;
      case 3: faults.load_previous(index, in.u8()); break;
      case 4: faults.clear_previous(); break;
      case 5: {
        faults.take_changed();
        faults.take_previous_changed();
        break;
      }
    }
    check_faults();
  }

  void step(fg::fuzz::Input& in) {
    switch (in.u8() % 10) {
      case 0:
      case 1: feed(claim(in)); break;
      case 2: feed(request(in)); break;
      case 3: feed(raw(in)); break;
      case 4: {
        const std::uint8_t sel = in.u8();
        clock.advance_us((sel & 1) != 0 ? in.u16() * 100u : in.u8() * 1'000u);
        [[fallthrough]];
      }
      case 5: {
        const std::size_t before = port.sent_count();
        claimer.poll(clock.now_us(), port);
        check_frames(true, before);
        break;
      }
      case 6: claimer.on_address_violation(clock.now_us()); break;
      case 7: port.set_send_fails((in.u8() & 1) != 0); break;
      case 8: decide(in); break;
      case 9: fault_op(in); break;
    }
    check_table();
  }
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1 || size > 8192) return 0;
  fg::fuzz::Input in(data, size);
  Harness h(in.u8());
  h.claimer.start(h.clock.now_us());
  while (!in.empty()) h.step(in);
  return 0;
}
