#include "app/publications.h"

#include <algorithm>
#include <cmath>

#include "core/limits.h"
#include "core/math.h"
#include "ism/implement/section_hints.h"
#include "proto/messages.h"

namespace fg::app {
namespace {
/// Tile messages get what the budget leaves after the periodic messages (config-checked > 0).
std::uint32_t tile_rate_bps(const Config& c) {
  const double budget = c.summaries.bus_budget_percent / 100.0 * c.summaries.bitrate;
  const double rest = budget - periodic_bits_per_s(c);
  return rest > 0.0 ? static_cast<std::uint32_t>(rest) : 0u;
}

/// The share of the bus that transfers to us (prior tiles) may take.
std::uint32_t delivery_rate_bps(const Config& c) {
  return static_cast<std::uint32_t>(c.global_map.delivery_bus_percent / 100.0 *
                                    c.summaries.bitrate);
}

/// Whether `id` is a transport frame (TP / ETP connection management or data) to `address`.
bool transport_to(const j1939::Id& id, std::uint8_t address) {
  const bool transport = id.pgn == j1939::kPgnTpCm || id.pgn == j1939::kPgnTpDt ||
                         id.pgn == j1939::kPgnEtpCm || id.pgn == j1939::kPgnEtpDt;
  return transport && id.destination == address;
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

proto::SectionHint hint_of(ism::Ahead a) {
  switch (a) {
    case ism::Ahead::kUnprocessed: return proto::SectionHint::kWork;
    case ism::Ahead::kProcessed: return proto::SectionHint::kProcessedAhead;
    case ism::Ahead::kOutside: break;
  }
  return proto::SectionHint::kNotAvailable;
}

/// Whether a periodic message is due at `now_us`; moves its next time on by `period_us`
/// (from now when the daemon fell more than a period behind).
bool due(core::TimeUs now_us, core::TimeUs& next_us, core::TimeUs period_us) {
  if (now_us < next_us) return false;
  next_us += period_us;
  if (next_us <= now_us) next_us = now_us + period_us;
  return true;
}
}  // namespace

Publications::Publications(const Config& config, const Sources& sources)
    : config_(config),
      s_(sources),
      // No address until the claim settles: the transport then receives broadcasts only.
      transport_(std::make_unique<j1939::TransportProtocol>(j1939::kNullAddress)),
      tile_view_(std::make_unique<summary::TileView>(sources.map.coverage(), sources.map.local(),
                                                     config.summaries.coverage_cells)),
      publisher_(std::make_unique<summary::Publisher>(
          *tile_view_, layout_of(config),
          summary::PublisherConfig{config.summaries.subscription_timeout_us,
                                   config.summaries.tile_period_us})),
      new_field_(std::make_unique<NewField>(config.storage, config.pose.speed_timeout_us,
                                            sources.map.coverage(), sources.map.local(),
                                            *tile_view_, sources.pose)),
      prior_(std::make_unique<PriorDelivery>(sources.map, sources.counters)),
      tc_(config.tc.enabled ? std::make_unique<TcDisplay>(config, sources.claimer.name(),
                                                          sources.map, sources.pose)
                            : nullptr),
      tile_budget_(tile_rate_bps(config)),
      tile_rate_bps_(tile_rate_bps(config)),
      delivery_budget_(delivery_rate_bps(config)),
      delivery_rate_bps_(delivery_rate_bps(config)) {
  sources.map.coverage().set_change_sink(tile_view_.get());
}

void Publications::attach_vt(const isobus::PoolFile& pool) {
  vt_ = std::make_unique<VtDisplay>(config_, pool, s_.map, s_.pose, s_.faults);
}

void Publications::start(core::TimeUs now_us) {
  next_status_us_ = now_us;
  next_diagnostics_us_ = now_us;
  next_hints_us_ = now_us;
  next_pose_us_ = now_us;
  next_layer_stats_us_ = now_us;
}

void Publications::send(const bus::CanFrame& frame) {
  if (!s_.isobus.send(frame)) s_.counters.tx_dropped.inc();
}

void Publications::on_address_claim(const bus::CanFrame& frame, core::TimeUs now_us) {
  s_.claimer.on_frame(frame, now_us, owed_);
  if (vt_) vt_->on_address_claim(j1939::decode_id(frame.id).source, now_us);
  transport_->set_address(s_.claimer.claimed() ? s_.claimer.address() : j1939::kNullAddress);
}

void Publications::on_network_frame(const j1939::Id& id, const bus::CanFrame& frame,
                                    core::TimeUs now_us) {
  if (id.pgn == j1939::kPgnRequest) {
    on_request(frame, now_us);
    return;
  }
  if (id.pgn == summary::kPgnProprietaryA) {
    on_command(id, frame, now_us);
    return;
  }
  if (id.pgn == isobus::kPgnVtToEcu && frame.len <= 8 && vt_) {
    if (s_.claimer.claimed()) vt_->on_frame(id, frame, now_us);
    return;
  }
  if (id.pgn == isobus::kPgnProcessData) {  // the implement's too: Ingest decodes those
    if (tc_ && frame.len <= 8 && s_.claimer.claimed()) tc_->on_frame(id, frame, now_us);
    return;
  }
  if (s_.claimer.claimed() && transport_to(id, s_.claimer.address()))
    delivery_budget_.take(bus::frame_bits(frame), now_us);
  transport_->on_frame(frame, now_us, owed_);
  // Prior tiles (FG_PriorTile, to us) are the only transfers fieldgridd uses; the rest (DM1 of
  // other nodes by BAM) are counted and dropped.
  while (const j1939::TransportMessage* m = transport_->front_message()) {
    const bool to_us = s_.claimer.claimed() && m->destination == s_.claimer.address();
    const bool vt = to_us && vt_ && vt_->on_message(*m, s_.claimer.address(), now_us);
    const bool tc = to_us && !vt && tc_ && tc_->on_message(*m, s_.claimer.address(), now_us);
    if (!vt && !tc && (!to_us || !prior_->on_message(*m))) s_.counters.tp_messages_ignored.inc();
    transport_->pop_message();
  }
}

void Publications::on_request(const bus::CanFrame& frame, core::TimeUs now_us) {
  j1939::Request req;
  switch (j1939::decode_request(frame, s_.claimer.address(), req)) {
    case j1939::RequestStatus::kOk: break;
    case j1939::RequestStatus::kMalformed: s_.counters.rx_malformed.inc(); return;
    case j1939::RequestStatus::kOtherNode:
    case j1939::RequestStatus::kNotRequest: return;
  }
  if (req.pgn == j1939::kPgnAddressClaimed) {
    s_.claimer.on_frame(frame, now_us, owed_);
    return;
  }
  const j1939::RequestAction action =
      j1939::request_action(!req.global(), j1939::fieldgridd_serves(req.pgn));
  if (action == j1939::RequestAction::kIgnore) return;
  requests_.push({req.pgn, req.requester, action, now_us, !req.global()});
}

void Publications::on_command(const j1939::Id& id, const bus::CanFrame& frame,
                              core::TimeUs now_us) {
  if (id.destination != s_.claimer.address() || !s_.claimer.claimed()) {
    s_.counters.rx_unknown_pgn.inc();  // another node's proprietary traffic
    return;
  }
  if (frame.len > 0 && frame.data[0] == proto::kFieldCommandNewField) {
    proto::FieldCommand cmd;
    if (proto::decode_field_command(frame, cmd) != proto::Decode::kOk) {
      s_.counters.rx_malformed.inc();
      return;
    }
    new_field_->on_command(id.source, now_us);
    return;
  }
  if (frame.len > 0 && frame.data[0] == proto::kFieldCommandPriorList) {
    if (!prior_->on_list_command(frame, id.source, now_us)) s_.counters.rx_malformed.inc();
    return;
  }
  const summary::CommandResult r =
      publisher_->on_command(frame.data.data(), frame.len, id.source, now_us);
  if (r == summary::CommandResult::kMalformed) s_.counters.rx_malformed.inc();
  if (r == summary::CommandResult::kRefused) {
    requests_.push(
        {summary::kPgnProprietaryA, id.source, j1939::RequestAction::kNack, now_us, true});
  }
}

void Publications::publish(core::TimeUs now_us) {
  owed_.flush([this](const bus::CanFrame& f) { send(f); });
  hand_on_datum();
  s_.faults.update(now_us);
  s_.claimer.poll(now_us, s_.isobus);
  // Sessions bound to an address we no longer hold end there (j1939/transport.h).
  transport_->set_address(s_.claimer.claimed() ? s_.claimer.address() : j1939::kNullAddress);
  if (!s_.claimer.claimed()) return;
  const std::uint8_t sa = s_.claimer.address();
  if (sa != heartbeat_address_) {  // a new address starts a new heartbeat sequence
    heartbeat_.reset();
    heartbeat_address_ = sa;
  }
  bus::CanFrame frame;
  if (heartbeat_.due(now_us, sa, frame)) send(frame);
  answer_requests(now_us, sa);
  // The VT's "New field" soft key is the same command as the bus's, its commander the VT.
  if (vt_ && vt_->take_new_field_press())
    new_field_->on_command(vt_->client().vt_address(), now_us);
  NewField::Answer answer;
  if (new_field_->take_answer(answer)) {
    NewField::make_frame(answer, sa, frame);
    send(frame);
    if (vt_ && answer.commander == vt_->client().vt_address())
      vt_->show_new_field_answer(answer, now_us);
  }
  if (vt_) vt_->poll(now_us, sa, s_.isobus, *transport_);
  if (tc_) tc_->poll(now_us, sa, s_.isobus, *transport_);
  while (prior_->take_ack(sa, frame)) send(frame);
  prior_->poll_report(*transport_, now_us);
  send_periodic(now_us, sa);
  publish_summaries(now_us);
}

void Publications::hand_on_datum() {
  const pose::Ekf& ekf = s_.pose.ekf();
  if (!ekf.has_origin()) return;
  const pose::Geodetic& o = ekf.origin();
  if (store_ != nullptr && !datum_handed_) {
    // The global map's cells are ENU cells at this origin: persist it with them.
    store_->set_datum({o.latitude_deg, o.longitude_deg, o.height_m});
    datum_handed_ = true;
  }
  if (!publisher_datum_set_) {
    publisher_->set_datum(o.latitude_deg, o.longitude_deg, o.height_m);
    publisher_datum_set_ = true;
  }
}

void Publications::send_periodic(core::TimeUs now_us, std::uint8_t sa) {
  const PublishSettings& c = config_.publish;
  if (due(now_us, next_status_us_, c.status_period_us)) send_status(now_us, sa);
  if (due(now_us, next_hints_us_, c.hints_period_us)) send_section_hints(sa);
  if (due(now_us, next_pose_us_, c.pose_period_us)) send_machine_pose(sa);
  if (due(now_us, next_diagnostics_us_, c.diagnostics_period_us)) {
    send_diagnostics(sa);
    send_bus_health(sa);
    send_cycle_health(now_us, sa);
    send_map_integrity(now_us, sa);
    send_input_trust(sa);
    send_map_schedule(sa);
  }
  if (due(now_us, next_layer_stats_us_, c.layer_stats_period_us)) send_layer_stats(sa);
  if (dm1_schedule_.due(now_us, s_.faults.table().take_changed())) send_dm1(now_us, sa);
}

void Publications::answer_requests(core::TimeUs now_us, std::uint8_t sa) {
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
      s_.faults.clear_previous();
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

bool Publications::send_message(std::uint32_t pgn, core::TimeUs now_us, std::uint8_t sa) {
  switch (pgn) {
    case proto::kPgnProcessedAreaStatus: send_status(now_us, sa); return true;
    case proto::kPgnDiagnostics: send_diagnostics(sa); return true;
    case proto::kPgnBusHealth: send_bus_health(sa); return true;
    case proto::kPgnLayerStats: send_layer_stats(sa); return true;
    case proto::kPgnCycleHealth: send_cycle_health(now_us, sa); return true;
    case proto::kPgnSectionHints: send_section_hints(sa); return true;
    case proto::kPgnMachinePose: send_machine_pose(sa); return true;
    case proto::kPgnMapIntegrity: send_map_integrity(now_us, sa); return true;
    case proto::kPgnInputTrust: send_input_trust(sa); return true;
    case proto::kPgnLayerRefused: send_layer_refused(sa); return true;
    case proto::kPgnMapSchedule: send_map_schedule(sa); return true;
    case j1939::kPgnDm1: send_dm1(now_us, sa); return true;
    case j1939::kPgnDm2: send_dm2(now_us, sa); return true;
    default: return false;
  }
}

void Publications::send_status(core::TimeUs now_us, std::uint8_t sa) {
  proto::ProcessedAreaStatus st;
  st.processed_area_m2 = s_.map.coverage().processed_area_m2();
  st.overlap_area_m2 = s_.map.coverage().overlap_area_m2();
  st.sections_on = s_.pose.sections_on(now_us);
  send(proto::encode_processed_area_status(st, sa));
}

void Publications::send_diagnostics(std::uint8_t sa) {
  proto::Diagnostics dg;
  const proto::FastPacketAssembler::Counters& fp = s_.ingest.fast_packet_counters();
  const DaemonCounters& c = s_.counters;
  const proto::Nmea0183Reader::Counters& nmea = s_.ingest.nmea_counters();  // serial GNSS
  dg.rx_malformed = c.rx_malformed.value() + s_.claimer.counters().malformed.value() +
                    fp.aborted_out_of_order.value() + fp.aborted_new_sequence.value() +
                    fp.aborted_restarted.value() + fp.aborted_timeout.value() +
                    fp.aborted_short_frame.value() + fp.orphan_frames.value() +
                    fp.bad_length.value() + fp.no_free_session.value() +
                    transport_->counters().malformed.value() + nmea.checksum_errors.value() +
                    nmea.malformed.value() + nmea.overlong.value();
  dg.rx_not_available = c.rx_not_available.value();
  dg.rx_unknown_pgn = c.rx_unknown_pgn.value();
  dg.deadline_overruns = c.deadline_overruns.value();
  dg.section_count = config_.implement.section_count;
  dg.pose_valid = s_.pose.pose_valid();
  dg.mapping_active = s_.map.mapping_active();
  dg.storage_fault = s_.faults.active(Fault::kStorage);
  send(proto::encode_diagnostics(dg, sa));
}

void Publications::send_bus_health(std::uint8_t sa) {
  proto::BusHealth bh;
  bh.rx_overflow = s_.isobus.counters().rx_overflow.value() +
                   (s_.sensor != nullptr ? s_.sensor->counters().rx_overflow.value() : 0);
  bh.tx_failed = s_.counters.tx_dropped.value();
  bh.rx_foreign_source = s_.counters.rx_foreign_source.value();
  bh.rx_budget_hits = s_.counters.rx_budget_hits.value();
  const pose::Ekf::Counters& ec = s_.pose.ekf().counters();
  bh.pose_faults = ec.pose_invalidations.value() + ec.speed_rejected.value();
  bh.map_outside_or_truncated =
      s_.map.coverage().passes_outside() + s_.map.footprint().counters().truncated.value();
  send(proto::encode_bus_health(bh, sa));
}

void Publications::send_cycle_health(core::TimeUs now_us, std::uint8_t sa) {
  proto::CycleHealth h;
  if (period_cycles_ > 0) {
    h.cycle_mean_ms = static_cast<double>(period_cycle_sum_us_) / period_cycles_ / 1000.0;
    h.cycle_max_ms = static_cast<double>(period_cycle_max_us_) / 1000.0;
  }
  period_cycle_sum_us_ = period_cycle_max_us_ = 0;
  period_cycles_ = 0;
  h.bus_load_percent = s_.load.load_permille(now_us) / 10.0;
  h.own_bus_load_percent = s_.load.own_load_permille(now_us) / 10.0;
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

void Publications::send_map_integrity(core::TimeUs now_us, std::uint8_t sa) {
  proto::MapIntegrity mi;
  const pose::Ekf::Counters& ec = s_.pose.ekf().counters();
  const ism::ImplementFootprint::Counters& fc = s_.map.footprint().counters();
  mi.gnss_gated = static_cast<std::uint32_t>(ec.gnss_gated.value());
  mi.anchor_resets = static_cast<std::uint32_t>(ec.gnss_resets.value());
  mi.sweeps_held_back = static_cast<std::uint32_t>(fc.held_back.value());
  mi.sweeps_restarted = static_cast<std::uint32_t>(fc.restarted.value() + fc.jumped.value());
  mi.held_area_m2 = s_.gate.held_m2();
  mi.dropped_area_m2 = s_.gate.dropped_m2();
  bool frame_valid = false;
  s_.pose.map_from_odom(frame_valid);
  mi.anchor = config_.global_map.frame == MapFrame::kOdom ? proto::MapAnchor::kOdomFrame
              : s_.gate.anchored(now_us) && frame_valid   ? proto::MapAnchor::kAnchored
                                                          : proto::MapAnchor::kNotAnchored;
  send(proto::encode_map_integrity(mi, sa));
}

void Publications::send_map_schedule(std::uint8_t sa) {
  proto::MapSchedule m;
  const DaemonCounters& c = s_.counters;
  m.deferred_cycles = static_cast<std::uint32_t>(c.map_deferred.value());
  m.late_steps = static_cast<std::uint32_t>(c.map_late_steps.value());
  m.dropped = static_cast<std::uint32_t>(c.lidar_scans_dropped.value() + c.camera_dropped.value() +
                                         c.range_readings_dropped.value());
  // Since the last one, periodic or requested.
  const core::TimeUs latency_us = s_.map.take_latency_max();
  m.latency_available = latency_us != 0;
  m.latency_max_ms = static_cast<double>(latency_us) / 1e3;
  send(proto::encode_map_schedule(m, sa));
}

void Publications::send_input_trust(std::uint8_t sa) {
  proto::InputTrust it;
  it.address_violations = static_cast<std::uint32_t>(s_.counters.rx_address_violations.value());
  it.rx_unclaimed = static_cast<std::uint32_t>(s_.counters.rx_unclaimed_source.value());
  it.rx_implausible = static_cast<std::uint32_t>(s_.ingest.rx_implausible());
  it.source_conflicts = static_cast<std::uint32_t>(s_.ingest.source_conflicts());
  const pose::Ekf& ekf = s_.pose.ekf();
  const pose::OdometryCheck::Counters& oc = ekf.odometry().counters();
  it.odometry_drops =
      static_cast<std::uint32_t>(oc.speed_disagreements.value() + oc.pair_disagreements.value() +
                                 oc.course_disagreements.value());
  const int sensor = ekf.speed_sensor_in_use();
  if (sensor >= 0) {
    it.sensor = static_cast<proto::SpeedSensorInUse>(sensor);
    it.speed_scale_percent = (ekf.odometry().scale(sensor) - 1.0) * 100.0;
  }
  send(proto::encode_input_trust(it, sa));
}

void Publications::send_layer_stats(std::uint8_t sa) {
  const grid::SemanticGrid& local = s_.map.local();
  for (int l = 0; l < config_.grid.layer_count; ++l) {
    proto::LayerStats st;
    st.layer_index = static_cast<std::uint8_t>(l);
    st.occupied_cells = static_cast<std::uint32_t>(local.occupied_cells(l));
    st.free_cells = static_cast<std::uint32_t>(local.free_cells(l));
    st.patches_fused = s_.map.writer().fused(l);
    send(proto::encode_layer_stats(st, sa));
  }
  send_layer_refused(sa);
}

void Publications::send_layer_refused(std::uint8_t sa) {
  for (int l = 0; l < config_.grid.layer_count; ++l) {
    proto::LayerRefused r;
    r.layer_index = static_cast<std::uint8_t>(l);
    r.refused_cells = s_.map.writer().refused_cells(l);
    r.patches_refused = s_.map.writer().patches_refused(l);
    send(proto::encode_layer_refused(r, sa));
  }
}

void Publications::send_section_hints(std::uint8_t sa) {
  proto::SectionHints h;
  const unsigned n = config_.implement.section_count;
  h.look_ahead_m =
      std::abs(s_.pose.last_speed_mps()) * static_cast<double>(config_.hints.latency_us) / 1e6;
  for (unsigned k = n; k < core::kMaxSections; ++k) h.hints[k] = proto::SectionHint::kNotInstalled;
  if (!s_.pose.pose_valid() || !s_.map.have_global()) {
    for (unsigned k = 0; k < n; ++k) h.hints[k] = proto::SectionHint::kNotAvailable;
  } else {
    std::array<ism::Ahead, core::kMaxSections> ahead{};
    ism::sample_ahead(config_.implement, s_.map.coverage(), s_.map.last_global(), h.look_ahead_m,
                      config_.hints.processed_fraction, ahead);
    for (unsigned k = 0; k < n; ++k) h.hints[k] = hint_of(ahead[k]);
  }
  send(proto::encode_section_hints(h, sa));
}

void Publications::send_machine_pose(std::uint8_t sa) {
  proto::MachinePose mp;
  const pose::Pose2& g = s_.map.last_global();
  mp.valid = s_.pose.pose_valid() && s_.map.have_global();
  mp.x_m = g.x_m;
  mp.y_m = g.y_m;
  mp.heading_rad = core::kHalfPi - g.yaw_rad;  // ENU yaw -> clockwise from north
  send(proto::encode_machine_pose(mp, sa));
}

void Publications::send_dm1(core::TimeUs now_us, std::uint8_t sa) {
  j1939::Dm1Payload payload;
  s_.faults.table().encode(payload);
  send_dm(j1939::kPgnDm1, payload, now_us, sa);
}

void Publications::send_dm2(core::TimeUs now_us, std::uint8_t sa) {
  j1939::Dm1Payload payload;
  s_.faults.table().encode_previous(payload);
  send_dm(j1939::kPgnDm2, payload, now_us, sa);
}

void Publications::send_dm(std::uint32_t pgn, const j1939::Dm1Payload& payload, core::TimeUs now_us,
                           std::uint8_t sa) {
  if (!payload.needs_transport()) {
    bus::CanFrame f;
    const bool made = pgn == j1939::kPgnDm1 ? j1939::make_dm1_frame(payload, sa, f)
                                            : j1939::make_dm2_frame(payload, sa, f);
    if (made) send(f);
    return;
  }
  // Two or more faults: BAM to everyone (retried next period when the transport is busy).
  if (!transport_->send(pgn, j1939::kGlobalAddress, payload.data.data(), payload.len, now_us)
           .valid()) {
    s_.counters.tx_dropped.inc();
  }
}

void Publications::publish_summaries(core::TimeUs now_us) {
  // Publish what changed in the maps (bounded: 64 coverage blocks, one local layer a cycle).
  const int layers = config_.grid.layer_count;
  tile_view_->update(s_.map.local(), layers > 0 ? view_layer_ : -1, 64);
  if (layers > 0) view_layer_ = (view_layer_ + 1) % layers;
  // A busy bus shrinks the tile budget linearly to a tenth at 100 % (docs/summaries.md).
  const auto busy_permille = static_cast<std::uint32_t>(config_.summaries.busy_bus_percent * 10.0);
  const std::uint32_t rate =
      bus::busy_scaled_rate(tile_rate_bps_, s_.load.load_permille(now_us), busy_permille);
  if (rate != tile_budget_.rate_bps()) tile_budget_.set_rate(rate, now_us);
  const std::int64_t available = tile_budget_.available(now_us);
  throttled_ = rate < tile_rate_bps_ || (publisher_->pending_blocks() > 0 && available <= 0);
  publisher_->poll(now_us, *transport_, available > 0);
  // Transfers to us (prior tiles) within their own share, shrunk alike on a busy bus: while it
  // is spent, each next window is answered with CTS(0), repeated every Th, and the sender waits
  // (J1939-21 flow control); the release goes out in this cycle's poll below.
  const std::uint32_t delivery_rate =
      bus::busy_scaled_rate(delivery_rate_bps_, s_.load.load_permille(now_us), busy_permille);
  if (delivery_rate != delivery_budget_.rate_bps()) delivery_budget_.set_rate(delivery_rate, now_us);
  const bool hold = !delivery_budget_.may_send(now_us);
  if (hold && !delivery_held_) s_.counters.delivery_holds.inc();
  delivery_held_ = hold;
  transport_->set_receive_hold(hold);
  // Transport frames (tile transfers, DM1 BAM) go out as far as the budget has room.
  constexpr std::int64_t kFrameBits = 160;
  const std::size_t frames =
      available > 0 ? static_cast<std::size_t>((available + kFrameBits - 1) / kFrameBits) : 0;
  // The VT's pool transfer goes on top, within its own share (vt.upload_bus_percent).
  const std::size_t upload = vt_ ? vt_->client().upload_frames(now_us) : 0;
  const std::uint64_t before = s_.isobus.sent_bits();
  transport_->poll(now_us, s_.isobus, frames + upload);
  const std::uint64_t spent = s_.isobus.sent_bits() - before;
  const std::uint64_t own = std::min<std::uint64_t>(spent, frames * std::uint64_t{kFrameBits});
  if (own > 0) tile_budget_.take(static_cast<std::uint32_t>(own), now_us);
  if (spent > own) vt_->client().take_upload_bits(static_cast<std::uint32_t>(spent - own), now_us);
}

}  // namespace fg::app
