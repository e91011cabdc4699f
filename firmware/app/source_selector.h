// Which node an ISOBUS input group is taken from (docs/reliability.md, "Sources"): the speed
// messages (WBSD, GBSD, MSS), the navigation messages (heading, rate of turn, attitude), GNSS
// (129025, 129029) or the implement's process data all come from ONE node, chosen deliberately:
//
// - configured: a NAME (ISO 11783-5, resolved through the address claims, so it survives an
//   address change) or a source address. Only that node's frames are used.
// - learned (nothing configured): a node qualifies once it has claimed an address (its NAME is
//   known) and sent kLearnFrames consecutive plausible frames of the group's key message (WBSD,
//   heading, a GNSS position, the work state). The group's other messages are then taken only
//   from that node: a GBSD from a node that does not send the tractor's WBSD is never used.
//   While a second node qualifies too, neither is used (a conflict, reported): two receivers
//   differ in lever arm and datum, and which one is right is the integrator's call. A learned
//   node that falls silent is forgotten after release_us, but its NAME is remembered: when it
//   comes back (a dropout) it is the source again at its first plausible key frame, unless
//   another node qualified meanwhile.
//
// Every frame is checked against the previous frame of the same node and message slot
// (`check`, supplied by the caller: speed within acceleration, heading within turn rate,
// position within speed); an implausible frame is dropped, counted, and resets that node's
// qualification (random floods never qualify). A learned source stays learned while heard. An
// implausible frame of the source itself is counted and, where the caller asks for it
// (`drop_implausible`: heading, position), dropped: a step the check does not allow costs one
// frame, a spike two, and frames of another node interleaved under the source's address
// (spoofing) make both fail, so the input goes missing rather than wrong. Where dropping would
// do more harm than the value (speed: the sensor's real step, e.g. a stop, would be replaced
// by the filter's stale speed), the frame is kept and only counted; the cross-checks of
// pose/odometry_check.h judge sustained disagreement. Three implausible frames of the source
// within the release time raise erratic() (DM1); a single step or spike does not.
//
// Fixed memory (kCandidates nodes tracked), no allocation; offer() is constant time.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "core/clock.h"
#include "core/counter.h"

namespace fg::app {

class SourceSelector {
 public:
  static constexpr std::size_t kCandidates = 4;
  static constexpr std::size_t kSlots = 3;  ///< plausibility references per node
  /// Consecutive plausible key frames before a node is learned: a random value passes a check
  /// with a probability of a few per cent, eight in a row practically never.
  static constexpr int kLearnFrames = 8;

  struct Config {
    int address = -1;                    ///< configured source address 0..253, -1 = none
    std::uint64_t name = 0;              ///< configured source NAME, 0 = none
    core::TimeUs release_us = 500'000;   ///< a node silent this long is forgotten
    core::TimeUs reseed_us = 1'000'000;  ///< an older reference is replaced, not compared
  };
  enum class Verdict : std::uint8_t {
    kUse,          ///< from the source, plausible
    kForeign,      ///< another node than the source (or not the configured one)
    kUnclaimed,    ///< learning needs a NAME: the address has not been claimed
    kImplausible,  ///< fails the check against the node's previous frame
    kLearning,     ///< a candidate, not (yet) the source
    kConflict,     ///< a second node qualifies: none is used
  };
  /// The values a check compares (e.g. speed; heading; latitude, longitude).
  struct Sample {
    double a = 0.0;
    double b = 0.0;
  };
  struct Counters {
    core::Counter foreign;
    core::Counter unclaimed;
    core::Counter implausible;
    core::Counter conflicts;  ///< onsets of a conflict
    core::Counter learned;    ///< nodes learned as the source
  };

  explicit SourceSelector(const Config& config) : config_(config) {}

  /// Judges one frame of message slot `slot` (< kSlots) from `address`, whose claimed NAME is
  /// `name` (0: unclaimed). `key`: the group's key message (learning counts these).
  /// `check(reference, sample, dt_s)` -> bool says whether `sample` may follow `reference`
  /// dt_s later. `sample` null: a frame without a usable value (flagged not available), judged
  /// by its sender only (no check, not counted for learning). `drop_implausible`: an
  /// implausible frame of the source is kImplausible (else kUse, counted). Constant time.
  template <typename Check>
  Verdict offer(std::uint8_t address, std::uint64_t name, std::size_t slot, bool key,
                const Sample* sample, core::TimeUs now_us, Check&& check,
                bool drop_implausible = true);

  /// The node in use: its address, or -1 (none learned, conflict, or silent).
  int source_address(core::TimeUs now_us) const;
  /// False when a frame from `address` (claimed by `name`) cannot be used whatever its value: a
  /// cheap test before costly work such as a fast-packet reassembly, so that other nodes'
  /// messages cannot take its sessions. Constant time.
  bool may_use(std::uint8_t address, std::uint64_t name, core::TimeUs now_us) const {
    if (config_.name != 0) return name == config_.name;
    if (config_.address >= 0) return address == config_.address;
    if (name == 0) return false;
    const int s = source_address(now_us);
    return s < 0 || s == address;
  }
  /// Two nodes qualify (learned mode), for DM1. Constant time.
  bool conflict(core::TimeUs now_us) const { return now_us < conflict_until_us_; }
  /// The source sent three implausible frames within the release time, for DM1.
  bool erratic(core::TimeUs now_us) const { return now_us < erratic_until_us_; }
  bool configured() const { return config_.address >= 0 || config_.name != 0; }
  const Counters& counters() const { return counters_; }

