// The VT client against a scripted VT (its own transport receives the pool): the connection
// steps, upload then stored version on a second start, the updates within the budget and the
// outstanding bound, alarms and their acknowledgement, soft keys, VT loss and reconnection,
// refusals, the pool file's checks, and no allocation while connected.
#include "isobus/vt_client.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "isobus/scripted_bus_test_support.h"
#include "isobus/vt_test_support.h"
#include "j1939/id.h"

namespace fg::isobus {
namespace {

using testing::FakeVt;
using testing::Port;
using testing::kEcu;
using testing::kVt;
using testing::Picture;
using testing::pool_file;

struct Rig : testing::ScriptedBus<Rig, Port> {
  static constexpr int kMaxCycles = 1000;
  std::vector<std::uint8_t> file;
  PoolFile pool;
  VtClientConfig config;
  std::unique_ptr<VtClient> client;
  FakeVt vt;
  VtView view;
  Picture picture;
  bool vt_on = true;

  explicit Rig(std::size_t pool_bytes = 3000, std::uint32_t budget_bps = 25'000)
      : ScriptedBus(kEcu), file(pool_file(pool_bytes)) {
    EXPECT_EQ(parse_pool_file(file.data(), file.size(), pool), PoolFileError::kOk);
    config.budget_bps = budget_bps;
    client = std::make_unique<VtClient>(pool, config);
    vt.ecu_in = &in;
    view.health.fill(' ');
    view.sections.fill(Fill::kSectionOff);
    view.hints.fill(Fill::kHintNotAvailable);
  }
  /// One 10 ms cycle with a VT announcing itself every second.
  void cycle() {
    step(vt, vt_on, 1'000'000, kPgnVtToEcu,
         [this] { client->poll(now, kEcu, view, picture, out, tp); });
  }
};

TEST(VtClient, UploadsThePoolThenLoadsTheStoredVersionOnTheNextStart) {
  Rig r(5000);  // over 1785 bytes: ETP
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  EXPECT_EQ(r.vt.pools_received, 1);
  EXPECT_EQ(r.vt.pool, std::vector<std::uint8_t>(r.file.begin() + kPoolFileHeaderBytes,
                                                 r.file.end()))
      << "the pool arrives byte for byte";
  EXPECT_EQ(r.vt.stored.count("ABCDEF1"), 1u);
  EXPECT_EQ(r.vt.masters, 1);
  EXPECT_EQ(r.vt.init_maintenance, 1);
  // The order a VT expects: maintenance first, then the steps.
  const std::vector<std::uint8_t> want{0xFF, 0xC0, 0xC2, 0xC3, 0xC7, 0xDF, 0x11, 0x12, 0xD0};
  std::vector<std::uint8_t> got;
  for (std::uint8_t f : r.vt.functions)
    if (f != 0xFF || got.empty()) got.push_back(f);
  EXPECT_EQ(got, want);
  EXPECT_EQ(r.client->counters().uploads.value(), 1u);
  EXPECT_EQ(r.client->counters().versions_stored.value(), 1u);
  EXPECT_EQ(r.client->vt_version(), 4);
  EXPECT_EQ(r.client->data_mask_px(), 480);
  // Maintenance every second while connected.
  const int before = r.vt.maintenance;
  r.run(300);
  EXPECT_GE(r.vt.maintenance - before, 2);
  EXPECT_LE(r.vt.maintenance - before, 4);

  // A second start of the ECU: the VT lists our label, the pool is loaded, not uploaded.
  Rig second(5000);
  second.vt.stored = r.vt.stored;
  ASSERT_TRUE(second.run_until(VtClient::State::kConnected));
  EXPECT_EQ(second.vt.pools_received, 0);
  EXPECT_EQ(second.client->counters().versions_loaded.value(), 1u);
  EXPECT_EQ(second.client->counters().uploads.value(), 0u);
}

TEST(VtClient, SendsOnlyWhatChangedAndTheVtShowsTheView) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  r.run(10);
  EXPECT_TRUE(r.vt.numbers.empty()) << "the pool's initial values are not sent again";
  EXPECT_TRUE(r.vt.fills.empty());
  r.view.numbers[VtView::kProcessedM2] = 12'345;
  r.view.numbers[VtView::kSpeedMmS] = 2'500;
  r.view.sections[1] = Fill::kSectionWorking;
  r.view.hints[2] = Fill::kHintOff;
  const char text[] = "GNSS RTK fixed, 0 faults";
  std::memcpy(r.view.health.data(), text, sizeof text - 1);
  r.picture.checker = true;
  r.cycle();  // up_to_date() tells of the last poll
  for (int k = 0; k < 500 && !r.client->up_to_date(); ++k) r.cycle();
  r.run(5);
  ASSERT_TRUE(r.client->up_to_date())
      << r.client->counters().commands_sent.value() << " sent, "
      << r.client->counters().responses.value() << " answered, "
      << r.client->counters().response_timeouts.value() << " timed out, state "
      << describe(r.client->state()) << ", malformed " << r.client->counters().malformed.value();
  EXPECT_EQ(r.vt.numbers[5000], 12'345u);
  EXPECT_EQ(r.vt.numbers[5003], 2'500u);
  EXPECT_EQ(r.vt.numbers.count(5001), 0u) << "unchanged: not sent";
  EXPECT_EQ(r.vt.fills[4101], 7002u);
  EXPECT_EQ(r.vt.fills.count(4100), 0u);
  EXPECT_EQ(r.vt.fills[4202], 7007u);
  EXPECT_EQ(r.vt.health.substr(0, sizeof text - 1), text);
  EXPECT_EQ(r.vt.health.size(), kHealthChars);
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 8; ++i)
      EXPECT_EQ(r.vt.fills[static_cast<std::uint16_t>(10000 + j * 8 + i)],
                (i + j) % 2 == 0 ? 7004u : 7006u)
          << i << "," << j;
  EXPECT_EQ(r.client->counters().command_errors.value(), 0u);
  EXPECT_EQ(r.client->counters().response_timeouts.value(), 0u);
  // One more change: one command.
  const std::uint64_t sent = r.client->counters().commands_sent.value();
  r.view.numbers[VtView::kProcessedM2] = 12'346;
  r.run(5);
  EXPECT_EQ(r.client->counters().commands_sent.value(), sent + 1);
  EXPECT_EQ(r.vt.numbers[5000], 12'346u);
}

TEST(VtClient, UpdatesKeepToTheBudgetAndTheOutstandingBound) {
  Rig r(3000, 12'500);  // 5 % of 250 kbit/s
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  r.run(200);  // the bucket full again after the upload's steps
  r.picture.checker = true;  // 64 cells to change
  r.vt.answer = false;       // no responses: the bound holds it at max_outstanding
  const std::uint64_t before = r.client->counters().commands_sent.value();
  r.run(50);
  EXPECT_EQ(r.client->counters().commands_sent.value() - before,
            static_cast<std::uint64_t>(r.config.max_outstanding));
  r.run(250);  // the unanswered ones time out (2 s), then the next go
  EXPECT_GE(r.client->counters().response_timeouts.value(), 4u);
  r.vt.answer = true;
  r.run(400);  // the last unanswered ones time out, the checkerboard is drawn, the bucket fills
  // With answers, the budget paces: 12.5 kbit/s at 320 bits a command is 39 a second. The
  // picture changes every cycle, so there is always more to send than the budget allows.
  const std::uint64_t sent0 = r.client->counters().commands_sent.value();
  for (int k = 0; k < 300; ++k) {  // 3 s
    r.picture.checker = k % 2 == 0;
    r.picture.fill = Fill::kObstacle;
    r.cycle();
  }
  const std::uint64_t sent = r.client->counters().commands_sent.value() - sent0;
  std::printf("commands in 3 s at 12.5 kbit/s (320 bits each): %llu\n",
              static_cast<unsigned long long>(sent));
  EXPECT_LE(sent, 3 * 39u + 39u);  // the rate, and the bucket's one second of capacity
  EXPECT_GE(sent, 3 * 39u * 8 / 10);
}

TEST(VtClient, AnAlarmShowsUntilAcknowledgedAndTheMainMaskComesBack) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  r.view.pose_lost = true;
  r.run(5);
  ASSERT_FALSE(r.vt.masks.empty());
  EXPECT_EQ(r.vt.masks.back(), vt_id::kPoseAlarm);
  // The operator acknowledges: the VT sends the soft key (pressed, released), we echo both.
  r.vt.reply({0x00, 1, 0xC2, 0x0B, 0xE9, 0x03, 2, 0xFF});  // key 3010 pressed
  r.vt.reply({0x00, 0, 0xC2, 0x0B, 0xE9, 0x03, 2, 0xFF});
  r.run(5);
  EXPECT_EQ(r.vt.masks.back(), vt_id::kMainMask) << "acknowledged";
  EXPECT_GE(r.vt.echoes.size(), 1u);
  r.run(20);
  EXPECT_EQ(r.vt.masks.back(), vt_id::kMainMask) << "stays acknowledged while still lost";
  r.view.pose_lost = false;
  r.view.sensor_lost = true;
  r.run(5);
  EXPECT_EQ(r.vt.masks.back(), vt_id::kSensorAlarm) << "another alarm shows";
  r.view.sensor_lost = false;
  r.run(5);
  EXPECT_EQ(r.vt.masks.back(), vt_id::kMainMask);
}

TEST(VtClient, TheNewFieldSoftKeyIsTakenOnItsReleaseAndEchoed) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  r.vt.reply({0x00, 1, 0xB8, 0x0B, 0xE8, 0x03, 1, 0xFF});  // key 3000 pressed
  r.run(2);
  EXPECT_FALSE(r.client->take_new_field_press());
  r.vt.reply({0x00, 0, 0xB8, 0x0B, 0xE8, 0x03, 1, 0xFF});  // released
  r.run(2);
  EXPECT_TRUE(r.client->take_new_field_press());
  EXPECT_FALSE(r.client->take_new_field_press()) << "once";
  ASSERT_EQ(r.vt.echoes.size(), 2u);
  EXPECT_EQ(r.vt.echoes[1][1], 0);
  EXPECT_EQ(r.vt.echoes[1][2], 0xB8);
}

TEST(VtClient, WhatTheVtInitiatesIsAnsweredAndAMaskTheVtChangedIsSetAgain) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  const std::array<std::uint8_t, 8> button{0x01, 1, 0x10, 0x27, 0xE8, 0x03, 0xFF, 0xFF};
  const std::array<std::uint8_t, 8> pointing{0x02, 0x40, 0x01, 0x20, 0x00, 1, 0xFF, 0xFF};
  const std::array<std::uint8_t, 8> layout{0x09, 0xE8, 0x03, 1, 0xFF, 0xFF, 0xFF, 0xFF};
  for (const auto& m : {button, pointing, layout}) r.vt.reply(m);
  r.run(2);
  ASSERT_EQ(r.vt.echoes.size(), 3u);
  EXPECT_EQ(r.vt.echoes[0], button) << "the response is the message itself";
  EXPECT_EQ(r.vt.echoes[1], pointing);
  EXPECT_EQ(r.vt.echoes[2], layout);
  // The VT shows another mask itself (an error in ours: byte 3 bit 3): acknowledged, and the
  // ECU's own mask is set again.
  const std::size_t masks_before = r.vt.masks.size();
  r.vt.reply({0x06, 0xE9, 0x03, 0x08, 0xFF, 0xFF, 0xFF, 0xFF});
  r.run(3);
  ASSERT_EQ(r.vt.echoes.size(), 4u);
  EXPECT_EQ(r.vt.echoes[3], (std::array<std::uint8_t, 8>{0x06, 0xE9, 0x03, 0xFF, 0xFF, 0xFF,
                                                         0xFF, 0xFF}));
  ASSERT_EQ(r.vt.masks.size(), masks_before + 1);
  EXPECT_EQ(r.vt.masks.back(), 1000) << "the main mask again";
  EXPECT_EQ(r.client->counters().vt_initiated.value(), 4u);
  EXPECT_EQ(r.client->counters().malformed.value(), 0u);
}

TEST(VtClient, ALostVtIsFoundAgainAndShownTheViewAgain) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  r.view.numbers[VtView::kProcessedM2] = 100;
  r.run(10);
  EXPECT_EQ(r.vt.numbers[5000], 100u);
  r.vt_on = false;  // the VT powers off
  r.run(320);
  EXPECT_EQ(r.client->state(), VtClient::State::kWaitVt);
  EXPECT_EQ(r.client->counters().vt_losses.value(), 1u);
  r.vt.numbers.clear();  // a VT restarted from scratch, our pool stored
  r.vt_on = true;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  EXPECT_EQ(r.vt.pools_received, 1) << "the stored version is loaded";
  EXPECT_EQ(r.client->counters().versions_loaded.value(), 1u);
  r.run(10);
  EXPECT_EQ(r.vt.numbers[5000], 100u) << "what differs from the pool is sent again";
  EXPECT_EQ(r.vt.init_maintenance, 2);
}

TEST(VtClient, AVtThatClaimsItsAddressAgainHasRestartedAndIsShownTheViewAgain) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  r.view.numbers[VtView::kProcessedM2] = 100;
  r.run(10);
  r.client->on_address_claim(0x33, r.now);  // another node: nothing
  EXPECT_EQ(r.client->state(), VtClient::State::kConnected);
  // The VT rebooted faster than the status timeout: its claim is the only sign.
  r.vt.numbers.clear();
  r.client->on_address_claim(kVt, r.now);
  EXPECT_EQ(r.client->state(), VtClient::State::kWaitVt);
  EXPECT_EQ(r.client->counters().vt_losses.value(), 1u);
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  EXPECT_EQ(r.client->counters().versions_loaded.value(), 1u);
  r.run(10);
  EXPECT_EQ(r.vt.numbers[5000], 100u);
}

