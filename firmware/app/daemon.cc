#include "app/daemon.h"

#include <cmath>

#include "app/pose_inputs.h"
#include "core/limits.h"
#include "io/coverage_link.h"
#include "j1939/id.h"
#include "sensor/camera_frame.h"
#include "sensor/lidar_scan.h"
#include "sensor/range_reading.h"

namespace fg::app {
namespace {
constexpr double kPi = 3.141592653589793;
/// Tile messages get what the budget leaves after the periodic messages (config-checked > 0).
std::uint32_t tile_rate_bps(const Config& c) {
  const double budget = c.summaries.bus_budget_percent / 100.0 * c.summaries.bitrate;
  const double rest = budget - periodic_bits_per_s(c);
  return rest > 0.0 ? static_cast<std::uint32_t>(rest) : 0u;
}

/// The tile view's layout message fields from the configuration.
summary::LayoutInfo layout_of(const Config& c) {
  summary::LayoutInfo l;
  l.coverage_resolution_m = c.global_map.resolution_m;
  l.coverage_width_cells = c.global_map.width_cells;
  l.coverage_height_cells = c.global_map.height_cells;
  l.local_resolution_m = c.grid.resolution_m;
  l.local_side_cells = c.grid.side_cells;
  l.layer_count = c.grid.layer_count;
  for (int k = 0; k < c.grid.layer_count; ++k) {
    const auto i = static_cast<std::size_t>(k);
    l.layer_names[i] = c.grid.layers[i].name;
    l.layer_kinds[i] = c.grid.layers[i].kind == grid::LayerKind::kEvidence ? 1 : 0;
  }
  return l;
}

// Plausibility of a frame after the previous one of the same node and message (SourceSelector).
// Bounds are what a tractor can do, with the resolution of the messages: they never reject a
// real machine and reject nearly every random value.
constexpr double kMaxAccelMps2 = 10.0;     ///< wheel spin-up, braking
constexpr double kMaxYawRateRadS = 1.6;    ///< 90 deg/s
constexpr double kMaxGroundSpeedMps = 25.0;

/// Speed (signed, m/s) of one of WBSD / GBSD / MSS after its own previous value: no faster
/// than a ground vehicle, within acceleration plus the resolution of a noisy sensor.
bool plausible_speed(const SourceSelector::Sample& ref, const SourceSelector::Sample& s, double dt_s) {
  return std::fabs(s.a) <= kMaxGroundSpeedMps &&
         std::fabs(s.a - ref.a) <= kMaxAccelMps2 * dt_s + 0.3;
}
/// True heading (rad): within the turn rate, plus 5 degrees.
bool plausible_heading(const SourceSelector::Sample& ref, const SourceSelector::Sample& s, double dt_s) {
  return std::fabs(std::remainder(s.a - ref.a, 2.0 * kPi)) <= kMaxYawRateRadS * dt_s + 0.087;
}
/// WGS84 position (latitude, longitude in degrees): within speed, plus 10 m of GNSS jumps.
bool plausible_position(const SourceSelector::Sample& ref, const SourceSelector::Sample& s, double dt_s) {
  constexpr double kMetresPerDegree = 111'320.0;
  const double north = (s.a - ref.a) * kMetresPerDegree;
  const double east = (s.b - ref.b) * kMetresPerDegree * std::cos(ref.a * kPi / 180.0);
  return std::hypot(north, east) <= kMaxGroundSpeedMps * dt_s + 10.0;
}
bool plausible_any(const SourceSelector::Sample&, const SourceSelector::Sample&, double) { return true; }

SourceSelector::Config source_config(int address, std::uint64_t name, core::TimeUs release_us) {
  SourceSelector::Config c;
  c.address = address;
  c.name = name;
  c.release_us = release_us;
  c.reseed_us = release_us > 1'000'000 ? release_us : 1'000'000;
  return c;
}

/// A frame's kernel receive time, or `now_us` when unstamped (fake ports) or stamped after the
/// drain began.
core::TimeUs received_at(const bus::CanFrame& frame, core::TimeUs now_us) {
  const core::TimeUs t = frame.timestamp_us;
  return (t == 0 || t > now_us) ? now_us : t;
}
}  // namespace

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
    : config_(config), load_(static_cast<std::uint32_t>(config.summaries.bitrate)),
      isobus_(isobus, load_), sensor_(sensor), clock_(clock),
      claimer_(j1939::pack_name(config.name), config.preferred_address),
      speed_sources_(source_config(config.speed_source, config.speed_source_name,
                                   config.pose.speed_timeout_us)),
      navigation_sources_(source_config(config.heading_source, config.heading_source_name,
                                        config.pose.heading_timeout_us)),
      gnss_sources_(source_config(config.gnss_source, config.gnss_source_name,
                                  config.pose.gnss_quality_timeout_us)),
      implement_sources_(source_config(config.implement_source, config.implement_source_name,
                                       config.process_data_timeout_us)),
      ekf_(config.pose), local_(config.grid), coverage_(config.global_map),
      processed_layer_(local_.layer_index(config.implement_layer)),
      processed_prior_(coverage_, local_.lattice(),
                       grid::to_log_odds(config.implement.processed_probability)),
      footprint_(config.implement, processed_layer_),
      gate_(AnchorGate::Config{config.global_map_odom ? AnchorGate::Frame::kOdom
                                                      : AnchorGate::Frame::kMap,
                               config.confirm_timeout_us}),
      lidar_assembler_(config.lidar.geometry.beam_count),
      lidar_source_(config.lidar.source, config.pose.speed_timeout_us),
      ultrasonic_source_(config.ultrasonic.source, config.pose.speed_timeout_us),
      camera_source_(config.camera.source, config.pose.speed_timeout_us),
      tile_budget_(tile_rate_bps(config)), tile_rate_bps_(tile_rate_bps(config)) {
  local_.set_prior(processed_layer_, &processed_prior_);
  // No address until the claim settles: the transport then receives broadcasts only.
  transport_ = std::make_unique<j1939::TransportProtocol>(j1939::kNullAddress);
  tile_view_ = std::make_unique<summary::TileView>(coverage_, local_, config.summaries.coverage_cells);
  coverage_.set_change_sink(tile_view_.get());
  publisher_ = std::make_unique<summary::Publisher>(
      *tile_view_, layout_of(config),
      summary::PublisherConfig{config.summaries.subscription_timeout_us, config.summaries.tile_period_us});
  // DM1 faults (docs/summaries.md): SPN 520192.. (manufacturer-specific), amber lamp.
  auto reg = [this](Fault f, std::uint32_t spn, std::uint8_t fmi) {
    fault_index_[static_cast<std::size_t>(f)] = faults_.register_fault({spn, fmi});
  };
  reg(Fault::kSpeedMissing, 520192, 9);
  reg(Fault::kHeadingMissing, 520193, 9);
  reg(Fault::kProcessDataMissing, 520194, 9);
  reg(Fault::kLidarMissing, 520195, 9);
  reg(Fault::kCameraMissing, 520196, 9);
  reg(Fault::kUltrasonicMissing, 520197, 9);
  reg(Fault::kPoseLost, 520200, 31);
  reg(Fault::kDeadlineOverrun, 520201, 31);
  reg(Fault::kStorage, 520202, 12);
  reg(Fault::kSourceConflict, 520203, 2);
  reg(Fault::kInputErratic, 520204, 2);
  reg(Fault::kOdometryDisagrees, 520205, 2);
  reg(Fault::kMapNotAnchored, 520206, 31);
  reg(Fault::kAddressViolation, 2000u + config.preferred_address, 31);
  reg(Fault::kSnapshotSetAside, 520207, 2);
  reg(Fault::kJournalDamaged, 520208, 2);
  reg(Fault::kDatumSetAside, 520209, 2);
  reg(Fault::kFinalSaveFailed, 520210, 12);
  reg(Fault::kStateDirLost, 520211, 31);
  local_.reinitialize();
  // Configurations are validated at load, so the builders below cannot fail here.
  ism::DownwardConfig dc;
  ism::PlanarConfig pc;
  std::string unused;
  auto patch_for = [this](int layer) {
    const auto l = static_cast<std::size_t>(layer);
    if (!lidar_patches_[l]) lidar_patches_[l] = std::make_unique<grid::IsmPatch>();
    return lidar_patches_[l].get();
  };
  auto add_patch = [&](int layer) {
    lidar_patch_set_[static_cast<std::size_t>(layer)] = patch_for(layer);
  };
  if (config.lidar.enabled && config.lidar.mounting == "downward" &&
      lidar_ism_config(config, dc, unused)) {
    lidar_ = std::make_unique<ism::DownwardLidarIsm>(dc);
    for (int k = 0; k < dc.classes.count; ++k) {
      add_patch(dc.classes.entries[static_cast<std::size_t>(k)].layer);
    }
  } else if (config.lidar.enabled && config.lidar.mounting == "planar" &&
             planar_ism_config(config, pc, unused)) {
    planar_ = std::make_unique<ism::PlanarLidarIsm>(pc);
    add_patch(pc.layer);
  }
  if (lidar_ || planar_) pending_scan_ = std::make_unique<sensor::LidarScan>();
  ism::IpmConfig ic;
  if (config.camera.enabled && camera_ipm_config(config, ic, unused)) {
    ipm_ = std::make_unique<ism::IpmIsm>(ic);
    image_ = std::make_unique<sensor::LabelImage>();
    for (int k = 0; k < ic.classes.count; ++k) {
      const int layer = ic.classes.entries[static_cast<std::size_t>(k)].layer;
      if (layer >= 0) ipm_patch_set_[static_cast<std::size_t>(layer)] = patch_for(layer);
    }
    ism::BboxConfig bc;
    if (config.camera.detections && camera_bbox_config(config, bc, unused)) {
      bbox_ = std::make_unique<ism::BboxIsm>(bc);
      detections_ = std::make_unique<sensor::DetectionList>();
      bbox_patch_set_ = ipm_patch_set_;  // the same class table
    }
    ism::ContradictingConfig cc;
    if (config.camera.contradicting && camera_contradicting_config(config, cc, unused)) {
      contradicting_ = std::make_unique<ism::ContradictingIpmIsm>(cc);
      contradicting_patch_set_[static_cast<std::size_t>(cc.evidence_layer)] = patch_for(cc.evidence_layer);
      if (cc.conflict_layer >= 0) {
        contradicting_patch_set_[static_cast<std::size_t>(cc.conflict_layer)] = patch_for(cc.conflict_layer);
      }
    }
  }
  ism::UltrasonicConfig uc;
  if (config.ultrasonic.enabled && ultrasonic_ism_config(config, uc, unused)) {
    ultrasonic_ = std::make_unique<ism::UltrasonicIpfIsm>(uc);
    ultrasonic_patch_ = std::make_unique<grid::IsmPatch>();
  }
}

void Daemon::start(core::TimeUs now_us) {
  isobus_.set_now(now_us);
  claimer_.start(now_us);
  started_us_ = now_us;
  next_status_us_ = now_us;
  next_diagnostics_us_ = now_us;
  next_hints_us_ = now_us;
  next_pose_us_ = now_us;
  next_layer_stats_us_ = now_us;
  local_.reinitialize();  // the global map may have been restored since construction
}

void Daemon::send(const bus::CanFrame& frame) {
  if (!isobus_.send(frame)) counters_.tx_dropped.inc();
}

void Daemon::fuse(const grid::IsmPatch& patch) {
  local_.fuse(patch);
  ++patches_fused_[patch.layer()];  // wraps, as on the bus
}

void Daemon::cycle(core::TimeUs now_us) {
  isobus_.set_now(now_us);
  const core::TimeUs t0 = clock_.now_us();
  if (gpio_ != nullptr) gpio_->sample(now_us);  // the work switch gates this cycle's sweeps
  receive(now_us);
  const core::TimeUs t1 = clock_.now_us();
  update_pose(now_us);
  const core::TimeUs t2 = clock_.now_us();
  map(now_us);
  const core::TimeUs t3 = clock_.now_us();
  publish(now_us);
  if (gpio_ != nullptr) show_state(now_us);
  const core::TimeUs t4 = clock_.now_us();
  stages_[static_cast<std::size_t>(Stage::kReceive)].record(t1 - t0);
  stages_[static_cast<std::size_t>(Stage::kPose)].record(t2 - t1);
  stages_[static_cast<std::size_t>(Stage::kMap)].record(t3 - t2);
  stages_[static_cast<std::size_t>(Stage::kPublish)].record(t4 - t3);
  period_cycle_sum_us_ += t4 - t0;
  if (t4 - t0 > period_cycle_max_us_) period_cycle_max_us_ = t4 - t0;
  ++period_cycles_;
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

bool Daemon::from_source(SourceSelector& group, const j1939::Id& id, std::size_t slot, bool key,
                         const SourceSelector::Sample* sample, Plausible check,
                         core::TimeUs now_us, bool drop_implausible) {
  using V = SourceSelector::Verdict;
  const V v = group.offer(id.source, claimer_.name_at(id.source), slot, key, sample, now_us,
                          [check](const SourceSelector::Sample& ref, const SourceSelector::Sample& s,
                                  double dt_s) { return check(ref, s, dt_s); },
                          drop_implausible);
  switch (v) {
    case V::kUse: return true;
    case V::kUnclaimed: counters_.rx_unclaimed_source.inc(); return false;
    case V::kImplausible: return false;  // counted by the group (rx_implausible())
    case V::kLearning: return false;  // a candidate's frames while its group learns
    case V::kForeign:
    case V::kConflict: counters_.rx_foreign_source.inc(); return false;
  }
  return false;
}

void Daemon::handle_isobus(const bus::CanFrame& frame, core::TimeUs now_us) {
  if (!frame.extended) {
    counters_.rx_unknown_pgn.inc();
    return;
  }
  const j1939::Id id = j1939::decode_id(frame.id);
  if (id.pgn == j1939::kPgnAddressClaimed) {
    claimer_.on_frame(frame, now_us, isobus_);
    transport_->set_address(claimer_.claimed() ? claimer_.address() : j1939::kNullAddress);
    return;
  }
  // ISO 11783-5 4.4.4.3: our own frames never come back, so our address in a frame is another
  // node's. Nothing it sends is used; the claimer re-asserts our claim (rate-limited) and the
  // DM1 names the violation.
  if (claimer_.claimed() && id.source == claimer_.address()) {
    counters_.rx_address_violations.inc();
    claimer_.on_address_violation(now_us);
    return;
  }
  auto count = [this](proto::Decode d) {
    if (d == proto::Decode::kMalformed) counters_.rx_malformed.inc();
    if (d == proto::Decode::kNotAvailable) counters_.rx_not_available.inc();
  };
  Input& in = inputs_[static_cast<std::size_t>(input_count_)];  // one frame, at most one input
  auto queue = [&](Input::Kind kind) {
    in.kind = kind;
    in.t_us = input_time(frame, now_us);
    ++input_count_;
  };
  SourceSelector::Sample sample;
  switch (id.pgn) {
    case j1939::kPgnRequest:
    case summary::kPgnProprietaryA:
    case j1939::kPgnTpCm:
    case j1939::kPgnTpDt:
    case j1939::kPgnEtpCm:
    case j1939::kPgnEtpDt:
      handle_network(id, frame, now_us);
      return;
    // Speed: one node (the tractor's, which sends WBSD); each message checked after its own
    // previous value (the three differ by slip; odometry_check.h compares them), the source's
    // implausible values kept (dropping one would leave the filter a stale speed).
    case proto::kPgnWheelBasedSpeedDistance: {
      const proto::Decode d = proto::decode_wbsd(frame, in.wheel);
      count(d);
      if (d == proto::Decode::kMalformed) return;
      sample.a = in.wheel.direction == proto::Direction::kReverse ? -in.wheel.speed_mps : in.wheel.speed_mps;
      if (!from_source(speed_sources_, id, 0, true, in.wheel.speed_valid ? &sample : nullptr,
                       plausible_speed, now_us, false)) {
        return;
      }
      queue(Input::Kind::kWheel);  // values flagged n.a. are not used by the estimator
      return;
    }
    case proto::kPgnGroundBasedSpeedDistance: {
      const proto::Decode d = proto::decode_gbsd(frame, in.ground);
      count(d);
      if (d == proto::Decode::kMalformed) return;
      sample.a = in.ground.direction == proto::Direction::kReverse ? -in.ground.speed_mps : in.ground.speed_mps;
      if (!from_source(speed_sources_, id, 1, false, in.ground.speed_valid ? &sample : nullptr,
                       plausible_speed, now_us, false)) {
        return;
      }
      queue(Input::Kind::kGround);
      return;
    }
    case proto::kPgnMachineSelectedSpeed: {
      const proto::Decode d = proto::decode_mss(frame, in.mss);
      count(d);
      if (d == proto::Decode::kMalformed) return;
      sample.a = in.mss.direction == proto::Direction::kReverse ? -in.mss.speed_mps : in.mss.speed_mps;
      if (!from_source(speed_sources_, id, 2, false, in.mss.speed_valid ? &sample : nullptr,
                       plausible_speed, now_us, false)) {
        return;
      }
      queue(Input::Kind::kMachineSpeed);
      return;
    }
    // Navigation: heading (the key), rate of turn and attitude from the node that sends it.
    case proto::kPgnVehicleHeading: {
      proto::VehicleHeading v;
      const proto::Decode d = proto::decode_vehicle_heading(frame, v);
      count(d);
      if (d != proto::Decode::kOk) return;
      in.heading_rad = proto::true_heading_rad(v);
      sample.a = in.heading_rad;
      if (!from_source(navigation_sources_, id, 0, true, &sample, plausible_heading, now_us)) return;
      queue(Input::Kind::kHeading);
      return;
    }
    case proto::kPgnRateOfTurn: {
      const proto::Decode d = proto::decode_rate_of_turn(frame, in.rate);  // bounds checked
      count(d);
      if (d != proto::Decode::kOk) return;
      if (!from_source(navigation_sources_, id, 1, false, nullptr, plausible_any, now_us)) {
        return;
      }
      queue(Input::Kind::kRateOfTurn);
      return;
    }
    case proto::kPgnAttitude: {
      const proto::Decode d = proto::decode_attitude(frame, in.attitude);
      count(d);
      if (d != proto::Decode::kOk) return;
      if (!from_source(navigation_sources_, id, 2, false, nullptr, plausible_any, now_us)) return;
      queue(Input::Kind::kAttitude);
      return;
    }
    // GNSS: 129025 and 129029 from one receiver; one position reference for both.
    case proto::kPgnPositionRapid: {
      const proto::Decode d = proto::decode_position_rapid(frame, in.rapid);
      count(d);
      if (d != proto::Decode::kOk) return;
      sample = {in.rapid.latitude_deg, in.rapid.longitude_deg};
      if (!from_source(gnss_sources_, id, 0, true, in.rapid.valid ? &sample : nullptr,
                       plausible_position, now_us)) {
        return;
      }
      queue(Input::Kind::kPositionRapid);
      return;
    }
    case proto::kPgnGnssPositionData: {
      // Judged by the whole message's value, so reassembled first: but only from a node that
      // may be the source (others cannot take the assembler's sessions).
      if (!gnss_sources_.may_use(id.source, claimer_.name_at(id.source), now_us)) {
        counters_.rx_foreign_source.inc();
        return;
      }
      const core::TimeUs t = input_time(frame, now_us);
      proto::FastPacketMessage& m = fast_packet_;
      if (!fast_packets_.accept(frame, t, m)) return;  // more frames to come (or aborted)
      const proto::Decode d = proto::decode_gnss_position(m.data.data(), m.len, in.gnss);
      count(d);
      if (d == proto::Decode::kMalformed) return;  // n.a.: the quality (no fix) still counts
      sample = {in.gnss.latitude_deg, in.gnss.longitude_deg};
      if (!from_source(gnss_sources_, id, 0, true, in.gnss.position_valid ? &sample : nullptr,
                       plausible_position, now_us)) {
        return;
      }
      in.kind = Input::Kind::kGnssPosition;
      in.t_us = t;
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
      std::uint16_t on = 0;
      for (unsigned s = 0; s < config_.implement.section_count; ++s) {
        const proto::SectionState st = proto::condensed_section(v.value, s);
        if (st == proto::SectionState::kError || st == proto::SectionState::kNotInstalled) {
          counters_.rx_not_available.inc();  // a configured section without a usable state:
          return;                            // the frame is ignored, the last states stand
        }
        if (st == proto::SectionState::kOn) on = static_cast<std::uint16_t>(on | (1u << s));
      }
      // Section states have no redundancy to check: the sender is judged by identity alone,
      // but every frame counts for learning.
      if (!from_source(implement_sources_, id, 0, true, &sample, plausible_any, now_us)) return;
      in.sections = on;
      queue(Input::Kind::kSections);
      return;
    }
    default:
      counters_.rx_unknown_pgn.inc();
      return;
  }
}

void Daemon::handle_sensor(const bus::CanFrame& frame, core::TimeUs now_us) {
  if (!frame.extended) return;
  const j1939::Id id = j1939::decode_id(frame.id);
  if ((id.pgn == proto::kPgnLabelImage || id.pgn == proto::kPgnDetections) && ipm_) {
    if (!camera_source_.accept(id.source, now_us)) {
      counters_.rx_foreign_source.inc();
      return;
    }
    const core::TimeUs t = received_at(frame, now_us);
    // A newer image (list) replaces one not yet mapped: the map stage takes one a cycle.
    const bool label = id.pgn == proto::kPgnLabelImage;
    PendingCamera& state = label ? image_state_ : list_state_;
    const bool done = label ? label_assembler_.accept(frame, now_us, *image_)
                            : (detections_ && detection_assembler_.accept(frame, now_us, *detections_));
    if (!done) return;  // more frames to come, or malformed (the assembler counts)
    if (state.pending) counters_.camera_dropped.inc();
    state = {true, true, t, {}};
    last_camera_us_ = now_us;
    return;
  }
  if (id.pgn == proto::kPgnUltrasonic && ultrasonic_) {
    if (!ultrasonic_source_.accept(id.source, now_us)) {
      counters_.rx_foreign_source.inc();
      return;
    }
    sensor::RangeReading r;
    if (!ultrasonic_receiver_.accept(frame, now_us, r)) return;  // fault / malformed: counted
    if (reading_count_ == kMaxRangeReadingsPerCycle) {
      counters_.range_readings_dropped.inc();
      return;
    }
    r.stamp_us = received_at(frame, now_us);
    readings_[static_cast<std::size_t>(reading_count_++)] = {r, true, {}};
    last_ultrasonic_us_ = now_us;
    return;
  }
  if (id.pgn != proto::kPgnLidarScan || !pending_scan_) return;  // other sensors' traffic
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
    scan_pose_needed_ = true;
    // The beams were measured when the scan's frames arrived, not when the cycle drained them.
    scan_time_us_ = received_at(frame, now_us);
    last_lidar_us_ = now_us;
  }
}

std::uint16_t Daemon::sections_on(core::TimeUs now_us) const {
  const bool fresh = have_sections_ && (now_us <= sections_at_us_ ||
                                        now_us - sections_at_us_ <= config_.process_data_timeout_us);
  const bool lowered = gpio_ == nullptr || gpio_->implement_lowered();  // docs/gpio.md
  return fresh && lowered ? sections_on_ : 0;
}

void Daemon::show_state(core::TimeUs now_us) {
  using State = j1939::AddressClaimer::State;
  const State s = claimer_.state();
  gpio_->indicate(gpio::led_pattern(s == State::kWaitingToClaim || s == State::kClaiming,
                                    s == State::kCannotClaim, mapping_active_,
                                    faults_.active_count() > 0),
                  now_us);
  gpio_->kick_watchdog();
}

core::TimeUs Daemon::input_time(const bus::CanFrame& frame, core::TimeUs now_us) {
  core::TimeUs t = received_at(frame, now_us);
  if (t < last_input_us_) t = last_input_us_;
  last_input_us_ = t;
  return t;
}

pose::Transform2 Daemon::map_from_odom(bool& valid) const {
  if (config_.global_map_odom) {
    valid = true;
    return {};
  }
  const pose::Transform2Estimate m = ekf_.map_from_odom();
  valid = m.valid;
  return m.transform;
}

double Daemon::working_width_m(std::uint16_t sections) const {
  double w = 0.0;
  for (unsigned s = 0; s < config_.implement.section_count; ++s) {
    if (((static_cast<unsigned>(sections) >> s) & 1u) != 0) w += config_.implement.section_width_m[s];
  }
  return w;
}

void Daemon::push_step(core::TimeUs t_us, std::uint16_t sections) {
  if (t_us < last_step_us_) t_us = last_step_us_;
  last_step_us_ = t_us;
  const pose::PoseEstimate e = ekf_.odom_pose(t_us);
  Step step{};
  step.valid = e.valid;
  step.sections = sections;
  if (e.valid) {
    step.local = {e.pose.position.x(), e.pose.position.y(), e.pose.yaw_rad};
    const double moved_m = last_step_valid_ ? std::hypot(step.local.x_m - last_step_pose_.x_m,
                                                         step.local.y_m - last_step_pose_.y_m)
                                            : 0.0;
    gate_.on_step(step.local, sections, moved_m * working_width_m(sections), t_us);
    last_step_pose_ = step.local;
  } else {
    bool valid = false;
    const pose::Transform2 t = map_from_odom(valid);
    gate_.on_break(t, valid);
  }
  last_step_valid_ = e.valid;
  if (step_count_ == kMaxSweepsPerCycle) {  // flood: extend the last sweep instead
    --step_count_;
    counters_.steps_coalesced.inc();
  }
  steps_[static_cast<std::size_t>(step_count_++)] = step;
}

pose::PoseEstimate Daemon::sensor_pose(core::TimeUs t_us) const {
  pose::PoseEstimate e = ekf_.odom_pose(t_us);
  const pose::Transform2Estimate m = ekf_.map_from_odom();
  if (!e.valid || !m.valid) return e;
  // The odom covariance grows without bound (that is what GNSS re-anchors); where map->odom
  // is anchored, the map pose's GNSS-bounded covariance is the one the ISMs add, rotated into
  // odom.
  const pose::PoseEstimate in_map = ekf_.map_pose(t_us);
  const double c = std::cos(m.transform.yaw_rad);
  const double s = std::sin(m.transform.yaw_rad);
  Eigen::Matrix2d odom_from_map;
  odom_from_map << c, s, -s, c;
  pose::PoseCovariance& C = e.covariance;
  C.topLeftCorner<2, 2>() =
      odom_from_map * in_map.covariance.topLeftCorner<2, 2>() * odom_from_map.transpose();
  const Eigen::Vector2d cross = odom_from_map * in_map.covariance.block<2, 1>(0, 5);
  C.block<2, 1>(0, 5) = cross;
  C.block<1, 2>(5, 0) = cross.transpose();
  C(5, 5) = in_map.covariance(5, 5);
  return e;
}

void Daemon::capture_sensor_poses(core::TimeUs t_us) {
  if (scan_pose_needed_ && scan_time_us_ < t_us) {
    scan_pose_ = sensor_pose(scan_time_us_);
    scan_pose_needed_ = false;
  }
  for (PendingCamera* c : {&image_state_, &list_state_}) {
    if (c->pose_needed && c->t_us < t_us) {
      c->pose = sensor_pose(c->t_us);
      c->pose_needed = false;
    }
  }
  for (int k = 0; k < reading_count_; ++k) {
    PendingReading& p = readings_[static_cast<std::size_t>(k)];
    if (p.pose_needed && p.reading.stamp_us < t_us) {
      p.pose = sensor_pose(p.reading.stamp_us);
      p.pose_needed = false;
    }
  }
}

void Daemon::update_pose(core::TimeUs now_us) {
  step_count_ = 0;
  for (int k = 0; k < input_count_; ++k) {
    const Input& in = inputs_[static_cast<std::size_t>(k)];
    capture_sensor_poses(in.t_us);
    switch (in.kind) {
      case Input::Kind::kWheel:
        feed(ekf_, in.wheel, in.t_us);
        last_speed_us_ = in.t_us;
        if (in.wheel.speed_valid) last_speed_mps_ = in.wheel.speed_mps;
        break;
      case Input::Kind::kGround:
        feed(ekf_, in.ground, in.t_us);
        last_speed_us_ = in.t_us;
        if (in.ground.speed_valid) last_speed_mps_ = in.ground.speed_mps;
        break;
      case Input::Kind::kMachineSpeed:
        feed(ekf_, in.mss, in.t_us);
        last_speed_us_ = in.t_us;
        if (in.mss.speed_valid) last_speed_mps_ = in.mss.speed_mps;
        break;
      case Input::Kind::kHeading:
        ekf_.on_heading(in.heading_rad, in.t_us);
        last_heading_us_ = in.t_us;
        break;
      case Input::Kind::kRateOfTurn: feed(ekf_, in.rate, in.t_us); break;
      case Input::Kind::kAttitude: feed(ekf_, in.attitude, in.t_us); break;
      case Input::Kind::kPositionRapid:
      case Input::Kind::kGnssPosition: {
        const pose::Ekf::Counters& c = ekf_.counters();
        const std::uint64_t applied = c.gnss_updates.value() + c.gnss_resets.value();
        const std::uint64_t gated = c.gnss_gated.value();
        if (in.kind == Input::Kind::kPositionRapid) {
          feed(ekf_, in.rapid, in.t_us);
        } else {
          feed(ekf_, in.gnss, in.t_us);
        }
        // The anchor gate learns, in input order, what each fix did to map->odom.
        if (c.gnss_updates.value() + c.gnss_resets.value() != applied) {
          gate_.on_fix_accepted();
        } else if (c.gnss_gated.value() != gated) {
          gate_.on_fix_gated(in.t_us);
        }
        break;
      }
      case Input::Kind::kSections: {
        // Sweep up to the switch with the sections that were working until then.
        const std::uint16_t before = sections_on(in.t_us);
        if (before != in.sections) push_step(in.t_us, before);
        sections_on_ = in.sections;
        sections_at_us_ = in.t_us;
        have_sections_ = true;
        break;
      }
    }
  }
  capture_sensor_poses(~core::TimeUs{0});  // the rest, before the filter moves on to now
  ekf_.tick(now_us);
  if (now_us > last_input_us_) last_input_us_ = now_us;
  pose_valid_ = ekf_.valid(now_us);
  // The footprint is swept up to the latest speed reading, never extrapolated beyond it: when
  // the speed stops, the map stops where the last measurement put the machine.
  if (!pose_valid_) {
    push_step(now_us, 0);  // a break: the footprint restarts after the gap
  } else if (last_speed_us_ > last_step_us_) {
    push_step(last_speed_us_, sections_on(last_speed_us_));
  }
}

void Daemon::map(core::TimeUs now_us) {
  // After a ring overflow the store re-reads the live map, a bounded number of cells a cycle.
  if (store_ != nullptr) store_->resync_step(io::cell_reader(coverage_));
  for (int k = 0; k < step_count_; ++k) {
    const Step& s = steps_[static_cast<std::size_t>(k)];
    if (!s.valid) {
      footprint_.reset_local();  // never bridge a gap in the pose with a sweep
      continue;
    }
    local_.recenter(s.local.x_m, s.local.y_m);
    footprint_.sweep_local(s.local, s.sections, local_);
    if (s.sections != 0) ++patches_fused_[static_cast<std::size_t>(processed_layer_)];
  }
  // The global map gets what the anchor gate hands on: in an anchored frame, never across a gap.
  bool frame_valid = false;
  const pose::Transform2 t = map_from_odom(frame_valid);
  // The anchor's epoch: it changes when map->odom is (re-)initialised, a jump never swept.
  const auto epoch = static_cast<std::uint32_t>(ekf_.counters().gnss_resets.value());
  gate_.commit(now_us, t, frame_valid, kMaxCommitsPerCycle,
               [this, epoch](const pose::Pose2& odom, const pose::Transform2& map_from_odom,
                             std::uint16_t sections) {
                 footprint_.sweep_global(odom, map_from_odom, epoch, sections, coverage_);
               },
               [this] { footprint_.reset_global(); });
  const bool anchored = gate_.anchored(now_us) && frame_valid;
  processed_prior_.set_map_from_local(t.x_m, t.y_m, t.yaw_rad, anchored);
  have_global_ = anchored && last_step_valid_;
  if (have_global_) last_global_ = t.apply(last_step_pose_);
  mapping_active_ = pose_valid_ && sections_on(now_us) != 0;
  map_lidar();
  map_range_readings();
  map_camera();
}

template <typename Insert>
void Daemon::fuse_patches(const ism::PatchSet& set, bool distinct_cells, Insert&& insert) {
  for (std::size_t l = 0; l < set.size(); ++l) {
    if (set[l] != nullptr) set[l]->reset(static_cast<std::uint8_t>(l), distinct_cells);
  }
  insert(set);
  for (grid::IsmPatch* patch : set) {
    if (patch != nullptr) fuse(*patch);
  }
}

void Daemon::map_camera() {
  if (image_state_.pending) {
    image_state_.pending = false;
    if (!image_state_.pose.valid) {
      counters_.camera_dropped.inc();
    } else {
      const pose::PoseEstimate& pose = image_state_.pose;
      // Each IPM cell is written once per layer; the contradicting IPM likewise.
      fuse_patches(ipm_patch_set_, true, [&](const ism::PatchSet& set) {
        ipm_->insert(*image_, pose, local_, set);
      });
      if (contradicting_) {
        fuse_patches(contradicting_patch_set_, true, [&](const ism::PatchSet& set) {
          contradicting_->insert(*image_, pose, local_, set);
        });
      }
      counters_.camera_images_mapped.inc();
    }
  }
  if (list_state_.pending) {
    list_state_.pending = false;
    if (!list_state_.pose.valid) {
      counters_.camera_dropped.inc();
    } else {
      // Blobs of one list may overlap: most informative wins within the patch.
      fuse_patches(bbox_patch_set_, false, [&](const ism::PatchSet& set) {
        bbox_->insert(*detections_, list_state_.pose, local_, set);
      });
      counters_.camera_lists_mapped.inc();
    }
  }
}

void Daemon::map_range_readings() {
  for (int k = 0; k < reading_count_; ++k) {
    const PendingReading& p = readings_[static_cast<std::size_t>(k)];
    if (!p.pose.valid) {  // no guessed poses
      counters_.range_readings_dropped.inc();
      continue;
    }
    grid::IsmPatch& patch = *ultrasonic_patch_;
    patch.reset(static_cast<std::uint8_t>(ultrasonic_->config().layer), true);  // distinct cells
    ultrasonic_->insert(p.reading, p.pose, local_, patch);
    fuse(patch);
    counters_.range_readings_mapped.inc();
  }
  reading_count_ = 0;
}

void Daemon::map_lidar() {
  if (!scan_pending_) return;
  scan_pending_ = false;
  if (!scan_pose_.valid) {  // no guessed poses: a scan without a fresh pose is dropped
    counters_.lidar_scans_dropped.inc();
    return;
  }
  local_.recenter(scan_pose_.pose.position.x(), scan_pose_.pose.position.y());
  for (std::size_t l = 0; l < lidar_patch_set_.size(); ++l) {
    if (lidar_patch_set_[l] != nullptr) lidar_patch_set_[l]->reset(static_cast<std::uint8_t>(l));
  }
  if (lidar_) {
    lidar_->insert(*pending_scan_, scan_pose_, local_, lidar_patch_set_);
  } else {
    planar_->insert(*pending_scan_, scan_pose_, local_,
                    *lidar_patch_set_[static_cast<std::size_t>(planar_->config().layer)]);
  }
  for (grid::IsmPatch* patch : lidar_patch_set_) {
    if (patch != nullptr) fuse(*patch);
  }
  counters_.lidar_scans_mapped.inc();
}

void Daemon::handle_network(const j1939::Id& id, const bus::CanFrame& frame, core::TimeUs now_us) {
  const std::uint8_t us = claimer_.address();
  if (id.pgn == j1939::kPgnRequest) {
    j1939::Request req;
    switch (j1939::decode_request(frame, us, req)) {
      case j1939::RequestStatus::kOk: break;
      case j1939::RequestStatus::kMalformed: counters_.rx_malformed.inc(); return;
      case j1939::RequestStatus::kOtherNode:
      case j1939::RequestStatus::kNotRequest: return;
    }
    if (req.pgn == j1939::kPgnAddressClaimed) {
      claimer_.on_frame(frame, now_us, isobus_);
      return;
    }
    const j1939::RequestAction action = j1939::request_action(!req.global(), j1939::fieldgridd_serves(req.pgn));
    if (action == j1939::RequestAction::kIgnore) return;
    requests_.push({req.pgn, req.requester, action, now_us, !req.global()});
    return;
  }
  if (id.pgn == summary::kPgnProprietaryA) {
    if (id.destination != us || !claimer_.claimed()) {  // another node's proprietary traffic
      counters_.rx_unknown_pgn.inc();
      return;
    }
    const summary::CommandResult r = publisher_->on_command(frame.data.data(), frame.len, id.source, now_us);
    if (r == summary::CommandResult::kMalformed) counters_.rx_malformed.inc();
    if (r == summary::CommandResult::kRefused) {
      requests_.push({summary::kPgnProprietaryA, id.source, j1939::RequestAction::kNack, now_us, true});
    }
    return;
  }
  transport_->on_frame(frame, now_us, isobus_);
  // Nothing is transferred to fieldgridd that it uses (DM1 of other nodes arrive by BAM).
  while (transport_->front_message() != nullptr) {
    counters_.tp_messages_ignored.inc();
    transport_->pop_message();
  }
}

void Daemon::answer_requests(core::TimeUs now_us, std::uint8_t sa) {
  constexpr std::size_t kPerCycle = 4;  // bounds the publish stage under a request flood
  std::array<j1939::PendingResponse, kPerCycle> owed;
  const std::size_t n = requests_.take(now_us, owed.data(), kPerCycle);
  for (std::size_t k = 0; k < n; ++k) {
    const j1939::PendingResponse& r = owed[k];
    // Within the bus budget: beyond its rate an answer is a busy NACK (to us only) or nothing.
    const j1939::AnswerDecision decision = request_limiter_.decide(r, now_us);
    if (decision == j1939::AnswerDecision::kDrop) continue;
    bool nack = r.action == j1939::RequestAction::kNack;
    j1939::AckControl control = j1939::AckControl::kNack;
    if (decision == j1939::AnswerDecision::kBusyNack) {
      if (!nack) control = j1939::AckControl::kCannotRespond;
      nack = true;
    } else if (!nack && r.pgn == summary::kPgnProprietaryA) {
      nack = !publisher_->subscribe(r.requester, 0, summary::kAllLayers, true, now_us);
    } else if (!nack && r.pgn == j1939::kPgnDm3) {
      clear_previous_faults();
      if (r.destination_specific) {
        bus::CanFrame f;
        j1939::make_ack(j1939::AckControl::kAck, r.pgn, r.requester, sa, f);
        send(f);
      }
    } else if (!nack) {
      nack = !send_message(r.pgn, now_us, sa);
    }
    if (nack) {
      bus::CanFrame f;
      j1939::make_ack(control, r.pgn, r.requester, sa, f);
      send(f);
    }
  }
}

bool Daemon::send_message(std::uint32_t pgn, core::TimeUs now_us, std::uint8_t sa) {
  switch (pgn) {
    case proto::kPgnProcessedAreaStatus: {
      proto::ProcessedAreaStatus st;
      st.processed_area_m2 = coverage_.processed_area_m2();
      st.overlap_area_m2 = coverage_.overlap_area_m2();
      st.sections_on = sections_on(now_us);
      send(proto::encode_processed_area_status(st, sa));
      return true;
    }
    case proto::kPgnDiagnostics: send_diagnostics(sa); return true;
    case proto::kPgnBusHealth: send_bus_health(sa); return true;
    case proto::kPgnLayerStats: send_layer_stats(sa); return true;
    case proto::kPgnCycleHealth: send_cycle_health(now_us, sa); return true;
    case proto::kPgnSectionHints: send_section_hints(sa); return true;
    case proto::kPgnMachinePose: send_machine_pose(sa); return true;
    case proto::kPgnMapIntegrity: send_map_integrity(now_us, sa); return true;
    case proto::kPgnInputTrust: send_input_trust(sa); return true;
    case j1939::kPgnDm1: send_dm1(now_us, sa); return true;
    case j1939::kPgnDm2: send_dm2(now_us, sa); return true;
    default: return false;
  }
}

void Daemon::send_diagnostics(std::uint8_t sa) {
  proto::Diagnostics dg;
  const proto::FastPacketAssembler::Counters& fp = fast_packets_.counters();
  dg.rx_malformed = counters_.rx_malformed.value() + claimer_.counters().malformed.value() +
                    fp.aborted_out_of_order.value() + fp.aborted_new_sequence.value() +
                    fp.aborted_restarted.value() + fp.aborted_timeout.value() +
                    fp.aborted_short_frame.value() + fp.orphan_frames.value() +
                    fp.bad_length.value() + fp.no_free_session.value() +
                    transport_->counters().malformed.value();
  dg.rx_not_available = counters_.rx_not_available.value();
  dg.rx_unknown_pgn = counters_.rx_unknown_pgn.value();
  dg.deadline_overruns = counters_.deadline_overruns.value();
  dg.section_count = config_.implement.section_count;
  dg.pose_valid = pose_valid_;
  dg.mapping_active = mapping_active_;
  dg.storage_fault = faults_.active(fault_index_[static_cast<std::size_t>(Fault::kStorage)]);
  send(proto::encode_diagnostics(dg, sa));
}

void Daemon::send_bus_health(std::uint8_t sa) {
  proto::BusHealth bh;
  bh.rx_overflow = isobus_.counters().rx_overflow.value() +
                   (sensor_ != nullptr ? sensor_->counters().rx_overflow.value() : 0);
  bh.tx_failed = counters_.tx_dropped.value();
  bh.rx_foreign_source = counters_.rx_foreign_source.value();
  bh.rx_budget_hits = counters_.rx_budget_hits.value();
  bh.pose_faults = ekf_.counters().pose_invalidations.value() +
                   ekf_.counters().speed_rejected.value();
  bh.map_outside_or_truncated = coverage_.passes_outside() + footprint_.counters().truncated.value();
  send(proto::encode_bus_health(bh, sa));
}

void Daemon::send_cycle_health(core::TimeUs now_us, std::uint8_t sa) {
  proto::CycleHealth h;
  if (period_cycles_ > 0) {
    h.cycle_mean_ms = static_cast<double>(period_cycle_sum_us_) / period_cycles_ / 1000.0;
    h.cycle_max_ms = static_cast<double>(period_cycle_max_us_) / 1000.0;
  }
  period_cycle_sum_us_ = period_cycle_max_us_ = 0;
  period_cycles_ = 0;
  h.bus_load_percent = load_.load_permille(now_us) / 10.0;
  h.own_bus_load_percent = load_.own_load_permille(now_us) / 10.0;
  h.blocks_pending = static_cast<std::uint32_t>(publisher_->pending_blocks());
  const j1939::TransportProtocol::Counters& tc = transport_->counters();
  std::uint32_t aborts = 0;
  for (std::size_t k = 0; k < j1939::kAbortSlots; ++k) {
    aborts += tc.aborts_sent[k].value() + tc.aborts_received[k].value();
  }
  h.tp_aborts = aborts;
  h.throttled = throttled_;
  send(proto::encode_cycle_health(h, sa));
}

void Daemon::send_map_integrity(core::TimeUs now_us, std::uint8_t sa) {
  proto::MapIntegrity mi;
  const pose::Ekf::Counters& ec = ekf_.counters();
  const ism::ImplementFootprint::Counters& fc = footprint_.counters();
  mi.gnss_gated = static_cast<std::uint32_t>(ec.gnss_gated.value());
  mi.anchor_resets = static_cast<std::uint32_t>(ec.gnss_resets.value());
  mi.sweeps_held_back = static_cast<std::uint32_t>(fc.held_back.value());
  mi.sweeps_restarted = static_cast<std::uint32_t>(fc.restarted.value() + fc.jumped.value());
  mi.held_area_m2 = gate_.held_m2();
  mi.dropped_area_m2 = gate_.dropped_m2();
  bool frame_valid = false;
  map_from_odom(frame_valid);
  mi.anchor = config_.global_map_odom ? proto::MapAnchor::kOdomFrame
              : gate_.anchored(now_us) && frame_valid ? proto::MapAnchor::kAnchored
                                                      : proto::MapAnchor::kNotAnchored;
  send(proto::encode_map_integrity(mi, sa));
}

std::uint64_t Daemon::rx_implausible() const {
  return speed_sources_.counters().implausible.value() +
         navigation_sources_.counters().implausible.value() +
         gnss_sources_.counters().implausible.value() + implement_sources_.counters().implausible.value();
}

void Daemon::send_input_trust(std::uint8_t sa) {
  proto::InputTrust it;
  it.address_violations = static_cast<std::uint32_t>(counters_.rx_address_violations.value());
  it.rx_unclaimed = static_cast<std::uint32_t>(counters_.rx_unclaimed_source.value());
  it.rx_implausible = static_cast<std::uint32_t>(rx_implausible());
  std::uint64_t conflicts = 0;
  for (const SourceSelector* g : {&speed_sources_, &navigation_sources_, &gnss_sources_, &implement_sources_}) {
    conflicts += g->counters().conflicts.value();
  }
  it.source_conflicts = static_cast<std::uint32_t>(conflicts);
  const pose::OdometryCheck::Counters& oc = ekf_.odometry().counters();
  it.odometry_drops = static_cast<std::uint32_t>(oc.speed_disagreements.value() +
                                                 oc.pair_disagreements.value() +
                                                 oc.course_disagreements.value());
  const int sensor = ekf_.speed_sensor_in_use();
  if (sensor >= 0) {
    it.sensor = static_cast<proto::SpeedSensorInUse>(sensor);
    it.speed_scale_percent = (ekf_.odometry().scale(sensor) - 1.0) * 100.0;
  }
  send(proto::encode_input_trust(it, sa));
}

void Daemon::send_layer_stats(std::uint8_t sa) {
  for (int l = 0; l < config_.grid.layer_count; ++l) {
    proto::LayerStats st;
    st.layer_index = static_cast<std::uint8_t>(l);
    st.occupied_cells = static_cast<std::uint32_t>(local_.occupied_cells(l));
    st.free_cells = static_cast<std::uint32_t>(local_.free_cells(l));
    st.patches_fused = patches_fused_[static_cast<std::size_t>(l)];
    send(proto::encode_layer_stats(st, sa));
  }
}

void Daemon::send_section_hints(std::uint8_t sa) {
  proto::SectionHints h;
  const unsigned n = config_.implement.section_count;
  const double look_ahead_m =
      std::abs(last_speed_mps_) * static_cast<double>(config_.summaries.hint_latency_us) / 1e6;
  h.look_ahead_m = look_ahead_m;
  for (unsigned k = n; k < core::kMaxSections; ++k) h.hints[k] = proto::SectionHint::kNotInstalled;
  if (!pose_valid_ || !have_global_) {
    for (unsigned k = 0; k < n; ++k) h.hints[k] = proto::SectionHint::kNotAvailable;
    send(proto::encode_section_hints(h, sa));
    return;
  }
  // The working line look_ahead_m further on, sampled across each section (at most 16 points,
  // one per coverage cell): constant cost per section.
  const pose::Pose2& g = last_global_;
  const double fx = std::cos(g.yaw_rad), fy = std::sin(g.yaw_rad);  // forward
  const double lx = -fy, ly = fx;                                   // left
  const double ahead = config_.implement.offset_longitudinal_m + look_ahead_m;
  double total = 0.0;
  for (unsigned k = 0; k < n; ++k) total += config_.implement.section_width_m[k];
  double left_edge = config_.implement.offset_lateral_m + total / 2.0;  // section 1 is leftmost
  const grid::Lattice& lat = coverage_.lattice();
  for (unsigned k = 0; k < n; ++k) {
    const double w = config_.implement.section_width_m[k];
    int samples = static_cast<int>(std::ceil(w / lat.resolution_m));
    samples = samples < 1 ? 1 : (samples > 16 ? 16 : samples);
    int covered = 0, outside = 0;
    for (int q = 0; q < samples; ++q) {
      const double lateral = left_edge - (q + 0.5) * w / samples;
      const double x = g.x_m + ahead * fx + lateral * lx;
      const double y = g.y_m + ahead * fy + lateral * ly;
      const auto i = static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m));
      const auto j = static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) / lat.resolution_m));
      if (i < 0 || j < 0 || i >= coverage_.width() || j >= coverage_.height()) {
        ++outside;
      } else if (coverage_.passes(i, j) >= 1) {
        ++covered;
      }
    }
    if (2 * outside > samples) {
      h.hints[k] = proto::SectionHint::kNotAvailable;
    } else {
      h.hints[k] = covered >= config_.summaries.hint_processed_fraction * samples
                       ? proto::SectionHint::kProcessedAhead
                       : proto::SectionHint::kWork;
    }
    left_edge -= w;
  }
  send(proto::encode_section_hints(h, sa));
}

