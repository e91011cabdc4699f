// The daemon's cycle: receive (ISOBUS inputs and the sensor channels' frames), pose (the
// estimator and the footprint's steps), map (footprint and sensor ISMs), publish (every
// transmitted frame). The stages are their own classes; this one owns them and runs them in
// order, timing each. Everything is allocated in the constructor; cycle() allocates nothing
// and its cost is bounded by the per-stage limits.
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "app/anchor_gate.h"
#include "app/camera_channel.h"
#include "app/canopen_sensors.h"
#include "app/config.h"
#include "app/config_file.h"
#include "app/config_objects.h"
#include "app/cost_model.h"
#include "app/daemon_counters.h"
#include "app/fault_monitor.h"
#include "app/faults.h"
#include "app/ingest.h"
#include "app/lidar_channel.h"
#include "app/map_stage.h"
#include "app/metered_port.h"
#include "app/pose_stage.h"
#include "app/publications.h"
#include "app/sensor_channel.h"
#include "app/ultrasonic_channel.h"
#include "bus/bus_load.h"
#include "bus/can_port.h"
#include "bus/serial_port.h"
#include "canopen/node.h"
#include "core/clock.h"
#include "gpio/panel.h"
#include "io/coverage_store.h"
#include "j1939/address_claimer.h"

namespace fg::app {

class Daemon {
 public:
  /// Frames drained per port and cycle: bounds the receive stage (and the pose stage, which
  /// consumes at most one input event per frame).
  static constexpr int kMaxRxFramesPerCycle = Ingest::kMaxFramesPerCycle;
  static constexpr int kMaxSweepsPerCycle = PoseStage::kMaxStepsPerCycle;
  static constexpr std::size_t kMaxCommitsPerCycle = MapStage::kMaxCommitsPerCycle;

  /// `sensor` may be null. The clock measures stage times (a FakeClock in tests).
  Daemon(const Config& config, bus::CanPort& isobus, bus::CanPort* sensor,
         const core::Clock& clock);

  /// Lets the cycle drive the store's bounded resync and report its faults (nullptr: none).
  /// `sink` (the store's change sink) is told every coverage change after the tile view.
  /// Start-up use.
  void attach_store(io::CoverageStore* store, grid::CoverageChangeSink* sink);
  /// The tile store of [[global_map.layers]] (MapStage::attach_tiles). Start-up use.
  void attach_tiles(io::TileStore* store) { map_.attach_tiles(store); }
  /// Shows the ECU on the tractor's terminal (vt.enabled; docs/isobus-vt.md). Start-up use.
  void attach_vt(const isobus::PoolFile& pool) { publications_.attach_vt(pool); }
  const VtDisplay* vt() const { return publications_.vt(); }
  const TcDisplay* tc() const { return publications_.tc(); }
  io::GlobalMap* global_layers() { return map_.global_layers(); }
  const io::GlobalMap* global_layers() const { return map_.global_layers(); }
  /// The store's fault record of earlier runs (RestoreReport::recorded_faults): the previously
  /// active DTCs of DM2, until a DM3 clears them. Start-up use.
  void load_storage_history(const io::CoverageStore::FaultCounts& recorded) {
    faults_.load_storage_history(recorded);
  }
  /// GPIO (gpio.enabled; nullptr: none): the work switch gates the sections, the LED shows the
  /// state, the watchdog line toggles once a cycle. Start-up use; `panel` outlives the daemon.
  void attach_gpio(gpio::Panel* panel) {
    gpio_ = panel;
    pose_.attach_gpio(panel);
  }
  /// A serial GNSS receiver (--gnss; nullptr: none), opened by the caller: its NMEA 0183 is
  /// read in the receive stage, at most Ingest::kMaxSerialBytesPerCycle bytes a cycle in one
  /// non-blocking read, and it becomes the GNSS source (Ingest::use_serial_gnss). A read error
  /// or hang-up is counted and the port reopened, tried once every kGnssReopenIntervalUs.
  /// Start-up use; `port` outlives the daemon.
  void attach_gnss(bus::SerialPort* port) {
    gnss_ = port;
    if (port != nullptr) ingest_.use_serial_gnss();
  }
  static constexpr core::TimeUs kGnssReopenIntervalUs = 1'000'000;
  /// The file configuration writes over CANopen persist to (--config; nullptr: refused).
  /// Start-up use; `file` outlives the daemon.
  void attach_config_file(ConfigFile* file) {
    if (objects_) objects_->attach_file(file);
  }
  /// Starts the address claim (and the CANopen node: boot-up). Call once before the first
  /// cycle.
  void start(core::TimeUs now_us);
  /// One executive cycle at time `now_us`. No allocation; bounded cost.
  void cycle(core::TimeUs now_us);
  /// The patches and their counts (tests inject a patch that overflowed).
  GridWriter& grid_writer() { return map_.writer(); }
  /// Counts one deadline overrun (the executive measures the whole cycle).
  void count_overrun() {
    counters_.deadline_overruns.inc();
    faults_.count_overrun();
  }

