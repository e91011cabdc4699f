// Tile summaries to subscribed gateways (docs/summaries.md): subscriptions by Proprietary A
// command or Request, a per-subscriber pending set of blocks fed by the TileView, messages built
// from the view's current content and handed to the transport protocol (RTS/CTS up to 1785
// bytes, ETP above, to the subscriber's limit). A transfer that fails is retried under the same
// sequence number: its blocks go back (a failed layout or refresh message restarts the refresh),
// so a subscriber's mirror never diverges from the view.
//
// Memory (construction): per subscriber one bit per block id and the ids of one message in
// flight; one shared 16 KiB message buffer. poll() is linear in the block ids scanned (bit
// words) plus the records built; no allocation.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>

#include "core/clock.h"
#include "core/counter.h"
#include "j1939/transport.h"
#include "summary/tile_view.h"

namespace fg::summary {

inline constexpr std::uint32_t kPgnProprietaryA = 0xEF00;
inline constexpr std::uint8_t kKindLayout = 0x10;
inline constexpr std::uint8_t kKindTiles = 0x20;
inline constexpr std::uint8_t kCmdSubscribe = 0x01;
inline constexpr std::uint8_t kCmdRefresh = 0x02;
inline constexpr std::uint8_t kCmdUnsubscribe = 0x03;
inline constexpr std::uint8_t kFlagRefreshStart = 0x01;
inline constexpr std::uint8_t kFlagRefreshEnd = 0x02;
inline constexpr std::size_t kTilesHeaderBytes = 16;
inline constexpr std::size_t kBlockRecordBytes = 21;
inline constexpr std::uint32_t kDefaultMaxTransfer = 1785;  ///< TP: what any J1939 stack takes
inline constexpr std::uint16_t kAllLayers = 0xFFFF;

/// What a Layout message says besides the view's own geometry.
struct LayoutInfo {
  double coverage_resolution_m = 0.25;
  std::int32_t coverage_width_cells = 0;
  std::int32_t coverage_height_cells = 0;
  double local_resolution_m = 0.2;
  std::int32_t local_side_cells = 0;
  double datum_lat_deg = std::nan("");  ///< NaN: the map is not anchored (map frame = odom)
  double datum_lon_deg = std::nan("");
  double datum_height_m = 0.0;
  int layer_count = 0;
  std::array<std::string, grid::kMaxLayers> layer_names{};   ///< set at start-up only
  std::array<std::uint8_t, grid::kMaxLayers> layer_kinds{};  ///< 0 log-odds, 1 evidence
};

struct PublisherConfig {
  core::TimeUs subscription_timeout_us = 10'000'000;
  core::TimeUs tile_period_us =
      500'000;  ///< at most one tiles message a period (outside refreshes)
};

enum class CommandResult : std::uint8_t { kDone, kRefused, kMalformed };

class Publisher : public BlockListener {
 public:
  static constexpr int kMaxSubscribers = 2;

  /// Registers itself as the view's listener. Allocates (start-up).
  Publisher(TileView& view, const LayoutInfo& layout, PublisherConfig config);

  /// A Proprietary A command (PGN 0xEF00 to us) from `source`. kRefused: no subscriber slot.
  CommandResult on_command(const std::uint8_t* data, std::size_t len, std::uint8_t source,
                           core::TimeUs now_us);
  /// Subscribes / renews `source` (a refresh is started when `refresh` or when new).
  bool subscribe(std::uint8_t source, std::uint32_t max_transfer, std::uint16_t layer_mask,
                 bool refresh, core::TimeUs now_us);
  /// Map datum known / changed: every subscriber gets a new layout and a refresh.
  void set_datum(double lat_deg, double lon_deg, double height_m);

  void on_block_changed(std::uint8_t layer, std::int64_t bx, std::int64_t by) override;

  /// Follows transfers (blocks of failed ones go back), expires lapsed subscriptions and, when
  /// `may_start`, starts at most one message for one subscriber (round robin) through `tp`.
  void poll(core::TimeUs now_us, j1939::TransportProtocol& tp, bool may_start);

  int subscribers() const;
  std::size_t pending_blocks() const;  ///< over all subscribers
  /// Builds the Layout message (sequence given) into `out` (>= 64 + 34 x layers bytes).
  std::size_t encode_layout(std::uint16_t sequence, std::uint8_t* out) const;
  /// Writes the tile view dump (docs/summaries.md). Not for the cycle (stdio).
  bool write_dump(std::FILE* f) const;

  struct Counters {
    core::Counter messages_sent;    ///< transfers completed
    core::Counter messages_failed;  ///< transfers aborted or refused (blocks re-sent)
    core::Counter refreshes;
    core::Counter subscriptions_refused;
    core::Counter subscriptions_lapsed;
    core::Counter commands_malformed;
  };
  const Counters& counters() const { return counters_; }

 private:
  struct Subscriber {
    bool active = false;
    std::uint8_t address = 0xFE;
    std::uint32_t max_transfer = kDefaultMaxTransfer;
    std::uint16_t layer_mask = kAllLayers;
    core::TimeUs expires_us = 0;
    std::uint16_t sequence = 0;
    bool layout_owed = false;
    bool refresh_start_owed = false;  ///< next tiles message carries the start flag
    bool refreshing = false;          ///< until the scan passes the last id
    std::size_t cursor = 0;           ///< next block id to look at
    core::TimeUs next_tiles_us = 0;
    TileWindow sent_window{};
    bool window_sent = false;
    std::unique_ptr<std::uint64_t[]> pending;
    std::size_t pending_count = 0;
    j1939::TxHandle handle{};
    bool in_flight = false;
    bool flight_is_layout = false;
    std::uint8_t flight_refresh_flags = 0;  ///< refresh start / end flags of the message in flight
    std::unique_ptr<std::uint32_t[]> flight;  ///< block ids of the message in flight
    std::size_t flight_count = 0;
  };

  bool subscribed(const Subscriber& s, std::uint8_t layer) const {
    return (s.layer_mask >> layer) & 1u;
  }
  void mark(Subscriber& s, std::size_t id);
  void mark_all_nonzero(Subscriber& s);
  void start_refresh(Subscriber& s);
  /// Resolves block id to (layer, bx, by); false for a local id whose block is outside the window.
  bool resolve(std::size_t id, std::uint8_t& layer, std::int64_t& bx, std::int64_t& by) const;
  std::size_t local_id(int layer, std::int64_t bx, std::int64_t by) const;
  void follow_transfer(Subscriber& s, const j1939::TransportProtocol& tp);
  bool start_message(Subscriber& s, core::TimeUs now_us, j1939::TransportProtocol& tp);
  std::size_t build_tiles(Subscriber& s);
  std::size_t write_header(std::uint8_t* out, std::uint16_t sequence, std::uint8_t flags,
                           std::uint16_t blocks) const;
  std::size_t write_record(std::uint8_t* out, std::uint8_t layer, std::int64_t bx,
                           std::int64_t by) const;

  TileView& view_;
  LayoutInfo layout_;
  PublisherConfig config_;
  std::size_t coverage_ids_;
  std::int32_t ring_blocks_;  ///< local block ring side (power of two >= window blocks)
  std::size_t ids_;           ///< coverage ids + layers x ring_blocks^2
  std::size_t words_;
  std::size_t max_records_;
  std::array<Subscriber, kMaxSubscribers> subs_{};
  int rotate_ = 0;
  std::unique_ptr<std::uint8_t[]> buffer_;
  Counters counters_;
};

}  // namespace fg::summary
