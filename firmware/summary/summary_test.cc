// TileView and Publisher: the published view follows the maps, and a subscriber that receives
// the publisher's messages through a real transport ends with exactly the view.
#include <gtest/gtest.h>

#include <cstring>
#include <map>
#include <memory>
#include <tuple>

#include "bus/fake_can_port.h"
#include "core/clock.h"
#include "grid/log_odds.h"
#include "j1939/id.h"
#include "summary/publisher.h"
#include "summary/tile_view.h"

namespace fg::summary {
namespace {

using Port = bus::BasicFakeCanPort<64, 512>;
constexpr std::uint8_t kEcu = 0x80;
constexpr std::uint8_t kGateway = 0x26;

grid::GridSpec spec(std::int32_t side = 64) {
  grid::GridSpec s;
  s.resolution_m = 0.5;
  s.side_cells = side;
  s.layer_count = 2;
  s.layers[0].name = "processed";
  s.layers[1].name = "obstacle";
  return s;
}

std::uint8_t state_at(const BlockStates& b, int u, int v) {
  const int k = v * kBlockSide + u;
  return static_cast<std::uint8_t>((b[static_cast<std::size_t>(k / 4)] >> (2 * (k % 4))) & 0x3u);
}

struct Maps {
  grid::CoverageMap coverage;
  grid::SemanticGrid local{spec()};
  TileView view{coverage, local, 4};
  explicit Maps(std::int32_t width = 256, std::int32_t height = 128)
      : coverage({0.25, width, height}) {
    coverage.set_change_sink(&view);
  }
  void occupy(int layer, std::int64_t i, std::int64_t j) {
    auto patch = std::make_unique<grid::IsmPatch>();
    patch->reset(static_cast<std::uint8_t>(layer));
    for (int k = 0; k < 6; ++k) patch->add(i, j, grid::to_prob_u8(0.97));
    for (int k = 0; k < 6; ++k) local.fuse(*patch);
  }
  void update_all() {
    for (int l = 0; l < view.layer_count(); ++l) view.update(local, l, 1u << 20);
  }
};

TEST(TileView, CoverageStateRuleHalfProcessedHalfOverlapped) {
  EXPECT_EQ(coverage_state(7, 0, 16), 0);  // under half processed
  EXPECT_EQ(coverage_state(8, 0, 16), 1);
  EXPECT_EQ(coverage_state(16, 7, 16), 1);
  EXPECT_EQ(coverage_state(16, 8, 16), 2);
}

TEST(TileView, CoveragePassesReachTheViewOnlyThroughTheSinkAndUpdate) {
  Maps m;
  m.update_all();  // the start-up sweep of every block
  EXPECT_EQ(m.view.dirty_coverage_blocks(), 0u);
  // Summary cell (9, 3) = coverage cells [36, 40) x [12, 16): 8 of 16 cells once, 8 twice.
  for (int j = 12; j < 16; ++j) {
    for (int i = 36; i < 40; ++i) {
      m.coverage.add_pass(i, j);
      if (j >= 14) m.coverage.add_pass(i, j);
    }
  }
  EXPECT_EQ(m.view.dirty_coverage_blocks(), 1u);
  EXPECT_EQ(state_at(m.view.block(kCoverageLayer, 1, 0), 1, 3), 0);  // not yet published
  m.update_all();
  const BlockStates b = m.view.block(kCoverageLayer, 1, 0);
  EXPECT_EQ(state_at(b, 1, 3), 2);
  EXPECT_EQ(state_at(b, 0, 3), 0);
  EXPECT_TRUE(m.view.block_nonzero(kCoverageLayer, 1, 0));
  EXPECT_FALSE(m.view.block_nonzero(kCoverageLayer, 0, 0));
}

TEST(TileView, UpdateRespectsItsCoverageBudget) {
  Maps m;
  const std::size_t all =
      static_cast<std::size_t>(m.view.coverage_blocks_x() * m.view.coverage_blocks_y());
  EXPECT_EQ(m.view.update(m.local, 0, 3), all - 3);
}

TEST(TileView, LocalTilesFollowTheGridAndAreClearedWhenTheyLeaveTheWindow) {
  Maps m;
  m.local.recenter(0.0, 0.0);
  m.occupy(1, 3, 2);  // grid tile (0, 0) of layer "obstacle"
  m.update_all();
  EXPECT_EQ(state_at(m.view.block(2, 0, 0), 0, 0), 2);
  EXPECT_EQ(state_at(m.view.block(1, 0, 0), 0, 0), 0);
  // Drive 100 m east: the tile leaves the window and reads 0 again.
  m.local.recenter(100.0, 0.0);
  m.update_all();
  EXPECT_FALSE(m.view.window().contains(0, 0));
  EXPECT_EQ(state_at(m.view.block(2, 0, 0), 0, 0), 0);
  // Back: the tile re-enters unknown (no prior for this layer), still 0.
  m.local.recenter(0.0, 0.0);
  m.update_all();
  EXPECT_EQ(state_at(m.view.block(2, 0, 0), 0, 0), 0);
}

// ---- publisher through a real transport ------------------------------------------------------

/// The gateway side of the test: decodes what arrives and mirrors it (the spec's rules).
struct Mirror {
  std::map<std::tuple<int, std::int64_t, std::int64_t>, BlockStates> blocks;
  TileWindow window{};
  int layouts = 0, tiles = 0, starts = 0, ends = 0, gaps = 0;
  int expected_seq = -1;
  static std::int32_t s32(const std::uint8_t* p) {
    return static_cast<std::int32_t>(p[0] | (p[1] << 8) | (p[2] << 16) |
                                     (static_cast<std::uint32_t>(p[3]) << 24));
  }
  void apply(const std::uint8_t* d, std::size_t len) {
    ASSERT_GE(len, 3u);
    const int seq = d[1] | (d[2] << 8);
    if (expected_seq >= 0 && seq != expected_seq) ++gaps;
    expected_seq = (seq + 1) & 0xFFFF;
    if (d[0] == kKindLayout) {
      ++layouts;
      return;
    }
    ASSERT_EQ(d[0], kKindTiles);
    ++tiles;
    if (d[3] & kFlagRefreshStart) {
      ++starts;
      blocks.clear();
    }
    if (d[3] & kFlagRefreshEnd) ++ends;
    const std::size_t n = static_cast<std::size_t>(d[4] | (d[5] << 8));
    ASSERT_EQ(len, kTilesHeaderBytes + n * kBlockRecordBytes);
    window.tile_i0 = s32(d + 6);
    window.tile_j0 = s32(d + 10);
    window.side_tiles = d[14] | (d[15] << 8);
    for (std::size_t k = 0; k < n; ++k) {
      const std::uint8_t* r = d + kTilesHeaderBytes + k * kBlockRecordBytes;
      const auto bx = static_cast<std::int16_t>(r[1] | (r[2] << 8));
      const auto by = static_cast<std::int16_t>(r[3] | (r[4] << 8));
      BlockStates b;
      std::memcpy(b.data(), r + 5, kBlockBytes);
      blocks[{r[0], bx, by}] = b;
    }
  }
  /// The mirrored block with the window rule applied to local layers.
  BlockStates block(int layer, std::int64_t bx, std::int64_t by) const {
    BlockStates out{};
    auto it = blocks.find({layer, bx, by});
    if (it == blocks.end()) return out;
    if (layer == kCoverageLayer) return it->second;
    for (int v = 0; v < kBlockSide; ++v) {
      for (int u = 0; u < kBlockSide; ++u) {
        if (!window.contains(bx * kBlockSide + u, by * kBlockSide + v)) continue;
        const int k = v * kBlockSide + u;
        out[static_cast<std::size_t>(k / 4)] = static_cast<std::uint8_t>(
            out[static_cast<std::size_t>(k / 4)] | (state_at(it->second, u, v) << (2 * (k % 4))));
      }
    }
    return out;
  }
};

struct Bench {
  Maps maps;
  LayoutInfo layout;
  std::unique_ptr<Publisher> publisher;
  core::FakeClock clock{1'000'000};
  Port ecu_port, gw_port;
  std::unique_ptr<j1939::TransportProtocol> ecu = std::make_unique<j1939::TransportProtocol>(kEcu);
  std::unique_ptr<j1939::TransportProtocol> gw =
      std::make_unique<j1939::TransportProtocol>(kGateway);
  Mirror mirror;
  bool drop_next_dt = false;

