// The daemon as a node of the ISOBUS network: requests and NACKs, DM1, tile subscriptions with
// a gateway on the other end of a real transport, section hints and the bus-load budget.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <memory>

#include "app/daemon.h"
#include "app/daemon_test_support.h"
#include "app/grid_writer.h"
#include "bus/bus_load.h"
#include "core/math.h"
#include "grid/ism_patch.h"
#include "io/coverage_link.h"
#include "io/coverage_store.h"
#include "io/mem_file_ops.h"
#include "io/store_test_support.h"
#include "j1939/address_claimer.h"
#include "j1939/diagnostics.h"
#include "j1939/id.h"
#include "j1939/request.h"
#include "j1939/transport.h"
#include "proto/messages.h"
#include "summary/publisher.h"

namespace fg::app {
namespace {

using Port = bus::BasicFakeCanPort<256, 256>;
constexpr std::uint8_t kGateway = 0x26;
constexpr std::uint8_t kEcu = 128;

bus::CanFrame request(std::uint32_t pgn, std::uint8_t destination, std::uint8_t source = kGateway) {
  return j1939::AddressClaimer::request_frame(pgn, source, destination);
}

/// Proprietary A "subscribe / renew" without a refresh, all layers, TP-sized transfers.
bus::CanFrame subscribe_command() {
  bus::CanFrame f;
  f.id = j1939::encode_id({6, summary::kPgnProprietaryA, kGateway, kEcu});
  f.extended = true;
  f.len = 8;
  f.data = {summary::kCmdSubscribe, 0x00, 0xF9, 0x06, 0xFF, 0xFF, 0xFF, 0xFF};  // 1785 bytes
  return f;
}

/// A daemon on a fake bus with a gateway node (its own transport) on the other side.
struct Network {
  testing::DaemonRig<Port> rig;
  core::FakeClock& clock = rig.clock;
  Port& ecu_port = rig.isobus;
  Daemon* const daemon = &rig.daemon();
  testing::Tractor& tractor = rig.tractor;
  Port gw_port;
  std::unique_ptr<j1939::TransportProtocol> gw =
      std::make_unique<j1939::TransportProtocol>(kGateway);
  std::map<std::uint32_t, int> frames_by_pgn;  ///< what the ECU sent
  std::vector<bus::CanFrame> sent;             ///< the ECU's frames of the last run
  std::vector<std::vector<std::uint8_t>> gw_messages;
  std::vector<std::uint8_t> last_dm1;  ///< the latest DM1 the gateway reassembled (BAM)
  std::uint64_t ecu_bits = 0;
  bool renew = false;         ///< the gateway renews its subscription every 3 s (Proprietary A)
  int foreign_per_cycle = 0;  ///< other nodes' 8-byte frames injected every 10 ms

