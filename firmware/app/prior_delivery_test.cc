// Prior tiles delivered over the bus (FG_PriorTile by ETP, FG_PriorAck, the prior list report):
// the daemon on a fake ISOBUS with a gateway's own transport on the other end, the tile store
// in a temporary state directory (docs/maps.md, "Delivery over the bus").
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "app/daemon.h"
#include "app/daemon_test_support.h"
#include "app/prior_delivery.h"
#include "io/crc32.h"
#include "io/global_map.h"
#include "io/store_test_support.h"
#include "io/tile_store.h"
#include "j1939/id.h"
#include "j1939/transport.h"
#include "proto/messages.h"
#include "summary/publisher.h"

namespace fg::app {
namespace {

using Port = bus::BasicFakeCanPort<256, 256>;
using Result = io::GlobalMap::PriorResult;
constexpr std::uint8_t kGateway = 0x26;
constexpr std::uint8_t kForeign = 0x55;
constexpr std::uint8_t kEcu = 128;
constexpr io::TileDatum kDatum{52.0, 10.0, 100.0};

constexpr const char* kNoOrigin = R"(
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "crop"
[[global_map.layers]]
layer = "crop"
write = false
)";
/// kNoOrigin with the pose origin at kDatum, and `tables` (whole TOML tables) before the layers.
std::string with_origin(const char* tables = "") {
  const std::string origin = R"(
[pose]
origin_latitude_deg = 52.0
origin_longitude_deg = 10.0
origin_height_m = 100.0
)";
  return origin + tables + kNoOrigin;
}

std::uint32_t crc_of(const char* name) { return io::crc32(name, std::strlen(name)); }

/// A tile's payload of runs: each row one value.
std::vector<std::uint8_t> rows_tile(std::int32_t tx, std::int32_t ty, std::uint32_t layer_crc);

/// A whole tile file image: the payload a ramp, the CRC over the rest.
std::vector<std::uint8_t> tile(std::int32_t tx, std::int32_t ty, std::uint32_t layer_crc,
                               io::TileEncoding e = io::TileEncoding::kProbability8,
                               double resolution_m = 0.2, io::TileDatum datum = kDatum,
                               io::TileKind kind = io::TileKind::kPrior) {
  io::TileBuffer b;
  io::write_tile_header(b, e, kind, resolution_m, tx, ty, datum, layer_crc, 0);
  const std::size_t n = io::tile_file_bytes(e);
  for (std::size_t k = 0; k < io::payload_bytes(e); ++k)
    b.payload()[k] = static_cast<std::uint8_t>(1 + (k * 7 + static_cast<std::size_t>(tx)) % 250);
  const std::uint32_t crc = io::crc32(b.bytes.data(), n - 4);
  std::memcpy(b.bytes.data() + n - 4, &crc, 4);
  return {b.bytes.begin(), b.bytes.begin() + static_cast<std::ptrdiff_t>(n)};
}

std::vector<std::uint8_t> rows_tile(std::int32_t tx, std::int32_t ty, std::uint32_t layer_crc) {
  std::vector<std::uint8_t> t = tile(tx, ty, layer_crc);
  for (std::size_t k = 0; k < io::kMapTileCells; ++k)
    t[io::kTileHeaderBytes + k] = static_cast<std::uint8_t>(1 + (k / 64) % 3);
  const std::uint32_t crc = io::crc32(t.data(), t.size() - 4);
  std::memcpy(t.data() + t.size() - 4, &crc, 4);
  return t;
}

struct Ack {
  std::uint8_t destination;
  proto::PriorAck ack;
};

/// POSIX file operations that remember every directory fsynced (the storage thread's).
class SyncRecorder final : public io::PosixFileOps {
 public:
  int fsync_dir(const char* dir) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      dirs_.emplace_back(dir);
    }
    return io::PosixFileOps::fsync_dir(dir);
  }
  std::vector<std::string> dirs() {
    std::lock_guard<std::mutex> lock(mutex_);
    return dirs_;
  }

 private:
  std::mutex mutex_;
  std::vector<std::string> dirs_;
};

/// The daemon with a tile store of layer `crop` (0.2 m, probability8) and two nodes with their
/// own transports: the gateway (0x26) and a foreign node (0x55).
struct Rig {
  io::testing::TempDir dir;
  testing::DaemonRig<Port> rig;
  SyncRecorder files;
  std::unique_ptr<io::TileStore> store;
  Port gw_port;
  j1939::TransportProtocol gw{kGateway};
  j1939::TransportProtocol foreign{kForeign};
  std::vector<Ack> acks;
  std::vector<std::vector<std::uint8_t>> reports;
  std::uint64_t sender_bits = 0;  ///< worst-case bits of every frame the two nodes sent

