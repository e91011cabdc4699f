// Prior tiles delivered over the bus and the report of what the ECU holds (docs/maps.md,
// "Delivery over the bus"; docs/messages.md FG_PriorAck).
//
// FG_PriorTile (gateway -> ECU): one whole tile file v1 of kind prior (4164 or 8260 B) by ETP
// on Proprietary A (0xEF00) to our address, or its run-length form (io::expand_tile_runs(),
// usually a few hundred bytes by TP); a reassembled message whose payload starts with "FGTL"
// or "FGTR" is one. It goes to io::GlobalMap::deliver_prior(), which checks it fully and hands
// it to the storage thread. FG_PriorAck (ECU -> the sender): one frame on 0xEF00 to the message's
// source when the store answered the write, or at once for a refusal.
//
// Prior list (FG_Command 0x05 [0x05, layer, start u32, max_entries u16]): answered to the
// requester by TP / ETP on 0xEF00 with the report (integers little-endian):
//   0   kind 0x31
//   1   layer index
//   2   status: 0 ok, 1 no such layer, 2 no datum yet (the store is not open)
//   3   0xFF
//   4   layer name CRC-32 u32 (the tiles' header field: the gateway maps names to indices)
//   8   total tiles the layer holds u32
//   12  start u32 (the index of the first one listed, in the ECU's index order)
//   16  count u16
//   18  count x (tx i16, ty i16)
// up to what fits in 16384 bytes (4091 tiles) or max_entries. The index order is stable while
// nothing is added or removed; a gateway pages with start = start + count.
//
// Bounded: at most GlobalMap::kMaxPriorsPerCycle tiles are taken a cycle (the rest are
// acknowledged busy), acks are queued in a fixed ring, and at most one report is built a cycle
// (the index's for_each is O(capacity)). Fixed memory (the report buffer is a member).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "app/daemon_counters.h"
#include "app/map_stage.h"
#include "bus/can_frame.h"
#include "core/clock.h"
#include "io/global_map.h"
#include "j1939/transport.h"

namespace fg::app {

class PriorDelivery {
 public:
  static constexpr std::size_t kReportHeaderBytes = 18;
  static constexpr std::size_t kReportMaxBytes = j1939::TransportProtocol::kMaxPayload;
  static constexpr std::uint32_t kReportMaxEntries = (kReportMaxBytes - kReportHeaderBytes) / 4;
  static constexpr std::uint8_t kStatusOk = 0;
  static constexpr std::uint8_t kStatusNoLayer = 1;
  static constexpr std::uint8_t kStatusNoDatum = 2;
  static constexpr core::TimeUs kReportGiveUpUs = 2'000'000;

  PriorDelivery(MapStage& map, DaemonCounters& counters) : map_(map), counters_(counters) {}

  /// A reassembled message to us. True when it was a prior tile (consumed: accepted or
  /// refused, its ack queued). Linear in its length.
  bool on_message(const j1939::TransportMessage& m);
  /// FG_Command 0x05 from `source` to us. False: malformed.
  bool on_list_command(const bus::CanFrame& frame, std::uint8_t source, core::TimeUs now_us);
  /// The next FG_PriorAck to send from `sa` (the store's answers are taken here). Constant time.
  bool take_ack(std::uint8_t sa, bus::CanFrame& out);
  /// At most one report a cycle through `tp` (a refused send() is retried the next cycle, for
  /// kReportGiveUpUs). O(index capacity) when a report is built.
  void poll_report(j1939::TransportProtocol& tp, core::TimeUs now_us);
  /// Builds the report of `layer` from `start` into `out` (kReportMaxBytes); its length.
  std::size_t build_report(std::uint8_t layer, std::uint32_t start, std::uint32_t max_entries,
                           std::uint8_t* out) const;

 private:
  struct PendingAck {
    std::uint8_t destination = 0;
    io::GlobalMap::PriorAnswer answer;
  };
  struct ReportRequest {
    bool used = false;
    std::uint8_t requester = 0;
    std::uint8_t layer = 0;
    std::uint32_t start = 0;
    std::uint32_t max_entries = 0;
    core::TimeUs asked_us = 0;
  };
  void queue_ack(const io::GlobalMap::PriorAnswer& a);

  MapStage& map_;
  DaemonCounters& counters_;
  std::uint32_t received_ = 0;  ///< tiles received: the ack's sequence, the ticket
  static constexpr std::size_t kAckRing = 16;
  std::array<PendingAck, kAckRing> acks_{};
  std::size_t ack_head_ = 0, ack_count_ = 0;
  std::array<ReportRequest, 4> reports_{};
  std::size_t report_rotate_ = 0;
  std::array<std::uint8_t, kReportMaxBytes> report_{};
  std::array<std::uint8_t, io::kMaxTileFileBytes> expanded_{};  ///< a run-length tile, expanded
};

}  // namespace fg::app
