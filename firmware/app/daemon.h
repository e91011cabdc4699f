// The daemon's cycle: drain the buses, update the pose, map the implement footprint and the
// LiDAR scans, publish.
// Everything is allocated in the constructor; cycle() allocates nothing and its cost is
// bounded by the per-stage limits below.
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "app/anchor_gate.h"
#include "app/config.h"
#include "app/metered_port.h"
#include "app/source_latch.h"
#include "app/source_selector.h"
#include "bus/bus_load.h"
#include "bus/can_port.h"
#include "core/clock.h"
#include "core/counter.h"
#include "gpio/panel.h"
#include "grid/coverage_map.h"
#include "grid/coverage_prior.h"
#include "grid/semantic_grid.h"
#include "io/coverage_store.h"
#include "ism/implement/implement_footprint.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/lidar/lidar_planar.h"
#include "ism/camera/camera_bbox.h"
#include "ism/camera/camera_contradicting.h"
#include "ism/camera/camera_ipm.h"
#include "ism/patch_set.h"
#include "ism/ultrasonic/ultrasonic_ipf.h"
#include "proto/camera_frames.h"
#include "j1939/address_claimer.h"
#include "j1939/diagnostics.h"
#include "j1939/heartbeat.h"
#include "j1939/request.h"
#include "j1939/transport.h"
#include "pose/ekf.h"
#include "pose/pose.h"
#include "proto/fast_packet.h"
#include "proto/lidar_frames.h"
#include "proto/messages.h"
#include "proto/navigation.h"
#include "sensor/camera_frame.h"
#include "sensor/lidar_scan.h"
#include "sensor/range_reading.h"
#include "summary/publisher.h"
#include "summary/tile_view.h"

namespace fg::app {

enum class Stage : std::uint8_t { kReceive, kPose, kMap, kPublish, kCount };
const char* stage_name(Stage s);

/// Elapsed time of one stage (PX4 perf-counter style). Constant time to update.
struct StageStats {
  core::TimeUs last_us = 0;
  core::TimeUs max_us = 0;
  core::TimeUs total_us = 0;
  std::uint64_t runs = 0;
  void record(core::TimeUs elapsed_us) {
    last_us = elapsed_us;
    max_us = elapsed_us > max_us ? elapsed_us : max_us;
    total_us += elapsed_us;
    ++runs;
  }
};

struct DaemonCounters {
  core::Counter rx_malformed;       ///< known PGN, wrong length or out-of-range value
  core::Counter rx_not_available;   ///< known PGN, used value flagged error / not available
  core::Counter rx_unknown_pgn;     ///< PGNs (and 11-bit frames) the daemon does not use
  core::Counter rx_foreign_source;  ///< a used PGN from a node other than its group's source
  core::Counter rx_unclaimed_source;  ///< ... from an address no node has claimed (learning)
  core::Counter rx_address_violations;  ///< frames from our own source address (another node)
  core::Counter rx_budget_hits;     ///< drains that stopped at the per-cycle frame limit
  core::Counter sensor_rx_frames;   ///< frames on the sensor bus (no sensor ISMs yet)
  core::Counter deadline_overruns;  ///< cycles that ended after the next one was due
  core::Counter tx_dropped;         ///< publications the port refused
  core::Counter steps_coalesced;    ///< sweeps merged because a cycle had too many
  core::Counter sensor_rx_malformed;  ///< sensor frames that are not valid scan frames
  core::Counter lidar_scans_mapped;   ///< scans fused into the grid
  core::Counter lidar_scans_dropped;  ///< scans replaced before mapping or taken without a pose
  core::Counter range_readings_mapped;   ///< ultrasonic / IR readings fused into the grid
  core::Counter range_readings_dropped;  ///< over the per-cycle limit or without a pose
  core::Counter camera_images_mapped;    ///< label images through the IPM (and contradicting IPM)
  core::Counter camera_lists_mapped;     ///< detection lists through the blob ISM
  core::Counter camera_dropped;          ///< images / lists replaced before mapping or without a pose
  core::Counter tp_messages_ignored;     ///< transport messages to us that we do not consume
};

/// DM1 faults, in registration order (docs/summaries.md).
enum class Fault : std::uint8_t {
  kSpeedMissing, kHeadingMissing, kProcessDataMissing, kLidarMissing, kCameraMissing,
  kUltrasonicMissing, kPoseLost, kDeadlineOverrun, kStorage,
  kSourceConflict,     ///< two nodes qualify as the source of an input: neither is used
  kInputErratic,       ///< an input's source sent values it cannot have measured
  kOdometryDisagrees,  ///< a speed sensor or the heading disagreed with GNSS or each other
  kMapNotAnchored,     ///< working while the global map has no anchor (coverage held/dropped)
  kAddressViolation,   ///< another node uses our source address (ISO 11783-5: SPN 2000 + SA)
  // What the store found or lost (this run: active; earlier runs: DM2 until a DM3 clears it).
  kSnapshotSetAside, kJournalDamaged, kDatumSetAside, kFinalSaveFailed, kStateDirLost,
  kCount
};

class Daemon {
 public:
  /// Frames drained per port and cycle: bounds the receive stage (and the pose stage, which
  /// consumes at most one input event per frame).
  static constexpr int kMaxRxFramesPerCycle = 64;
  /// Footprint sweeps per cycle: bounds the map stage. A cycle sweeps once at its end and once
  /// at each section change it received; under a flood of changes, later sweeps are merged
  /// into the last one (counted).
  static constexpr int kMaxSweepsPerCycle = 8;
  /// Ultrasonic / IR readings mapped per cycle (each one patch of <= particles + cone cells):
  /// 16 sensors at 10 Hz send ~2 a cycle; more in one cycle are dropped and counted.
  static constexpr int kMaxRangeReadingsPerCycle = 16;
  /// Steps the anchor gate hands on to the global map per cycle (one or two in steady state;
  /// more after a hold, which drains at this rate: 4096 held steps in 2.6 s).
  static constexpr std::size_t kMaxCommitsPerCycle = 16;

