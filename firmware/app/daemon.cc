#include "app/daemon.h"

namespace fg::app {

const char* stage_name(Stage s) {
  switch (s) {
    case Stage::kReceive: return "receive";
    case Stage::kPose: return "pose";
    case Stage::kMap: return "map";
    case Stage::kPublish: return "publish";
    case Stage::kCount: break;
  }
  return "?";
}

Daemon::Daemon(const Config& config, bus::CanPort& isobus, bus::CanPort* sensor,
               const core::Clock& clock)
    : config_(config),
      load_(static_cast<std::uint32_t>(config.summaries.bitrate)),
      isobus_(isobus, load_),
      sensor_(sensor),
      clock_(clock),
      costs_(config_),
      claimer_(j1939::pack_name(config.j1939.name), config.j1939.preferred_address),
      gate_(AnchorGate::Config{config.global_map.frame == MapFrame::kOdom ? AnchorGate::Frame::kOdom
                                                                          : AnchorGate::Frame::kMap,
                               config.global_map.confirm_timeout_us}),
      pose_(config_, gate_, counters_),
      map_(config_, pose_, gate_, clock_, costs_.budget_us(), counters_),
      lidar_(LidarChannel::create(config_, costs_, map_.writer(), counters_)),
      ultrasonic_(UltrasonicChannel::create(config_, costs_, map_.writer(), counters_)),
      camera_(CameraChannel::create(config_, costs_, map_.writer(), counters_)),
      ingest_(config_, claimer_, publications_, counters_),
      faults_(config_, {claimer_, ingest_, pose_, map_, gate_, channels_}),
      publications_(config_, {isobus_, sensor_, load_, claimer_, ingest_, pose_, map_, gate_,
                              faults_, counters_}),
      live_{map_.coverage(), faults_.table(), counters_, pose_, cycle_stats_} {
  // The order the channels map in.
  channels_.add(lidar_.get());
  channels_.add(ultrasonic_.get());
  channels_.add(camera_.get());
  if (config_.canopen.enabled && sensor_ != nullptr) {
    objects_ = std::make_unique<ConfigObjects>(config_, &live_);
    canopen_ = std::make_unique<canopen::Node>(
        *objects_, *sensor_, config_.canopen.node_id,
        static_cast<std::uint16_t>(config_.canopen.heartbeat_period_us / 1000));
    canopen_sensors_ =
        CanopenSensors::create(config_, *sensor_, ingest_, ultrasonic_.get(), counters_);
    if (canopen_sensors_) faults_.watch_canopen_sensors(&canopen_sensors_->nodes());
  }
}

void Daemon::attach_store(io::CoverageStore* store, grid::CoverageChangeSink* sink) {
  map_.attach_store(store);
  faults_.attach_store(store);
  publications_.attach_store(store, sink);
}

void Daemon::start(core::TimeUs now_us) {
  isobus_.set_now(now_us);
  claimer_.start(now_us);
  faults_.start(now_us);
  publications_.start(now_us);
  map_.local().reinitialize();  // the global map may have been restored since construction
  if (canopen_) canopen_->start(now_us);
  if (canopen_sensors_) canopen_sensors_->start(now_us);
}

void Daemon::cycle(core::TimeUs now_us) {
  isobus_.set_now(now_us);
  const core::TimeUs t0 = clock_.now_us();
  if (gpio_ != nullptr) gpio_->sample(now_us);  // the work switch gates this cycle's sweeps
  receive(now_us);
  const core::TimeUs t1 = clock_.now_us();
  pose_.run(ingest_, channels_, now_us);
  const core::TimeUs t2 = clock_.now_us();
  map_.run(channels_, now_us);
  const core::TimeUs t3 = clock_.now_us();
  publications_.publish(now_us);
  if (gpio_ != nullptr) show_state(now_us);
  const core::TimeUs t4 = clock_.now_us();
  stages_[static_cast<std::size_t>(Stage::kReceive)].record(t1 - t0);
  stages_[static_cast<std::size_t>(Stage::kPose)].record(t2 - t1);
  stages_[static_cast<std::size_t>(Stage::kMap)].record(t3 - t2);
  stages_[static_cast<std::size_t>(Stage::kPublish)].record(t4 - t3);
  publications_.record_cycle(t4 - t0);
  cycle_stats_.record(t4 - t0);
}

void Daemon::receive(core::TimeUs now_us) {
  ingest_.begin_cycle();
  bus::CanFrame frame;
  int n = 0;
  while (n < kMaxRxFramesPerCycle && isobus_.receive(frame)) {
    ingest_.on_frame(frame, now_us);
    ++n;
  }
  if (n == kMaxRxFramesPerCycle) counters_.rx_budget_hits.inc();
  if (gnss_ != nullptr) receive_gnss(now_us);
  if (sensor_ == nullptr) return;
  if (objects_) objects_->set_now(now_us);
  int m = 0;
  while (m < kMaxRxFramesPerCycle && sensor_->receive(frame)) {
    counters_.sensor_rx_frames.inc();
    const bool canopen =
        canopen_ && (canopen_->on_frame(frame, now_us) ||
                     (canopen_sensors_ && canopen_sensors_->on_frame(frame, now_us)));
    if (!canopen) channels_.on_frame(frame, now_us);
    ++m;
  }
  if (m == kMaxRxFramesPerCycle) counters_.rx_budget_hits.inc();
  if (canopen_) {
    objects_->write_result();  // a finished configuration write taken over
    canopen_->poll(now_us);    // heartbeat, SDO timeout, the answer to a finished write
    if (canopen_sensors_) canopen_sensors_->poll(now_us);  // heartbeat timeouts
  }
}

void Daemon::receive_gnss(core::TimeUs now_us) {
  if (!gnss_->is_open()) {
    if (now_us - gnss_closed_us_ < kGnssReopenIntervalUs) return;
    gnss_closed_us_ = now_us;
    if (gnss_->open() != 0) return;  // still gone: the GNSS inputs go stale (docs/pose.md)
    counters_.gnss_reopens.inc();
  }
  const ssize_t r = gnss_->read(gnss_bytes_.data(), gnss_bytes_.size());
  if (r < 0) {
    counters_.gnss_read_errors.inc();
    gnss_closed_us_ = now_us;
    ingest_.on_gnss_closed();
    return;
  }
  const auto n = static_cast<std::size_t>(r);
  if (n == gnss_bytes_.size()) counters_.rx_budget_hits.inc();  // more may wait: next cycle
  ingest_.on_gnss_bytes(gnss_bytes_.data(), n, now_us);
}

void Daemon::show_state(core::TimeUs now_us) {
  using State = j1939::AddressClaimer::State;
  const State s = claimer_.state();
  gpio_->indicate(gpio::led_pattern(s == State::kWaitingToClaim || s == State::kClaiming,
                                    s == State::kCannotClaim, map_.mapping_active(),
                                    faults_.table().active_count() > 0),
                  now_us);
  gpio_->kick_watchdog();
}

}  // namespace fg::app