TEST(VtClient, AVtThatCannotTakeThePoolRefusesItAndTheClientSaysWhy) {
  {
    Rig r;
    r.vt.enough_memory = false;
    ASSERT_TRUE(r.run_until(VtClient::State::kRefused));
    EXPECT_EQ(r.client->refusal(), VtClient::Refusal::kMemory);
    EXPECT_EQ(r.vt.pools_received, 0);
  }
  {
    Rig r;
    r.vt.mask_px = 200;
    ASSERT_TRUE(r.run_until(VtClient::State::kRefused));
    EXPECT_EQ(r.client->refusal(), VtClient::Refusal::kMaskSize);
  }
  {
    Rig r;
    r.vt.faulty_object = 4103;  // the parse failed there
    ASSERT_TRUE(r.run_until(VtClient::State::kRefused));
    EXPECT_EQ(r.client->refusal(), VtClient::Refusal::kPoolError);
    EXPECT_EQ(r.client->faulty_object(), 4103);
    EXPECT_TRUE(r.vt.stored.empty()) << "a pool the VT could not parse is not stored";
  }
}

TEST(VtClient, AStepWithoutAnAnswerIsTriedAgainThenTheConnectionStartsOver) {
  Rig r;
  r.vt.answer = false;
  r.run(700);  // 3 tries of 2 s each
  EXPECT_GE(r.client->counters().step_timeouts.value(), 3u);
  EXPECT_NE(r.client->state(), VtClient::State::kConnected);
  r.vt.answer = true;
  EXPECT_TRUE(r.run_until(VtClient::State::kConnected, 1500));
}

