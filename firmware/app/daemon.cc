#include "app/daemon.h"

#include "io/coverage_link.h"
#include "j1939/id.h"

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
    : config_(config), isobus_(isobus), sensor_(sensor), clock_(clock),
      claimer_(j1939::pack_name(config.name), config.preferred_address),
      speed_source_(config.speed_source, config.pose.speed_timeout_us),
      heading_source_(config.heading_source, config.pose.heading_timeout_us),
      implement_source_(config.implement_source, config.process_data_timeout_us),
      pose_(config.pose), local_(config.grid), coverage_(config.global_map),
      processed_layer_(local_.layer_index(config.implement_layer)),
      processed_prior_(coverage_, local_.lattice(),
                       grid::to_log_odds(config.implement.processed_probability)),
      footprint_(config.implement, processed_layer_),
      lidar_assembler_(config.lidar.geometry.beam_count),
      lidar_source_(config.lidar.source, config.pose.speed_timeout_us) {
  local_.set_prior(processed_layer_, &processed_prior_);
  local_.reinitialize();
  ism::DownwardConfig dc;
  std::string unused;
  if (config.lidar.enabled && lidar_ism_config(config, dc, unused)) {  // validated at load
    lidar_ = std::make_unique<ism::DownwardLidarIsm>(dc);
    pending_scan_ = std::make_unique<ism::LidarScan>();
    for (int k = 0; k < dc.classes.count; ++k) {
      const auto layer = static_cast<std::size_t>(dc.classes.entries[static_cast<std::size_t>(k)].layer);
      if (!lidar_patches_[layer]) lidar_patches_[layer] = std::make_unique<grid::IsmPatch>();
      lidar_patch_set_[layer] = lidar_patches_[layer].get();
    }
  }
}

void Daemon::start(core::TimeUs now_us) {
  claimer_.start(now_us);
  next_status_us_ = now_us;
  next_diagnostics_us_ = now_us;
  local_.reinitialize();  // the global map may have been restored since construction
}

void Daemon::send(const bus::CanFrame& frame) {
  if (!isobus_.send(frame)) counters_.tx_dropped.inc();
}

void Daemon::cycle(core::TimeUs now_us) {
  const core::TimeUs t0 = clock_.now_us();
  receive(now_us);
  const core::TimeUs t1 = clock_.now_us();
  update_pose(now_us);
  const core::TimeUs t2 = clock_.now_us();
  map(now_us);
  const core::TimeUs t3 = clock_.now_us();
  publish(now_us);
  const core::TimeUs t4 = clock_.now_us();
  stages_[static_cast<std::size_t>(Stage::kReceive)].record(t1 - t0);
  stages_[static_cast<std::size_t>(Stage::kPose)].record(t2 - t1);
  stages_[static_cast<std::size_t>(Stage::kMap)].record(t3 - t2);
  stages_[static_cast<std::size_t>(Stage::kPublish)].record(t4 - t3);
}

void Daemon::receive(core::TimeUs now_us) {
  input_count_ = 0;
  bus::CanFrame frame;
  int n = 0;
  while (n < kMaxRxFramesPerCycle && isobus_.receive(frame)) {
    handle_isobus(frame, now_us);
    ++n;
  }
  if (n == kMaxRxFramesPerCycle) counters_.rx_budget_hits.inc();
  if (sensor_ == nullptr) return;
  int m = 0;
  while (m < kMaxRxFramesPerCycle && sensor_->receive(frame)) {
    counters_.sensor_rx_frames.inc();
    handle_sensor(frame, now_us);
    ++m;
  }
  if (m == kMaxRxFramesPerCycle) counters_.rx_budget_hits.inc();
}

