// J1939-21 Request (PGN 0xEA00) decoding, Acknowledgement (PGN 0xE800) frames, the NACK rule,
// a fixed-size queue of pending answers and the limiter of answers (docs/summaries.md,
// "Requests").
//
// Request:          PDU1, PS = destination (us or global 0xFF), SA = requester,
//                   data = requested PGN in bytes 0..2 little-endian; 3 bytes, or up to 8
//                   (many nodes pad to 8 with 0xFF): bytes 3.. are ignored.
// Acknowledgement:  priority 6, PDU1 to the global address, 8 bytes:
//                   [control, group function 0xFF, 0xFF, 0xFF, requester, PGN LE (3)]
//                   control 0 ACK, 1 NACK, 2 access denied, 3 cannot respond.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"
#include "core/counter.h"
#include "j1939/id.h"

namespace fg::j1939 {

inline constexpr std::uint32_t kPgnAcknowledgement = 0xE800;
inline constexpr std::uint8_t kAckPriority = 6;
inline constexpr std::uint32_t kPgnMax = 0x3FFFF;  ///< 18 bits

enum class AckControl : std::uint8_t {
  kAck = 0,
  kNack = 1,
  kAccessDenied = 2,
  kCannotRespond = 3,
};

struct Request {
  std::uint32_t pgn = 0;         ///< requested PGN
  std::uint8_t requester = 0;    ///< source address of the request
  std::uint8_t destination = 0;  ///< our address or kGlobalAddress
  bool global() const { return destination == kGlobalAddress; }
};

enum class RequestStatus : std::uint8_t {
  kOk,          ///< a request to us or to everyone; `out` filled
  kNotRequest,  ///< another PGN, or an 11-bit frame: not ours to judge
  kOtherNode,   ///< a well-formed request to another destination: ignore
  kMalformed,   ///< request PGN but under 3 data bytes, an FD frame, a PGN over 18 bits,
                ///< sent from the global address, or from the null address (0xFE) for
                ///< anything but address claimed (J1939-81 lets a node without an address
                ///< ask for 0xEE00, and only that)
};

/// Decodes `frame` as a request addressed to `our_address` or to the global address.
/// `out` is written only for kOk. Constant time.
RequestStatus decode_request(const bus::CanFrame& frame, std::uint8_t our_address, Request& out);

/// Builds an acknowledgement of `pgn` requested by `requester`, sent from `source` to the
/// global address. Constant time.
void make_ack(AckControl control, std::uint32_t pgn, std::uint8_t requester, std::uint8_t source,
              bus::CanFrame& out);

/// What to do with a decoded request.
enum class RequestAction : std::uint8_t {
  kRespond,  ///< we serve the PGN: send it (or act on it)
  kNack,     ///< destination-specific request for a PGN we do not serve: NACK (control 1)
  kIgnore,   ///< global request for a PGN we do not serve: say nothing
};

/// J1939-21: a node answers a request for a PGN it does not serve with a NACK only when the
/// request was sent to it; a global request for it goes unanswered. Pure, constant time.
constexpr RequestAction request_action(bool destination_specific, bool served) {
  if (served) return RequestAction::kRespond;
  return destination_specific ? RequestAction::kNack : RequestAction::kIgnore;
}

/// The PGNs fieldgridd answers (docs/summaries.md table): address claimed 0xEE00, DM1 0xFECA,
/// DM2 0xFECB, DM3 0xFECC (clears the previously active faults),
/// its Proprietary B messages 0xFF10..0xFF18, and Proprietary A 0xEF00 (subscribe). Pure.
constexpr bool fieldgridd_serves(std::uint32_t pgn) {
  return pgn == 0xEE00u || pgn == 0xFECAu || pgn == 0xFECBu || pgn == 0xFECCu || pgn == 0xEF00u ||
         (pgn >= 0xFF10u && pgn <= 0xFF18u);
}

/// One answer owed to a requester.
struct PendingResponse {
  std::uint32_t pgn = 0;
  std::uint8_t requester = 0;
  RequestAction action = RequestAction::kRespond;
  core::TimeUs received_us = 0;
  /// The request was sent to us (not global): only then may the answer be a NACK. A kNack
  /// action is destination specific by the rule above whatever this says.
  bool destination_specific = false;
};

/// FIFO of answers owed (capacity 8), filled in on_frame and drained by the daemon's cycle a
/// bounded number at a time. A push equal to a pending entry (same PGN, requester and action)
/// is merged into it: a requester that repeats itself is answered once. A full queue refuses
/// the push (counted). Entries older than `max_age_us` when popped are dropped (counted): the
/// requester has given up (J1939-21 allows it 1.25 s). No heap; every call is constant time
/// except pop()/take(), which skip at most kCapacity expired entries.
class RequestQueue {
 public:
  static constexpr std::size_t kCapacity = 8;
  static constexpr core::TimeUs kDefaultMaxAgeUs = 1'250'000;

