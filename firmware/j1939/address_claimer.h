// J1939-81 address claim in fixed memory: claim, contention, arbitrary-address fallback,
// cannot-claim, and answers to a request for address claim. Time is injected per call.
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
    core::Counter send_retries;     ///< claims the port refused, sent again next poll
    core::Counter duplicate_name;   ///< another node claims with OUR NAME (misconfiguration)
    core::Counter address_violations;
    core::Counter malformed;        ///< claims that are not 8 bytes, requests under 3
  };

  /// `name` is our J1939 NAME; `preferred` our preferred source address (0..253).
  AddressClaimer(std::uint64_t name, std::uint8_t preferred);

  /// Begins claiming: waits the NAME-seeded pseudo-random delay (0..153 ms), then claims.
  void start(core::TimeUs now_us);

  /// Feeds one received frame (any PGN; only address claims and requests matter).
  /// Constant time. Answers (our claim, a re-assertion) are sent at once through `tx`; one the
  /// port refuses is retried by the next poll().
  void on_frame(const bus::CanFrame& frame, core::TimeUs now_us, bus::CanPort& tx);

  /// Advances timers and sends whatever is due. Constant time except when an address is lost
  /// (a scan of the 120 self-configurable addresses).
  void poll(core::TimeUs now_us, bus::CanPort& tx);

  State state() const { return state_; }
  bool claimed() const { return state_ == State::kClaimed; }
  /// Current (claimed or being claimed) source address; kNullAddress when cannot claim.
  std::uint8_t address() const { return address_; }
  std::uint64_t name() const { return name_; }
  std::uint64_t name_at(std::uint8_t address) const { return owners_[address]; }
  void on_address_violation(core::TimeUs now_us) {
    counters_.address_violations.inc();
    last_violation_us_ = now_us;
  }
  bool violation_recent(core::TimeUs now_us) const {
    return counters_.address_violations.value() > 0 && now_us < last_violation_us_ + 5'000'000;
  }
  const Counters& counters() const { return counters_; }

  /// Builds an address-claimed frame (exposed for tests and codec checks). Constant time.
  static bus::CanFrame claim_frame(std::uint64_t name, std::uint8_t source);
  /// The NAME an address-claimed frame carries (8 bytes little-endian). Constant time.
  static std::uint64_t name_of(const bus::CanFrame& frame);

 private:
  /// Sends our claim; the 250 ms settle starts only when the port accepted it.
  void send_claim(core::TimeUs now_us, bus::CanPort& tx);
  void lose(core::TimeUs now_us, bus::CanPort& tx);
  /// Forgets every address `name` held (it moved or could not claim).
  void release(std::uint64_t name);
  core::TimeUs random_delay_us();

  std::uint64_t name_;
  std::uint8_t preferred_;
  std::uint8_t address_;
  State state_ = State::kIdle;
  core::TimeUs deadline_us_ = 0;         ///< claim time / settle end, by state
  core::TimeUs cannot_claim_due_us_ = 0;  ///< pending delayed cannot-claim, 0 = none
  bool claim_unsent_ = false;             ///< our claim is owed to the bus (send refused)
  std::uint64_t prng_;
  std::array<std::uint64_t, 256> owners_{};  ///< NAME claiming each address, 0 = none seen
  core::TimeUs last_violation_us_ = 0;
  Counters counters_;
};

}  // namespace fg::j1939