  explicit Bench(PublisherConfig config = {}, std::int32_t width = 256, std::int32_t height = 128)
      : maps(width, height) {
    layout.coverage_width_cells = width;
    layout.coverage_height_cells = height;
    layout.local_side_cells = 64;
    layout.layer_count = 2;
    layout.layer_names[0] = "processed";
    layout.layer_names[1] = "obstacle";
    publisher = std::make_unique<Publisher>(maps.view, layout, config);
  }
  void shuttle(Port& from, j1939::TransportProtocol& to, Port& to_port) {
    std::array<bus::CanFrame, 512> buf;
    const std::size_t n = from.sent_count();
    for (std::size_t i = 0; i < n; ++i) buf[i] = from.sent(i);
    from.clear_sent();
    for (std::size_t i = 0; i < n; ++i) {
      if (drop_next_dt && j1939::decode_id(buf[i].id).pgn == j1939::kPgnTpDt) {
        drop_next_dt = false;
        continue;
      }
      to.on_frame(buf[i], clock.now_us(), to_port);
    }
  }
  void step(int layer) {
    clock.advance_us(10'000);
    maps.view.update(maps.local, layer, 64);
    publisher->poll(clock.now_us(), *ecu, true);
    ecu->poll(clock.now_us(), ecu_port);
    gw->poll(clock.now_us(), gw_port);
    while (ecu_port.sent_count() > 0 || gw_port.sent_count() > 0) {
      shuttle(ecu_port, *gw, gw_port);
      shuttle(gw_port, *ecu, ecu_port);
    }
    while (const j1939::TransportMessage* m = gw->front_message()) {
      EXPECT_EQ(m->pgn, kPgnProprietaryA);
      EXPECT_EQ(m->source, kEcu);
      mirror.apply(m->data, m->len);
      gw->pop_message();
    }
  }
  void run(int cycles) {
    for (int k = 0; k < cycles; ++k) step(k % 2);
  }
  void expect_mirror_equals_view() {
    for (std::int64_t by = 0; by < maps.view.coverage_blocks_y(); ++by) {
      for (std::int64_t bx = 0; bx < maps.view.coverage_blocks_x(); ++bx) {
        ASSERT_EQ(mirror.block(0, bx, by), maps.view.block(0, bx, by)) << bx << "," << by;
      }
    }
    for (int layer = 1; layer <= 2; ++layer) {
      for (std::int64_t by = -4; by < 8; ++by) {
        for (std::int64_t bx = -4; bx < 40; ++bx) {
          ASSERT_EQ(mirror.block(layer, bx, by),
                    maps.view.block(static_cast<std::uint8_t>(layer), bx, by))
              << layer << ":" << bx << "," << by;
        }
      }
    }
  }
};

std::array<std::uint8_t, 8> subscribe_cmd(std::uint32_t max_transfer, std::uint16_t mask) {
  return {kCmdSubscribe,
          0x01,
          static_cast<std::uint8_t>(max_transfer),
          static_cast<std::uint8_t>(max_transfer >> 8),
          static_cast<std::uint8_t>(mask),
          static_cast<std::uint8_t>(mask >> 8),
          0xFF,
          0xFF};
}

TEST(Publisher, SubscriberMirrorEqualsTheViewAfterADrive) {
  Bench b;
  // A restored map before the subscription: part of the refresh.
  for (int i = 0; i < 40; ++i) b.maps.coverage.add_pass(i, 5);
  b.maps.local.recenter(0.0, 0.0);
  const auto cmd = subscribe_cmd(1785, kAllLayers);
  ASSERT_EQ(b.publisher->on_command(cmd.data(), cmd.size(), kGateway, b.clock.now_us()),
            CommandResult::kDone);
  b.run(200);
  EXPECT_EQ(b.mirror.layouts, 1);
  EXPECT_EQ(b.mirror.starts, 1);
  EXPECT_GE(b.mirror.ends, 1);
  // Drive east over the map: coverage strips and obstacles, the window scrolls.
  for (int step = 0; step < 60; ++step) {
    const double x = -20.0 + step * 0.5;
    b.maps.local.recenter(x, 0.0);
    const auto ci = static_cast<std::int64_t>((x + 32.0) / 0.25);
    for (std::int64_t j = 50; j < 70; ++j) b.maps.coverage.add_pass(ci, j);
    if (step % 7 == 0) b.maps.occupy(1, static_cast<std::int64_t>(x / 0.5) + 3, step % 5);
    b.run(5);
  }
  b.run(300);  // flush
  EXPECT_EQ(b.publisher->pending_blocks(), 0u);
  EXPECT_EQ(b.mirror.gaps, 0);
  EXPECT_GT(b.mirror.tiles, 5);
  b.expect_mirror_equals_view();
}

// A tile that leaves the window and comes back before any message carried the window without
// it (a machine backing up over a tile boundary within a tile period) starts from 0 on the
// ECU's side; its cells are gone from the grid. The subscriber never saw it leave, so the ECU
// must send its block again, or the subscriber keeps the old state for good.
TEST(Publisher, ATileThatLeavesAndComesBackBetweenTwoMessagesIsSentAgain) {
  Bench b;
  b.maps.local.recenter(0.0, 0.0);  // window i in [-32, 32): tile column -4 at its west edge
  const auto cmd = subscribe_cmd(1785, kAllLayers);
  ASSERT_EQ(b.publisher->on_command(cmd.data(), cmd.size(), kGateway, b.clock.now_us()),
            CommandResult::kDone);
  b.maps.occupy(1, -30, 2);  // obstacle tile (-4, 0)
  b.run(300);
  ASSERT_EQ(b.mirror.block(2, -1, 0), b.maps.view.block(2, -1, 0));
  ASSERT_NE(state_at(b.mirror.block(2, -1, 0), 4, 0), 0);
  // 4 m east and back within one cycle of the view, no message in between: the tile column
  // left (its cells are gone from the grid: the layer has no prior) and re-entered unknown.
  b.maps.local.recenter(4.0, 0.0);
  b.maps.update_all();
  b.maps.local.recenter(0.0, 0.0);
  b.run(300);
  EXPECT_EQ(state_at(b.maps.view.block(2, -1, 0), 4, 0), 0);
  EXPECT_EQ(b.publisher->pending_blocks(), 0u);
  b.expect_mirror_equals_view();
}

TEST(Publisher, LargeTransferLimitUsesEtpAndTpLimitSplitsTheRefresh) {
  for (std::uint32_t limit : {1785u, 16384u}) {
    Bench b({}, 1024, 512);  // 32 x 16 coverage blocks
    for (int j = 0; j < 512; ++j) {
      for (int i = 0; i < 1024; i += 2) b.maps.coverage.add_pass(i, j);  // half: state 1
    }
    for (int k = 0; k < 20; ++k) b.maps.view.update(b.maps.local, 0, 64);  // publish all 512
    const auto cmd = subscribe_cmd(limit, 0x0001);
    ASSERT_EQ(b.publisher->on_command(cmd.data(), cmd.size(), kGateway, b.clock.now_us()),
              CommandResult::kDone);
    b.run(3000);
    EXPECT_EQ(b.mirror.gaps, 0);
    EXPECT_EQ(b.mirror.starts, 1);
    EXPECT_EQ(b.mirror.ends, 1);
    EXPECT_EQ(b.mirror.blocks.size(), 512u);
    b.expect_mirror_equals_view();
    // 512 records = 10768 bytes: one ETP transfer, or 7 TP transfers of at most 84 blocks.
    if (limit == 16384u) {
      EXPECT_EQ(b.ecu->counters().tx_completed_etp.value(), 1u);
      EXPECT_EQ(b.mirror.tiles, 1);
    } else {
      EXPECT_EQ(b.ecu->counters().tx_completed_etp.value(), 0u);
      EXPECT_EQ(b.mirror.tiles, 7);
    }
  }
}

TEST(Publisher, AnAbortedTransferIsSentAgainAndTheMirrorStillConverges) {
  Bench b;
  const auto cmd = subscribe_cmd(1785, 0x0001);
  b.publisher->on_command(cmd.data(), cmd.size(), kGateway, b.clock.now_us());
  b.run(100);
  for (int j = 64; j < 68; ++j) {
    for (int i = 0; i < 256; ++i) b.maps.coverage.add_pass(i, j);  // a row of summary cells
  }
  b.drop_next_dt = true;  // the gateway aborts (bad sequence) the next transfer
  b.run(400);
  EXPECT_GE(b.publisher->counters().messages_failed.value(), 1u);
  EXPECT_EQ(b.publisher->pending_blocks(), 0u);
  EXPECT_EQ(b.mirror.gaps, 0);  // the retry carries the failed message's number
  b.expect_mirror_equals_view();
}

TEST(Publisher, AFailedLayoutRestartsTheRefresh) {
  Bench b;
  for (int i = 0; i < 64; ++i) b.maps.coverage.add_pass(i, 0);
  for (int k = 0; k < 10; ++k) b.maps.view.update(b.maps.local, 0, 64);
  const auto cmd = subscribe_cmd(1785, 0x0001);
  b.drop_next_dt = true;  // the layout (51 bytes, 8 packets) is lost
  b.publisher->on_command(cmd.data(), cmd.size(), kGateway, b.clock.now_us());
  b.run(400);
  EXPECT_GE(b.publisher->counters().messages_failed.value(), 1u);
  EXPECT_EQ(b.publisher->counters().refreshes.value(), 2u);
  EXPECT_EQ(b.mirror.layouts, 1);
  EXPECT_EQ(b.mirror.starts, 1);
  EXPECT_EQ(b.mirror.gaps, 0);
  b.expect_mirror_equals_view();
}

TEST(Publisher, SubscriptionsLapseAThirdIsRefusedAndCommandsAreChecked) {
  Bench b({2'000'000, 500'000});
  EXPECT_TRUE(b.publisher->subscribe(0x26, 0, kAllLayers, false, b.clock.now_us()));
  EXPECT_TRUE(b.publisher->subscribe(0x27, 0, kAllLayers, false, b.clock.now_us()));
  EXPECT_FALSE(b.publisher->subscribe(0x28, 0, kAllLayers, false, b.clock.now_us()));
  EXPECT_EQ(b.publisher->counters().subscriptions_refused.value(), 1u);
  const std::uint8_t bad[3] = {kCmdSubscribe, 0, 0};
  EXPECT_EQ(b.publisher->on_command(bad, 3, 0x26, b.clock.now_us()), CommandResult::kMalformed);
  const std::uint8_t unknown[8] = {0x7E, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF};
  EXPECT_EQ(b.publisher->on_command(unknown, 8, 0x26, b.clock.now_us()), CommandResult::kMalformed);
  b.clock.advance_us(1'500'000);
  b.publisher->subscribe(0x26, 0, kAllLayers, false, b.clock.now_us());  // renews 0x26 only
  b.clock.advance_us(1'000'000);
  b.publisher->poll(b.clock.now_us(), *b.ecu, false);
  EXPECT_EQ(b.publisher->subscribers(), 1);
  EXPECT_EQ(b.publisher->counters().subscriptions_lapsed.value(), 1u);
}

TEST(Publisher, ChangesBetweenRefreshesGoOutOncePerTilePeriod) {
  Bench b;
  const auto cmd = subscribe_cmd(1785, 0x0001);
  b.publisher->on_command(cmd.data(), cmd.size(), kGateway, b.clock.now_us());
  b.run(100);
  const int before = b.mirror.tiles;
  // 1 s of a change every cycle: two tile messages (500 ms period), not one hundred.
  for (int k = 0; k < 100; ++k) {
    for (int c = 0; c < 16; ++c)
      b.maps.coverage.add_pass(4 * (k % 64) + c % 4, 8 + 4 * (k / 64) + c / 4);
    b.step(0);
  }
  EXPECT_LE(b.mirror.tiles - before, 3);
  EXPECT_GE(b.mirror.tiles - before, 2);
}

TEST(Publisher, LayoutCarriesGeometryDatumAndLayerNames) {
  Bench b;
  b.publisher->set_datum(52.5, 13.25, 40.0);
  std::array<std::uint8_t, 400> out{};
  const std::size_t n = b.publisher->encode_layout(7, out.data());
  EXPECT_EQ(n, 40u + 2 + 9 + 2 + 8);
  EXPECT_EQ(out[0], kKindLayout);
  EXPECT_EQ(out[1], 7);
  EXPECT_EQ(out[4], 2);  // layers
  EXPECT_EQ(out[5], 4);  // coverage cells
  EXPECT_EQ(out[6] | (out[7] << 8), 256);
  EXPECT_EQ(out[8] | (out[9] << 8), 128);
  double lat = 0;
  std::memcpy(&lat, out.data() + 20, 8);
  EXPECT_DOUBLE_EQ(lat, 52.5);
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(out.data() + 42), 9), "processed");
}

}  // namespace
}  // namespace fg::summary
