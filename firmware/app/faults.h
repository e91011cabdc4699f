// The daemon's DM1 faults and their DTCs (docs/summaries.md): manufacturer-specific SPNs from
// 520192, the lamp amber; one ISO 11783-5 address violation (SPN 2000 + our address).
#pragma once

#include <array>
#include <cstdint>

namespace fg::app {

/// DM1 faults, in registration order.
enum class Fault : std::uint8_t {
  kSpeedMissing,
  kHeadingMissing,
  kProcessDataMissing,
  kLidarMissing,
  kCameraMissing,
  kUltrasonicMissing,
  kPoseLost,
  kDeadlineOverrun,
  kStorage,
  kSourceConflict,     ///< two nodes qualify as the source of an input: neither is used
  kInputErratic,       ///< an input's source sent values it cannot have measured
  kOdometryDisagrees,  ///< a speed sensor or the heading disagreed with GNSS or each other
  kMapNotAnchored,     ///< working while the global map has no anchor (coverage held/dropped)
  kAddressViolation,   ///< another node uses our source address (ISO 11783-5: SPN 2000 + SA)
  // What the store found or lost (this run: active; earlier runs: DM2 until a DM3 clears it).
  kSnapshotSetAside,
  kJournalDamaged,
  kDatumSetAside,
  kFinalSaveFailed,
  kStateDirLost,
  // The local map (this run).
  kEvidenceRefused,  ///< a full patch refused ISM cells within the last 5 s (FG_LayerRefused)
  // The sensor bus.
  kCanopenSensorLost,  ///< a [[canopen.sensors]] node silent past its heartbeat timeout
  // The global tile store ([[global_map.layers]], docs/maps.md).
  kTilesSetAside,  ///< this run: a corrupt or foreign tile, or a store of another datum, set aside
  kTilesFailing,   ///< within 5 s: tile I/O errors, tiles refused at the disk bound, cells lost
  kCount
};

struct FaultDtc {
  Fault fault;
  std::uint32_t spn;  ///< kAddressViolation: 2000, plus the address it names
  std::uint8_t fmi;
};

inline constexpr std::uint32_t kAddressViolationSpnBase = 2000;

inline constexpr std::array<FaultDtc, static_cast<std::size_t>(Fault::kCount)> kFaultDtcs{{
    {Fault::kSpeedMissing, 520192, 9},
    {Fault::kHeadingMissing, 520193, 9},
    {Fault::kProcessDataMissing, 520194, 9},
    {Fault::kLidarMissing, 520195, 9},
    {Fault::kCameraMissing, 520196, 9},
    {Fault::kUltrasonicMissing, 520197, 9},
    {Fault::kPoseLost, 520200, 31},
    {Fault::kDeadlineOverrun, 520201, 31},
    {Fault::kStorage, 520202, 12},
    {Fault::kSourceConflict, 520203, 2},
    {Fault::kInputErratic, 520204, 2},
    {Fault::kOdometryDisagrees, 520205, 2},
    {Fault::kMapNotAnchored, 520206, 31},
    {Fault::kAddressViolation, kAddressViolationSpnBase, 31},
    {Fault::kSnapshotSetAside, 520207, 2},
    {Fault::kJournalDamaged, 520208, 2},
    {Fault::kDatumSetAside, 520209, 2},
    {Fault::kFinalSaveFailed, 520210, 12},
    {Fault::kStateDirLost, 520211, 31},
    {Fault::kEvidenceRefused, 520212, 14},
    {Fault::kCanopenSensorLost, 520213, 9},
    {Fault::kTilesSetAside, 520214, 2},
    {Fault::kTilesFailing, 520215, 12},
}};

/// The table is in the enum's order (the fault table's index of a fault is its position).
constexpr bool dtcs_in_enum_order() {
  for (std::size_t k = 0; k < kFaultDtcs.size(); ++k) {
    if (static_cast<std::size_t>(kFaultDtcs[k].fault) != k) return false;
  }
  return true;
}
static_assert(dtcs_in_enum_order());

}  // namespace fg::app
