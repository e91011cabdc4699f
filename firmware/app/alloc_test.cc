// Zero heap allocations after start-up: counts every malloc/new while a loaded daemon cycles.
// The allocation hooks are in core/allocation_counter_test_support.h (this binary only).
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <new>

#include "app/daemon.h"
#include "app/daemon_test_support.h"
#include "app/executive.h"
#include "app/gnss_serial_test_support.h"
#include "bus/private_netns_test_support.h"
#include "bus/udp_multicast_port.h"
#include "canopen/canopen.h"
#include "core/allocation_counter_test_support.h"
#include "core/sanitizer_scale_test_support.h"
#include "io/coverage_link.h"
#include "io/coverage_store.h"
#include "io/file_ops.h"
#include "isobus/vt_test_support.h"
#include "j1939/id.h"
#include "proto/camera_frames.h"
#include "proto/lidar_frames.h"
#include "sensor/camera_frame.h"

namespace fg::app {
namespace {

TEST(AllocationCount, LoadedSteadyStateAllocatesNothing) {
  Config config = default_config();
  testing::configure_sources(config);
  testing::DaemonRig<> rig(config, false, 1);
  core::FakeClock& clock = rig.clock;
  bus::BasicFakeCanPort<256, 256>& port = rig.isobus;
  Daemon& daemon = rig.daemon();
  testing::Tractor& tractor = rig.tractor;
  rig.feed_navigation = true;  // GNSS, rate of turn, attitude: the whole estimator input path
  rig.start();

  bus::CanFrame garbage = proto::encode_wbsd({}, 0xF0);
  garbage.len = 3;
  bus::CanFrame unknown;
  unknown.id = j1939::encode_id({6, 0xFEF1, 0x00, 0xFF});
  unknown.len = 8;
  bus::CanFrame request;
  request.id = j1939::encode_id({6, j1939::kPgnRequest, 0x26, 0xFF});
  request.len = 3;
  request.data[1] = 0xEE;
  // A gateway subscribed to the tile view (renewing) with its own transport on the other end,
  // and requests for served and unserved PGNs (answers and NACKs).
  auto gateway = std::make_unique<j1939::TransportProtocol>(0x26);
  bus::BasicFakeCanPort<256, 256> gateway_port;
  bus::CanFrame subscribe;
  subscribe.id = j1939::encode_id({6, summary::kPgnProprietaryA, 0x26, 128});
  subscribe.len = 8;
  subscribe.data = {summary::kCmdSubscribe, 0x01, 0x00, 0x40, 0xFF, 0xFF, 0xFF, 0xFF};  // + refresh
  bus::CanFrame unserved;
  unserved.id = j1939::encode_id({6, j1939::kPgnRequest, 0x26, 128});
  unserved.len = 3;
  unserved.data[0] = 0xEC;
  unserved.data[1] = 0xFE;
  bus::CanFrame health = unserved;
  health.data[0] = 0x14;
  health.data[1] = 0xFF;

  // Gentle S-curves, sections toggling: the course of cycle k, set before its frames are sent.
  auto course = [&](int k) {
    tractor.heading_rad = 0.3 * std::sin(k * 0.01);
    tractor.sections_on = (k / 300) % 2 ? 0xFF : 0x3C;
  };
  auto run = [&](int cycles) {
    course(0);
    rig.run(
        cycles,
        [&](int k) {
          if (k % 7 == 0) port.inject(garbage);
          if (k % 5 == 0) port.inject(unknown);
          if (k % 500 == 0) port.inject(request);
          if (k % 300 == 0) port.inject(subscribe);
          if (k % 250 == 0) port.inject(unserved);
          if (k % 250 == 100) port.inject(health);
        },
        [&](int k) {
          gateway->poll(clock.now_us(), gateway_port);
          for (std::size_t i = 0; i < port.sent_count(); ++i)
            gateway->on_frame(port.sent(i), clock.now_us(), gateway_port);
          for (std::size_t i = 0; i < gateway_port.sent_count(); ++i)
            port.inject(gateway_port.sent(i));
          gateway_port.clear_sent();
          while (gateway->front_message() != nullptr) gateway->pop_message();
          course(k + 1);
        });
  };
  run(1'000);  // warm up: claim, first sweeps, window scrolls
  ASSERT_TRUE(daemon.claimer().claimed());

  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  run(6'000);  // 60 s of driving under load
  fg::testing::allocations_arm(false);

  EXPECT_EQ(fg::testing::allocations(), 0);
  // The loop really was loaded: it mapped, counted the garbage, and answered requests.
  EXPECT_GT(daemon.coverage().processed_area_m2(), 1000.0);
  EXPECT_GT(daemon.counters().rx_malformed.value(), 800u);
  EXPECT_GT(daemon.claimer().counters().requests_answered.value(), 10u);
  EXPECT_GT(daemon.estimator().counters().gnss_updates.value(), 500u);
  EXPECT_GT(daemon.publisher().counters().messages_sent.value(), 50u);  // tiles flowed
  EXPECT_GE(daemon.publisher().counters().refreshes.value(), 10u);      // every renew refreshes
  EXPECT_GT(gateway->counters().rx_completed_tp.value(), 50u);
}

TEST(AllocationCount, SerialGnssSteadyStateAllocatesNothing) {
  // The tractor on the ISOBUS, the fixes from a serial receiver on a pty at 10 Hz (RMC, GGA,
  // GSV, THS; a GGA with a bad checksum every 5 s), each epoch split across two writes. The
  // epochs are rendered before the count (the test's strings would count): a straight drive
  // north at 4 m/s, so the position of epoch i is known ahead.
  Config config = default_config();
  testing::configure_sources(config);
  testing::DaemonRig<> rig(config, false, 1);
  Daemon& daemon = rig.daemon();
  bus::PtyPair pty;
  ASSERT_TRUE(pty.ok());
  bus::SerialPort port({pty.slave_path(), 115200});
  ASSERT_EQ(port.open(), 0) << port.failed_step();
  daemon.attach_gnss(&port);
  rig.feed_tractor = false;
  constexpr int kEpochs = 700;
  std::vector<std::string> epochs;
  testing::SerialReceiver rx;
  rx.heading = true;
  rx.gst_sigma_m = 0.02;  // the GST's sigma into the next fix
  testing::Tractor at;
  for (int i = 0; i < kEpochs; ++i) {
    at.y_m = 0.4 * i;
    rx.corrupt_next = i % 50 == 25;
    epochs.push_back(rx.epoch(at));
  }
  int next = 0;
  auto run = [&](int cycles) {
    rig.run(cycles, [&](int) {
      if (!rig.feeding() || next == kEpochs) return;
      const std::string_view e = epochs[static_cast<std::size_t>(next++)];
      const std::size_t cut = e.size() / 3;
      EXPECT_TRUE(pty.send(e.substr(0, cut)) && pty.send(e.substr(cut)));
      rig.tractor.tick(rig.isobus, 100'000, rig.clock.now_us());
    });
  };
  rig.start();
  run(1'000);  // warm up: claim, first fix (the origin), window scrolls

  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  run(6'000);  // 60 s
  fg::testing::allocations_arm(false);

  EXPECT_EQ(fg::testing::allocations(), 0);
  const proto::Nmea0183Reader::Counters& n = daemon.nmea_counters();
  EXPECT_EQ(n.checksum_errors.value(), 14u);
  EXPECT_EQ(n.sentences_ok.value(), 4u * kEpochs - 14u);  // RMC, GGA, GST, THS (superseded)
  EXPECT_EQ(daemon.estimator().counters().gnss_updates.value(), kEpochs - 14u);
  EXPECT_EQ(daemon.estimator().counters().gnss_measured_sigma.value(), kEpochs - 15u);
  EXPECT_EQ(daemon.counters().gnss_heading_superseded.value(), static_cast<unsigned>(kEpochs));
  EXPECT_GT(daemon.coverage().processed_area_m2(), 3000.0);
}

TEST(AllocationCount, EverySensorLoadedSteadyStateAllocatesNothing) {
  // The sensor bus at full load: a downward LiDAR at 25 Hz, label images at 5 Hz (IPM and the
  // contradicting IPM), detection lists at 10 Hz, two ultrasonic sensors at 10 Hz.
  const Config c = testing::DaemonRig<>::config_from(R"(
[grid]
resolution_m = 0.1
size_cells = 512
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "ground"
[[grid.layers]]
name = "crop"
[[grid.layers]]
name = "human"
[[grid.layers]]
name = "canopy"
kind = "evidence"
[[grid.layers]]
name = "conflict"
[lidar]
enabled = true
beam_count = 541
start_angle_deg = -45
increment_deg = 0.16666667
mount_x_m = 1.5
mount_z_m = 2.0
mount_pitch_deg = 30
sigma_pitch_deg = 1.0
ground_layer = "ground"
crop_layer = "crop"
[camera]
enabled = true
detections = true
contradicting = true
evidence_layer = "canopy"
conflict_layer = "conflict"
[[camera.classes]]
id = 1
layer = "ground"
surface = "ground"
[[camera.classes]]
id = 2
layer = "crop"
surface = "crop"
[[camera.classes]]
id = 4
layer = "human"
elevated = true
[ultrasonic]
enabled = true
layer = "human"
[[ultrasonic.sensors]]
mount_yaw_deg = 90
[[ultrasonic.sensors]]
mount_yaw_deg = -90
[canopen]
enabled = true
node_id = 5
heartbeat_period_ms = 100
[[canopen.sensors]]
node_id = 40
kind = "inclinometer"
[[canopen.sensors]]
node_id = 41
kind = "distance"
ultrasonic_sensor = 1
)");
  testing::DaemonRig<> rig(c, true, 1);
  Daemon& daemon = rig.daemon();
  bus::BasicFakeCanPort<256, 256>& sensor = rig.sensor;
  testing::Tractor& tractor = rig.tractor;
  rig.feed_navigation = true;
  rig.start();

  // Prepared frames: a scan of crop at 4-6 m, a label image of crop with a bare track and a
  // person, a list of two detections.
  std::vector<bus::CanFrame> scan;
  for (unsigned first = 0; first < 541; first += proto::kLidarBeamsPerFrame) {
    proto::LidarFrame f;
    f.first_beam = static_cast<std::uint16_t>(first);
    f.count = static_cast<std::uint8_t>(std::min(proto::kLidarBeamsPerFrame, 541u - first));
    for (unsigned b = 0; b < f.count; ++b) {
      f.range_mm[b] = static_cast<std::uint16_t>(4000 + (first + b) * 3);
      f.class_id[b] = static_cast<std::uint8_t>(1 + (b % 2));
    }
    f.last = first + f.count >= 541;
    scan.push_back(proto::encode_lidar_frame(f, 0x30));
  }
  sensor::LabelImage img;
  img.width = sensor::kMaxLabelWidth;
  img.height = sensor::kMaxLabelHeight;
  for (std::uint16_t v = 0; v < img.height; ++v) {
    img.row_received[v] = true;
    for (std::uint16_t u = 0; u < img.width; ++u) {
      const std::uint8_t label =
          v < 40 ? 0 : (u >= 70 && u < 80 ? 1 : (u >= 100 && u < 104 ? 4 : 2));
      img.labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth + u] = label;
    }
  }
  sensor::DetectionList list;
  list.count = 2;
  list.detections[0] = {4, 0.9, 90, 50, 100, 90, true, 9.0};
  list.detections[1] = {4, 0.8, 20, 60, 26, 80, false, 0.0};
  std::vector<bus::CanFrame> image_frames, list_frames;
  proto::LabelImageEncoder enc(img, 0, 0x31);
  for (bus::CanFrame f; enc.next(f);) image_frames.push_back(f);
  std::array<bus::CanFrame, 7> lf{};
  const std::size_t nl = proto::encode_detection_list(list, 0, 0x31, lf);
  list_frames.assign(lf.begin(), lf.begin() + static_cast<std::ptrdiff_t>(nl));

  // A CANopen client on the sensor bus: each 100 ms an expedited upload (1018h sub 2), a
  // segmented one (storage.directory, 18 bytes), live figures, a configuration write refused
  // (locked, then moving after the unlock), the unlock, and an NMT start.
  auto sdo = [](std::initializer_list<std::uint8_t> bytes) {
    bus::CanFrame f = canopen::make_frame(canopen::kSdoRxBase + 5, 8);
    std::size_t i = 0;
    for (std::uint8_t b : bytes) f.data[i++] = b;
    return f;
  };
  const std::vector<bus::CanFrame> canopen_requests = {
      sdo({0x40, 0x18, 0x10, 0x02}),
      sdo({0x40, 0x0A, 0x20, 0x02}),
      sdo({0x60}),
      sdo({0x70}),
      sdo({0x60}),
      sdo({0x40, 0x00, 0x21, 0x01}),
      sdo({0x23, 0x10, 0x20, 0x02, 7, 0, 0, 0}),  // canopen.node_id: locked or moving
      sdo({0x23, 0x00, 0x2F, 0x01, 0x6F, 0x70, 0x65, 0x6E}),
      sdo({0x23, 0x10, 0x20, 0x02, 7, 0, 0, 0}),
  };
  bus::CanFrame nmt_start = canopen::make_frame(canopen::kNmtCobId, 2);
  nmt_start.data[0] = 0x01;
  nmt_start.data[1] = 5;
  std::uint64_t sdo_responses = 0, sdo_refusals = 0;
  // CANopen sensors: an inclinometer's TPDO (2 deg nose up, level across) every 20 ms, a
  // distance sensor's (1.8 m) every 100 ms, both heartbeats (operational) every 100 ms.
  bus::CanFrame inclination = canopen::make_frame(canopen::kTpdo1Base + 40, 4);
  inclination.data[0] = 200;
  bus::CanFrame range = canopen::make_frame(canopen::kTpdo1Base + 41, 4);
  range.data[0] = 0x08;  // 1800 mm
  range.data[1] = 0x07;
  bus::CanFrame beat40 = canopen::make_frame(canopen::kHeartbeatBase + 40, 1);
  beat40.data[0] = 0x05;
  bus::CanFrame beat41 = beat40;
  beat41.id = canopen::kHeartbeatBase + 41;

  std::uint8_t seq = 0;
  auto run = [&](int cycles) {
    tractor.heading_rad = 0.0;  // the course of cycle k, set before its frames are sent
    rig.run(
        cycles,
        [&](int k) {
          if (k % 10 == 0) {
            for (std::uint8_t s = 0; s < 2; ++s) {
              proto::UltrasonicFrame u;
              u.sensor = s;
              u.sequence = seq;
              u.status = proto::UltrasonicStatus::kEcho;
              u.range_mm = static_cast<std::uint16_t>(1500 + 100 * (k % 7));
              sensor.inject(proto::encode_ultrasonic_frame(u, 0x32));
            }
            ++seq;
          }
          if (k % 4 == 0) {
            for (bus::CanFrame f : scan) {
              f.data[1] = seq;  // a new scan sequence
              sensor.inject(f);
            }
          }
          if (k % 20 == 0) {
            for (bus::CanFrame f : image_frames) {
              f.data[1] = seq;
              sensor.inject(f);
            }
          }
          if (k % 10 == 5) {
            for (bus::CanFrame f : list_frames) {
              f.data[1] = seq;
              sensor.inject(f);
            }
          }
          if (k % 10 == 7) {
            for (const bus::CanFrame& f : canopen_requests) sensor.inject(f);
            sensor.inject(nmt_start);
            sensor.inject(range);
            sensor.inject(beat40);
            sensor.inject(beat41);
          }
          if (k % 2 == 0) sensor.inject(inclination);
        },
        [&](int k) {
          tractor.heading_rad = 0.3 * std::sin((k + 1) * 0.01);
          for (std::size_t i = 0; i < sensor.sent_count(); ++i) {
            const bus::CanFrame& f = sensor.sent(i);
            if (f.id != canopen::kSdoTxBase + 5) continue;
            ++sdo_responses;
            if (f.data[0] == 0x80) ++sdo_refusals;
          }
          sensor.clear_sent();
        });
  };
  // 5 s warm-up, then 20 s counted (2.5 s and 2.5 s under ASan, where a cycle costs ~90 ms).
  const int warm_up = fg::testing::sanitizer_scaled(500, 2);
  const int counted = fg::testing::sanitizer_scaled(2'000, 8);
  run(warm_up);
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  run(counted);
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  // Most of what was sent was mapped (scans every 4 cycles, images every 20, lists every 10,
  // two ultrasonic readings every 10; the first half second has no valid pose): 64-80 %.
  const auto total = static_cast<std::uint64_t>(warm_up + counted);
  EXPECT_GT(daemon.counters().lidar_scans_mapped.value(), total / 4 * 64 / 100);
  EXPECT_GT(daemon.counters().camera_images_mapped.value(), total / 20 * 64 / 100);
  EXPECT_GT(daemon.counters().camera_lists_mapped.value(), total / 10 * 72 / 100);
  // Two ultrasonic readings and a CANopen distance every 10 cycles.
  EXPECT_GT(daemon.counters().range_readings_mapped.value(), total * 3 / 10 * 80 / 100);
  EXPECT_EQ(daemon.counters().canopen_pdos_used.value(), total / 2 + total / 10);
  EXPECT_FALSE(daemon.canopen_sensors()->nodes().any_lost());
  EXPECT_EQ(daemon.counters().sensor_rx_malformed.value(), 0u);
  // Every request answered; the two configuration writes refused (locked or moving).
  const std::uint64_t rounds = static_cast<std::uint64_t>(warm_up + counted) / 10;
  EXPECT_EQ(sdo_responses, rounds * 9);  // one per request (the NMT command has none)
  EXPECT_EQ(sdo_refusals, rounds * 2);
  EXPECT_EQ(daemon.canopen()->state(), canopen::NmtState::kOperational);
  EXPECT_EQ(daemon.config_objects()->writes_accepted(), 0u);
}

/// Lets the tractor "inject" onto a real bus by sending from a peer port.
struct SendingPeer {
  bus::CanPort& port;
  bool inject(const bus::CanFrame& f) { return port.send(f); }
};

TEST(AllocationCount, RealExecutiveOnRealPortsAllocatesNothing) {
  // The production loop as main() runs it: run_executive on the steady clock, the daemon on a
  // real udp_multicast port with the coverage store's writer thread persisting every change,
  // a peer port driving the tractor and draining what the ECU sends.
  if (!bus::testing::isolation_failure().empty()) {
    if (bus::testing::isolation_required()) FAIL() << bus::testing::isolation_failure();
    GTEST_SKIP() << "cannot isolate the network: " << bus::testing::isolation_failure();
  }
  core::SteadyClock clock;
  std::string error;
  const bus::CanFilter extended_only{0, 0, true};
  auto isobus = bus::UdpMulticastPort::open(0xEF4AA302u, 43113, &extended_only, 1, clock, error);
  ASSERT_NE(isobus, nullptr) << error;
  auto peer = bus::UdpMulticastPort::open(0xEF4AA302u, 43113, nullptr, 0, clock, error);
  ASSERT_NE(peer, nullptr) << error;
  Config config = default_config();
  testing::configure_sources(config);
  Daemon daemon(config, *isobus, nullptr, clock);
  char dir_template[] = "/tmp/fieldgrid-alloc-XXXXXX";
  ASSERT_NE(mkdtemp(dir_template), nullptr);
  io::PosixFileOps files;
  io::CoverageStore::Config sc = io::store_config_for(default_config().global_map, dir_template);
  sc.snapshot_interval_us = 1'000'000;  // a snapshot inside the counted window too
  io::CoverageStore store(sc, files, clock);
  store.restore();
  ASSERT_TRUE(io::load_map(daemon.coverage(), store));
  io::StoreChangeSink sink(store);
  daemon.attach_store(&store, &sink);
  ASSERT_TRUE(store.start());
  testing::Tractor tractor;
  testing::Navigation nav;
  SendingPeer sender{*peer};
  bus::CanFrame garbage = proto::encode_wbsd({}, 0xF0);
  garbage.len = 3;
  std::uint32_t heartbeats = 0;
  int cycles = 0;
  volatile std::sig_atomic_t stop = 0;
  daemon.start(clock.now_us());
  const CycleStats stats = run_executive(daemon, clock, 10'000, stop, [&] {
    ++cycles;
    if (cycles == 60) {  // claimed by now (<= 153 ms + 250 ms): count from here on
      fg::testing::allocations_reset();
      fg::testing::allocations_arm(true);
    }
    tractor.sections_on = (cycles / 50) % 2 ? 0xFF : 0x0F;
    if (cycles % 10 == 0) {
      nav.tick(sender, tractor, 0);
      tractor.tick(sender, 100'000);
    }
    if (cycles % 7 == 0) peer->send(garbage);
    bus::CanFrame f;
    while (peer->receive(f)) heartbeats += j1939::decode_id(f.id).pgn == j1939::kPgnHeartbeat;
    if (cycles == 260) stop = 1;
  });
  fg::testing::allocations_arm(false);
  store.stop();
  EXPECT_EQ(fg::testing::allocations(), 0);
  std::filesystem::remove_all(dir_template);
  EXPECT_GE(store.counters().snapshots, 2u);  // periodic + final
  EXPECT_GT(store.counters().records_written, 100u);
  EXPECT_TRUE(daemon.claimer().claimed());
  EXPECT_GT(heartbeats, 15u);
  EXPECT_GT(daemon.coverage().processed_area_m2(), 40.0);  // ~26 steps of 0.4 m, 6-12 m wide
  EXPECT_GT(daemon.counters().rx_malformed.value(), 20u);
  // The 26 fixes reached the filter, stamped by the kernel. Under ASan on a loaded host a cycle
  // takes far more than its 10 ms while the tractor counts its time in cycles, so speed goes
  // stale and fixes are gated or come while the pose is invalid: count every fix the filter saw.
  const pose::Ekf::Counters& ec = daemon.estimator().counters();
  EXPECT_GT(ec.gnss_updates.value() + ec.gnss_gated.value() + ec.gnss_while_invalid.value() +
                ec.gnss_below_threshold.value() + ec.gnss_no_quality.value(),
            15u);
  // Uninstrumented, cycles keep their time and the fixes must be used, not just seen.
  if (!fg::testing::kSanitized) {
    EXPECT_GT(ec.gnss_updates.value(), 15u);
  }
  EXPECT_EQ(stats.cycle.runs, 260u);
}

// The daemon shown on a VT while it drives: the view, the picture and the client's commands
// every cycle (the scripted VT's own containers are outside the counted span).
TEST(AllocationCount, ShownOnAVtWhileDrivingAllocatesNothing) {
  using Port = isobus::testing::Port;
  testing::DaemonRig<Port> rig(testing::no_gnss_config());
  const std::vector<std::uint8_t> file = isobus::testing::pool_file(3000, 8, 16);
  isobus::PoolFile pool;
  ASSERT_EQ(isobus::parse_pool_file(file.data(), file.size(), pool), isobus::PoolFileError::kOk);
  rig.daemon().attach_vt(pool);
  isobus::testing::FakeVt vt;
  vt.ecu_in = &rig.isobus;
  vt.ecu = 128;
  rig.start();
  core::TimeUs next_status = 0;
  bool counting = false;
  auto cycles = [&](int n) {
    rig.run(
        n,
        [&](int) {
          const core::TimeUs now = rig.clock.now_us();
          if (now >= next_status) {
            vt.status();
            next_status = now + 1'000'000;
          }
          vt.tp.poll(now, vt.tp_out);
          for (std::size_t i = 0; i < vt.tp_out.sent_count(); ++i) rig.isobus.inject(vt.tp_out.sent(i));
          vt.tp_out.clear_sent();
          fg::testing::allocations_arm(counting);
        },
        [&](int) {
          fg::testing::allocations_arm(false);
          vt.hear(rig.isobus, rig.clock.now_us());
        });
  };
  cycles(400);  // connected, the pool uploaded, driving
  ASSERT_EQ(rig.daemon().vt()->client().state(), isobus::VtClient::State::kConnected);
  fg::testing::allocations_reset();
  counting = true;
  cycles(500);  // 5 s of driving: numbers, sections and the picture change
  counting = false;
  EXPECT_EQ(fg::testing::allocations(), 0);
  EXPECT_GT(rig.daemon().vt()->client().counters().commands_sent.value(), 50u);
  EXPECT_EQ(rig.daemon().vt()->client().counters().response_timeouts.value(), 0u);
}

}  // namespace
}  // namespace fg::app