  /// `sensor` may be null. The clock measures stage times (a FakeClock in tests).
  Daemon(const Config& config, bus::CanPort& isobus, bus::CanPort* sensor,
         const core::Clock& clock);

  /// Lets the cycle drive the store's bounded resync and report its faults (nullptr: none).
  /// `sink` (the store's change sink) is told every coverage change after the tile view.
  /// Start-up use.
  void attach_store(io::CoverageStore* store, grid::CoverageChangeSink* sink) {
    store_ = store;
    tile_view_->chain(sink);
  }
  /// The store's fault record of earlier runs (RestoreReport::recorded_faults): the previously
  /// active DTCs of DM2, until a DM3 clears them. Start-up use.
  void load_storage_history(const io::CoverageStore::FaultCounts& recorded);
  /// GPIO (gpio.enabled; nullptr: none): the work switch gates the sections, the LED shows the
  /// state, the watchdog line toggles once a cycle. Start-up use; `panel` outlives the daemon.
  void attach_gpio(gpio::Panel* panel) { gpio_ = panel; }
  /// Starts the address claim. Call once before the first cycle.
  void start(core::TimeUs now_us);
  /// One executive cycle at time `now_us`. No allocation; bounded cost.
  void cycle(core::TimeUs now_us);
  /// Counts one deadline overrun (the executive measures the whole cycle).
  void count_overrun() {
    counters_.deadline_overruns.inc();
    overrun_pending_ = true;
  }

