// The maximum configured load (docs/performance.md, "Maximum configured load") fed to the real
// daemon: an app::Daemon built from firmware/bench/max_load.toml on fake ISOBUS and sensor ports,
// simulated time in 10 ms cycles (a fake clock: the cycle time the daemon is given and every
// frame's receive stamp), the stage times measured by the daemon itself on the steady clock.
// Every input is a wire frame from the product's own encoders (firmware/proto), so the receive
// stage decodes and assembles as on a machine:
//   ISOBUS   the tractor + implement and the navigation node of the daemon tests
//            (app/sim_nodes_test_support.h: 100 ms of frames every 10th cycle, all 8 sections
//            on, 4 m/s north, GNSS once a second); a gateway at 0x26 that subscribes by a
//            Request for PGN 0xEF00 once the ECU has claimed, renews every 3 s and answers the
//            transport (its own j1939::TransportProtocol); foreign frames (other nodes' PGNs,
//            used PGNs from nodes that are not the configured sources, other nodes' proprietary
//            traffic) filling the receive budget to Daemon::kMaxRxFramesPerCycle every cycle.
//   sensor   LiDAR scans at 50 Hz (the Fig. 3 scanner over crop rows: bench/workloads.h,
//            lidar_drive(), 29 frames each), label images at 5 Hz (160 x 120 rendered from the
//            configured camera over the same rows with a person and a post; each image's
//            frames spread over the 20 cycles it takes), detection lists of 32 at 10 Hz
//            (7 frames), one reading of each of the 16 ultrasonic sensors at 10 Hz.
// Phases are aligned by default: every cycle k with k % 20 == 0 (counted from start()) completes
// a scan, an image, a detection list and 16 readings, and gets the ISOBUS nodes' 100 ms of
// frames (a footprint sweep and a window scroll): the worst cycle, deterministically, 5 % of
// cycles. MaxLoad::kSpread gives each input a cycle of its own instead.
// The frames are prepared, and the driver's buffers allocated, in its constructor.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "app/config.h"
#include "app/daemon.h"
#include "app/sim_nodes_test_support.h"
#include "bus/can_frame.h"
#include "bus/fake_can_port.h"
#include "core/clock.h"
#include "j1939/transport.h"

namespace fg::bench {

/// What one cycle carried and what it cost.
struct MaxLoadCycle {
  int index = 0;              ///< cycles since start(), from 0
  std::int64_t cycle_ns = 0;  ///< Daemon::cycle, steady clock around the call
  std::int64_t cpu_ns = 0;    ///< the same, CPU time of the thread (preemption left out)
  /// The daemon's own stage times (receive, pose, map, publish; StageStats::last_us).
  std::array<core::TimeUs, static_cast<std::size_t>(app::Stage::kCount)> stage_us{};
  int fed_scans = 0;       ///< LiDAR scans completed by this cycle's frames
  int fed_images = 0;      ///< label images completed
  int fed_lists = 0;       ///< detection lists completed
  int fed_readings = 0;    ///< ultrasonic readings
  int scans = 0;           ///< LiDAR scans mapped in this cycle (daemon counters, before and after)
  int images = 0;          ///< label images mapped (their last band)
  int lists = 0;           ///< detection lists mapped
  int readings = 0;        ///< ultrasonic readings mapped
  bool deferred = false;   ///< the map budget left sensor steps to the next cycle
  int late_steps = 0;      ///< sensor steps that ended after the map budget
  bool nodes = false;      ///< the tractor, implement and navigation node sent this cycle
  int isobus_frames = 0;   ///< frames waiting on the ISOBUS port when the cycle ran
  int foreign_frames = 0;  ///< of those: foreign frames injected this cycle
  int sensor_frames = 0;   ///< frames waiting on the sensor port when the cycle ran
  bool sensor_backlog = false;  ///< sensor frames left for the next cycle (over the budget)

  /// A scan, an image, a detection list and all 16 readings arrived together.
  bool everything() const {
    return fed_scans > 0 && fed_images > 0 && fed_lists > 0 && fed_readings >= 16;
  }
};

/// The cycle (modulo its period) in which each input arrives: a scan completes in cycles k
/// with (k - scan) % MaxLoad::kScanPeriodCycles == 0, and so on. All 0: aligned, the worst case.
struct MaxLoadPhases {
  int scan = 0;
  int image = 0;
  int list = 0;
  int range = 0;
  int nodes = 0;
};

class MaxLoad {
 public:
  using Port = bus::BasicFakeCanPort<256, 256>;
  static constexpr core::TimeUs kCycleUs = 10'000;
  static constexpr int kScanPeriodCycles = 2;    ///< 50 Hz
  static constexpr int kImagePeriodCycles = 20;  ///< 5 Hz
  static constexpr int kListPeriodCycles = 10;   ///< 10 Hz
  static constexpr int kRangePeriodCycles = 10;  ///< each sensor at 10 Hz, all at once
  static constexpr int kNodePeriodCycles = 10;   ///< the ISOBUS nodes' 100 ms
  static constexpr int kAlignedPeriodCycles = 20;
  static constexpr int kRenewPeriodCycles = 300;  ///< the gateway renews every 3 s
  static constexpr int kDetections = 32;
  static constexpr std::uint8_t kGateway = 0x26;
  static constexpr std::uint8_t kLidarAddress = 0x30;
  static constexpr std::uint8_t kCameraAddress = 0x31;
  static constexpr std::uint8_t kUltrasonicAddress = 0x32;