  explicit Network(const Config& c = testing::no_gnss_config()) : rig(c) { rig.start(); }
  void run(core::TimeUs duration_us, bool feed = true) {
    sent.clear();
    rig.feed_tractor = feed;
    const auto cycles = static_cast<int>((duration_us + rig.kCycleUs - 1) / rig.kCycleUs);
    rig.run(
        cycles, [this](int) { inject_others(); }, [this](int) { exchange_with_gateway(); });
  }
  /// The gateway's renewal and the foreign nodes' traffic of one cycle.
  void inject_others() {
    if (renew && clock.now_us() % 3'000'000 == 0) ecu_port.inject(subscribe_command());
    for (int k = 0; k < foreign_per_cycle; ++k) {
      bus::CanFrame f;
      f.id = j1939::encode_id({6, 0xFF40, 0x33, 0xFF});  // another node's proprietary traffic
      f.extended = true;
      f.len = 8;
      ecu_port.inject(f);
    }
  }
  /// The ECU's frames of one cycle to the gateway's transport, the gateway's answers back.
  void exchange_with_gateway() {
    gw->poll(clock.now_us(), gw_port);
    for (std::size_t i = 0; i < ecu_port.sent_count(); ++i) {
      const bus::CanFrame& f = ecu_port.sent(i);
      ++frames_by_pgn[j1939::decode_id(f.id).pgn];
      ecu_bits += bus::frame_bits(f);
      sent.push_back(f);
      gw->on_frame(f, clock.now_us(), gw_port);
    }
    for (std::size_t i = 0; i < gw_port.sent_count(); ++i) ecu_port.inject(gw_port.sent(i));
    gw_port.clear_sent();
    while (const j1939::TransportMessage* m = gw->front_message()) {
      if (m->pgn == j1939::kPgnDm1) last_dm1.assign(m->data, m->data + m->len);
      gw_messages.emplace_back(m->data, m->data + m->len);
      gw->pop_message();
    }
  }
  int count(std::uint32_t pgn) const {
    auto it = frames_by_pgn.find(pgn);
    return it == frames_by_pgn.end() ? 0 : it->second;
  }
  const bus::CanFrame* last(std::uint32_t pgn) const {
    for (auto it = sent.rbegin(); it != sent.rend(); ++it) {
      if (j1939::decode_id(it->id).pgn == pgn) return &*it;
    }
    return nullptr;
  }
};

TEST(DaemonNetwork, RequestsAreAnsweredOrNackedOnlyWhenAddressedToUs) {
  Network n;
  n.run(400'000, false);
  ASSERT_TRUE(n.daemon->claimer().claimed());
  n.ecu_port.inject(request(0xFF14, kEcu));  // cycle health: served
  n.ecu_port.inject(request(0xFEEC, kEcu));  // vehicle identification: not ours -> NACK
  n.ecu_port.inject(request(0xFEEC, 0xFF));  // the same, global: no answer
  n.frames_by_pgn.clear();
  n.run(20'000, false);
  EXPECT_EQ(n.count(proto::kPgnCycleHealth), 1);
  ASSERT_EQ(n.count(j1939::kPgnAcknowledgement), 1);
  const bus::CanFrame* ack = n.last(j1939::kPgnAcknowledgement);
  EXPECT_EQ(ack->data[0], 1);         // NACK
  EXPECT_EQ(ack->data[4], kGateway);  // the requester
  EXPECT_EQ(ack->data[5] | (ack->data[6] << 8) | (ack->data[7] << 16), 0xFEEC);
  EXPECT_EQ(j1939::decode_id(ack->id).destination, 0xFF);
}

TEST(DaemonNetwork, Dm1ReportsMissingInputsAndClearsWhenTheyArrive) {
  Network n;
  n.run(2'500'000, false);  // no speed, heading, process data: three faults + pose lost
  const j1939::FaultTable& f = n.daemon->faults();
  EXPECT_EQ(f.active_count(), 4u);
  // Four faults = 18 bytes: DM1 goes by BAM (TP.CM 0x20 announcing PGN 0xFECA) to everyone.
  int bam_bytes = 0;  // of the latest BAM announcing a DM1
  for (const bus::CanFrame& c : n.sent) {
    const j1939::Id id = j1939::decode_id(c.id);
    if (id.pgn == j1939::kPgnTpCm && c.data[0] == j1939::kTpBam &&
        (c.data[5] | (c.data[6] << 8) | (c.data[7] << 16)) == static_cast<int>(j1939::kPgnDm1)) {
      bam_bytes = c.data[1] | (c.data[2] << 8);
    }
  }
  EXPECT_EQ(bam_bytes, 2 + 4 * 4);
  n.run(2'000'000, true);  // the tractor and implement talk now
  EXPECT_EQ(f.active_count(), 0u);
  const bus::CanFrame* dm1 = n.last(j1939::kPgnDm1);
  ASSERT_NE(dm1, nullptr);
  EXPECT_EQ(dm1->len, 8);
  EXPECT_EQ(dm1->data[0] & 0x0C, 0);  // amber lamp off
  EXPECT_EQ(dm1->data[2] | dm1->data[3] | dm1->data[4] | dm1->data[5], 0);
}

/// (SPN, FMI) of each DTC of a DM1 payload (2 lamp bytes, then 4 bytes a DTC).
std::vector<std::pair<std::uint32_t, int>> dm1_dtcs(const std::vector<std::uint8_t>& dm1) {
  std::vector<std::pair<std::uint32_t, int>> out;
  for (std::size_t at = 2; at + 4 <= dm1.size(); at += 4) {
    const std::uint32_t spn = dm1[at] | (dm1[at + 1] << 8) | ((dm1[at + 2] >> 5) << 16);
    out.emplace_back(spn, dm1[at + 2] & 0x1F);
  }
  return out;
}

TEST(DaemonNetwork, Dm1NamesASilentCameraAndUltrasonicSensor) {
  // Both sensors enabled, neither sends: after the sensor timeout the DM1 carries SPN 520196
  // (camera) and 520197 (ultrasonic), FMI 9, beside the tractor's inputs which do arrive.
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config(R"(
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "ground"
[[grid.layers]]
name = "obstacles"
[camera]
enabled = true
[[camera.classes]]
id = 1
layer = "ground"
[ultrasonic]
enabled = true
layer = "obstacles"
[[ultrasonic.sensors]]
mount_yaw_deg = 90
)",
                           "sensors.toml", c, errors))
      << (errors.empty() ? "" : errors[0]);
  testing::configure_sources(c);
  testing::without_gnss(c);
  Network n(c);
  ASSERT_NE(n.daemon->camera_ipm(), nullptr);
  ASSERT_NE(n.daemon->ultrasonic(), nullptr);
  n.run(4'000'000);
  const auto dtcs = dm1_dtcs(n.last_dm1);
  EXPECT_EQ(dtcs, (std::vector<std::pair<std::uint32_t, int>>{{520196, 9}, {520197, 9}}));
}

TEST(DaemonNetwork, Dm1CarriesAStorageFault) {
  // A snapshot that is not ours is set aside at restore: the store latches the fault and the
  // DM1 names it (SPN 520202, FMI 12) beside the missing inputs of a daemon fed nothing (five
  // faults: the DM1 goes by BAM, which the gateway reassembles).
  io::testing::TempDir dir;
  io::testing::write_bytes(dir.file("coverage.snap"), std::vector<std::uint8_t>(4096, 0x5A));
  io::PosixFileOps files;
  Network n;
  io::CoverageStore store(io::store_config_for(default_config().global_map, dir.path()), files,
                          n.clock);
  store.restore();
  ASSERT_TRUE(store.faults().snapshot_rejected);
  io::StoreChangeSink sink(store);
  n.daemon->attach_store(&store, &sink);
  n.run(2'500'000, false);
  const auto dtcs = dm1_dtcs(n.last_dm1);
  EXPECT_NE(std::find(dtcs.begin(), dtcs.end(), std::make_pair(std::uint32_t{520202}, 12)),
            dtcs.end());
}

TEST(DaemonNetwork, ASubscribedGatewayReceivesTheTileViewAndTheMirrorMatches) {
  Network n;
  n.run(400'000, false);
  n.ecu_port.inject(request(summary::kPgnProprietaryA, kEcu));  // subscribe by request
  n.renew = true;
  n.run(20'000'000);        // 80 m at 4 m/s with all sections on
  n.run(3'000'000, false);  // stopped: the last changes go out
  ASSERT_GE(n.gw_messages.size(), 3u);
  EXPECT_EQ(n.gw_messages.front()[0], summary::kKindLayout);
  EXPECT_EQ(n.daemon->publisher().pending_blocks(), 0u);
  // Mirror the coverage layer as a gateway does and compare with the ECU's view.
  std::map<std::pair<int, int>, summary::BlockStates> mirror;
  int expected = -1, gaps = 0;
  for (const auto& m : n.gw_messages) {
    if (m[0] != summary::kKindTiles && m[0] != summary::kKindLayout) continue;  // DM1 by BAM
    const int seq = m[1] | (m[2] << 8);
    if (expected >= 0 && seq != expected) ++gaps;
    expected = (seq + 1) & 0xFFFF;
    if (m[0] != summary::kKindTiles) continue;
    const std::size_t blocks = static_cast<std::size_t>(m[4] | (m[5] << 8));
    ASSERT_EQ(m.size(), summary::kTilesHeaderBytes + blocks * summary::kBlockRecordBytes);
    for (std::size_t k = 0; k < blocks; ++k) {
      const std::uint8_t* r =
          m.data() + summary::kTilesHeaderBytes + k * summary::kBlockRecordBytes;
      if (r[0] != summary::kCoverageLayer) continue;
      summary::BlockStates b{};
      std::copy(r + 5, r + 21, b.begin());
      mirror[{static_cast<std::int16_t>(r[1] | (r[2] << 8)),
              static_cast<std::int16_t>(r[3] | (r[4] << 8))}] = b;
    }
  }
  EXPECT_EQ(gaps, 0);
  const summary::TileView& view = n.daemon->tile_view();
  int nonzero = 0;
  for (std::int64_t by = 0; by < view.coverage_blocks_y(); ++by) {
    for (std::int64_t bx = 0; bx < view.coverage_blocks_x(); ++bx) {
      const auto it = mirror.find({static_cast<int>(bx), static_cast<int>(by)});
      const summary::BlockStates mirrored =
          it == mirror.end() ? summary::BlockStates{} : it->second;
      ASSERT_EQ(mirrored, view.block(summary::kCoverageLayer, bx, by)) << bx << "," << by;
      nonzero += view.block_nonzero(summary::kCoverageLayer, bx, by);
    }
  }
  EXPECT_GE(nonzero, 3);  // a 12 m x 80 m strip at 1 m summary cells spans several blocks
}

TEST(DaemonNetwork, OwnTrafficStaysWithinTheBudgetWhileStreamingTiles) {
  Network n;
  n.run(400'000, false);
  n.ecu_port.inject(request(summary::kPgnProprietaryA, kEcu));
  n.renew = true;
  n.run(1'000'000);
  n.ecu_bits = 0;
  n.frames_by_pgn.clear();
  n.run(60'000'000);  // 60 s of mapping: 240 m
  const double percent = 100.0 * static_cast<double>(n.ecu_bits) / 60.0 / 250'000.0;
  EXPECT_LE(percent, 5.0);
  EXPECT_GT(percent, 1.5);                   // the periodic messages alone are ~1.9 %
  EXPECT_GE(n.count(j1939::kPgnTpDt), 100);  // tiles did flow
  EXPECT_EQ(n.count(j1939::kPgnHeartbeat), 600);
  std::printf("own bus load over 60 s: %.2f %% of 250 kbit/s (%d TP.DT frames)\n", percent,
              n.count(j1939::kPgnTpDt));
}

TEST(DaemonNetwork, ABusyBusThrottlesTilesButNeverTheHeartbeat) {
  int dt_frames[2] = {0, 0};
  int heartbeats[2] = {0, 0};
  for (int busy = 0; busy < 2; ++busy) {
    Network n;
    n.run(400'000, false);
    n.ecu_port.inject(request(summary::kPgnProprietaryA, kEcu));
    n.renew = true;
    n.run(5'000'000);
    n.foreign_per_cycle = busy ? 15 : 0;  // 1500 frames/s x 160 bits = 96 % of 250 kbit/s
    n.frames_by_pgn.clear();
    n.run(20'000'000);
    dt_frames[busy] = n.count(j1939::kPgnTpDt);
    heartbeats[busy] = n.count(j1939::kPgnHeartbeat);
    if (busy) {
      EXPECT_TRUE(n.daemon->throttled());
      EXPECT_GT(n.daemon->bus_load().load_permille(n.clock.now_us()), 900u);
    }
  }
  std::printf("TP.DT frames in 20 s: quiet bus %d, busy bus %d\n", dt_frames[0], dt_frames[1]);
  EXPECT_EQ(heartbeats[0], 200);
  EXPECT_EQ(heartbeats[1], 200);
  EXPECT_GT(dt_frames[0], 200);
  EXPECT_LT(dt_frames[1], dt_frames[0] / 2);
}

TEST(DaemonNetwork, SectionHintsSeeTheProcessedAreaAhead) {
  Network n;
  n.run(400'000, false);
  n.run(10'000'000);  // 40 m north, all 8 sections
  // Turn around and come back over the same strip: everything ahead is processed.
  n.tractor.heading_rad = core::kPi;
  n.tractor.sections_on = 0;
  n.run(3'000'000);
  const bus::CanFrame* f = n.last(proto::kPgnSectionHints);
  ASSERT_NE(f, nullptr);
  proto::SectionHints h;
  ASSERT_EQ(proto::decode_section_hints(*f, h), proto::Decode::kOk);
  EXPECT_NEAR(h.look_ahead_m, 4.0, 0.01);  // 4 m/s x 1 s
  for (int k = 0; k < 8; ++k)
    EXPECT_EQ(h.hints[static_cast<std::size_t>(k)], proto::SectionHint::kProcessedAhead) << k;
  for (int k = 8; k < 16; ++k)
    EXPECT_EQ(h.hints[static_cast<std::size_t>(k)], proto::SectionHint::kNotInstalled);
  // Turned east, beside the strip: nothing processed ahead.
  n.tractor.heading_rad = core::kHalfPi;
  n.run(2'000'000);
  proto::decode_section_hints(*n.last(proto::kPgnSectionHints), h);
  for (int k = 0; k < 8; ++k)
    EXPECT_EQ(h.hints[static_cast<std::size_t>(k)], proto::SectionHint::kWork) << k;
}

TEST(DaemonNetwork, ADeadlineOverrunIsAnActiveFaultForFiveSeconds) {
  Network n;
  n.run(3'000'000);  // inputs flowing: no fault
  EXPECT_EQ(n.daemon->faults().active_count(), 0u);
  n.daemon->count_overrun();
  n.run(1'000'000);
  ASSERT_EQ(n.daemon->faults().active_count(), 1u);
  const bus::CanFrame* dm1 = n.last(j1939::kPgnDm1);
  ASSERT_NE(dm1, nullptr);
  EXPECT_EQ(dm1->data[2] | (dm1->data[3] << 8) | ((dm1->data[4] >> 5) << 16), 520201);
  EXPECT_EQ(dm1->data[4] & 0x1F, 31);
  EXPECT_EQ(dm1->data[5] & 0x7F, 1);  // occurrence count
  n.run(4'500'000);                   // 5 s after the overrun it clears
  EXPECT_EQ(n.daemon->faults().active_count(), 0u);
}

TEST(DaemonNetwork, LayerStatsCountTheProcessedLayer) {
  Network n;
  n.run(400'000, false);
  n.run(5'000'000);  // 20 m x 12 m swept into the local processed layer
  const bus::CanFrame* f = n.last(proto::kPgnLayerStats);
  ASSERT_NE(f, nullptr);
  proto::LayerStats st;
  ASSERT_EQ(proto::decode_layer_stats(*f, st), proto::Decode::kOk);
  EXPECT_EQ(st.layer_index, 0);
  // Sent up to 1 s ago: at most what the grid holds now, at least 15 m x 12 m at 0.2 m cells.
  EXPECT_LE(st.occupied_cells,
            static_cast<std::uint32_t>(n.daemon->local_grid().occupied_cells(0)));
  EXPECT_GT(st.occupied_cells, 4500u);
  EXPECT_GT(st.patches_fused, 40u);  // one sweep a cycle with the sections on
}

TEST(DaemonNetwork, EvidenceAFullPatchRefusedIsReportedPerLayerAndAsADm1) {
  Network n;
  n.run(2'000'000);
  auto refused_of = [&n](std::uint8_t layer) {
    proto::LayerRefused r;
    for (auto it = n.sent.rbegin(); it != n.sent.rend(); ++it) {
      if (j1939::decode_id(it->id).pgn != proto::kPgnLayerRefused) continue;
      EXPECT_EQ(proto::decode_layer_refused(*it, r), proto::Decode::kOk);
      if (r.layer_index == layer) return r;
    }
    ADD_FAILURE() << "no FG_LayerRefused for layer " << int{layer};
    return r;
  };
  EXPECT_EQ(refused_of(0).refused_cells, 0u);  // sent beside the layer statistics, clean
  EXPECT_EQ(n.daemon->faults().active_count(), 0u);
  // A patch that overflowed by 100 cells (no validated configuration produces one).
  GridWriter& writer = n.daemon->grid_writer();
  grid::IsmPatch* patch = writer.patch_for(0);
  patch->reset(0, true);
  for (std::uint32_t k = 0; k < grid::IsmPatch::kMaxCells + 100; ++k) {
    patch->add(static_cast<std::int64_t>(k % 256), static_cast<std::int64_t>(k / 256), 130);
  }
  writer.fuse(*patch);
  n.run(1'200'000);
  const proto::LayerRefused r = refused_of(0);
  EXPECT_EQ(r.refused_cells, 100u);
  EXPECT_EQ(r.patches_refused, 1u);
  ASSERT_EQ(n.daemon->faults().active_count(), 1u);
  const bus::CanFrame* dm1 = n.last(j1939::kPgnDm1);
  ASSERT_NE(dm1, nullptr);
  EXPECT_EQ(dm1->data[2] | (dm1->data[3] << 8) | ((dm1->data[4] >> 5) << 16), 520212);
  EXPECT_EQ(dm1->data[4] & 0x1F, 14);
  n.run(4'500'000);  // 5 s without a refusal: it clears
  EXPECT_EQ(n.daemon->faults().active_count(), 0u);
}

TEST(DaemonNetwork, MachinePoseReportsTheMapFramePosition) {
  Network n;
  n.run(400'000, false);
  n.run(5'000'000);  // 20 m north
  proto::MachinePose p;
  ASSERT_EQ(proto::decode_machine_pose(*n.last(proto::kPgnMachinePose), p), proto::Decode::kOk);
  EXPECT_NEAR(p.x_m, 0.0, 0.05);
  EXPECT_NEAR(p.y_m, n.tractor.y_m, 1.0);  // published every 200 ms: up to 0.8 m behind
  EXPECT_NEAR(p.heading_rad, 0.0, 0.01);
}

// ---- new field (app/new_field.h) ------------------------------------------------------------

bus::CanFrame new_field_command(std::uint8_t destination = kEcu) {
  return proto::encode_field_command(proto::FieldCommand{}, kGateway, destination);
}

/// A daemon with a store on memory files whose writer the test drives by hand, every cycle.
struct FieldNetwork {
  io::testing::MemFileOps files;
  Network n;
  io::CoverageStore store{io::store_config_for(default_config().global_map, "state"), files,
                          n.clock};
  io::StoreChangeSink sink{store};
  FieldNetwork() {
    store.restore();
    n.daemon->attach_store(&store, &sink);
  }
  void run(core::TimeUs duration_us, bool feed = true) {
    for (core::TimeUs t = 0; t < duration_us; t += 10'000) {
      n.run(10'000, feed);
      store.writer_step(n.clock.now_us());
      all.insert(all.end(), n.sent.begin(), n.sent.end());
    }
  }
  /// The acknowledgements of PGN 0xEF00 the ECU sent since the last call.
  std::vector<bus::CanFrame> acks() {
    std::vector<bus::CanFrame> out;
    for (const bus::CanFrame& f : all) {
      if (j1939::decode_id(f.id).pgn == j1939::kPgnAcknowledgement && f.data[5] == 0x00 &&
          f.data[6] == 0xEF)
        out.push_back(f);
    }
    all.clear();
    return out;
  }
  std::vector<bus::CanFrame> all;
};

TEST(DaemonNewField, TheMapIsArchivedAndRestartsEmptyWithAnAckNamingTheArchive) {
  FieldNetwork f;
  f.run(400'000, false);
  f.run(5'000'000);  // 20 m, all sections
  f.n.tractor.speed_mps = 0.0;
  f.run(500'000);
  const std::int64_t before = f.n.daemon->coverage().processed_cells();
  ASSERT_GT(before, 1000);
  f.acks();
  f.n.ecu_port.inject(new_field_command());
  f.run(200'000);
  const std::vector<bus::CanFrame> acks = f.acks();
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].data[0], 0);  // ACK
  EXPECT_EQ(acks[0].data[1], proto::kFieldCommandNewField);
  EXPECT_EQ(acks[0].data[2] | acks[0].data[3] << 8, 1);  // archive 1
  EXPECT_EQ(acks[0].data[4], kGateway);
  EXPECT_EQ(j1939::decode_id(acks[0].id).destination, 0xFF);
  EXPECT_EQ(f.n.daemon->coverage().processed_cells(), 0);
  EXPECT_EQ(f.n.daemon->new_field().counters().accepted.value(), 1u);
  io::CoverageStore::Archive a;
  ASSERT_TRUE(io::CoverageStore::read_archive_file(f.files, "state", 0, a));
  EXPECT_EQ(a.number, 1u);
  EXPECT_EQ(static_cast<std::int64_t>(a.processed_cells), before);
  // The next pass maps into the new field only.
  f.n.tractor.speed_mps = 4.0;
  f.run(2'000'000);
  const std::int64_t second = f.n.daemon->coverage().processed_cells();
  EXPECT_GT(second, 100);
  EXPECT_LT(second, before);
  f.store.finish(f.n.clock.now_us(), f.n.daemon->coverage().cells());
  io::CoverageStore again(io::store_config_for(default_config().global_map, "state"), f.files,
                          f.n.clock);
  EXPECT_EQ(again.restore().processed_cells, second);
}

TEST(DaemonNewField, RefusedWhileMovingOrBusyAndIgnoredForAnotherNode) {
  FieldNetwork f;
  f.run(400'000, false);
  f.run(2'000'000);  // 4 m/s, above the default 0.5 m/s
  const std::int64_t cells = f.n.daemon->coverage().processed_cells();
  f.acks();
  f.n.ecu_port.inject(new_field_command());
  f.run(100'000);
  std::vector<bus::CanFrame> acks = f.acks();
  ASSERT_EQ(acks.size(), 1u);
  EXPECT_EQ(acks[0].data[0], 1);  // NACK
  EXPECT_EQ(acks[0].data[2], static_cast<std::uint8_t>(NewField::Refusal::kMoving));
  EXPECT_GE(f.n.daemon->coverage().processed_cells(), cells);  // nothing restarted
  EXPECT_FALSE(f.files.has("state/archive-0.field"));

  const std::uint32_t unknown = f.n.daemon->counters().rx_unknown_pgn.value();
  f.n.ecu_port.inject(new_field_command(0x90));  // to another node: its business
  f.run(100'000);
  EXPECT_TRUE(f.acks().empty());
  EXPECT_EQ(f.n.daemon->counters().rx_unknown_pgn.value(), unknown + 1);

  const std::uint32_t malformed = f.n.daemon->counters().rx_malformed.value();
  bus::CanFrame bad = new_field_command();
  bad.data[7] = 0x00;
  f.n.ecu_port.inject(bad);
  bad = new_field_command();
  bad.len = 7;
  f.n.ecu_port.inject(bad);
  f.run(100'000);
  EXPECT_TRUE(f.acks().empty());
  EXPECT_EQ(f.n.daemon->counters().rx_malformed.value(), malformed + 2);

  // Standing, two commands in one cycle: the first is taken, the second is busy.
  f.n.tractor.speed_mps = 0.0;
  f.run(300'000);
  f.acks();
  f.n.ecu_port.inject(new_field_command());
  f.n.ecu_port.inject(new_field_command());
  f.run(200'000);
  acks = f.acks();
  ASSERT_EQ(acks.size(), 2u);
  EXPECT_EQ(acks[0].data[0], 1);
  EXPECT_EQ(acks[0].data[2], static_cast<std::uint8_t>(NewField::Refusal::kBusy));
  EXPECT_EQ(acks[1].data[0], 0);
  EXPECT_EQ(acks[1].data[2], 1);
}

TEST(DaemonNewField, RefusedWithoutStorage) {
  Network n;
  n.run(400'000, false);
  n.ecu_port.inject(new_field_command());
  n.run(20'000, false);
  const bus::CanFrame* ack = n.last(j1939::kPgnAcknowledgement);
  ASSERT_NE(ack, nullptr);
  EXPECT_EQ(ack->data[0], 1);
  EXPECT_EQ(ack->data[1], proto::kFieldCommandNewField);
  EXPECT_EQ(ack->data[2], static_cast<std::uint8_t>(NewField::Refusal::kNoStorage));
}

}  // namespace
}  // namespace fg::app
