// J1939-81 address claim in fixed memory: claim, contention, arbitrary-address fallback,
// cannot-claim, answers to a request for address claim, the table of the NAMEs behind the other
// nodes' addresses, and address violations (ISO 11783-5 4.4.4.3). Time is injected per call.
//
// Frames it sends (all priority 6, from our address unless said otherwise):
//   Address Claimed 0xEE00 to global: the claim (after the random delay); a re-assertion when a
//     higher NAME claims our address and an answer to a Request for it, at once unless one
//     went out less than kClaimAnswerGapUs ago (then one merged answer when the gap is over,
//     so a flood of requests or claims costs at most 10 claims a second); a re-claim after an
//     address violation (at most one a second); cannot-claim from 0xFE after a random delay
//     (requests while one is pending do not postpone it).
//   Request 0xEA00 for 0xEE00 to global, once each time a claim settles (constructor flag):
//     every node answers with its claim, so the table knows every NAME on the bus.
#pragma once

#include <array>
#include <cstdint>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::j1939 {

inline constexpr std::uint8_t kArbitraryFirst = 128;  ///< ISO 11783-5 self-configurable range
inline constexpr std::uint8_t kArbitraryLast = 247;
inline constexpr core::TimeUs kClaimSettleUs = 250'000;  ///< silence before an address is ours
inline constexpr core::TimeUs kRandomDelayStepUs = 600;  ///< 0.6 ms x (0..255) = 0..153 ms
/// Answers (to requests, re-assertions against higher NAMEs) closer together than this are
/// merged into one sent when the gap is over: well inside a contender's 250 ms settle.
inline constexpr core::TimeUs kClaimAnswerGapUs = 100'000;
/// Address violation: our claim is sent again at most this often, however many frames violate.
inline constexpr core::TimeUs kViolationClaimIntervalUs = 1'000'000;
/// violation_recent() stays true this long after the last violation (DTC SPN 2000 + SA, FMI 31).
inline constexpr core::TimeUs kViolationRecentUs = 5'000'000;

class AddressClaimer {
 public:
  enum class State : std::uint8_t {
    kIdle,            ///< start() not called yet
    kWaitingToClaim,  ///< randomised delay before the first claim
    kClaiming,        ///< claim sent, waiting 250 ms for contention
    kClaimed,         ///< address is ours; normal traffic allowed
    kCannotClaim,     ///< lost and no address left: silent except cannot-claim answers
  };

  struct Counters {
    core::Counter contentions_won;
    core::Counter contentions_lost;
    core::Counter requests_answered;
    core::Counter send_retries;         ///< claims the port refused, sent again next poll
    core::Counter duplicate_name;       ///< another node claims with OUR NAME (misconfiguration)
    core::Counter malformed;            ///< claims not 8 bytes or from 0xFF; malformed requests
                                        ///< (decode_request: under 3 bytes, FD, bad source)
    core::Counter address_violations;   ///< on_address_violation() while claimed
    core::Counter violation_claims;     ///< claims sent again because of a violation
    core::Counter claim_requests_sent;  ///< Requests for Address Claimed sent after settling
    core::Counter answers_merged;       ///< answers folded into one already owed (a flood)
  };

  /// `name` is our J1939 NAME; `preferred` our preferred source address (0..253).
  /// `request_claims_when_settled`: send a Request for Address Claimed to global each time our
  /// claim settles, so that nodes that claimed before we started are learnt too, and answer it
  /// with our own claim as every node does (J1939-81).
  AddressClaimer(std::uint64_t name, std::uint8_t preferred,
                 bool request_claims_when_settled = true);

  /// Begins claiming: waits the NAME-seeded pseudo-random delay (0..153 ms), then claims.
  void start(core::TimeUs now_us);

  /// Feeds one received frame (any PGN; only address claims and requests matter). A claim
  /// records its NAME at its address (forgetting the NAME's older address); a claim from 0xFE
  /// (cannot claim) only forgets it; one from 0xFF is malformed. Constant time but for one
  /// bounded scan of the 256-entry table per claim. Answers (our claim, a re-assertion) are
  /// sent at once through `tx`; one the port refuses is retried by the next poll().
  void on_frame(const bus::CanFrame& frame, core::TimeUs now_us, bus::CanPort& tx);