  const j1939::AddressClaimer& claimer() const { return claimer_; }
  const grid::CoverageMap& coverage() const { return map_.coverage(); }
  grid::CoverageMap& coverage() { return map_.coverage(); }
  const grid::SemanticGrid& local_grid() const { return map_.local(); }
  /// Index of the processed-area layer in local_grid().
  int processed_layer() const { return map_.processed_layer(); }
  const pose::Ekf& estimator() const { return pose_.ekf(); }
  const ism::ImplementFootprint& footprint() const { return map_.footprint(); }
  /// What stands between the footprint's steps and the global map (docs/reliability.md).
  const AnchorGate& anchor_gate() const { return gate_; }
  const DaemonCounters& counters() const { return counters_; }
  const CostModel& costs() const { return costs_; }
  /// The longest time from a measurement to its last map step since start.
  core::TimeUs map_latency_worst_us() const { return map_.latency_worst_us(); }
  enum class Sensor : std::uint8_t { kLidar, kUltrasonic, kCamera };
  /// A sensor's map steps, measured beside the cost model's estimates (null: not configured).
  const MapStage::StepStats* map_steps(Sensor s) const {
    const SensorChannel* c = s == Sensor::kLidar ? lidar_.get()
                             : s == Sensor::kUltrasonic
                                 ? static_cast<SensorChannel*>(ultrasonic_.get())
                                 : camera_.get();
    return c == nullptr ? nullptr : &map_.step_stats(channels_.index_of(c));
  }
  const StageStats& stage(Stage s) const { return stages_[static_cast<std::size_t>(s)]; }
  /// The whole cycle's time (the four stages and the GPIO).
  const StageStats& cycle_stats() const { return cycle_stats_; }
  /// The CANopen node on the sensor bus and its dictionary: null unless canopen.enabled and a
  /// sensor port (docs/canopen.md).
  const canopen::Node* canopen() const { return canopen_.get(); }
  /// The CANopen sensor nodes it masters: null unless [[canopen.sensors]] and a sensor port.
  const CanopenSensors* canopen_sensors() const { return canopen_sensors_.get(); }
  const ConfigObjects* config_objects() const { return objects_.get(); }
  /// Sections reported working by fresh process data (bit i = section i+1); stale = none, and
  /// none while an attached work switch reads raised.
  std::uint16_t sections_on(core::TimeUs now_us) const { return pose_.sections_on(now_us); }
  bool mapping_active() const { return map_.mapping_active(); }
  const bus::CanPort& isobus() const { return isobus_; }
  /// The downward LiDAR ISM, null unless lidar.enabled with mounting "downward".
  const ism::DownwardLidarIsm* lidar() const { return lidar_ ? lidar_->downward() : nullptr; }
  /// The planar LiDAR ISM, null unless lidar.enabled with mounting "planar".
  const ism::PlanarLidarIsm* planar_lidar() const { return lidar_ ? lidar_->planar() : nullptr; }
  /// The camera ISMs, null unless camera.enabled (detections / contradicting as configured).
  const ism::IpmIsm* camera_ipm() const { return camera_ ? &camera_->ipm() : nullptr; }
  const ism::BboxIsm* camera_bbox() const { return camera_ ? camera_->bbox() : nullptr; }
  const ism::ContradictingIpmIsm* camera_contradicting() const {
    return camera_ ? camera_->contradicting() : nullptr;
  }
  /// The ultrasonic ISM, null unless ultrasonic.enabled.
  const ism::UltrasonicIpfIsm* ultrasonic() const {
    return ultrasonic_ ? &ultrasonic_->ism() : nullptr;
  }
  /// Input frames whose value their sender cannot have measured after its previous one, of
  /// every group (dropped, or for speed kept and counted: source_selector.h).
  std::uint64_t rx_implausible() const { return ingest_.rx_implausible(); }
  const SourceSelector& speed_sources() const { return ingest_.speed_sources(); }
  const SourceSelector& navigation_sources() const { return ingest_.navigation_sources(); }
  const SourceSelector& gnss_sources() const { return ingest_.gnss_sources(); }
  const SourceSelector& implement_sources() const { return ingest_.implement_sources(); }
  const bus::CanPort* sensor() const { return sensor_; }
  bool gnss_attached() const { return gnss_ != nullptr; }
  const proto::Nmea0183Reader::Counters& nmea_counters() const { return ingest_.nmea_counters(); }
  const summary::TileView& tile_view() const { return publications_.tile_view(); }
  const NewField& new_field() const { return publications_.new_field(); }
  const summary::Publisher& publisher() const { return publications_.publisher(); }
  const j1939::TransportProtocol& transport() const { return publications_.transport(); }
  const j1939::FaultTable& faults() const { return faults_.table(); }
  const bus::BusLoadMeter& bus_load() const { return load_; }
  /// Whether summaries are held back by the bus-load budget at the moment.
  bool throttled() const { return publications_.throttled(); }