 private:
  struct Reference {
    Sample value;
    core::TimeUs t_us = 0;
    bool valid = false;
  };
  struct Candidate {
    bool used = false;
    std::uint8_t address = 0;
    std::uint64_t name = 0;
    int streak = 0;
    core::TimeUs last_key_us = 0;
    core::TimeUs last_us = 0;
    std::array<Reference, kSlots> refs{};
  };
  bool alive(const Candidate& c, core::TimeUs now_us) const {
    return c.used && now_us - c.last_us <= config_.release_us;
  }
  bool qualified(const Candidate& c, core::TimeUs now_us) const {
    return c.used && c.streak >= kLearnFrames && now_us - c.last_key_us <= config_.release_us;
  }
  /// The candidate of this node (by NAME when known, else by address), or a new one in a free
  /// or silent slot; -1 when every slot holds a live node.
  int candidate_for(std::uint8_t address, std::uint64_t name, core::TimeUs now_us);

  Config config_;
  std::array<Candidate, kCandidates> candidates_{};
  int source_ = -1;
  std::uint64_t last_source_name_ = 0;  ///< the NAME last learned: back at once after a dropout
  core::TimeUs conflict_until_us_ = 0;
  core::TimeUs erratic_until_us_ = 0;
  std::array<core::TimeUs, 2> implausible_us_{};  ///< the source's two previous implausible frames
  std::size_t implausible_next_ = 0;
  Counters counters_;
};

template <typename Check>
SourceSelector::Verdict SourceSelector::offer(std::uint8_t address, std::uint64_t name,
                                              std::size_t slot, bool key, const Sample* sample,
                                              core::TimeUs now_us, Check&& check,
                                              bool drop_implausible) {
  if (configured()) {
    const bool match = config_.name != 0 ? name == config_.name : address == config_.address;
    if (!match) {
      counters_.foreign.inc();
      return Verdict::kForeign;
    }
  } else if (name == 0) {
    counters_.unclaimed.inc();
    return Verdict::kUnclaimed;
  }
  const int k = configured() ? 0 : candidate_for(address, name, now_us);
  if (k < 0) {
    counters_.foreign.inc();
    return Verdict::kForeign;
  }
  Candidate& c = candidates_[static_cast<std::size_t>(k)];
  if (configured() && (!c.used || c.name != name || c.address != address)) {
    c = Candidate{};  // the configured node (re)appeared: start its references afresh
    c.used = true;
    c.address = address;
    c.name = name;
  }
  Reference& ref = c.refs[slot < kSlots ? slot : kSlots - 1];
  const bool compare = sample != nullptr && ref.valid && now_us >= ref.t_us &&
                       now_us - ref.t_us <= config_.reseed_us;
  const double dt_s = compare ? static_cast<double>(now_us - ref.t_us) * 1e-6 : 0.0;
  const bool is_source = configured() || k == source_;
  const bool plausible = !compare || check(ref.value, *sample, dt_s);
  if (sample != nullptr) ref = {*sample, now_us, true};  // the next frame follows this one
  if (!plausible) {
    counters_.implausible.inc();
    c.streak = 0;
    if (!is_source) return Verdict::kImplausible;
    const core::TimeUs two_before = implausible_us_[implausible_next_];  // the older of two
    implausible_us_[implausible_next_] = now_us;
    implausible_next_ = (implausible_next_ + 1) % implausible_us_.size();
    if (two_before != 0 && now_us - two_before <= config_.release_us) {
      erratic_until_us_ = now_us + config_.release_us;
    }
    if (drop_implausible) return Verdict::kImplausible;
  }
  c.last_us = now_us;
  key = key && sample != nullptr;
  if (key) {
    if (c.streak < kLearnFrames) ++c.streak;
    c.last_key_us = now_us;
  }
  if (configured()) return Verdict::kUse;
  if (source_ >= 0 && !alive(candidates_[static_cast<std::size_t>(source_)], now_us)) source_ = -1;
  if (k == source_) return Verdict::kUse;
  const bool returning = key && c.name == last_source_name_ && source_ < 0;
  if (!(key && (qualified(c, now_us) || returning))) {
    if (source_ >= 0) counters_.foreign.inc();
    return source_ >= 0 ? Verdict::kForeign : Verdict::kLearning;
  }
  // This node qualifies. It is the source only if no other live node does.
  bool other = source_ >= 0;
  for (std::size_t o = 0; o < kCandidates && !other; ++o) {
    other = static_cast<int>(o) != k && qualified(candidates_[o], now_us);
  }
  if (other) {
    if (!conflict(now_us)) counters_.conflicts.inc();
    conflict_until_us_ = now_us + config_.release_us;
    source_ = -1;
    last_source_name_ = 0;  // neither comes back by itself
    return Verdict::kConflict;
  }
  if (conflict(now_us)) return Verdict::kConflict;  // until the other one has gone silent
  source_ = k;
  if (c.name != last_source_name_) counters_.learned.inc();
  last_source_name_ = c.name;
  return Verdict::kUse;
}

}  // namespace fg::app
