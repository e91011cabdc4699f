// The daemon on the tractor's terminal: a scripted VT (isobus/vt_test_support.h) on the
// daemon's ISOBUS port, the tractor driving with all sections working. What the VT shows is
// what the ECU knows: processed area, speed, sections, the coverage picture; the "New field"
// soft key reaches NewField and its answer shows in the health line.
#include "app/vt_display.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "app/daemon.h"
#include "app/daemon_test_support.h"
#include "isobus/vt_test_support.h"

namespace fg::app {
namespace {

using isobus::testing::FakeVt;
using isobus::testing::kVt;
using Port = isobus::testing::Port;

struct VtRig {
  testing::DaemonRig<Port> rig{testing::no_gnss_config()};
  std::vector<std::uint8_t> file = isobus::testing::pool_file(3000, 8, 8);
  FakeVt vt;
  core::TimeUs next_status = 0;

  VtRig() {
    isobus::PoolFile pool;
    EXPECT_EQ(isobus::parse_pool_file(file.data(), file.size(), pool), isobus::PoolFileError::kOk);
    rig.daemon().attach_vt(pool);
    vt.ecu_in = &rig.isobus;
    vt.ecu = 128;
    rig.start();
  }
  void run(core::TimeUs duration_us) {
    rig.run(
        static_cast<int>(duration_us / testing::DaemonRig<Port>::kCycleUs),
        [this](int) {
          const core::TimeUs now = rig.clock.now_us();
          if (now >= next_status) {
            vt.status();
            next_status = now + 1'000'000;
          }
          vt.tp.poll(now, vt.tp_out);
          for (std::size_t i = 0; i < vt.tp_out.sent_count(); ++i) rig.isobus.inject(vt.tp_out.sent(i));
          vt.tp_out.clear_sent();
        },
        [this](int) { vt.hear(rig.isobus, rig.clock.now_us()); });
  }
  const isobus::VtClient& client() { return rig.daemon().vt()->client(); }
};

TEST(DaemonVt, TheTerminalShowsWhatTheEcuMaps) {
  VtRig r;
  r.rig.feed_tractor = false;
  r.run(3'000'000);
  ASSERT_EQ(r.client().state(), isobus::VtClient::State::kConnected);
  EXPECT_EQ(r.vt.pools_received, 1);
  r.rig.feed_tractor = true;  // 4 m/s, the 8 sections of 1.5 m working
  r.run(10'000'000);
  const double area = r.rig.daemon().coverage().processed_area_m2();
  ASSERT_GT(area, 400.0);
  // Up to a cycle of driving behind (a few m2), at most one change a cycle.
  EXPECT_NEAR(static_cast<double>(r.vt.numbers[5000]), area, 6.0);
  EXPECT_EQ(r.vt.numbers[5003], 4000u) << "4 m/s in mm/s";
  EXPECT_EQ(r.vt.numbers[5005], 8u) << "sections working";
  for (int k = 0; k < 8; ++k) EXPECT_EQ(r.vt.fills[static_cast<std::uint16_t>(4100 + k)], 7002u) << k;
  // The picture: processed cells behind the machine (rows below the centre), unknown or free
  // ahead; no cell of the picture was sent as overlap on a single straight pass.
  int processed = 0, overlap = 0;
  for (const auto& [id, fill] : r.vt.fills) {
    if (id < 10000) continue;
    processed += fill == 7004u;
    overlap += fill == 7003u;
  }
  EXPECT_GT(processed, 4);
  EXPECT_EQ(overlap, 0);
  EXPECT_EQ(r.client().counters().command_errors.value(), 0u);
  std::string health = r.vt.health.substr(0, 7);
  EXPECT_EQ(health, "Working");
}

TEST(DaemonVt, TheNewFieldSoftKeyIsTheNewFieldCommandAndItsAnswerShows) {
  VtRig r;
  r.rig.feed_tractor = false;
  r.run(3'000'000);
  ASSERT_EQ(r.client().state(), isobus::VtClient::State::kConnected);
  // Released "New field" (key 3000 in mask 1000): without storage NewField refuses it.
  r.vt.reply({0x00, 1, 0xB8, 0x0B, 0xE8, 0x03, 1, 0xFF});
  r.vt.reply({0x00, 0, 0xB8, 0x0B, 0xE8, 0x03, 1, 0xFF});
  r.run(500'000);
  EXPECT_EQ(r.rig.daemon().new_field().counters().refused.value(), 1u);
  EXPECT_EQ(r.vt.health.substr(0, 28), "New field refused, no storag");
  EXPECT_EQ(r.vt.echoes.size(), 2u);
}

}  // namespace
}  // namespace fg::app