 private:
  void receive(core::TimeUs now_us);
  /// The serial GNSS receiver's bytes of this cycle (reopening a closed port once a second).
  void receive_gnss(core::TimeUs now_us);
  /// Status LED pattern and watchdog kick (gpio_ attached). End of the cycle.
  void show_state(core::TimeUs now_us);

  Config config_;
  bus::BusLoadMeter load_;
  MeteredPort isobus_;  ///< the ISOBUS port, metered
  bus::CanPort* sensor_;
  const core::Clock& clock_;
  DaemonCounters counters_;
  CostModel costs_;  ///< the map budget and each sensor step's estimate
  j1939::AddressClaimer claimer_;
  AnchorGate gate_;
  gpio::Panel* gpio_ = nullptr;
  bus::SerialPort* gnss_ = nullptr;
  core::TimeUs gnss_closed_us_ = 0;  ///< when the port closed or a reopen last failed
  std::array<std::uint8_t, Ingest::kMaxSerialBytesPerCycle> gnss_bytes_{};
  PoseStage pose_;
  MapStage map_;
  std::unique_ptr<LidarChannel> lidar_;
  std::unique_ptr<UltrasonicChannel> ultrasonic_;
  std::unique_ptr<CameraChannel> camera_;
  SensorChannels channels_;
  Ingest ingest_;
  FaultMonitor faults_;
  Publications publications_;
  std::array<StageStats, static_cast<std::size_t>(Stage::kCount)> stages_{};
  StageStats cycle_stats_;
  ConfigObjects::Live live_;  ///< what the dictionary's live figures read
  std::unique_ptr<ConfigObjects> objects_;
  std::unique_ptr<canopen::Node> canopen_;
  std::unique_ptr<CanopenSensors> canopen_sensors_;  ///< null unless [[canopen.sensors]]
};

}  // namespace fg::app
