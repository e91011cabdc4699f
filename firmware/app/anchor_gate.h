// The global map is drawn only in a frame that is anchored (docs/reliability.md, "One frame per
// map"). The implement's sweep ends (odom poses) pass through this gate on their way to the
// global pass-count map:
//
// - frame "map" (GNSS): map->odom must be anchored for the odom epoch a step belongs to. An
//   epoch begins at start-up and after every pose gap (speed or heading lost: odom resumes where
//   it stopped while the machine went on, so the old transform is wrong by the gap's motion).
//   Until a GNSS fix has been applied in the epoch (the first fix, or the first one after the
//   gap), its steps are HELD; once it has, they are handed on with the transform of that moment
//   (re-projected, never drawn in the frame they were measured in). While fixes are being
//   rejected by the filter's gate, new steps are held too, until a fix is accepted or the
//   anchor is re-initialised; if no fix at all arrives for confirm_timeout after a rejection
//   (GNSS lost), the rejection is stale and the held steps go on with the latest transform
//   (dead reckoning, counted), as do the steps of a GNSS outage with a good pose. When an epoch
//   ends unanchored (a gap before any fix), its held steps cannot be placed: they are DROPPED
//   (counted, with their area). When the gate is full, the oldest held step goes on (anchored
//   epoch, dead reckoning) or is dropped.
// - frame "odom" (a machine without GNSS): the global map is this run's odom frame; every step
//   is handed on at once with the identity.
//
// Every pose gap reaches the map as a restart of the footprint, so no sweep bridges a gap; a
// change of map->odom between two steps is never swept either (ImplementFootprint::
// sweep_global maps both ends by one transform).
//
// Fixed memory (kCapacity entries inside the object), no allocation. Every call is constant
// time except on_break() and on_fix_accepted(), linear in the held entries (at most kCapacity;
// each entry is resolved once), and commit(), linear in the entries it hands on.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "core/clock.h"
#include "core/counter.h"
#include "pose/pose.h"

namespace fg::app {

class AnchorGate {
 public:
  /// About 2 min of steps at 30 speed readings a second (WBSD + GBSD + MSS at 10 Hz).
  static constexpr std::size_t kCapacity = 4096;
  /// commit() keeps at least this many entries free for the next cycle's steps and break.
  static constexpr std::size_t kHeadroom = 16;

  enum class Frame : std::uint8_t { kMap, kOdom };
  struct Config {
    Frame frame = Frame::kMap;
    core::TimeUs confirm_timeout_us = 2'000'000;
  };
  struct Counters {
    core::Counter held;           ///< steps that had to wait for an anchor
    core::Counter committed;      ///< steps handed on to the global map
    core::Counter dead_reckoned;  ///< ... of them without a fix after they were held
    core::Counter dropped;        ///< steps of an epoch that was never anchored: not drawn
    core::Counter breaks;         ///< pose gaps handed on as footprint restarts
  };

  explicit AnchorGate(const Config& config);

  // ---- pose stage, in input order -----------------------------------------------------------
  /// A sweep end at `t_us`: base_link in odom and the sections working up to it; `swept_m2` is
  /// the area it adds at most (reported while held or when dropped).
  void on_step(const pose::Pose2& odom, std::uint16_t sections, double swept_m2, core::TimeUs t_us);
  /// The pose was lost: the footprint restarts, and a new odom epoch begins. `live` is
  /// map->odom now (the transform of the epoch that ends), `live_valid` whether it is
  /// initialised. Repeated breaks without a step between them are one.
  void on_break(const pose::Transform2& live, bool live_valid);
  /// A GNSS fix updated or (re)initialised map->odom: the current epoch is anchored.
  void on_fix_accepted();
  /// A GNSS fix was rejected by the filter's gate at `t_us`: hold new steps until one is
  /// accepted (or none arrives for confirm_timeout).
  void on_fix_gated(core::TimeUs t_us);

  // ---- map stage ------------------------------------------------------------------------------
  /// Hands on, in order, up to `max` resolved entries: `sweep(odom, map_from_odom, sections)`
  /// for a step, `restart()` for a break or a dropped step. `live` is map->odom now. Then makes
  /// room for the next cycle (kHeadroom) by resolving the oldest held entries (dead reckoning in
  /// an anchored epoch, else dropped), which may hand on a few more. Returns entries handed on.
  template <typename Sweep, typename Restart>
  std::size_t commit(core::TimeUs now_us, const pose::Transform2& live, bool live_valid,
                     std::size_t max, Sweep&& sweep, Restart&& restart);