  /// ISO 11783-5 4.4.4.3: the caller saw a frame other than Address Claimed whose source is
  /// our claimed address (our own frames never come back, so another node uses it). While we
  /// are claimed: counted, and our claim is sent again by the next poll(), at most once per
  /// kViolationClaimIntervalUs (a flood of such frames never makes us flood, whatever
  /// address we hold). Ignored while not claimed. Forgotten when our address changes (the
  /// interval since the last violation claim is not). Constant time.
  void on_address_violation(core::TimeUs now_us);
  /// True for kViolationRecentUs after the last violation (the daemon raises DTC SPN 2000 +
  /// our address, FMI 31, while it is). Constant time.
  bool violation_recent(core::TimeUs now_us) const;

  /// Advances timers and sends whatever is due, at most three frames: the claim or an owed
  /// answer, a violation re-claim, and (once after settling) the Request for Address Claimed.
  /// Constant time except when an address is lost (a scan of the 120 self-configurable
  /// addresses).
  void poll(core::TimeUs now_us, bus::CanPort& tx);

  State state() const { return state_; }
  bool claimed() const { return state_ == State::kClaimed; }
  /// Current (claimed or being claimed) source address; kNullAddress when cannot claim.
  std::uint8_t address() const { return address_; }
  std::uint64_t name() const { return name_; }
  const Counters& counters() const { return counters_; }

  /// The NAME last claimed at `address`, 0 if none seen (or it moved, or sent cannot-claim);
  /// our own NAME at our address while claiming or claimed. Constant time.
  std::uint64_t name_at(std::uint8_t address) const;
  /// The address `name` holds, kNullAddress if unknown (ours while claiming or claimed).
  /// A bounded scan of the 254-entry table (at most 254 compares).
  std::uint8_t address_of(std::uint64_t name) const;

  /// Builds an address-claimed frame (exposed for tests and codec checks). Constant time.
  static bus::CanFrame claim_frame(std::uint64_t name, std::uint8_t source);
  /// The NAME an address-claimed frame carries (8 bytes little-endian). Constant time.
  static std::uint64_t name_of(const bus::CanFrame& frame);
  /// A Request (priority 6, 3 bytes) for `pgn` from `source` to `destination`. Constant time.
  static bus::CanFrame request_frame(std::uint32_t pgn, std::uint8_t source,
                                     std::uint8_t destination);

 private:
  /// Sends our claim; the 250 ms settle starts only when the port accepted it.
  void send_claim(core::TimeUs now_us, bus::CanPort& tx);
  void lose(core::TimeUs now_us, bus::CanPort& tx);
  /// Our claim as an answer: at once, or owed when one went out less than the gap ago.
  void answer(core::TimeUs now_us, bus::CanPort& tx);
  /// Sends an owed answer once the gap is over (poll()).
  void send_owed_answer(core::TimeUs now_us, bus::CanPort& tx);
  /// Our address changed (or is gone): a violation of the old one no longer concerns us.
  void forget_violation();
  /// Forgets every address `name` held (it moved or could not claim).
  void release(std::uint64_t name);
  core::TimeUs random_delay_us();

  std::uint64_t name_;
  std::uint8_t preferred_;
  std::uint8_t address_;
  State state_ = State::kIdle;
  core::TimeUs deadline_us_ = 0;          ///< claim time / settle end, by state
  core::TimeUs cannot_claim_due_us_ = 0;  ///< pending delayed cannot-claim, 0 = none
  bool claim_unsent_ = false;             ///< our claim is owed to the bus (send refused)
  bool answer_owed_ = false;              ///< an answer / re-assertion waits (gap, port refused)
  bool answered_ = false;                 ///< a claim went out at last_answer_us_
  core::TimeUs last_answer_us_ = 0;
  bool request_claims_;              ///< constructor flag
  bool self_answer_owed_ = false;    ///< our claim, answering our own global request
  bool claim_request_owed_ = false;  ///< Request for Address Claimed due (settled)
  bool violation_seen_ = false;
  bool violation_claim_owed_ = false;
  bool violation_claim_sent_ = false;  ///< a violation claim went out at violation_claim_us_
  core::TimeUs last_violation_us_ = 0;
  core::TimeUs violation_claim_us_ = 0;
  std::uint64_t prng_;
  std::array<std::uint64_t, 256> owners_{};  ///< NAME claiming each address, 0 = none seen
  Counters counters_;
};

}  // namespace fg::j1939