  const j1939::AddressClaimer& claimer() const { return claimer_; }
  const grid::CoverageMap& coverage() const { return coverage_; }
  grid::CoverageMap& coverage() { return coverage_; }
  const grid::SemanticGrid& local_grid() const { return local_; }
  /// Index of the processed-area layer in local_grid().
  int processed_layer() const { return processed_layer_; }
  const pose::Ekf& estimator() const { return ekf_; }
  const ism::ImplementFootprint& footprint() const { return footprint_; }
  /// What stands between the footprint's steps and the global map (docs/reliability.md).
  const AnchorGate& anchor_gate() const { return gate_; }
  const DaemonCounters& counters() const { return counters_; }
  const StageStats& stage(Stage s) const { return stages_[static_cast<std::size_t>(s)]; }
  /// Sections reported working by fresh process data (bit i = section i+1); stale = none, and
  /// none while an attached work switch reads raised.
  std::uint16_t sections_on(core::TimeUs now_us) const;
  bool mapping_active() const { return mapping_active_; }
  const bus::CanPort& isobus() const { return isobus_; }
  /// The downward LiDAR ISM, null unless lidar.enabled with mounting "downward".
  const ism::DownwardLidarIsm* lidar() const { return lidar_.get(); }
  /// The planar LiDAR ISM, null unless lidar.enabled with mounting "planar".
  const ism::PlanarLidarIsm* planar_lidar() const { return planar_.get(); }
  /// The camera ISMs, null unless camera.enabled (detections / contradicting as configured).
  const ism::IpmIsm* camera_ipm() const { return ipm_.get(); }
  const ism::BboxIsm* camera_bbox() const { return bbox_.get(); }
  const ism::ContradictingIpmIsm* camera_contradicting() const { return contradicting_.get(); }
  /// Input frames whose value their sender cannot have measured after its previous one, of
  /// every group (dropped, or for speed kept and counted: source_selector.h).
  std::uint64_t rx_implausible() const;
  const SourceSelector& speed_sources() const { return speed_sources_; }
  const SourceSelector& navigation_sources() const { return navigation_sources_; }
  const SourceSelector& gnss_sources() const { return gnss_sources_; }
  const SourceSelector& implement_sources() const { return implement_sources_; }
  /// The ultrasonic ISM, null unless ultrasonic.enabled.
  const ism::UltrasonicIpfIsm* ultrasonic() const { return ultrasonic_.get(); }
  const bus::CanPort* sensor() const { return sensor_; }
  const summary::TileView& tile_view() const { return *tile_view_; }
  const summary::Publisher& publisher() const { return *publisher_; }
  const j1939::TransportProtocol& transport() const { return *transport_; }
  const j1939::FaultTable& faults() const { return faults_; }
  const bus::BusLoadMeter& bus_load() const { return load_; }
  /// Whether summaries are held back by the bus-load budget at the moment.
  bool throttled() const { return throttled_; }

 private:
  /// A decoded input, queued by the receive stage and consumed in arrival order by the pose
  /// stage, so that a section switch and a pose step are applied in the order they happened.
  struct Input {
    enum class Kind : std::uint8_t {
      kWheel, kGround, kMachineSpeed, kHeading, kRateOfTurn, kAttitude, kPositionRapid,
      kGnssPosition, kSections
    } kind;
    core::TimeUs t_us;  ///< receive time (kernel stamp), in arrival order
    proto::WheelBasedSpeedDistance wheel;
    proto::GroundBasedSpeedDistance ground;
    proto::MachineSelectedSpeed mss;
    double heading_rad;
    proto::RateOfTurn rate;
    proto::Attitude attitude;
    proto::PositionRapid rapid;
    proto::GnssPosition gnss;
    std::uint16_t sections;
  };
  /// One sweep end for the map stage's local sweep: where the machine was (odom) and what was
  /// working up to there; `valid` false = the pose was lost (the footprint restarts). The same
  /// step goes to the anchor gate for the global map.
  struct Step {
    pose::Pose2 local;
    std::uint16_t sections;
    bool valid;
  };