  struct Counters {
    core::Counter pushed;    ///< entries queued
    core::Counter merged;    ///< pushes folded into an equal pending entry
    core::Counter overflow;  ///< pushes refused because the queue was full
    core::Counter expired;   ///< entries dropped at pop because older than max_age_us
    core::Counter popped;    ///< entries handed to the caller
  };

  explicit RequestQueue(core::TimeUs max_age_us = kDefaultMaxAgeUs) : max_age_us_(max_age_us) {}

  /// Queues `r`; false when the queue is full (overflow counted). A merge returns true.
  bool push(const PendingResponse& r);

  /// Takes the oldest entry not older than max_age_us at `now_us`; false when none is left.
  bool pop(core::TimeUs now_us, PendingResponse& out);

  /// Takes up to `max` entries into out[0..max) (oldest first); returns how many. Linear in
  /// `max` plus the expired entries skipped (together at most kCapacity).
  std::size_t take(core::TimeUs now_us, PendingResponse* out, std::size_t max);

  std::size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  const Counters& counters() const { return counters_; }

 private:
  std::array<PendingResponse, kCapacity> ring_{};
  std::size_t head_ = 0;  ///< oldest entry
  std::size_t size_ = 0;
  core::TimeUs max_age_us_;
  Counters counters_;
};

/// Rates of RequestAnswerLimiter. Suggested defaults: 20 answers/s with a burst of 10 and
/// 5 busy NACKs/s with a burst of 5, so a flood costs at most about 26 frames/s (~1.7 % of
/// 250 kbit/s at 160 bits a frame) instead of an answer per request. The daemon derives them
/// from its bus-load budget.
struct AnswerLimits {
  std::uint32_t answers_per_s = 20;
  std::uint32_t answer_burst = 10;
  std::uint32_t busy_nacks_per_s = 5;  ///< 0 with a burst of 0: never NACK busy
  std::uint32_t busy_nack_burst = 5;
};

/// What to do with one owed answer.
enum class AnswerDecision : std::uint8_t {
  kAnswer,    ///< send the answer (the message, or the NACK the request rule asks for)
  kBusyNack,  ///< send one acknowledgement instead: control kCannotRespond ("busy"); for an
              ///< entry owed a NACK anyway, its NACK (one frame either way)
  kDrop,      ///< send nothing; the requester times out (J1939-21 allows it 1.25 s)
};

/// Limits the answers to requests, so that a flood of requests cannot take the bus: two token
/// buckets, one of answers and a smaller one of busy NACKs. Each owed answer takes an answer
/// token if there is one; else a destination-specific request takes a busy-NACK token; else it
/// is dropped (a global request is never NACKed). Buckets start full and refill continuously
/// (integer micro-tokens, no drift). Fixed memory; decide() is constant time.
class RequestAnswerLimiter {
 public:
  struct Counters {
    core::Counter answered;     ///< kAnswer decisions
    core::Counter busy_nacked;  ///< kBusyNack decisions
    core::Counter dropped;      ///< kDrop decisions
  };

  explicit RequestAnswerLimiter(AnswerLimits limits = {})
      : answers_(limits.answers_per_s, limits.answer_burst),
        busy_(limits.busy_nacks_per_s, limits.busy_nack_burst) {}

  /// Decides for one owed answer at `now_us` and counts the decision. Constant time.
  AnswerDecision decide(bool destination_specific, core::TimeUs now_us);
  /// The same for a queued entry (destination specific when flagged or when owed a NACK).
  AnswerDecision decide(const PendingResponse& r, core::TimeUs now_us) {
    return decide(r.destination_specific || r.action == RequestAction::kNack, now_us);
  }

  const Counters& counters() const { return counters_; }

 private:
  class Bucket {
   public:
    static constexpr std::uint64_t kUnit = 1'000'000;  ///< micro-tokens per token
    Bucket(std::uint32_t per_s, std::uint32_t burst)
        : per_s_(per_s), cap_(static_cast<std::uint64_t>(burst) * kUnit), level_(cap_) {}
    /// Refills for the time since the last call and takes one token if there is one.
    bool take(core::TimeUs now_us);

   private:
    std::uint64_t per_s_;
    std::uint64_t cap_;
    std::uint64_t level_;
    core::TimeUs last_us_ = 0;
    bool started_ = false;
  };
  Bucket answers_;
  Bucket busy_;
  Counters counters_;
};

}  // namespace fg::j1939