void Daemon::handle_isobus(const bus::CanFrame& frame, core::TimeUs now_us) {
  if (!frame.extended) {
    counters_.rx_unknown_pgn.inc();
    return;
  }
  const j1939::Id id = j1939::decode_id(frame.id);
  auto count = [this](proto::Decode d) {
    if (d == proto::Decode::kMalformed) counters_.rx_malformed.inc();
    if (d == proto::Decode::kNotAvailable) counters_.rx_not_available.inc();
  };
  Input& in = inputs_[static_cast<std::size_t>(input_count_)];  // one frame, at most one input
  switch (id.pgn) {
    case j1939::kPgnAddressClaimed:
    case j1939::kPgnRequest:
      claimer_.on_frame(frame, now_us, isobus_);
      return;
    case proto::kPgnWheelBasedSpeedDistance: {
      const proto::Decode d = proto::decode_wbsd(frame, in.wheel);
      count(d);
      if (d == proto::Decode::kMalformed) return;
      if (!speed_source_.accept(id.source, now_us)) {
        counters_.rx_foreign_source.inc();
        return;
      }
      in.kind = Input::Kind::kWheel;  // values flagged n.a. are not used by on_wheel()
      ++input_count_;
      return;
    }
    case proto::kPgnVehicleHeading: {
      proto::VehicleHeading v;
      const proto::Decode d = proto::decode_vehicle_heading(frame, v);
      count(d);
      if (d != proto::Decode::kOk) return;
      if (!heading_source_.accept(id.source, now_us)) {
        counters_.rx_foreign_source.inc();
        return;
      }
      in.kind = Input::Kind::kHeading;
      in.heading_rad = proto::true_heading_rad(v);
      ++input_count_;
      return;
    }
    case proto::kPgnProcessData: {
      proto::ProcessData v;
      const proto::Decode d = proto::decode_process_data(frame, v);
      count(d);
      if (d != proto::Decode::kOk || v.command != proto::kPdCommandValue ||
          v.ddi != proto::kDdiActualCondensedWorkState1To16 ||
          (config_.implement_element >= 0 && v.element_number != config_.implement_element)) {
        return;  // other process data is legitimate traffic we do not use
      }
      if (!implement_source_.accept(id.source, now_us)) {
        counters_.rx_foreign_source.inc();
        return;
      }
      std::uint16_t on = 0;
      for (unsigned s = 0; s < config_.implement.section_count; ++s) {
        const proto::SectionState st = proto::condensed_section(v.value, s);
        if (st == proto::SectionState::kError || st == proto::SectionState::kNotInstalled) {
          counters_.rx_not_available.inc();  // a configured section without a usable state:
          return;                            // the frame is ignored, the last states stand
        }
        if (st == proto::SectionState::kOn) on = static_cast<std::uint16_t>(on | (1u << s));
      }
      in.kind = Input::Kind::kSections;
      in.sections = on;
      ++input_count_;
      return;
    }
    default:
      counters_.rx_unknown_pgn.inc();
      return;
  }
}

void Daemon::handle_sensor(const bus::CanFrame& frame, core::TimeUs now_us) {
  if (!lidar_ || !frame.extended) return;
  const j1939::Id id = j1939::decode_id(frame.id);
  if (id.pgn != proto::kPgnLidarScan) return;  // other sensors' traffic
  proto::LidarFrame f;
  if (proto::decode_lidar_frame(frame, f) != proto::Decode::kOk) {
    counters_.sensor_rx_malformed.inc();
    return;
  }
  if (!lidar_source_.accept(id.source, now_us)) {
    counters_.rx_foreign_source.inc();
    return;
  }
  const bool had_pending = scan_pending_;
  if (lidar_assembler_.accept(f, now_us, *pending_scan_)) {
    if (had_pending) counters_.lidar_scans_dropped.inc();  // the older one was overwritten
    scan_pending_ = true;
  }
}

std::uint16_t Daemon::sections_on(core::TimeUs now_us) const {
  const bool fresh = have_sections_ && now_us - sections_at_us_ <= config_.process_data_timeout_us;
  return fresh ? sections_on_ : 0;
}

void Daemon::update_pose(core::TimeUs now_us) {
  step_count_ = 0;
  for (int k = 0; k < input_count_; ++k) {
    const Input& in = inputs_[static_cast<std::size_t>(k)];
    switch (in.kind) {
      case Input::Kind::kHeading:
        pose_.on_heading(in.heading_rad, now_us);
        break;
      case Input::Kind::kSections:
        sections_on_ = in.sections;
        sections_at_us_ = now_us;
        have_sections_ = true;
        break;
      case Input::Kind::kWheel:
        pose_.on_wheel(in.wheel, now_us);
        if (pose_.valid(now_us)) {
          if (step_count_ == kMaxSweepsPerCycle) {  // flood: extend the last sweep instead
            --step_count_;
            counters_.steps_coalesced.inc();
          }
          steps_[static_cast<std::size_t>(step_count_++)] = {pose_.pose(), sections_on(now_us)};
        }
        break;
    }
  }
  pose_valid_ = pose_.valid(now_us);
}