  void receive(core::TimeUs now_us);
  void handle_sensor(const bus::CanFrame& frame, core::TimeUs now_us);
  void map_lidar();
  void handle_isobus(const bus::CanFrame& frame, core::TimeUs now_us);
  using Plausible = bool (*)(const SourceSelector::Sample&, const SourceSelector::Sample&, double);
  /// Whether a frame of `group` from `id.source` is used (SourceSelector::offer with the NAME the
  /// address claim table holds for it); counts what is not. Constant time.
  bool from_source(SourceSelector& group, const j1939::Id& id, std::size_t slot, bool key,
                   const SourceSelector::Sample* sample, Plausible check, core::TimeUs now_us,
                   bool drop_implausible = true);
  /// Receive time of `frame` for the pose stage: its kernel stamp, not after `now_us` and not
  /// before the previous input (inputs stay in order).
  core::TimeUs input_time(const bus::CanFrame& frame, core::TimeUs now_us);
  void update_pose(core::TimeUs now_us);
  /// Queues a sweep end at `t_us` (not before the previous one) with the sections working up
  /// to it, or a pose break when the estimator is not valid; both also go to the anchor gate.
  void push_step(core::TimeUs t_us, std::uint16_t sections);
  /// map->odom for the global map: the filter's (map frame) or the identity (odom frame).
  pose::Transform2 map_from_odom(bool& valid) const;
  /// Total width of the sections set in `sections` (m).
  double working_width_m(std::uint16_t sections) const;
  /// A sensor's pose at time `t_us`: base_link in odom predicted to `t_us`, its covariance from
  /// map (GNSS-bounded) when anchored. Pose stage only (the filter has not passed `t_us`).
  pose::PoseEstimate sensor_pose(core::TimeUs t_us) const;
  /// Takes the poses of the pending scan and readings measured before `t_us` (all when
  /// `t_us` is the end of the stage).
  void capture_sensor_poses(core::TimeUs t_us);
  void map_range_readings();
  void map_camera();
  /// Resets the patches of `set`, inserts with `insert(set)`, fuses them.
  template <typename Insert>
  void fuse_patches(const ism::PatchSet& set, bool distinct_cells, Insert&& insert);
  void map(core::TimeUs now_us);
  void publish(core::TimeUs now_us);
  void send(const bus::CanFrame& frame);
  void fuse(const grid::IsmPatch& patch);
  /// Request (0xEA00), Proprietary A command (0xEF00) or transport frame. Receive stage.
  void handle_network(const j1939::Id& id, const bus::CanFrame& frame, core::TimeUs now_us);
  void answer_requests(core::TimeUs now_us, std::uint8_t sa);
  /// Sends our message of `pgn` (0xFF10 .. 0xFF16, DM1) now. False for other PGNs.
  bool send_message(std::uint32_t pgn, core::TimeUs now_us, std::uint8_t sa);
  void send_diagnostics(std::uint8_t sa);
  void send_bus_health(std::uint8_t sa);
  void send_cycle_health(core::TimeUs now_us, std::uint8_t sa);
  void send_section_hints(std::uint8_t sa);
  void send_machine_pose(std::uint8_t sa);
  void send_layer_stats(std::uint8_t sa);
  void send_map_integrity(core::TimeUs now_us, std::uint8_t sa);
  void send_input_trust(std::uint8_t sa);
  void send_dm1(core::TimeUs now_us, std::uint8_t sa);
  /// DM2 (previously active DTCs), on request; by BAM when it needs more than one frame.
  void send_dm2(core::TimeUs now_us, std::uint8_t sa);
  /// DM3: clears the previously active DTCs, in the table and in the store's record.
  void clear_previous_faults();
  void update_faults(core::TimeUs now_us);
  /// Status LED pattern and watchdog kick (gpio_ attached). End of the cycle.
  void show_state(core::TimeUs now_us);
  /// Tile view, subscriptions and the transport, within the bus-load budget.
  void publish_summaries(core::TimeUs now_us);