  explicit Rig(const std::string& toml = with_origin(), std::uint32_t max_tiles = 4096)
      : rig(testing::DaemonRig<Port>::config_from(toml)) {
    const Config& config = testing::DaemonRig<Port>::config_from(toml);
    io::TileStore::Config tc;
    tc.state_dir = dir.path();
    tc.layer_count = 1;
    tc.layers[0] = {"crop", 0.2, io::TileEncoding::kProbability8, max_tiles};
    tc.poll_period_us = 1'000;
    tc.buffers = io::GlobalMap::buffers_needed(config.grid, tc, config.global_map.tile_margin_m,
                                               io::GlobalMap::Config{}.max_requests_per_cycle);
    store = std::make_unique<io::TileStore>(tc, files);
    rig.daemon().attach_tiles(store.get());
    store->start();
    rig.feed_tractor = false;
    rig.start();
    run(40);  // the claim settles (250 ms)
    // The storage thread opens the store (it runs at a lower priority: give it real time).
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (!store->ready() && std::chrono::steady_clock::now() < deadline) run(1);
  }
  ~Rig() { rig.daemon().global_layers()->finish(2'000'000); }

  void run(int cycles) {
    rig.run(
        cycles, [](int) {},
        [this](int k) {
          const core::TimeUs now = rig.clock.now_us();
          for (std::size_t i = 0; i < rig.isobus.sent_count(); ++i) {
            const bus::CanFrame& f = rig.isobus.sent(i);
            const j1939::Id id = j1939::decode_id(f.id);
            proto::PriorAck a;
            if (id.pgn == summary::kPgnProprietaryA &&
                proto::decode_prior_ack(f, a) == proto::Decode::kOk)
              acks.push_back({id.destination, a});
            gw.on_frame(f, now, gw_port);
            foreign.on_frame(f, now, gw_port);
          }
          gw.poll(now, gw_port);
          foreign.poll(now, gw_port);
          for (std::size_t i = 0; i < gw_port.sent_count(); ++i) {
            rig.isobus.inject(gw_port.sent(i));
            sender_bits += bus::frame_bits(gw_port.sent(i));
          }
          gw_port.clear_sent();
          while (const j1939::TransportMessage* m = gw.front_message()) {
            if (m->len > 0 && m->data[0] == proto::kPriorReportKind)
              reports.emplace_back(m->data, m->data + m->len);
            gw.pop_message();
          }
          while (foreign.front_message() != nullptr) foreign.pop_message();
          if (k % 4 == 0) std::this_thread::sleep_for(std::chrono::microseconds(300));
        });
  }
  /// Sends `bytes` from `node` and cycles until an ack comes (at least 1000 cycles and 5 s of
  /// real time: the ack waits for the storage thread's write and fsync).
  Ack deliver(const std::vector<std::uint8_t>& bytes, j1939::TransportProtocol& node) {
    const std::size_t before = acks.size();
    EXPECT_TRUE(
        node.send(summary::kPgnProprietaryA, kEcu, bytes.data(), bytes.size(), rig.clock.now_us())
            .valid());
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    for (int k = 0;
         acks.size() == before && (k < 1000 || std::chrono::steady_clock::now() < deadline); ++k)
      run(1);
    EXPECT_EQ(acks.size(), before + 1) << "one ack";
    return acks.size() > before ? acks[before] : Ack{0, {}};
  }
  Ack deliver(const std::vector<std::uint8_t>& bytes) { return deliver(bytes, gw); }
  bool on_disk(std::int32_t tx, std::int32_t ty) const {
    return std::filesystem::exists(store->tile_path(0, io::TileKind::kPrior, tx, ty));
  }
  std::vector<std::uint8_t> report(std::uint8_t layer, std::uint32_t start, std::uint16_t max) {
    const std::size_t before = reports.size();
    rig.isobus.inject(proto::encode_prior_list_command({layer, start, max}, kGateway, kEcu));
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    for (int k = 0;
         reports.size() == before && (k < 300 || std::chrono::steady_clock::now() < deadline); ++k)
      run(1);
    EXPECT_EQ(reports.size(), before + 1);
    return reports.size() > before ? reports.back() : std::vector<std::uint8_t>{};
  }
};