void Daemon::send_machine_pose(std::uint8_t sa) {
  proto::MachinePose mp;
  mp.valid = pose_valid_ && have_global_;
  mp.x_m = last_global_.x_m;
  mp.y_m = last_global_.y_m;
  mp.heading_rad = 1.5707963267948966 - last_global_.yaw_rad;  // ENU yaw -> clockwise from north
  send(proto::encode_machine_pose(mp, sa));
}

void Daemon::update_faults(core::TimeUs now_us) {
  auto silent = [&](core::TimeUs last_us, core::TimeUs timeout_us) {
    const core::TimeUs since = last_us > started_us_ ? last_us : started_us_;
    return now_us > since + timeout_us;
  };
  auto set = [&](Fault f, bool active) {
    faults_.set_active(fault_index_[static_cast<std::size_t>(f)], active, now_us);
  };
  const core::TimeUs sensor_timeout = config_.summaries.sensor_timeout_us;
  set(Fault::kSpeedMissing, silent(last_speed_us_, config_.pose.speed_timeout_us));
  set(Fault::kHeadingMissing, silent(last_heading_us_, config_.pose.heading_timeout_us));
  set(Fault::kProcessDataMissing,
      silent(have_sections_ ? sections_at_us_ : 0, config_.process_data_timeout_us));
  set(Fault::kLidarMissing, (lidar_ || planar_) && silent(last_lidar_us_, sensor_timeout));
  set(Fault::kCameraMissing, ipm_ && silent(last_camera_us_, sensor_timeout));
  set(Fault::kUltrasonicMissing, ultrasonic_ && silent(last_ultrasonic_us_, sensor_timeout));
  set(Fault::kPoseLost, !pose_valid_);
  if (overrun_pending_) {
    last_overrun_us_ = now_us;
    overrun_pending_ = false;
  }
  set(Fault::kDeadlineOverrun, last_overrun_us_ != 0 && now_us < last_overrun_us_ + 5'000'000);
  set(Fault::kSourceConflict, speed_sources_.conflict(now_us) || navigation_sources_.conflict(now_us) ||
                                  gnss_sources_.conflict(now_us) || implement_sources_.conflict(now_us));
  set(Fault::kInputErratic, speed_sources_.erratic(now_us) || navigation_sources_.erratic(now_us) ||
                                gnss_sources_.erratic(now_us) || implement_sources_.erratic(now_us));
  set(Fault::kOdometryDisagrees, ekf_.odometry().speed_disagrees(now_us) ||
                                     ekf_.odometry().course_disagrees(now_us));
  // Working without an anchor (coverage held), or coverage dropped within the last 5 s.
  if (gate_.dropped_m2() != dropped_m2_seen_) {
    dropped_m2_seen_ = gate_.dropped_m2();
    last_drop_us_ = now_us;
  }
  bool frame_valid = false;
  map_from_odom(frame_valid);
  const bool held = mapping_active_ && !(gate_.anchored(now_us) && frame_valid);
  set(Fault::kMapNotAnchored, held || (last_drop_us_ != 0 && now_us < last_drop_us_ + 5'000'000));
  // ISO 11783-5: the DTC names the address that is violated, ours at the moment.
  if (claimer_.claimed()) faults_.set_spn(fault_index_[static_cast<std::size_t>(Fault::kAddressViolation)],
                                          2000u + claimer_.address());
  set(Fault::kAddressViolation, claimer_.violation_recent(now_us));
  io::CoverageStore::Faults f;
  if (store_ != nullptr) f = store_->faults();
  // Failing now, or what restore set aside this run; a lost directory and a failed final
  // save have their own DTCs (and latch for the run), so this one clears once repaired.
  set(Fault::kStorage, f.storage || f.snapshot_rejected || f.journal_rejected || f.datum_rejected);
  set(Fault::kSnapshotSetAside, f.snapshot_rejected);
  set(Fault::kJournalDamaged, f.journal_rejected);
  set(Fault::kDatumSetAside, f.datum_rejected);
  set(Fault::kFinalSaveFailed, f.final_save_failed);
  set(Fault::kStateDirLost, f.state_dir_lost);
}