  /// What was fed so far.
  struct Fed {
    std::uint64_t scans = 0;
    std::uint64_t images = 0;
    std::uint64_t lists = 0;
    std::uint64_t readings = 0;
    std::uint64_t sensor_frames = 0;
    std::uint64_t isobus_frames = 0;  ///< every frame injected on the ISOBUS port
    std::uint64_t foreign_frames = 0;
    std::uint64_t gateway_frames = 0;  ///< the gateway's request, renewals, CTS / EoMA
    std::uint64_t requests = 0;        ///< Request for 0xEF00 (the subscription)
    std::uint64_t renewals = 0;
    std::uint64_t to_gateway_frames = 0;  ///< the ECU's transport frames to the gateway
    std::uint64_t gateway_messages = 0;   ///< transport messages the gateway reassembled
    int first_gateway_message = -1;       ///< the cycle the first one completed
  };

  using Phases = MaxLoadPhases;
  /// Each input in a cycle of its own (scans in even cycles, the rest in odd ones): what each
  /// costs alone, and what spreading the work would give.
  static constexpr Phases kSpread{0, 7, 5, 3, 1};

  /// `config` as load_config() returns it for max_load.toml (any valid configuration with the
  /// LiDAR, camera and ultrasonic enabled works: the frames follow its geometry).
  /// `foreign_per_cycle` < 0: fill the receive budget; else at most that many a cycle.
  /// `stage_clock`: what the daemon measures its stages and map budget on (null: the steady
  /// clock; a clock that stands still in a cycle maps everything in the cycle it arrives, the
  /// same on any machine and build; a test clock that ticks per reading makes the map
  /// budget's decisions deterministic).
  explicit MaxLoad(const app::Config& config, int foreign_per_cycle = -1, Phases phases = {},
                   const core::Clock* stage_clock = nullptr);
  ~MaxLoad();
  MaxLoad(const MaxLoad&) = delete;
  MaxLoad& operator=(const MaxLoad&) = delete;

  /// Starts the daemon's address claim. Once, before the first cycle.
  void start();
  /// One 10 ms cycle: the clock moves, the nodes and sensors send, the daemon cycles, the
  /// gateway answers what the ECU sent.
  MaxLoadCycle cycle();

  const app::Daemon& daemon() const { return *daemon_; }
  const j1939::TransportProtocol& gateway() const { return *gateway_; }
  const Fed& fed() const { return fed_; }
  core::TimeUs now_us() const { return clock_.now_us(); }
  /// Frames of each label image the camera sends (they differ by the person's distance).
  const std::vector<int>& image_frame_counts() const { return image_frame_counts_; }
  int scan_frames() const { return static_cast<int>(scan_frames_.front().size()); }
  int list_frames() const { return static_cast<int>(list_frames_.size()); }

 private:
  /// Whether cycle k is one of an input with that period and phase.
  static bool due(int k, int period, int phase) {
    return ((k - phase) % period + period) % period == 0;
  }
  void feed_isobus(int k);
  void feed_sensors(int k);
  void exchange_with_gateway();
  bus::CanFrame foreign_frame();

  app::Config config_;
  int foreign_per_cycle_;
  Phases phases_;
  core::FakeClock clock_{10'000'000};
  core::SteadyClock stage_clock_;
  Port isobus_;
  Port sensor_;
  Port gateway_port_;
  std::unique_ptr<app::Daemon> daemon_;
  std::unique_ptr<j1939::TransportProtocol> gateway_;
  app::testing::Tractor tractor_;
  app::testing::Navigation nav_;
  Fed fed_;
  int k_ = 0;
  bool started_ = false;
  bool subscribed_ = false;
  int subscribed_at_ = 0;

  // Prepared frames (the sequence byte is set when sent).
  std::vector<std::vector<bus::CanFrame>> scan_frames_;   ///< the drive's scans, in turn
  std::vector<std::vector<bus::CanFrame>> image_frames_;  ///< the images, in turn
  std::vector<int> image_frame_counts_;
  std::vector<bus::CanFrame> list_frames_;
  std::vector<bus::CanFrame> foreign_;  ///< the foreign frames, sent round robin
  std::vector<bus::CanFrame> staging_;  ///< this cycle's sensor frames, before stamping
  std::size_t next_foreign_ = 0;
  std::uint8_t scan_seq_ = 0;
  std::uint8_t image_seq_ = 0;
  std::uint8_t list_seq_ = 0;
  std::uint8_t range_seq_ = 0;
  std::size_t image_ = 0;       ///< image being sent
  bool image_started_ = false;  ///< its first frames went out (the first image waits for a start)
};

/// Nearest-rank percentile `p` (0 < p <= 100) of `values` (sorted in place). 0 when empty.
std::int64_t percentile(std::vector<std::int64_t>& values, double p);

}  // namespace fg::bench
