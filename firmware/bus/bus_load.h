// Bus-load accounting for the classic CAN (ISOBUS) channel: worst-case frame length on the wire,
// a 1 s sliding load meter and a token bucket for our own budget (docs/summaries.md, "Bus-load
// budget"). Integer arithmetic only, no heap, constant time per call.
//
// Worst-case length of a classic data frame with n data bytes, in bits (Davis, Burns, Bril,
// Lukkien, "Controller Area Network (CAN) schedulability analysis: refuted, revisited and
// revised", Real-Time Systems 35, 2007, eq. 2; it corrects the older floor((g + 8 n) / 5)):
//   g    = bits under bit stuffing, SOF up to the end of the CRC sequence:
//          34 for an 11-bit id (SOF 1, id 11, RTR, IDE, r0, DLC 4, CRC 15)
//          54 for a 29-bit id  (SOF 1, id 11, SRR, IDE, id 18, RTR, r1, r0, DLC 4, CRC 15)
//   stuff bits, worst case: floor((g + 8 n - 1) / 4)  (the first after 5 equal bits, then one
//          every 4, since each stuff bit starts the next run)
//   13   unstuffed: CRC delimiter 1, ACK slot 1, ACK delimiter 1, EOF 7, interframe space 3
//   bits = g + 8 n + 13 + floor((g + 8 n - 1) / 4)
//   29-bit: 67 + 8 n + floor((53 + 8 n) / 4)   n = 0: 80,  n = 8: 160 (131 without stuffing)
//   11-bit: 47 + 8 n + floor((33 + 8 n) / 4)   n = 0: 55,  n = 8: 135 (111 without stuffing)
// CAN FD frames (the sensor bus) are not accounted: frame_bits() returns 0 for them.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::bus {

inline constexpr std::uint32_t kDefaultBitrate = 250'000;  ///< ISOBUS

/// Worst-case bits on the wire of a classic data frame (formula above); `dlc` over 8 counts as
/// 8. Constant time.
constexpr std::uint32_t classic_frame_bits(bool extended, std::uint8_t dlc) {
  const std::uint32_t data_bits =
      8u * static_cast<std::uint32_t>(dlc < kClassicMaxLen ? dlc : kClassicMaxLen);
  const std::uint32_t stuffed = (extended ? 54u : 34u) + data_bits;
  return stuffed + 13u + (stuffed - 1u) / 4u;
}

/// Worst-case bits of `frame` on the wire; 0 for a CAN FD frame (not accounted). Constant time.
constexpr std::uint32_t frame_bits(const CanFrame& frame) {
  return frame.fd ? 0u : classic_frame_bits(frame.extended, frame.len);
}

/// Bus load over the last second: heard frames and our own sent frames in kBuckets fixed
/// buckets of kBucketUs on an absolute time grid. The load is taken over the kBuckets buckets
/// completed before the one `now_us` falls in: exactly one second of traffic, at most one
/// bucket (100 ms) old. During the first second the missing buckets count as idle.
/// On a medium without a real bit rate (udp_multicast) the load may exceed 1000 permille; it
/// is not clamped. Constant time (kBuckets + 1 slots), no heap.
class BusLoadMeter {
 public:
  static constexpr std::size_t kBuckets = 10;
  static constexpr core::TimeUs kBucketUs = 100'000;
  static constexpr core::TimeUs kWindowUs = kBuckets * kBucketUs;

  struct Counters {
    core::Counter stale;  ///< add_*() over 1 s older than the newest add (dropped)
  };

  explicit BusLoadMeter(std::uint32_t bitrate_bps = kDefaultBitrate) : bitrate_bps_(bitrate_bps) {}

  /// Accounts `bits` of a frame heard from another node at `now_us`.
  void add_heard(std::uint32_t bits, core::TimeUs now_us) { add(bits, now_us, false); }
  /// Accounts `bits` of a frame we sent at `now_us`.
  void add_sent(std::uint32_t bits, core::TimeUs now_us) { add(bits, now_us, true); }

  /// Bits heard plus sent in the window ending at the start of `now_us`'s bucket.
  std::uint64_t total_bits(core::TimeUs now_us) const;
  /// Bits we sent in that window.
  std::uint64_t own_bits(core::TimeUs now_us) const;

