// NMEA 2000 fast-packet reassembly (and, for simulators and tests, segmentation) in fixed
// memory.
//
// Wire format: byte 0 of every frame = sequence counter (bits 5-7) | frame counter (bits 0-4).
// Frame 0 carries the total payload length in byte 1 and payload bytes 0..5 in bytes 2..7;
// frame n >= 1 carries payload bytes 6 + 7(n-1) .. in bytes 1..7. At most 32 frames:
// 6 + 31 x 7 = 223 payload bytes.
//
// A session is keyed by (source address, PGN). Aborted and counted, never guessed:
//  - a frame n >= 1 that is not the next expected one (lost or reordered frame): the session is
//    dropped (`aborted_out_of_order`), later frames of that message are orphans;
//  - a frame of another sequence counter while a session runs: `aborted_new_sequence` (and a
//    frame 0 of any sequence restarts the session: `aborted_restarted` when one was running);
//  - no frame for `timeout_us` (injected time): `aborted_timeout`;
//  - a frame too short for the bytes it must carry: `aborted_short_frame`;
//  - a frame n >= 1 without a session: `orphan_frames`; a declared length of 0 or > 223:
//    `bad_length`; no free session slot for a new message: `no_free_session`.
// Memory: kMaxSessions x (223 + 16) bytes, inside the object. Every call: constant time
// (at most kMaxSessions slots are looked at), no allocation.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::proto {

inline constexpr std::size_t kFastPacketMaxPayload = 223;
inline constexpr std::size_t kFastPacketMaxFrames = 32;

struct FastPacketMessage {
  std::uint32_t pgn = 0;
  std::uint8_t source = 0;
  std::uint8_t len = 0;
  core::TimeUs completed_us = 0;  ///< time of the last frame
  std::array<std::uint8_t, kFastPacketMaxPayload> data{};
};

class FastPacketAssembler {
 public:
  static constexpr std::size_t kMaxSessions = 8;
  /// NMEA 2000 senders emit the frames of one message back to back; 750 ms (J1939-21's T1
  /// between the packets of a transport session) is generous.
  static constexpr core::TimeUs kDefaultTimeoutUs = 750'000;

  struct Counters {
    core::Counter frames;     ///< frames offered
    core::Counter completed;  ///< messages reassembled
    core::Counter aborted_out_of_order;
    core::Counter aborted_new_sequence;
    core::Counter aborted_restarted;  ///< frame 0 while a session of that key was running
    core::Counter aborted_timeout;
    core::Counter aborted_short_frame;
    core::Counter orphan_frames;
    core::Counter bad_length;
    core::Counter no_free_session;
  };

  explicit FastPacketAssembler(core::TimeUs timeout_us = kDefaultTimeoutUs)
      : timeout_us_(timeout_us) {}

  /// Feeds one frame's data of a fast-packet PGN from `source` at `now_us` (the frame's receive
  /// time). Expires stale sessions first. Returns true when this frame completed a message,
  /// which is then in `out` (untouched otherwise). Constant time.
  bool accept(std::uint32_t pgn, std::uint8_t source, const std::uint8_t* data, std::uint8_t len,
              core::TimeUs now_us, FastPacketMessage& out);
  /// Same for a received CAN frame (PGN and source from its 29-bit id).
  bool accept(const bus::CanFrame& f, core::TimeUs now_us, FastPacketMessage& out);

  /// Aborts (and counts) the sessions silent for longer than the timeout. Constant time.
  void expire(core::TimeUs now_us);

  std::size_t active_sessions() const;
  const Counters& counters() const { return counters_; }

 private:
  struct Session {
    bool active = false;
    std::uint8_t source = 0;
    std::uint8_t sequence = 0;
    std::uint8_t next_frame = 0;
    std::uint8_t total_len = 0;
    std::uint8_t received = 0;
    std::uint32_t pgn = 0;
    core::TimeUs last_us = 0;
    std::array<std::uint8_t, kFastPacketMaxPayload> data{};
  };
  Session* find(std::uint32_t pgn, std::uint8_t source);
  Session* free_slot();

  core::TimeUs timeout_us_;
  std::array<Session, kMaxSessions> sessions_{};
  Counters counters_;
};

/// Splits `len` payload bytes (1..223) into fast-packet frames with sequence counter
/// `sequence` (0..7) into `frames`; unused bytes of the last frame are 0xFF. Returns the number
/// of frames (0 when len is 0 or > 223, or `frames` is too small). Linear in the frames.
std::size_t encode_fast_packet(std::uint32_t pgn, std::uint8_t priority, std::uint8_t source,
                               std::uint8_t sequence, const std::uint8_t* payload, std::size_t len,
                               bus::CanFrame* frames, std::size_t max_frames);

}  // namespace fg::proto
