#include "app/daemon.h"

#include "j1939/id.h"
#include "proto/messages.h"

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
      claimer_(j1939::pack_name(config.name), config.preferred_address), pose_(config.pose),
      local_(config.grid), coverage_(config.global_map),
      processed_layer_(local_.layer_index(config.implement_layer)),
      processed_prior_(coverage_, local_.lattice(),
                       grid::to_log_odds(config.implement.processed_probability)),
      footprint_(config.implement, processed_layer_) {
  local_.set_prior(processed_layer_, &processed_prior_);
  local_.reinitialize();
}

void Daemon::start(core::TimeUs now_us) {
  claimer_.start(now_us);
  next_status_us_ = now_us;
  next_diagnostics_us_ = now_us;
}

void Daemon::send(const bus::CanFrame& frame) {
  if (!isobus_.send(frame)) counters_.tx_dropped.inc();
}

void Daemon::cycle(core::TimeUs now_us) {
  core::TimeUs t0 = clock_.now_us();
  receive(now_us);
  core::TimeUs t1 = clock_.now_us();
  stages_[static_cast<std::size_t>(Stage::kReceive)].record(t1 - t0);

  // Pose: dead reckoning integrates in receive(); here we only judge its freshness.
  const bool pose_valid = pose_.valid(now_us);
  t0 = clock_.now_us();
  stages_[static_cast<std::size_t>(Stage::kPose)].record(t0 - t1);

  if (pose_valid) {
    map(now_us);
  } else {
    footprint_.reset();  // never bridge a gap in the pose with a sweep
    mapping_active_ = false;
  }
  t1 = clock_.now_us();
  stages_[static_cast<std::size_t>(Stage::kMap)].record(t1 - t0);

  publish(now_us);
  stages_[static_cast<std::size_t>(Stage::kPublish)].record(clock_.now_us() - t1);
}

void Daemon::receive(core::TimeUs now_us) {
  bus::CanFrame frame;
  int n = 0;
  while (n < kMaxRxFramesPerCycle && isobus_.receive(frame)) {
    handle_isobus(frame, now_us);
    ++n;
  }
  if (n == kMaxRxFramesPerCycle) counters_.rx_budget_hits.inc();
  if (sensor_ != nullptr) {
    for (int k = 0; k < kMaxRxFramesPerCycle && sensor_->receive(frame); ++k) {
      counters_.sensor_rx_frames.inc();
    }
  }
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
  switch (id.pgn) {
    case j1939::kPgnAddressClaimed:
    case j1939::kPgnRequest:
      claimer_.on_frame(frame, now_us, isobus_);
      return;
    case proto::kPgnWheelBasedSpeedDistance: {
      proto::WheelBasedSpeedDistance v;
      const proto::Decode d = proto::decode_wbsd(frame, v);
      count(d);
      if (d != proto::Decode::kMalformed) pose_.on_wheel(v, now_us);
      return;
    }
    case proto::kPgnVehicleHeading: {
      proto::VehicleHeading v;
      const proto::Decode d = proto::decode_vehicle_heading(frame, v);
      count(d);
      if (d == proto::Decode::kOk) pose_.on_heading(proto::true_heading_rad(v), now_us);
      return;
    }
    case proto::kPgnProcessData: {
      proto::ProcessData v;
      const proto::Decode d = proto::decode_process_data(frame, v);
      count(d);
      if (d != proto::Decode::kOk || v.command != proto::kPdCommandValue ||
          v.ddi != proto::kDdiActualCondensedWorkState1To16) {
        return;  // other process data is legitimate traffic we do not use
      }
      std::uint16_t on = 0;
      bool flagged = false;
      for (unsigned s = 0; s < config_.implement.section_count; ++s) {
        const proto::SectionState st = proto::condensed_section(v.value, s);
        if (st == proto::SectionState::kOn) on = static_cast<std::uint16_t>(on | (1u << s));
        if (st == proto::SectionState::kError || st == proto::SectionState::kNotInstalled) {
          flagged = true;  // a configured section without a usable state counts as off
        }
      }
      if (flagged) counters_.rx_not_available.inc();
      sections_on_ = on;
      sections_at_us_ = now_us;
      have_sections_ = true;
      return;
    }
    default:
      counters_.rx_unknown_pgn.inc();
      return;
  }
}

std::uint16_t Daemon::sections_on(core::TimeUs now_us) const {
  const bool fresh = have_sections_ && now_us - sections_at_us_ <= config_.process_data_timeout_us;
  return fresh ? sections_on_ : 0;
}

void Daemon::map(core::TimeUs now_us) {
  const std::uint16_t on = sections_on(now_us);
  const pose::Pose2& p = pose_.pose();
  local_.recenter(p.x_m, p.y_m);
  footprint_.sweep(p, on, coverage_, local_);
  mapping_active_ = on != 0;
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
    dg.rx_malformed = counters_.rx_malformed.value();
    dg.rx_not_available = counters_.rx_not_available.value();
    dg.rx_unknown_pgn = counters_.rx_unknown_pgn.value();
    dg.deadline_overruns = counters_.deadline_overruns.value();
    dg.section_count = config_.implement.section_count;
    dg.pose_valid = pose_.valid(now_us);
    dg.mapping_active = mapping_active_;
    send(proto::encode_diagnostics(dg, sa));
  }
}

}  // namespace fg::app