void Daemon::send_dm1(core::TimeUs now_us, std::uint8_t sa) {
  j1939::Dm1Payload payload;
  faults_.encode(payload);
  if (!payload.needs_transport()) {
    bus::CanFrame f;
    if (j1939::make_dm1_frame(payload, sa, f)) send(f);
    return;
  }
  // Two or more faults: BAM to everyone (retried next period when the transport is busy).
  if (!transport_->send(j1939::kPgnDm1, j1939::kGlobalAddress, payload.data.data(), payload.len, now_us).valid()) {
    counters_.tx_dropped.inc();
  }
}

void Daemon::send_dm2(core::TimeUs now_us, std::uint8_t sa) {
  j1939::Dm1Payload payload;
  faults_.encode_previous(payload);
  if (!payload.needs_transport()) {
    bus::CanFrame f;
    if (j1939::make_dm2_frame(payload, sa, f)) send(f);
    return;
  }
  if (!transport_->send(j1939::kPgnDm2, j1939::kGlobalAddress, payload.data.data(), payload.len, now_us).valid()) {
    counters_.tx_dropped.inc();
  }
}

void Daemon::clear_previous_faults() {
  faults_.clear_previous();
  if (store_ != nullptr) store_->clear_previous_faults();
}

void Daemon::load_storage_history(const io::CoverageStore::FaultCounts& recorded) {
  using Kind = io::CoverageStore::FaultKind;
  auto load = [&](Fault fault, std::uint32_t count) {
    const auto n = static_cast<std::uint8_t>(count < j1939::kOccurrenceMax ? count : j1939::kOccurrenceMax);
    if (n != 0) faults_.load_previous(fault_index_[static_cast<std::size_t>(fault)], n);
  };
  load(Fault::kStorage, recorded.of(Kind::kWriteErrors));
  load(Fault::kSnapshotSetAside, recorded.of(Kind::kSnapshotSetAside));
  load(Fault::kJournalDamaged, recorded.of(Kind::kJournalDamaged));
  load(Fault::kDatumSetAside, recorded.of(Kind::kDatumSetAside));
  load(Fault::kFinalSaveFailed, recorded.of(Kind::kFinalSaveFailed));
  load(Fault::kStateDirLost, recorded.of(Kind::kStateDirLost));
}