std::uint32_t u32(const std::vector<std::uint8_t>& m, std::size_t at) {
  return static_cast<std::uint32_t>(m[at] | (m[at + 1] << 8) | (m[at + 2] << 16)) |
         (static_cast<std::uint32_t>(m[at + 3]) << 24);
}

TEST(PriorDelivery, ATileDeliveredByEtpIsStoredByteForByteAndAcknowledged) {
  Rig r;
  ASSERT_TRUE(r.rig.daemon().claimer().claimed());
  ASSERT_TRUE(r.store->ready()) << "the configured origin opens the store";
  const std::vector<std::uint8_t> t = tile(3, -2, crc_of("crop"));
  ASSERT_EQ(t.size(), 4164u);
  const Ack a = r.deliver(t);
  EXPECT_EQ(a.destination, kGateway);
  EXPECT_EQ(a.ack.result, static_cast<std::uint8_t>(Result::kStored));
  EXPECT_EQ(a.ack.layer, 0);
  EXPECT_EQ(a.ack.tx, 3);
  EXPECT_EQ(a.ack.ty, -2);
  EXPECT_EQ(a.ack.sequence, 0);
  EXPECT_EQ(io::testing::read_bytes(r.store->tile_path(0, io::TileKind::kPrior, 3, -2)), t);
  EXPECT_TRUE(r.rig.daemon().global_layers()->prior_index(0).contains(3, -2));
  // The rename is made durable before the ack: the prior directory was fsynced.
  const std::string prior_dir = r.dir.path() + "/tiles/crop/prior";
  const std::vector<std::string> synced = r.files.dirs();
  EXPECT_NE(std::find(synced.begin(), synced.end(), prior_dir), synced.end()) << prior_dir;
  const DaemonCounters& c = r.rig.daemon().counters();
  EXPECT_EQ(c.prior_tiles_received.value(), 1u);
  EXPECT_EQ(c.prior_tiles_stored.value(), 1u);
  EXPECT_EQ(c.prior_tiles_refused.value(), 0u);
  EXPECT_EQ(c.tp_messages_ignored.value(), 0u);
  // A second delivery of the same tile replaces it (resending with --replace); the sequence
  // counts on.
  const std::vector<std::uint8_t> t2 = tile(3 + 250, -2, crc_of("crop"));  // another payload
  std::vector<std::uint8_t> again = t2;
  std::memcpy(again.data() + 20, t.data() + 20, 4);  // tx 3 again, the CRC made anew
  const std::uint32_t crc = io::crc32(again.data(), again.size() - 4);
  std::memcpy(again.data() + again.size() - 4, &crc, 4);
  const Ack b = r.deliver(again);
  EXPECT_EQ(b.ack.result, static_cast<std::uint8_t>(Result::kStored));
  EXPECT_EQ(b.ack.sequence, 1);
  EXPECT_EQ(io::testing::read_bytes(r.store->tile_path(0, io::TileKind::kPrior, 3, -2)), again);
  EXPECT_EQ(r.rig.daemon().global_layers()->prior_index(0).size(), 1u);
}

TEST(PriorDelivery, EachRefusalHasItsAckCodeAndWritesNothing) {
  Rig r;
  const std::uint32_t crop = crc_of("crop");
  std::vector<std::uint8_t> corrupt = tile(1, 1, crop);
  corrupt[100] ^= 0x01;
  struct Case {
    const char* what;
    std::vector<std::uint8_t> bytes;
    Result result;
  };
  std::vector<Case> cases;
  cases.push_back({"corrupt CRC", corrupt, Result::kCorrupt});
  cases.push_back({"unknown layer", tile(2, 1, crc_of("weeds")), Result::kUnknownLayer});
  cases.push_back(
      {"wrong encoding", tile(3, 1, crop, io::TileEncoding::kLogOdds16), Result::kWrongFormat});
  cases.push_back({"wrong resolution", tile(4, 1, crop, io::TileEncoding::kProbability8, 0.1),
                   Result::kWrongFormat});
  cases.push_back({"other datum",
                   tile(5, 1, crop, io::TileEncoding::kProbability8, 0.2, {52.001, 10.0, 100.0}),
                   Result::kOtherDatum});
  cases.push_back(
      {"a seen tile",
       tile(6, 1, crop, io::TileEncoding::kProbability8, 0.2, kDatum, io::TileKind::kSeen),
       Result::kNotPrior});
  cases.push_back({"beyond int16", tile(40000, 1, crop), Result::kOutOfRange});
  std::vector<std::uint8_t> truncated = tile(8, 1, crop);
  truncated.resize(4000);
  cases.push_back({"truncated", truncated, Result::kCorrupt});
  for (const Case& c : cases) {
    const Ack a = r.deliver(c.bytes);
    EXPECT_EQ(a.ack.result, static_cast<std::uint8_t>(c.result)) << c.what;
    EXPECT_EQ(a.destination, kGateway) << c.what;
  }
  for (std::int32_t tx : {1, 2, 3, 4, 5, 6, 8, 40000}) EXPECT_FALSE(r.on_disk(tx, 1)) << tx;
  EXPECT_EQ(r.rig.daemon().global_layers()->prior_index(0).size(), 0u);
  EXPECT_EQ(r.rig.daemon().counters().prior_tiles_refused.value(), cases.size());
  EXPECT_EQ(r.rig.daemon().counters().prior_tiles_stored.value(), 0u);
  // The corrupt tile's ack names its tile as the header says.
  EXPECT_EQ(r.acks[0].ack.tx, 1);
  EXPECT_EQ(r.acks[0].ack.layer, 0xFF);
}

