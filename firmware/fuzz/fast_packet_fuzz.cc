// Fuzz target: the NMEA 2000 fast-packet assembler (proto/fast_packet.h), frame sequences with
// time steps, against a reference model of its documented rules.
//
// Input: records until the input ends, each
//   ctrl u8: bits 0-1 PGN (one of 4), bits 2-4 source (one of 8: 32 keys for 8 session slots),
//            bit 5 "well-formed": the frame is made to be the key's next one (frame 0 of a new
//            message when none runs), bit 6 a time step backwards, bit 7 frame length from the
//            input (else 8)
//   dt  u16: time step in 50 us units (0 .. 3.3 s, both sides of the 750 ms timeout)
//   then the frame: [len u8, if bit 7] data bytes (well-formed: sequence/total + payload).
//
// The model keeps one session per (PGN, source) with no slot limit; where the assembler had
// no free slot (its no_free_session counter rose) the model drops that session too. Checked
// after every frame: the same return value, the same completed message (PGN, source, length,
// bytes, time), the same number of active sessions (<= 8), and the counters `frames` and
// `completed` equal to what was fed and returned.
#include <array>
#include <cstdint>
#include <cstring>

#include "fuzz/fuzz_check.h"
#include "j1939/id.h"
#include "proto/fast_packet.h"

namespace fg::proto {
namespace {

constexpr std::array<std::uint32_t, 4> kPgns = {0x1F805, 0x1F814, 0x1FD07, 0x1F119};
constexpr std::array<std::uint8_t, 8> kSources = {0x1C, 0x1D, 0x00, 0x80, 0xFE, 0x01, 0x23, 0x7F};
constexpr unsigned kKeys = 32;

struct ModelSession {
  bool active = false;
  std::uint8_t sequence = 0;
  std::uint8_t next_frame = 0;
  std::uint8_t total = 0;
  std::uint8_t received = 0;
  core::TimeUs last_us = 0;
  std::array<std::uint8_t, kFastPacketMaxPayload> data{};
};

struct Model {
  std::array<ModelSession, kKeys> s{};
  core::TimeUs timeout_us = FastPacketAssembler::kDefaultTimeoutUs;

  void expire(core::TimeUs now) {
    for (ModelSession& m : s) {
      if (m.active && now > m.last_us && now - m.last_us > timeout_us) m.active = false;
    }
  }
  std::size_t active() const {
    std::size_t n = 0;
    for (const ModelSession& m : s) n += m.active ? 1u : 0u;
    return n;
  }