void Daemon::map(core::TimeUs now_us) {
  // After a ring overflow the store re-reads the live map, a bounded number of cells a cycle.
  if (store_ != nullptr) store_->resync_step(io::cell_reader(coverage_));
  if (!pose_valid_) {
    footprint_.reset();  // never bridge a gap in the pose with a sweep
    mapping_active_ = false;
    return;
  }
  for (int k = 0; k < step_count_; ++k) {
    const Step& s = steps_[static_cast<std::size_t>(k)];
    local_.recenter(s.pose.x_m, s.pose.y_m);
    footprint_.sweep(s.pose, s.sections, coverage_, local_);
  }
  mapping_active_ = sections_on(now_us) != 0;
  map_lidar(now_us);
}

void Daemon::map_lidar(core::TimeUs now_us) {
  if (!scan_pending_) return;
  scan_pending_ = false;
  if (!pose_valid_) {
    counters_.lidar_scans_dropped.inc();
    return;
  }
  // The dead-reckoned pose on flat ground, with the configured uncertainty (the pose
  // estimator supplies a full covariance instead).
  const pose::Pose2& p = pose_.pose();
  pose::PoseEstimate est;
  est.pose.position = Eigen::Vector3d(p.x_m, p.y_m, 0.0);
  est.pose.yaw_rad = p.yaw_rad;
  est.covariance(0, 0) = est.covariance(1, 1) =
      config_.pose_position_sigma_m * config_.pose_position_sigma_m;
  est.covariance(5, 5) = config_.pose_yaw_sigma_rad * config_.pose_yaw_sigma_rad;
  est.valid = true;
  est.stamp_us = now_us;
  local_.recenter(p.x_m, p.y_m);
  for (std::size_t l = 0; l < lidar_patch_set_.size(); ++l) {
    if (lidar_patch_set_[l] != nullptr) lidar_patch_set_[l]->reset(static_cast<std::uint8_t>(l));
  }
  lidar_->insert(*pending_scan_, est, local_, lidar_patch_set_);
  for (grid::IsmPatch* patch : lidar_patch_set_) {
    if (patch != nullptr) local_.fuse(*patch);
  }
  counters_.lidar_scans_mapped.inc();
}

void Daemon::publish(core::TimeUs now_us) {
  claimer_.poll(now_us, isobus_);
  if (!claimer_.claimed()) return;
  const std::uint8_t sa = claimer_.address();
  if (sa != heartbeat_address_) {  // a new address starts a new heartbeat sequence
    heartbeat_.reset();
    heartbeat_address_ = sa;
  }
  bus::CanFrame frame;
  if (heartbeat_.due(now_us, sa, frame)) send(frame);
  if (now_us >= next_status_us_) {
    next_status_us_ += config_.status_period_us;
    if (next_status_us_ <= now_us) next_status_us_ = now_us + config_.status_period_us;
    proto::ProcessedAreaStatus st;
    st.processed_area_m2 = coverage_.processed_area_m2();
    st.overlap_area_m2 = coverage_.overlap_area_m2();
    st.sections_on = sections_on(now_us);
    send(proto::encode_processed_area_status(st, sa));
  }
  if (now_us >= next_diagnostics_us_) {
    next_diagnostics_us_ += config_.diagnostics_period_us;
    if (next_diagnostics_us_ <= now_us) next_diagnostics_us_ = now_us + config_.diagnostics_period_us;
    proto::Diagnostics dg;
    dg.rx_malformed = counters_.rx_malformed.value() + claimer_.counters().malformed.value();
    dg.rx_not_available = counters_.rx_not_available.value();
    dg.rx_unknown_pgn = counters_.rx_unknown_pgn.value();
    dg.deadline_overruns = counters_.deadline_overruns.value();
    dg.section_count = config_.implement.section_count;
    dg.pose_valid = pose_valid_;
    dg.mapping_active = mapping_active_;
    if (store_ != nullptr) {
      const io::CoverageStore::Faults f = store_->faults();
      dg.storage_fault = f.storage || f.snapshot_rejected || f.journal_rejected;
    }
    send(proto::encode_diagnostics(dg, sa));
    proto::BusHealth bh;
    bh.rx_overflow = isobus_.counters().rx_overflow.value() +
                     (sensor_ != nullptr ? sensor_->counters().rx_overflow.value() : 0);
    bh.tx_failed = counters_.tx_dropped.value();
    bh.rx_foreign_source = counters_.rx_foreign_source.value();
    bh.rx_budget_hits = counters_.rx_budget_hits.value();
    bh.pose_rejected_steps = pose_.counters().distance_jumps.value() +
                             pose_.counters().steps_without_heading.value();
    bh.map_outside_or_truncated = coverage_.passes_outside() + footprint_.counters().truncated.value();
    send(proto::encode_bus_health(bh, sa));
  }
}

}  // namespace fg::app