TEST(PriorDelivery, NoDatumYetIsARefusal) {
  Rig r(kNoOrigin);
  ASSERT_FALSE(r.store->ready());
  const Ack a = r.deliver(tile(0, 0, crc_of("crop")));
  EXPECT_EQ(a.ack.result, static_cast<std::uint8_t>(Result::kNoDatum));
  EXPECT_FALSE(r.on_disk(0, 0));
  const std::vector<std::uint8_t> rep = r.report(0, 0, 0);
  ASSERT_GE(rep.size(), PriorDelivery::kReportHeaderBytes);
  EXPECT_EQ(rep[2], PriorDelivery::kStatusNoDatum);
}

TEST(PriorDelivery, AFullStoreRefusesNewTilesButReplacesHeldOnes) {
  Rig r(with_origin(), 2);
  const std::uint32_t crop = crc_of("crop");
  EXPECT_EQ(r.deliver(tile(0, 0, crop)).ack.result, 0);
  EXPECT_EQ(r.deliver(tile(1, 0, crop)).ack.result, 0);
  EXPECT_EQ(r.deliver(tile(2, 0, crop)).ack.result, static_cast<std::uint8_t>(Result::kStoreFull));
  EXPECT_FALSE(r.on_disk(2, 0));
  EXPECT_EQ(r.deliver(tile(1, 0, crop)).ack.result, 0) << "a held tile is replaced";
}

TEST(PriorDelivery, AForeignNodesTileIsTakenTheSameAndAckedToIt) {
  Rig r;
  const std::vector<std::uint8_t> t = tile(-7, 9, crc_of("crop"));
  const Ack a = r.deliver(t, r.foreign);
  EXPECT_EQ(a.destination, kForeign);
  EXPECT_EQ(a.ack.result, 0);
  EXPECT_EQ(io::testing::read_bytes(r.store->tile_path(0, io::TileKind::kPrior, -7, 9)), t);
  std::vector<std::uint8_t> bad = tile(-8, 9, crc_of("other"));
  const Ack b = r.deliver(bad, r.foreign);
  EXPECT_EQ(b.destination, kForeign);
  EXPECT_EQ(b.ack.result, static_cast<std::uint8_t>(Result::kUnknownLayer));
}

TEST(PriorDelivery, TheReportListsWhatIsHeldPaged) {
  Rig r;
  const std::uint32_t crop = crc_of("crop");
  std::set<std::pair<int, int>> sent;
  for (int k = 0; k < 5; ++k) {
    const int tx = k * 3 - 4, ty = 100 - k;
    ASSERT_EQ(r.deliver(tile(tx, ty, crop)).ack.result, 0);
    sent.insert({tx, ty});
  }
  std::set<std::pair<int, int>> listed;
  for (std::uint32_t start : {0u, 2u, 4u}) {
    const std::vector<std::uint8_t> m = r.report(0, start, 2);
    ASSERT_GE(m.size(), PriorDelivery::kReportHeaderBytes);
    EXPECT_EQ(m[0], proto::kPriorReportKind);
    EXPECT_EQ(m[1], 0);
    EXPECT_EQ(m[2], PriorDelivery::kStatusOk);
    EXPECT_EQ(u32(m, 4), crop);
    EXPECT_EQ(u32(m, 8), 5u);
    EXPECT_EQ(u32(m, 12), start);
    const unsigned count = m[16] | (m[17] << 8);
    EXPECT_EQ(count, start == 4 ? 1u : 2u);
    ASSERT_EQ(m.size(), PriorDelivery::kReportHeaderBytes + 4 * count);
    for (unsigned k = 0; k < count; ++k) {
      const std::uint8_t* e = m.data() + PriorDelivery::kReportHeaderBytes + 4 * k;
      listed.insert({static_cast<std::int16_t>(e[0] | (e[1] << 8)),
                     static_cast<std::int16_t>(e[2] | (e[3] << 8))});
    }
  }
  EXPECT_EQ(listed, sent);
  const std::vector<std::uint8_t> all = r.report(0, 0, 0);
  EXPECT_EQ(all.size(), PriorDelivery::kReportHeaderBytes + 4 * 5);
  const std::vector<std::uint8_t> none = r.report(3, 0, 0);
  ASSERT_GE(none.size(), 3u);
  EXPECT_EQ(none[2], PriorDelivery::kStatusNoLayer);
  EXPECT_EQ(r.rig.daemon().counters().prior_reports_sent.value(), 5u);
}

