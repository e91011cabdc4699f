// J1939-73 DM1 (active diagnostic trouble codes, PGN 0xFECA), DM2 (previously active, 0xFECB)
// and DM3 (clear previously active, 0xFECC) in fixed memory: a table of faults registered at
// start-up, their active state, occurrence counts and previously-active counts, the DM1 / DM2
// encoding and the DM1 schedule (docs/summaries.md, "DM1, DM2 and DM3").
//
// DM1 payload (all from J1939-73):
//   byte 0  lamp status, 2 bits each: 7-6 MIL, 5-4 red stop, 3-2 amber warning, 1-0 protect
//           (00 off, 01 on)
//   byte 1  flash byte 0xFF (do not flash)
//   then 4 bytes per active DTC:
//     SPN bits 0-7 | SPN bits 8-15 | SPN bits 16-18 in bits 7-5, FMI in bits 4-0 |
//     CM (bit 7, 0 = J1939 version 4 SPN layout) + occurrence count (bits 6-0)
// No active DTC: [lamps, 0xFF, 0, 0, 0, 0, 0xFF, 0xFF]. One: 6 bytes padded to 8 with 0xFF.
// Two or more: 2 + 4 n bytes (10..66), which the caller sends by BAM (TransportProtocol).
// DM2 has the same layout with every lamp off and the previously active DTCs.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::j1939 {

inline constexpr std::uint32_t kPgnDm1 = 0xFECA;
inline constexpr std::uint32_t kPgnDm2 = 0xFECB;  ///< previously active DTCs (on request)
inline constexpr std::uint32_t kPgnDm3 = 0xFECC;  ///< request it: clear previously active DTCs
inline constexpr std::uint8_t kDm1Priority = 6;

inline constexpr std::uint32_t kSpnMax = 0x7FFFF;  ///< 19 bits
inline constexpr std::uint8_t kFmiMax = 31;        ///< 5 bits
/// 127 means "not available" on the wire, so a count stops one short of it.
inline constexpr std::uint8_t kOccurrenceMax = 126;

/// Lamps a fault turns on while it is active (bit set = on). OR-ed over all active faults.
namespace lamp {
inline constexpr std::uint8_t kProtect = 1u << 0;
inline constexpr std::uint8_t kAmber = 1u << 1;
inline constexpr std::uint8_t kRedStop = 1u << 2;
inline constexpr std::uint8_t kMil = 1u << 3;
}  // namespace lamp

struct Dtc {
  std::uint32_t spn = 0;  ///< 19 bits
  std::uint8_t fmi = 0;   ///< 5 bits
};

/// DM1 lamp byte for a set of lamp::k* bits: 01 ("on") in each lit lamp's 2-bit field, 00 in
/// the others. Constant time.
constexpr std::uint8_t dm1_lamp_byte(std::uint8_t lamps) {
  std::uint8_t out = 0;
  if ((lamps & lamp::kProtect) != 0) out |= 0x01u;
  if ((lamps & lamp::kAmber) != 0) out |= 0x04u;
  if ((lamps & lamp::kRedStop) != 0) out |= 0x10u;
  if ((lamps & lamp::kMil) != 0) out |= 0x40u;
  return out;
}

/// Writes the 4 wire bytes of one DTC (CM bit 0) to out[0..3]. `occurrences` is clamped to 126.
/// Constant time.
constexpr void encode_dtc(const Dtc& dtc, std::uint8_t occurrences, std::uint8_t* out) {
  const std::uint32_t spn = dtc.spn & kSpnMax;
  out[0] = static_cast<std::uint8_t>(spn & 0xFFu);
  out[1] = static_cast<std::uint8_t>((spn >> 8) & 0xFFu);
  out[2] = static_cast<std::uint8_t>(((spn >> 16) << 5) | (dtc.fmi & kFmiMax));
  out[3] = occurrences < kOccurrenceMax ? occurrences : kOccurrenceMax;
}

/// A DM1 payload: 8 bytes (zero or one DTC, single frame) or 2 + 4 n bytes (BAM).
struct Dm1Payload {
  static constexpr std::size_t kMaxBytes = 2 + 4 * 24;  ///< FaultTable::kCapacity DTCs
  std::array<std::uint8_t, kMaxBytes> data{};
  std::size_t len = 0;
  std::size_t dtc_count = 0;
  /// True when the payload does not fit one frame: send it with TransportProtocol (BAM).
  bool needs_transport() const { return len > bus::kClassicMaxLen; }
};

/// Faults registered at start-up (up to kCapacity), each with its lamps, active state,
/// occurrence count (activations since start, DM1) and previously-active count (DM2: seeded
/// from persisted state by load_previous(), +1 each time the fault goes inactive, J1939-73;
/// cleared by DM3). A fault is previously active while it is inactive with a count above 0.
/// Counts stay with the slot when set_spn() changes its SPN. No heap; every call is constant
/// time except encode(), encode_previous(), clear_previous() and lamps() (linear in the
/// registered faults, at most kCapacity).
class FaultTable {
 public:
  static constexpr std::size_t kCapacity = 24;
  static constexpr std::size_t kInvalid = 0xFF;  ///< register_fault() refused

  struct Counters {
    core::Counter activations;  ///< inactive -> active transitions, all faults
    core::Counter bad_index;    ///< set_active() with an index that was never registered
    core::Counter refused;      ///< register_fault() refused (full, SPN/FMI out of range)
  };

  /// Registers a fault (inactive, count 0) and returns its index, kInvalid when the table is
  /// full or the SPN/FMI do not fit 19/5 bits. Start-up only by convention; constant time.
  std::size_t register_fault(const Dtc& dtc, std::uint8_t lamps = lamp::kAmber);