  /// Load of the whole bus (heard + sent) in permille of the bit rate; 0 at bit rate 0.
  std::uint32_t load_permille(core::TimeUs now_us) const { return permille(total_bits(now_us)); }
  /// Our own share of the bit rate in permille.
  std::uint32_t own_load_permille(core::TimeUs now_us) const { return permille(own_bits(now_us)); }

  std::uint32_t bitrate_bps() const { return bitrate_bps_; }
  const Counters& counters() const { return counters_; }

 private:
  struct Bucket {
    std::uint64_t index = 0;  ///< now_us / kBucketUs of the traffic it holds
    std::uint32_t heard_bits = 0;
    std::uint32_t sent_bits = 0;
  };

  void add(std::uint32_t bits, core::TimeUs now_us, bool sent);
  std::uint64_t window_bits(core::TimeUs now_us, bool own_only) const;
  std::uint32_t permille(std::uint64_t bits) const;

  // One slot more than the window: the bucket being filled must not evict the oldest one
  // the window still counts.
  static constexpr std::size_t kSlots = kBuckets + 1;
  std::array<Bucket, kSlots> buckets_{};
  std::uint64_t newest_index_ = 0;
  std::uint32_t bitrate_bps_;
  Counters counters_;
};

/// Token bucket for our own traffic: fills at `rate_bps`, holds at most one second of rate.
/// take() always succeeds and may drive the level negative (frames that must go out are still
/// accounted); deferrable frames go only while available() > 0. The debt is limited to one
/// second of rate (the excess is forgiven and counted), so deferrable traffic resumes at most
/// one second after the mandatory traffic falls back under the rate.
/// The level is kept in micro-bits (bits x 1e6, so that rate_bps x elapsed_us is exact): no
/// rounding, no drift however long it runs. Starts full at the first call. Constant time.
class TokenBucket {
 public:
  struct Counters {
    core::Counter debt_clamped;  ///< take() calls whose debt went beyond one second of rate
  };

  explicit TokenBucket(std::uint32_t rate_bps) : rate_bps_(rate_bps) {}

  /// Accounts `bits` sent at `now_us`, whether or not the bucket had room.
  void take(std::uint32_t bits, core::TimeUs now_us);

  /// Whole bits in the bucket at `now_us` (rounded down; negative while in debt).
  std::int64_t available(core::TimeUs now_us) const;

  /// True when a deferrable frame may be sent at `now_us`: available(now_us) > 0.
  bool may_send(core::TimeUs now_us) const { return available(now_us) > 0; }

  /// Changes the rate from `now_us` on: what accrued until then at the old rate is kept, then
  /// the level is clamped to the new +-1 s of rate.
  void set_rate(std::uint32_t rate_bps, core::TimeUs now_us);

  std::uint32_t rate_bps() const { return rate_bps_; }
  std::int64_t capacity_bits() const { return rate_bps_; }
  const Counters& counters() const { return counters_; }

 private:
  static constexpr std::int64_t kMicro = 1'000'000;
  /// Beyond this much elapsed time the bucket is full from any level (-1 s .. +1 s of rate).
  static constexpr core::TimeUs kRefillCapUs = 2'000'000;

  std::int64_t capacity_micro() const { return static_cast<std::int64_t>(rate_bps_) * kMicro; }
  /// Level at `now_us` without changing the state.
  std::int64_t level_at(core::TimeUs now_us) const;
  void advance(core::TimeUs now_us);

  std::uint32_t rate_bps_;
  bool started_ = false;
  core::TimeUs last_us_ = 0;
  std::int64_t level_micro_ = 0;
  Counters counters_;
};

/// The budget rate under a busy bus (docs/summaries.md): `rate_bps` while the bus load is at or
/// under `busy_permille`, shrinking linearly to a tenth of it at 1000 permille, a tenth above.
/// Pure, constant time.
constexpr std::uint32_t busy_scaled_rate(std::uint32_t rate_bps, std::uint32_t load_permille,
                                         std::uint32_t busy_permille) {
  if (load_permille <= busy_permille) return rate_bps;
  if (load_permille >= 1000u || busy_permille >= 1000u) return rate_bps / 10u;
  const std::uint64_t factor_permille =
      1000u -
      900u * static_cast<std::uint64_t>(load_permille - busy_permille) / (1000u - busy_permille);
  return static_cast<std::uint32_t>(static_cast<std::uint64_t>(rate_bps) * factor_permille / 1000u);
}

}  // namespace fg::bus