void Daemon::publish_summaries(core::TimeUs now_us) {
  // Publish what changed in the maps (bounded: 64 coverage blocks, one local layer a cycle).
  const int layers = config_.grid.layer_count;
  tile_view_->update(local_, layers > 0 ? view_layer_ : -1, 64);
  if (layers > 0) view_layer_ = (view_layer_ + 1) % layers;
  // A busy bus shrinks the tile budget linearly to a tenth at 100 % (docs/summaries.md).
  const auto busy_permille = static_cast<std::uint32_t>(config_.summaries.busy_bus_percent * 10.0);
  const std::uint32_t rate = bus::busy_scaled_rate(tile_rate_bps_, load_.load_permille(now_us), busy_permille);
  if (rate != tile_budget_.rate_bps()) tile_budget_.set_rate(rate, now_us);
  const std::int64_t available = tile_budget_.available(now_us);
  throttled_ = rate < tile_rate_bps_ || (publisher_->pending_blocks() > 0 && available <= 0);
  publisher_->poll(now_us, *transport_, available > 0);
  // Transport frames (tile transfers, DM1 BAM) go out as far as the budget has room.
  constexpr std::int64_t kFrameBits = 160;
  const std::size_t frames = available > 0 ? static_cast<std::size_t>((available + kFrameBits - 1) / kFrameBits) : 0;
  const std::uint64_t before = isobus_.sent_bits();
  transport_->poll(now_us, isobus_, frames);
  const std::uint64_t spent = isobus_.sent_bits() - before;
  if (spent > 0) tile_budget_.take(static_cast<std::uint32_t>(spent), now_us);
}