TEST(VtClient, ASecondVtAndForeignFramesAreIgnored) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  constexpr std::uint8_t kOtherVt = 0x27;
  r.in.inject(testing::frame(kPgnVtToEcu, kOtherVt, j1939::kGlobalAddress,
                             {0xFE, kOtherVt, 0, 0, 0, 0, 0, 0}));
  const std::array<std::uint8_t, 8> release{0x00, 0, 0xB8, 0x0B, 0xE8, 0x03, 1, 0xFF};
  r.in.inject(testing::frame(kPgnVtToEcu, kOtherVt, kEcu, release));  // its "New field" release
  bus::CanFrame f = testing::frame(kPgnVtToEcu, kVt, kEcu, release);
  f.len = 3;  // too short
  r.in.inject(f);
  r.run(5);
  EXPECT_EQ(r.client->counters().foreign_vt.value(), 1u);
  EXPECT_EQ(r.client->counters().malformed.value(), 1u);
  EXPECT_FALSE(r.client->take_new_field_press()) << "only our VT's keys";
  EXPECT_EQ(r.client->vt_address(), kVt);
  EXPECT_EQ(r.client->state(), VtClient::State::kConnected);
}

TEST(VtClient, ConnectedItAllocatesNothing) {
  Rig r;
  ASSERT_TRUE(r.run_until(VtClient::State::kConnected));
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (int k = 0; k < 300; ++k) {
    r.view.numbers[VtView::kProcessedM2] = static_cast<std::uint32_t>(k);
    r.picture.checker = (k / 50) % 2 == 0;
    r.cycle();
  }
  fg::testing::allocations_arm(false);
  // The fake VT's maps and vectors allocate; the client's own path must not: count only
  // while polling the client.
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (int k = 0; k < 300; ++k) {
    r.view.numbers[VtView::kSpeedMmS] = static_cast<std::uint32_t>(k);
    r.picture.checker = (k / 50) % 2 == 1;
    r.now += Rig::kCycleUs;
    r.client->poll(r.now, kEcu, r.view, r.picture, r.out, r.tp);
    r.out.clear_sent();
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
}

TEST(VtPoolFile, EachDamageIsNamed) {
  const std::vector<std::uint8_t> good = pool_file(1000);
  PoolFile p;
  ASSERT_EQ(parse_pool_file(good.data(), good.size(), p), PoolFileError::kOk);
  EXPECT_EQ(std::string(p.label.data(), 7), "ABCDEF1");
  EXPECT_EQ(p.sections, 4);
  EXPECT_EQ(p.picture_side, 8);
  EXPECT_EQ(p.pool_size, 1000u);
  auto with = [&](std::size_t at, std::uint8_t v) {
    std::vector<std::uint8_t> f = good;
    f[at] = v;
    return parse_pool_file(f.data(), f.size(), p);
  };
  EXPECT_EQ(parse_pool_file(good.data(), 20, p), PoolFileError::kTooShort);
  EXPECT_EQ(with(0, 'X'), PoolFileError::kMagic);
  EXPECT_EQ(with(4, 2), PoolFileError::kVersion);
  EXPECT_EQ(with(6, 33), PoolFileError::kHeaderSize);
  EXPECT_EQ(parse_pool_file(good.data(), good.size() - 1, p), PoolFileError::kPoolSize);
  EXPECT_EQ(with(100, good[100] ^ 1), PoolFileError::kCrc);
  EXPECT_EQ(with(18, 17), PoolFileError::kFields) << "17 sections";
  EXPECT_EQ(with(19, 25), PoolFileError::kFields) << "picture side 25";
  EXPECT_EQ(with(8, 0x07), PoolFileError::kFields) << "a label not printable";
  const std::vector<std::uint8_t> big = pool_file(kMaxPoolBytes + 1);
  EXPECT_EQ(parse_pool_file(big.data(), big.size(), p), PoolFileError::kPoolSize);
}

}  // namespace
}  // namespace fg::isobus
