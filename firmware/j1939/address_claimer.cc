#include "j1939/address_claimer.h"

#include "j1939/id.h"
#include "j1939/name.h"

namespace fg::j1939 {
std::uint64_t AddressClaimer::name_of(const bus::CanFrame& f) {
  std::uint64_t v = 0;
  for (std::size_t i = 8; i-- > 0;) v = (v << 8) | f.data[i];
  return v;
}

namespace {

/// splitmix64: spreads every NAME bit over the seed, so ECUs that differ only in their
/// instance, function or manufacturer still get different claim delays.
std::uint64_t mix(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return z != 0 ? z : 0x9E3779B97F4A7C15ull;  // xorshift must not start at 0
}

}  // namespace

AddressClaimer::AddressClaimer(std::uint64_t name, std::uint8_t preferred)
    : name_(name), preferred_(preferred), address_(preferred), prng_(mix(name)) {}

core::TimeUs AddressClaimer::random_delay_us() {
  prng_ ^= prng_ << 13;
  prng_ ^= prng_ >> 7;
  prng_ ^= prng_ << 17;
  return (prng_ >> 56) * kRandomDelayStepUs;
}

bus::CanFrame AddressClaimer::claim_frame(std::uint64_t name, std::uint8_t source) {
  bus::CanFrame f;
  f.id = encode_id({6, kPgnAddressClaimed, source, kGlobalAddress});
  f.len = 8;
  for (std::size_t i = 0; i < 8; ++i) f.data[i] = static_cast<std::uint8_t>(name >> (8 * i));
  return f;
}

void AddressClaimer::start(core::TimeUs now_us) {
  address_ = preferred_;
  state_ = State::kWaitingToClaim;
  deadline_us_ = now_us + random_delay_us();
}

void AddressClaimer::send_claim(core::TimeUs now_us, bus::CanPort& tx) {
  state_ = State::kClaiming;
  claim_unsent_ = !tx.send(claim_frame(name_, address_));
  if (claim_unsent_) {
    counters_.send_retries.inc();
    return;
  }
  deadline_us_ = now_us + kClaimSettleUs;
}

void AddressClaimer::release(std::uint64_t name) {
  for (std::uint64_t& owner : owners_) {
    if (owner == name) owner = 0;
  }
}

void AddressClaimer::lose(core::TimeUs now_us, bus::CanPort& tx) {
  counters_.contentions_lost.inc();
  if (name_arbitrary_capable(name_)) {
    // Next address after the current one, wrapping inside the self-configurable range, that
    // nobody holds or whose holder we would beat (a higher NAME).
    const unsigned span = kArbitraryLast - kArbitraryFirst + 1u;
    const unsigned start = (address_ >= kArbitraryFirst && address_ <= kArbitraryLast)
                               ? static_cast<unsigned>(address_ - kArbitraryFirst) + 1u
                               : 0u;
    for (unsigned k = 0; k < span; ++k) {
      const auto candidate = static_cast<std::uint8_t>(kArbitraryFirst + (start + k) % span);
      const std::uint64_t owner = owners_[candidate];
      if (candidate != address_ && (owner == 0 || owner > name_)) {
        address_ = candidate;
        send_claim(now_us, tx);
        return;
      }
    }
  }
  address_ = kNullAddress;
  state_ = State::kCannotClaim;
  claim_unsent_ = false;
  cannot_claim_due_us_ = now_us + random_delay_us() + 1;  // +1: 0 means "none pending"
}

void AddressClaimer::on_frame(const bus::CanFrame& frame, core::TimeUs now_us,
                              bus::CanPort& tx) {
  if (!frame.extended || state_ == State::kIdle) return;
  const Id id = decode_id(frame.id);
  if (id.pgn == kPgnAddressClaimed) {
    if (frame.len != 8) {
      counters_.malformed.inc();
      return;
    }
    const std::uint64_t their_name = name_of(frame);
    if (their_name == name_) {  // our ports never hand us our own frames: this is a twin
      counters_.duplicate_name.inc();
      return;
    }
    release(their_name);
    if (id.source >= kNullAddress) return;  // cannot claim: it holds nothing now
    owners_[id.source] = their_name;
    const bool contending = id.source == address_ && (state_ == State::kClaiming ||
                                                      state_ == State::kClaimed);
    if (!contending) return;
    if (name_ < their_name) {  // lower NAME wins: re-assert our claim
      counters_.contentions_won.inc();
      claim_unsent_ = !tx.send(claim_frame(name_, address_));
    } else {
      lose(now_us, tx);
    }
    return;
  }
  if (id.pgn == kPgnRequest) {
    std::uint32_t requested = 0;
    if (!parse_request(frame.data.data(), frame.len, requested)) {
      counters_.malformed.inc();
      return;
    }
    const bool for_us = id.destination == kGlobalAddress ||
                        (id.destination == address_ && state_ != State::kCannotClaim);
    if (requested != kPgnAddressClaimed || !for_us) return;
    counters_.requests_answered.inc();
    if (state_ == State::kCannotClaim) {
      cannot_claim_due_us_ = now_us + random_delay_us() + 1;
    } else if (state_ == State::kClaiming || state_ == State::kClaimed) {
      claim_unsent_ = !tx.send(claim_frame(name_, address_));
    }
  }
}

void AddressClaimer::poll(core::TimeUs now_us, bus::CanPort& tx) {
  switch (state_) {
    case State::kWaitingToClaim:
      if (now_us >= deadline_us_) send_claim(now_us, tx);
      break;
    case State::kClaiming:
      if (claim_unsent_) {
        send_claim(now_us, tx);
      } else if (now_us >= deadline_us_) {
        state_ = State::kClaimed;
      }
      break;
    case State::kClaimed:
      if (claim_unsent_) {  // an answer or re-assertion the port refused
        claim_unsent_ = !tx.send(claim_frame(name_, address_));
        if (claim_unsent_) counters_.send_retries.inc();
      }
      break;
    case State::kCannotClaim:
      if (cannot_claim_due_us_ != 0 && now_us >= cannot_claim_due_us_) {
        if (tx.send(claim_frame(name_, kNullAddress))) cannot_claim_due_us_ = 0;
      }
      break;
    case State::kIdle:
      break;
  }
}

}  // namespace fg::j1939