void Daemon::publish(core::TimeUs now_us) {
  if (store_ != nullptr && !datum_handed_ && ekf_.has_origin()) {
    // The global map's cells are ENU cells at this origin: persist it with them.
    const pose::Geodetic& o = ekf_.origin();
    store_->set_datum({o.latitude_deg, o.longitude_deg, o.height_m});
    datum_handed_ = true;
  }
  if (!publisher_datum_set_ && ekf_.has_origin()) {
    const pose::Geodetic& o = ekf_.origin();
    publisher_->set_datum(o.latitude_deg, o.longitude_deg, o.height_m);
    publisher_datum_set_ = true;
  }
  update_faults(now_us);
  claimer_.poll(now_us, isobus_);
  // Sessions bound to an address we no longer hold end there (j1939/transport.h).
  transport_->set_address(claimer_.claimed() ? claimer_.address() : j1939::kNullAddress);
  if (!claimer_.claimed()) return;
  const std::uint8_t sa = claimer_.address();
  if (sa != heartbeat_address_) {  // a new address starts a new heartbeat sequence
    heartbeat_.reset();
    heartbeat_address_ = sa;
  }
  bus::CanFrame frame;
  if (heartbeat_.due(now_us, sa, frame)) send(frame);
  answer_requests(now_us, sa);
  auto due = [now_us](core::TimeUs& next_us, core::TimeUs period_us) {
    if (now_us < next_us) return false;
    next_us += period_us;
    if (next_us <= now_us) next_us = now_us + period_us;
    return true;
  };
  if (due(next_status_us_, config_.status_period_us)) send_message(proto::kPgnProcessedAreaStatus, now_us, sa);
  if (due(next_hints_us_, config_.summaries.hints_period_us)) send_section_hints(sa);
  if (due(next_pose_us_, config_.summaries.pose_period_us)) send_machine_pose(sa);
  if (due(next_diagnostics_us_, config_.diagnostics_period_us)) {
    send_diagnostics(sa);
    send_bus_health(sa);
    send_cycle_health(now_us, sa);
    send_map_integrity(now_us, sa);
    send_input_trust(sa);
  }
  if (due(next_layer_stats_us_, config_.summaries.layer_stats_period_us)) send_layer_stats(sa);
  if (dm1_schedule_.due(now_us, faults_.take_changed())) send_dm1(now_us, sa);
  publish_summaries(now_us);
}

}  // namespace fg::app