  /// Steps of the present go into the global map now (frame odom, or the epoch anchored and no
  /// fix being rejected). Section hints and the machine pose are valid only then.
  bool anchored(core::TimeUs now_us) const {
    return config_.frame == Frame::kOdom || (epoch_anchored_ && !gated(now_us));
  }
  std::size_t held_steps() const { return pending_; }
  /// Entries not handed on yet: held, or resolved and beyond a commit's `max`.
  std::size_t queued() const { return size_; }
  double held_m2() const { return held_m2_; }
  double dropped_m2() const { return dropped_m2_; }
  const Counters& counters() const { return counters_; }
  const Config& config() const { return config_; }

 private:
  enum class Resolution : std::uint8_t { kPending, kLive, kFixed, kDrop };
  struct Entry {
    pose::Pose2 odom;
    pose::Transform2 fixed;  ///< kFixed: the transform of its ended epoch
    double swept_m2 = 0.0;
    std::uint16_t sections = 0;
    bool is_break = false;
    Resolution resolution = Resolution::kPending;
  };
  Entry& at(std::size_t k) { return entries_[(head_ + k) % kCapacity]; }
  bool gated(core::TimeUs now_us) const {
    return gated_ && now_us < gated_us_ + config_.confirm_timeout_us;
  }
  /// Resolves every pending entry (they are the newest `pending_` ones) to `r`.
  void resolve_pending(Resolution r, const pose::Transform2& fixed);
  void push(const Entry& e);
  template <typename Sweep, typename Restart>
  void hand_on(const Entry& e, const pose::Transform2& live, Sweep& sweep, Restart& restart);

  Config config_;
  std::array<Entry, kCapacity> entries_{};
  std::size_t head_ = 0;
  std::size_t size_ = 0;
  std::size_t pending_ = 0;  ///< the newest entries still waiting for an anchor
  bool epoch_anchored_ = false;
  bool gated_ = false;
  core::TimeUs gated_us_ = 0;   ///< the latest rejected fix
  bool last_was_break_ = true;  ///< nothing to restart before the first step
  double held_m2_ = 0.0;
  double dropped_m2_ = 0.0;
  Counters counters_;
};

template <typename Sweep, typename Restart>
void AnchorGate::hand_on(const Entry& e, const pose::Transform2& live, Sweep& sweep,
                         Restart& restart) {
  switch (e.resolution) {
    case Resolution::kDrop:
      counters_.dropped.inc();
      dropped_m2_ += e.swept_m2;
      restart();  // the next step must not sweep from before the ones dropped
      return;
    case Resolution::kLive:
    case Resolution::kFixed:
      if (e.is_break) {
        restart();
        return;
      }
      counters_.committed.inc();
      sweep(e.odom, e.resolution == Resolution::kFixed ? e.fixed : live, e.sections);
      return;
    case Resolution::kPending: return;  // never handed on
  }
}

template <typename Sweep, typename Restart>
std::size_t AnchorGate::commit(core::TimeUs now_us, const pose::Transform2& live, bool live_valid,
                               std::size_t max, Sweep&& sweep, Restart&& restart) {
  std::size_t n = 0;
  // Held only because of a rejection that is now stale: dead reckoning in an anchored epoch.
  const bool may_reckon =
      config_.frame == Frame::kMap && epoch_anchored_ && !gated(now_us) && live_valid;
  while (size_ > 0) {
    Entry& e = at(0);
    const bool must_make_room = size_ > kCapacity - kHeadroom;
    if (n >= max && !must_make_room) break;
    if (e.resolution == Resolution::kPending) {
      if (!must_make_room && !may_reckon) break;
      // Dead reckoning within an anchored epoch; outside one the frame is unknown.
      e.resolution = epoch_anchored_ && live_valid ? Resolution::kLive : Resolution::kDrop;
      if (e.resolution == Resolution::kLive) counters_.dead_reckoned.inc();
      --pending_;
      held_m2_ -= e.swept_m2;
    }
    const Entry taken = e;
    head_ = (head_ + 1) % kCapacity;
    --size_;
    hand_on(taken, live, sweep, restart);
    ++n;
  }
  if (pending_ == 0) held_m2_ = 0.0;  // no drift of the running sum
  return n;
}

}  // namespace fg::app