  /// Sets fault `index` active or inactive. An inactive -> active transition counts one
  /// occurrence (saturating at 126) and stamps `now_us`; active -> inactive makes it previously
  /// active (its previous count +1, saturating at 126; previous_changed() set). Returns true
  /// when the state changed (then changed() is set until take_changed()). Constant time.
  bool set_active(std::size_t index, bool active, core::TimeUs now_us);

  /// Changes the SPN of fault `index` at run time (e.g. SPN 2000 + our address for an address
  /// violation). False (nothing changed) for an unregistered index (bad_index) or an SPN over
  /// 19 bits (refused). A different SPN on an active fault sets changed() (the DM1 differs), on
  /// a previously active one previous_changed(). Constant time.
  bool set_spn(std::size_t index, std::uint32_t spn);
  std::uint32_t spn(std::size_t index) const { return index < size_ ? faults_[index].dtc.spn : 0; }

  /// Seeds the previously-active count of `index` from persisted state (start-up; clamped to
  /// 126; does not set previous_changed()). False for an unregistered index. Constant time.
  bool load_previous(std::size_t index, std::uint8_t occurrences);
  std::uint8_t previous(std::size_t index) const {
    return index < size_ ? faults_[index].previous : 0;
  }
  /// DM3: forgets every previously active DTC: the previous counts, and the occurrence counts
  /// of the faults that are not active (their history is gone: a new activation counts 1).
  /// Active faults keep theirs. Sets previous_changed() when anything was cleared; returns the
  /// number of DTCs cleared.
  std::size_t clear_previous();
  /// Whether the previous counts changed since the last take_previous_changed() (persist them
  /// then); clears the flag. Constant time.
  bool take_previous_changed() {
    const bool c = previous_changed_;
    previous_changed_ = false;
    return c;
  }
  bool previous_changed() const { return previous_changed_; }

  /// Whether the active set changed since the last take_changed(); clears the flag. Constant.
  bool take_changed() {
    const bool c = changed_;
    changed_ = false;
    return c;
  }
  bool changed() const { return changed_; }

  bool active(std::size_t index) const { return index < size_ && faults_[index].active; }
  std::uint8_t occurrences(std::size_t index) const {
    return index < size_ ? faults_[index].occurrences : 0;
  }
  /// Time of the last activation of `index`, 0 if never active.
  core::TimeUs activated_us(std::size_t index) const {
    return index < size_ ? faults_[index].activated_us : 0;
  }
  std::size_t size() const { return size_; }
  std::size_t active_count() const { return active_count_; }
  /// lamp::k* bits of all active faults OR-ed together.
  std::uint8_t lamps() const;

  /// The DM1 payload of the current state: active faults in registration order.
  /// Linear in size() (at most kCapacity), no allocation.
  void encode(Dm1Payload& out) const;
  /// The DM2 payload: lamps off, the previously active faults (inactive, previous count > 0)
  /// in registration order, each with its previous count. Same lengths as DM1. Linear in size().
  void encode_previous(Dm1Payload& out) const;

  const Counters& counters() const { return counters_; }

 private:
  struct Fault {
    Dtc dtc;
    std::uint8_t lamps = 0;
    bool active = false;
    std::uint8_t occurrences = 0;
    core::TimeUs activated_us = 0;
    std::uint8_t previous = 0;  ///< DM2 occurrence count
  };
  /// DTC list of `out` (after the lamp and flash bytes) for the faults `pick` selects.
  template <typename Pick, typename Count>
  void encode_list(std::uint8_t lamp_byte, Pick pick, Count count, Dm1Payload& out) const;

  std::array<Fault, kCapacity> faults_{};
  std::size_t size_ = 0;
  std::size_t active_count_ = 0;
  bool changed_ = false;
  bool previous_changed_ = false;
  Counters counters_;
};

/// Builds the single DM1 frame (priority 6, to global) of a payload of at most 8 bytes.
/// False (frame untouched) when the payload needs the transport protocol. Constant time.
bool make_dm1_frame(const Dm1Payload& payload, std::uint8_t source, bus::CanFrame& out);
/// The same for DM2 (PGN 0xFECB; sent to global, as J1939-73 answers a request for it).
bool make_dm2_frame(const Dm1Payload& payload, std::uint8_t source, bus::CanFrame& out);

/// When DM1 is due: every kPeriodUs, and on a change of the active set but never sooner than
/// kMinGapUs after the previous DM1. The first call is always due. Periodic DM1s stay on a
/// fixed 1 s grid (no drift) until a change-triggered DM1 or a gap of a whole period re-anchors
/// the grid at that DM1, so two DM1s are never more than 1 s (plus call jitter) apart.
/// A Request for DM1 is answered by the caller directly (FaultTable::encode) and does not touch
/// this schedule. Constant time.
class DmScheduler {
 public:
  static constexpr core::TimeUs kPeriodUs = 1'000'000;
  static constexpr core::TimeUs kMinGapUs = 100'000;

  /// True when a DM1 is due at `now_us`; the caller sends it (a true return counts as sent).
  /// `active_set_changed` is latched: a change that arrives within kMinGapUs of the previous
  /// DM1 makes the DM1 due once the gap has passed.
  bool due(core::TimeUs now_us, bool active_set_changed);

  bool change_pending() const { return change_pending_; }

 private:
  bool started_ = false;
  bool change_pending_ = false;
  core::TimeUs last_us_ = 0;
  core::TimeUs next_periodic_us_ = 0;
};

}  // namespace fg::j1939
