// The new field command (docs/messages.md, "New field"): a gateway asks the ECU to archive the
// global processed-area map and start an empty one. Accepted only when storage can keep the
// archive and the machine is not moving faster than storage.new_field_max_speed_mps; then the
// live map, the local grid and the tile view restart at once, the store archives the old map
// on its writer thread (io/coverage_store.h, "New field") and the ACK follows when the archive
// is on disk. Every answer is one J1939 acknowledgement (PGN 0xE800) of PGN 0xEF00 to the
// global address naming the commander:
//   [control, 0x04 (the command), value LE (2), commander, 0x00 0xEF 0x00]
//   control 0 ACK: value = the archive number (1, 2, ...; modulo 65536)
//   control 1 NACK: value = Refusal
// Fixed memory (one zero page mapping of the map's size, start-up); constant time except the
// accepting command, which clears the live map through CoverageMap::load_passes: linear in the
// map's size, once per field, at standstill; 0.1 s for 16 Mi cells on the development host,
// so that cycle overruns (counted, like any overrun; the frames wait in the port).
#pragma once

#include <cstdint>
#include <cstdlib>
#include <memory>

#include "app/config.h"
#include "app/pose_stage.h"
#include "core/clock.h"
#include "core/counter.h"
#include "grid/coverage_map.h"
#include "grid/semantic_grid.h"
#include "io/coverage_store.h"
#include "j1939/request.h"
#include "summary/tile_view.h"

namespace fg::app {

class NewField {
 public:
  /// Why a new field was refused: the NACK's value.
  enum class Refusal : std::uint8_t {
    kMoving = 1,          ///< faster than storage.new_field_max_speed_mps
    kBusy = 2,            ///< the previous new field is still being archived, or the store
                          ///< is resending the map after a ring overflow
    kStorageFailing = 3,  ///< the storage fault is active: nothing changed
    kNoStorage = 4,       ///< storage.enabled = false: no archive can be kept
    kArchiveFailed = 5,   ///< accepted, but the archive write failed: the new field runs, the
                          ///< old one stays the map on disk until a retry succeeds
  };
  struct Answer {
    j1939::AckControl control = j1939::AckControl::kAck;
    std::uint8_t commander = 0;
    std::uint16_t value = 0;  ///< ACK: archive number; NACK: Refusal
  };
  struct Counters {
    core::Counter accepted;
    core::Counter refused;       ///< NACKs sent at once (moving, busy, storage, no storage)
    core::Counter answers_lost;  ///< a second command in one cycle: its answer was not sent
  };

  NewField(const StorageSettings& settings, core::TimeUs speed_timeout_us,
           grid::CoverageMap& coverage, grid::SemanticGrid& local, summary::TileView& view,
           const PoseStage& pose);

  /// The store keeps the archives (nullptr: none, every command is refused). Start-up use.
  void attach_store(io::CoverageStore* store);
  /// A well-formed new field command to us from `commander`. Constant time unless accepted.
  void on_command(std::uint8_t commander, core::TimeUs now_us);
  /// Once per cycle: the answer owed now, if any (a refusal, or the writer's outcome of an
  /// accepted command). Constant time.
  bool take_answer(Answer& out);
  /// Frame of an answer from `source`. Constant time.
  static void make_frame(const Answer& a, std::uint8_t source, bus::CanFrame& out);

  const Counters& counters() const { return counters_; }

 private:
  void owe(j1939::AckControl control, std::uint8_t commander, std::uint16_t value);

  double max_speed_mps_;
  core::TimeUs speed_timeout_us_;
  grid::CoverageMap& coverage_;
  grid::SemanticGrid& local_;
  summary::TileView& view_;
  const PoseStage& pose_;
  io::CoverageStore* store_ = nullptr;
  /// width x height zeros for CoverageMap::load_passes. calloc of this size maps the kernel's
  /// zero page: it costs address space, not memory, as long as it is only read.
  std::unique_ptr<std::uint8_t, decltype(&std::free)> zeros_{nullptr, &std::free};
  bool waiting_ = false;  ///< an accepted command's ACK is owed when the writer is done
  std::uint8_t waiting_for_ = 0;
  std::uint32_t failures_at_accept_ = 0;
  bool owed_ = false;
  Answer answer_;
  Counters counters_;
};

}  // namespace fg::app