TEST(PriorDelivery, ARunLengthTileIsStoredAsItsFileAndMalformedRunsAreCorrupt) {
  Rig r;
  const std::vector<std::uint8_t> t = rows_tile(2, 5, crc_of("crop"));
  const std::vector<std::uint8_t> runs = io::testing::run_length_form(t);
  ASSERT_EQ(runs.size(), io::kTileHeaderBytes + 64 * 2 + 4) << "a run a row";
  const Ack a = r.deliver(runs);
  EXPECT_EQ(a.ack.result, static_cast<std::uint8_t>(Result::kStored));
  EXPECT_EQ(a.ack.tx, 2);
  EXPECT_EQ(io::testing::read_bytes(r.store->tile_path(0, io::TileKind::kPrior, 2, 5)), t);
  std::vector<std::uint8_t> bad = io::testing::run_length_form(rows_tile(3, 5, crc_of("crop")));
  bad[io::kTileHeaderBytes] = 63;  // one cell short
  const Ack b = r.deliver(bad);
  EXPECT_EQ(b.ack.result, static_cast<std::uint8_t>(Result::kCorrupt));
  EXPECT_EQ(b.ack.tx, 3) << "the ack names the header's tile";
  EXPECT_FALSE(r.on_disk(3, 5));
  std::vector<std::uint8_t> flipped = io::testing::run_length_form(rows_tile(4, 5, crc_of("crop")));
  flipped[io::kTileHeaderBytes + 1] ^= 1;  // a cell value: the file's CRC no longer fits
  EXPECT_EQ(r.deliver(flipped).ack.result, static_cast<std::uint8_t>(Result::kCorrupt));
  EXPECT_EQ(r.rig.daemon().counters().prior_tiles_run_length.value(), 3u);
}

TEST(PriorDelivery, DeliveriesKeepToTheirShareOfTheBus) {
  Rig r(with_origin("[global_map]\ndelivery_bus_percent = 10\n"));
  const std::uint32_t crop = crc_of("crop");
  constexpr double kRateBps = 0.10 * 250'000;
  const core::TimeUs t0 = r.rig.clock.now_us();
  const std::uint64_t bits0 = r.sender_bits;
  for (int k = 0; k < 4; ++k) ASSERT_EQ(r.deliver(tile(k, 0, crop)).ack.result, 0);  // raw
  const double seconds = static_cast<double>(r.rig.clock.now_us() - t0) * 1e-6;
  const double bits = static_cast<double>(r.sender_bits - bits0);
  std::printf("4 raw tiles in %.1f s: %.0f bits from the sender, %.1f kbit/s (share %.1f %%)\n",
              seconds, bits, bits / seconds / 1000, 100 * bits / seconds / 250'000);
  // The bucket starts full (1 s of rate), and one window of 16 packets may go past it.
  EXPECT_LE(bits, kRateBps * seconds + kRateBps + 2 * 17 * 160);
  EXPECT_GE(bits, 0.8 * kRateBps * seconds) << "the share is used, not starved";
  EXPECT_GT(r.rig.daemon().counters().delivery_holds.value(), 10u);
  EXPECT_EQ(r.rig.daemon().transport().counters().rx_timeout_t2.value() +
                r.rig.daemon().transport().counters().rx_timeout_t1.value(),
            0u)
      << "the holds keep the sessions open";
}

}  // namespace
}  // namespace fg::app