  /// The documented rules for one frame; `slot_refused`: the assembler found no free slot.
  /// Returns true with `out` when the frame completes a message.
  bool accept(unsigned key, const std::uint8_t* d, std::uint8_t len, core::TimeUs now,
              bool slot_refused, std::uint8_t& out_len,
              std::array<std::uint8_t, kFastPacketMaxPayload>& out) {
    expire(now);
    if (len < 1) return false;
    ModelSession& m = s[key];
    const auto sequence = static_cast<std::uint8_t>(d[0] >> 5);
    const auto frame_no = static_cast<std::uint8_t>(d[0] & 0x1F);
    if (frame_no == 0) {
      m.active = false;
      if (len < 2) return false;
      const std::uint8_t total = d[1];
      if (total == 0 || total > kFastPacketMaxPayload) return false;
      const std::uint8_t first = total < 6 ? total : 6;
      if (len < 2 + first) return false;
      if (total == first) {
        out_len = total;
        std::memcpy(out.data(), d + 2, first);
        return true;
      }
      if (slot_refused) return false;
      m.active = true;
      m.sequence = sequence;
      m.next_frame = 1;
      m.total = total;
      m.received = first;
      m.last_us = now;
      std::memcpy(m.data.data(), d + 2, first);
      return false;
    }
    if (!m.active) return false;
    if (sequence != m.sequence || frame_no != m.next_frame) {
      m.active = false;
      return false;
    }
    const unsigned remaining = static_cast<unsigned>(m.total - m.received);
    const unsigned n = remaining < 7 ? remaining : 7;
    if (len < 1 + n) {
      m.active = false;
      return false;
    }
    std::memcpy(m.data.data() + m.received, d + 1, n);
    m.received = static_cast<std::uint8_t>(m.received + n);
    ++m.next_frame;
    m.last_us = now;
    if (m.received < m.total) return false;
    m.active = false;
    out_len = m.total;
    out = m.data;
    return true;
  }
};

}  // namespace
}  // namespace fg::proto

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace fg::proto;
  fg::fuzz::Input in(data, size);
  FastPacketAssembler fp;
  Model model;
  fg::core::TimeUs now = 1'000'000;
  fg::core::TimeUs latest = now;  // the latest time fed
  std::uint64_t fed = 0;
  std::uint64_t completed = 0;
  while (!in.empty()) {
    const std::uint8_t ctrl = in.u8();
    const unsigned pgn_i = ctrl & 0x3u;
    const unsigned src_i = (ctrl >> 2) & 0x7u;
    const unsigned key = pgn_i * 8 + src_i;
    const fg::core::TimeUs dt = static_cast<fg::core::TimeUs>(in.u16()) * 50;
    if ((ctrl & 0x40u) != 0) {
      now = now > dt ? now - dt : 0;
    } else {
      now += dt;
    }
    if (now > latest) latest = now;
    std::uint8_t frame[8];
    std::memset(frame, 0xFF, sizeof frame);
    std::uint8_t len = 8;
    if ((ctrl & 0x80u) != 0) len = static_cast<std::uint8_t>(in.u8() % 9);
    if ((ctrl & 0x20u) != 0) {
      // The key's next frame (by the model, after expiry at this time), payload from the input.
      const ModelSession& m = model.s[key];
      if (m.active && !(now > m.last_us && now - m.last_us > model.timeout_us)) {
        frame[0] = static_cast<std::uint8_t>((m.sequence << 5) | m.next_frame);
        in.bytes(frame + 1, 7);
      } else {
        const std::uint8_t b = in.u8();
        frame[0] = static_cast<std::uint8_t>(b & 0xE0u);  // frame 0, sequence from the input
        frame[1] = static_cast<std::uint8_t>(1 + in.u8() % kFastPacketMaxPayload);
        in.bytes(frame + 2, 6);
      }
    } else {
      in.bytes(frame, len);
    }
    // The assembler gets exactly `len` bytes (a heap copy, so ASan sees any read past them).
    std::uint8_t* exact = new std::uint8_t[len == 0 ? 1 : len];
    std::memcpy(exact, frame, len);
    const auto refused_before = fp.counters().no_free_session.value();
    FastPacketMessage msg;
    msg.len = 0xEE;
    const bool done = fp.accept(kPgns[pgn_i], kSources[src_i], exact, len, now, msg);
    delete[] exact;
    ++fed;
    const bool refused = fp.counters().no_free_session.value() != refused_before;
    std::uint8_t want_len = 0;
    std::array<std::uint8_t, kFastPacketMaxPayload> want{};
    const bool want_done = model.accept(key, frame, len, now, refused, want_len, want);
    FUZZ_CHECK(done == want_done);
    if (done) {
      ++completed;
      FUZZ_CHECK(msg.pgn == kPgns[pgn_i] && msg.source == kSources[src_i]);
      FUZZ_CHECK(msg.len == want_len && msg.len >= 1 && msg.len <= kFastPacketMaxPayload);
      FUZZ_CHECK(std::memcmp(msg.data.data(), want.data(), msg.len) == 0);
      FUZZ_CHECK(msg.completed_us == now);
    } else {
      FUZZ_CHECK(msg.len == 0xEE);  // untouched
    }
    FUZZ_CHECK(fp.active_sessions() == model.active());
    FUZZ_CHECK(fp.active_sessions() <= FastPacketAssembler::kMaxSessions);
    FUZZ_CHECK(fp.counters().frames.value() == fed);
    FUZZ_CHECK(fp.counters().completed.value() == completed);
  }
  // A message sent whole after all that still comes through (the assembler recovers).
  std::array<std::uint8_t, kFastPacketMaxPayload> payload{};
  for (std::size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<std::uint8_t>(i * 7);
  fg::bus::CanFrame frames[kFastPacketMaxFrames];
  const std::size_t n = encode_fast_packet(kPgns[0], 3, kSources[0], 5, payload.data(),
                                           payload.size(), frames, kFastPacketMaxFrames);
  FUZZ_CHECK(n == kFastPacketMaxFrames);
  // Every earlier session times out (sessions stamped later than a backward step expire only
  // once time passes them: the daemon's frame times go back by at most bus::kMaxFrameAgeUs).
  now = latest + 10 * FastPacketAssembler::kDefaultTimeoutUs;
  FastPacketMessage msg;
  for (std::size_t k = 0; k < n; ++k) {
    const bool done = fp.accept(frames[k], now + k, msg);
    FUZZ_CHECK(done == (k + 1 == n));
  }
  FUZZ_CHECK(msg.len == payload.size() && msg.data == payload);
  return 0;
}
