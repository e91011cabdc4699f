#include "proto/fast_packet.h"

#include <gtest/gtest.h>

#include <numeric>

namespace fg::proto {
namespace {

constexpr std::uint32_t kPgn = 129029;

struct Msg {
  std::array<std::uint8_t, kFastPacketMaxPayload> payload{};
  bus::CanFrame frames[kFastPacketMaxFrames];
  std::size_t n = 0;
};

Msg make(std::size_t len, std::uint8_t seq = 1, std::uint8_t source = 0x1C,
         std::uint8_t first_byte = 0) {
  Msg m;
  std::iota(m.payload.begin(), m.payload.end(), first_byte);
  m.n = encode_fast_packet(kPgn, 3, source, seq, m.payload.data(), len, m.frames, 32);
  return m;
}

TEST(FastPacket, EncoderFrameCounts) {
  EXPECT_EQ(make(1).n, 1u);
  EXPECT_EQ(make(6).n, 1u);
  EXPECT_EQ(make(7).n, 2u);
  EXPECT_EQ(make(13).n, 2u);
  EXPECT_EQ(make(14).n, 3u);
  EXPECT_EQ(make(223).n, 32u);
  EXPECT_EQ(make(224).n, 0u);
  EXPECT_EQ(make(0).n, 0u);
  const Msg m = make(19, 5);
  EXPECT_EQ(m.frames[0].data[0], 0xA0);  // sequence 5, frame 0
  EXPECT_EQ(m.frames[0].data[1], 19);
  EXPECT_EQ(m.frames[2].data[0], 0xA2);
  EXPECT_EQ(m.frames[2].data[6], 18);    // payload bytes 13..18 in data[1..6]
  EXPECT_EQ(m.frames[2].data[7], 0xFF);  // padding
}

TEST(FastPacket, ReassemblesEveryLength) {
  FastPacketAssembler fp;
  for (std::size_t len = 1; len <= kFastPacketMaxPayload; ++len) {
    const Msg m = make(len, static_cast<std::uint8_t>(len % 8));
    FastPacketMessage out;
    bool done = false;
    for (std::size_t i = 0; i < m.n; ++i) {
      ASSERT_FALSE(done);
      done = fp.accept(m.frames[i], 10 + i, out);
    }
    ASSERT_TRUE(done) << len;
    ASSERT_EQ(out.len, len);
    EXPECT_EQ(out.pgn, kPgn);
    for (std::size_t i = 0; i < len; ++i) ASSERT_EQ(out.data[i], m.payload[i]);
  }
  EXPECT_EQ(fp.counters().completed.value(), 223u);
  EXPECT_EQ(fp.active_sessions(), 0u);
}

TEST(FastPacket, InterleavedSourcesAndPgns) {
  FastPacketAssembler fp;
  const Msg a = make(40, 1, 0x1C, 0);
  const Msg b = make(40, 1, 0x1D, 100);
  FastPacketMessage out;
  int completed = 0;
  for (std::size_t i = 0; i < a.n; ++i) {
    if (fp.accept(a.frames[i], 100, out)) {
      ++completed;
      EXPECT_EQ(out.source, 0x1C);
      EXPECT_EQ(out.data[0], 0);
    }
    if (fp.accept(b.frames[i], 100, out)) {
      ++completed;
      EXPECT_EQ(out.source, 0x1D);
      EXPECT_EQ(out.data[0], 100);
    }
    if (i == 2) {
      EXPECT_EQ(fp.active_sessions(), 2u);
    }
  }
  EXPECT_EQ(completed, 2);
}

TEST(FastPacket, MissingFrameAborts) {
  FastPacketAssembler fp;
  const Msg m = make(30);
  FastPacketMessage out;
  EXPECT_FALSE(fp.accept(m.frames[0], 0, out));
  EXPECT_FALSE(fp.accept(m.frames[2], 0, out));  // frame 1 lost
  EXPECT_EQ(fp.counters().aborted_out_of_order.value(), 1u);
  EXPECT_FALSE(fp.accept(m.frames[3], 0, out));  // session gone: orphan
  EXPECT_EQ(fp.counters().orphan_frames.value(), 1u);
  EXPECT_EQ(fp.counters().completed.value(), 0u);
}

TEST(FastPacket, ReorderedAndDuplicatedFramesAbort) {
  FastPacketAssembler fp;
  const Msg m = make(30);
  FastPacketMessage out;
  fp.accept(m.frames[0], 0, out);
  fp.accept(m.frames[1], 0, out);
  EXPECT_FALSE(fp.accept(m.frames[1], 0, out));  // duplicate
  EXPECT_EQ(fp.counters().aborted_out_of_order.value(), 1u);
  // A complete retransmission afterwards is fine.
  for (std::size_t i = 0; i + 1 < m.n; ++i) EXPECT_FALSE(fp.accept(m.frames[i], 1, out));
  EXPECT_TRUE(fp.accept(m.frames[m.n - 1], 1, out));
}

TEST(FastPacket, OrphanWithoutFirstFrame) {
  FastPacketAssembler fp;
  const Msg m = make(30);
  FastPacketMessage out;
  EXPECT_FALSE(fp.accept(m.frames[1], 0, out));
  EXPECT_EQ(fp.counters().orphan_frames.value(), 1u);
  EXPECT_EQ(fp.active_sessions(), 0u);
}

TEST(FastPacket, NewSequenceAborts) {
  FastPacketAssembler fp;
  const Msg a = make(30, 1);
  const Msg b = make(30, 2);
  FastPacketMessage out;
  fp.accept(a.frames[0], 0, out);
  EXPECT_FALSE(fp.accept(b.frames[1], 0, out));  // frame 1 of another sequence
  EXPECT_EQ(fp.counters().aborted_new_sequence.value(), 1u);
  EXPECT_EQ(fp.active_sessions(), 0u);
}

TEST(FastPacket, NewFirstFrameRestarts) {
  FastPacketAssembler fp;
  const Msg a = make(30, 1, 0x1C, 0);
  const Msg b = make(30, 2, 0x1C, 50);
  FastPacketMessage out;
  fp.accept(a.frames[0], 0, out);
  fp.accept(a.frames[1], 0, out);
  bool done = false;
  for (std::size_t i = 0; i < b.n; ++i) done = fp.accept(b.frames[i], 0, out);
  EXPECT_TRUE(done);
  EXPECT_EQ(out.data[0], 50);
  EXPECT_EQ(fp.counters().aborted_restarted.value(), 1u);
}

TEST(FastPacket, TimeoutAbortsWithInjectedTime) {
  FastPacketAssembler fp(750'000);
  const Msg m = make(30);
  FastPacketMessage out;
  fp.accept(m.frames[0], 1'000'000, out);
  fp.expire(1'750'000);  // exactly the timeout: still alive
  EXPECT_EQ(fp.active_sessions(), 1u);
  EXPECT_FALSE(fp.accept(m.frames[1], 1'750'001, out));  // expired first, then orphan
  EXPECT_EQ(fp.counters().aborted_timeout.value(), 1u);
  EXPECT_EQ(fp.counters().orphan_frames.value(), 1u);
  // expire() alone also frees the slot.
  fp.accept(m.frames[0], 2'000'000, out);
  fp.expire(3'000'000);
  EXPECT_EQ(fp.active_sessions(), 0u);
  EXPECT_EQ(fp.counters().aborted_timeout.value(), 2u);
}

TEST(FastPacket, BadLengthsAndShortFrames) {
  FastPacketAssembler fp;
  FastPacketMessage out;
  const std::uint8_t zero_len[8] = {0x20, 0, 1, 2, 3, 4, 5, 6};
  EXPECT_FALSE(fp.accept(kPgn, 0x1C, zero_len, 8, 0, out));
  const std::uint8_t too_long[8] = {0x20, 224, 1, 2, 3, 4, 5, 6};
  EXPECT_FALSE(fp.accept(kPgn, 0x1C, too_long, 8, 0, out));
  EXPECT_EQ(fp.counters().bad_length.value(), 2u);
  const std::uint8_t short_first[4] = {0x20, 30, 1, 2};
  EXPECT_FALSE(fp.accept(kPgn, 0x1C, short_first, 4, 0, out));
  EXPECT_EQ(fp.counters().aborted_short_frame.value(), 1u);
  const Msg m = make(30);
  fp.accept(m.frames[0], 0, out);
  EXPECT_FALSE(fp.accept(kPgn, 0x1C, m.frames[1].data.data(), 5, 0, out));  // needs 8
  EXPECT_EQ(fp.counters().aborted_short_frame.value(), 2u);
  EXPECT_EQ(fp.active_sessions(), 0u);
  EXPECT_FALSE(fp.accept(kPgn, 0x1C, m.frames[1].data.data(), 0, 0, out));
  EXPECT_EQ(fp.counters().aborted_short_frame.value(), 3u);
  // A short last frame that still carries its bytes is accepted.
  const Msg s = make(8);  // frame 1 carries 2 bytes
  fp.accept(s.frames[0], 0, out);
  EXPECT_TRUE(fp.accept(kPgn, 0x1C, s.frames[1].data.data(), 3, 0, out));
  EXPECT_EQ(out.len, 8);
}

TEST(FastPacket, SessionTableFull) {
  FastPacketAssembler fp;
  FastPacketMessage out;
  for (std::uint8_t src = 0; src < FastPacketAssembler::kMaxSessions + 1; ++src) {
    const Msg m = make(30, 0, src);
    fp.accept(m.frames[0], 0, out);
  }
  EXPECT_EQ(fp.active_sessions(), FastPacketAssembler::kMaxSessions);
  EXPECT_EQ(fp.counters().no_free_session.value(), 1u);
  fp.expire(1'000'000);
  EXPECT_EQ(fp.active_sessions(), 0u);
}

}  // namespace
}  // namespace fg::proto