  Config config_;
  bus::BusLoadMeter load_;
  MeteredPort isobus_;  ///< the ISOBUS port, metered
  bus::CanPort* sensor_;
  const core::Clock& clock_;
  j1939::AddressClaimer claimer_;
  j1939::Heartbeat heartbeat_;
  std::uint8_t heartbeat_address_ = 0xFE;
  // One node per input group (docs/reliability.md, "Sources").
  SourceSelector speed_sources_;       ///< WBSD (key), GBSD, MSS
  SourceSelector navigation_sources_;  ///< heading (key), rate of turn, attitude
  SourceSelector gnss_sources_;        ///< 129025, 129029
  SourceSelector implement_sources_;   ///< process data work states
  proto::FastPacketAssembler fast_packets_;  ///< 129029 reassembly
  proto::FastPacketMessage fast_packet_;
  pose::Ekf ekf_;
  core::TimeUs last_input_us_ = 0;
  core::TimeUs last_speed_us_ = 0;  ///< latest speed input: sweeps end there (no extrapolation)
  core::TimeUs last_step_us_ = 0;
  pose::Pose2 last_step_pose_{};  ///< odom pose of the latest valid step
  bool last_step_valid_ = false;
  grid::SemanticGrid local_;
  grid::CoverageMap coverage_;
  int processed_layer_;
  grid::CoveragePrior processed_prior_;
  ism::ImplementFootprint footprint_;
  AnchorGate gate_;
  io::CoverageStore* store_ = nullptr;
  gpio::Panel* gpio_ = nullptr;
  bool datum_handed_ = false;  ///< the map origin went to the store
  // LiDAR (lidar.enabled): scans assembled in the receive stage, one pending scan mapped in
  // the map stage with one patch per mapped layer.
  std::unique_ptr<ism::DownwardLidarIsm> lidar_;
  std::unique_ptr<ism::PlanarLidarIsm> planar_;
  proto::LidarScanAssembler lidar_assembler_;
  SourceLatch lidar_source_;
  std::unique_ptr<sensor::LidarScan> pending_scan_;
  bool scan_pending_ = false;
  core::TimeUs scan_time_us_ = 0;    ///< receive time of the frame that completed the scan
  bool scan_pose_needed_ = false;    ///< pose stage: capture the pose at scan_time_us_
  pose::PoseEstimate scan_pose_;
  // Ultrasonic / IR (ultrasonic.enabled): readings of this cycle with their poses.
  struct PendingReading {
    sensor::RangeReading reading;
    bool pose_needed;
    pose::PoseEstimate pose;
  };
  std::unique_ptr<ism::UltrasonicIpfIsm> ultrasonic_;
  proto::UltrasonicReceiver ultrasonic_receiver_;
  SourceLatch ultrasonic_source_;
  std::unique_ptr<grid::IsmPatch> ultrasonic_patch_;
  std::array<PendingReading, kMaxRangeReadingsPerCycle> readings_{};
  int reading_count_ = 0;
  // Camera (camera.enabled): the latest label image and detection list, each mapped once with
  // the pose at its receive time. Patches are shared per layer with the LiDAR (lidar_patches_):
  // the ISMs run one after the other in the map stage.
  struct PendingCamera {
    bool pending = false;
    bool pose_needed = false;
    core::TimeUs t_us = 0;
    pose::PoseEstimate pose;
  };
  std::unique_ptr<ism::IpmIsm> ipm_;
  std::unique_ptr<ism::BboxIsm> bbox_;
  std::unique_ptr<ism::ContradictingIpmIsm> contradicting_;
  proto::LabelImageAssembler label_assembler_;
  proto::DetectionAssembler detection_assembler_;
  SourceLatch camera_source_;
  std::unique_ptr<sensor::LabelImage> image_;
  std::unique_ptr<sensor::DetectionList> detections_;
  PendingCamera image_state_;
  PendingCamera list_state_;
  ism::PatchSet ipm_patch_set_{};
  ism::PatchSet bbox_patch_set_{};
  ism::PatchSet contradicting_patch_set_{};
  std::array<std::unique_ptr<grid::IsmPatch>, grid::kMaxLayers> lidar_patches_{};
  ism::PatchSet lidar_patch_set_{};
  std::array<Input, kMaxRxFramesPerCycle> inputs_{};
  int input_count_ = 0;
  std::array<Step, kMaxSweepsPerCycle> steps_{};
  int step_count_ = 0;
  bool pose_valid_ = false;
  std::uint16_t sections_on_ = 0;
  core::TimeUs sections_at_us_ = 0;
  bool have_sections_ = false;
  bool mapping_active_ = false;
  core::TimeUs next_status_us_ = 0;
  core::TimeUs next_diagnostics_us_ = 0;
  // Network services and summaries (docs/summaries.md).
  std::unique_ptr<j1939::TransportProtocol> transport_;
  std::unique_ptr<summary::TileView> tile_view_;
  std::unique_ptr<summary::Publisher> publisher_;
  j1939::RequestQueue requests_;
  j1939::RequestAnswerLimiter request_limiter_;  ///< answers within the bus budget
  j1939::FaultTable faults_;
  j1939::DmScheduler dm1_schedule_;
  std::array<std::size_t, static_cast<std::size_t>(Fault::kCount)> fault_index_{};
  bus::TokenBucket tile_budget_;
  std::uint32_t tile_rate_bps_;  ///< the budget minus the periodic messages
  bool throttled_ = false;
  int view_layer_ = 0;  ///< local layer whose changed tiles the tile view drains next
  bool publisher_datum_set_ = false;
  core::TimeUs started_us_ = 0;
  core::TimeUs last_heading_us_ = 0;
  core::TimeUs last_lidar_us_ = 0;
  core::TimeUs last_camera_us_ = 0;
  core::TimeUs last_ultrasonic_us_ = 0;
  core::TimeUs last_overrun_us_ = 0;
  bool overrun_pending_ = false;
  double dropped_m2_seen_ = 0.0;     ///< the gate's dropped area at the last fault update
  core::TimeUs last_drop_us_ = 0;    ///< when it last grew
  double last_speed_mps_ = 0.0;
  bool have_global_ = false;
  pose::Pose2 last_global_{};
  core::TimeUs next_hints_us_ = 0;
  core::TimeUs next_pose_us_ = 0;
  core::TimeUs next_layer_stats_us_ = 0;
  core::TimeUs period_cycle_sum_us_ = 0;  ///< cycle times since the last cycle health
  core::TimeUs period_cycle_max_us_ = 0;
  std::uint32_t period_cycles_ = 0;
  std::array<std::uint16_t, grid::kMaxLayers> patches_fused_{};
  DaemonCounters counters_;
  std::array<StageStats, static_cast<std::size_t>(Stage::kCount)> stages_{};
};

}  // namespace fg::app
