#include "app/ingest.h"

#include <cmath>

#include "app/receive_time.h"
#include "core/math.h"
#include "isobus/vt_client.h"
#include "j1939/request.h"
#include "j1939/transport.h"
#include "summary/publisher.h"

namespace fg::app {
namespace {
// Plausibility of a frame after the previous one of the same node and message (SourceSelector).
// Bounds are what a tractor can do, with the resolution of the messages: they never reject a
// real machine and reject nearly every random value.
constexpr double kMaxAccelMps2 = 10.0;   ///< wheel spin-up, braking
constexpr double kMaxYawRateRadS = 1.6;  ///< 90 deg/s
constexpr double kMaxGroundSpeedMps = 25.0;

/// Speed (signed, m/s) of one of WBSD / GBSD / MSS after its own previous value: no faster
/// than a ground vehicle, within acceleration plus the resolution of a noisy sensor.
bool plausible_speed(const SourceSelector::Sample& ref, const SourceSelector::Sample& s,
                     double dt_s) {
  return std::fabs(s.a) <= kMaxGroundSpeedMps &&
         std::fabs(s.a - ref.a) <= kMaxAccelMps2 * dt_s + 0.3;
}
/// True heading (rad): within the turn rate, plus 5 degrees.
bool plausible_heading(const SourceSelector::Sample& ref, const SourceSelector::Sample& s,
                       double dt_s) {
  return std::fabs(std::remainder(s.a - ref.a, core::kTwoPi)) <= kMaxYawRateRadS * dt_s + 0.087;
}
/// WGS84 position (latitude, longitude in degrees): within speed, plus 10 m of GNSS jumps.
bool plausible_position(const SourceSelector::Sample& ref, const SourceSelector::Sample& s,
                        double dt_s) {
  constexpr double kMetresPerDegree = 111'320.0;
  const double north = (s.a - ref.a) * kMetresPerDegree;
  const double east = (s.b - ref.b) * kMetresPerDegree * std::cos(core::deg_to_rad(ref.a));
  return std::hypot(north, east) <= kMaxGroundSpeedMps * dt_s + 10.0;
}
bool plausible_any(const SourceSelector::Sample&, const SourceSelector::Sample&, double) {
  return true;
}

SourceSelector::Config source_config(int address, std::uint64_t name, core::TimeUs release_us) {
  SourceSelector::Config c;
  c.address = address;
  c.name = name;
  c.release_us = release_us;
  c.reseed_us = release_us > 1'000'000 ? release_us : 1'000'000;
  return c;
}

double signed_speed(double speed_mps, proto::Direction direction) {
  return direction == proto::Direction::kReverse ? -speed_mps : speed_mps;
}
}  // namespace

// Speed: one node (the tractor's, which sends WBSD); each message checked after its own
// previous value (the three differ by slip; odometry_check.h compares them), the source's
// implausible values kept. Navigation: heading (the key), rate of turn and attitude from the
// node that sends it. GNSS: 129025 and 129029 from one receiver, one position reference for
// both. Section states have no redundancy to check: the sender is judged by identity alone.
const std::array<Ingest::Route, 9> Ingest::kRoutes{{
    {proto::kPgnWheelBasedSpeedDistance, &Ingest::decode_wbsd, Group::kSpeed, 0, true,
     plausible_speed, false, Input::Kind::kWheel},
    {proto::kPgnGroundBasedSpeedDistance, &Ingest::decode_gbsd, Group::kSpeed, 1, false,
     plausible_speed, false, Input::Kind::kGround},
    {proto::kPgnMachineSelectedSpeed, &Ingest::decode_mss, Group::kSpeed, 2, false, plausible_speed,
     false, Input::Kind::kMachineSpeed},
    {proto::kPgnVehicleHeading, &Ingest::decode_heading, Group::kNavigation, 0, true,
     plausible_heading, true, Input::Kind::kHeading},
    {proto::kPgnRateOfTurn, &Ingest::decode_rate, Group::kNavigation, 1, false, plausible_any, true,
     Input::Kind::kRateOfTurn},
    {proto::kPgnAttitude, &Ingest::decode_attitude, Group::kNavigation, 2, false, plausible_any,
     true, Input::Kind::kAttitude},
    {proto::kPgnPositionRapid, &Ingest::decode_rapid, Group::kGnss, 0, true, plausible_position,
     true, Input::Kind::kPositionRapid},
    {proto::kPgnGnssPositionData, &Ingest::decode_gnss, Group::kGnss, 0, true, plausible_position,
     true, Input::Kind::kGnssPosition},
    {proto::kPgnProcessData, &Ingest::decode_sections, Group::kImplement, 0, true, plausible_any,
     true, Input::Kind::kSections},
}};

Ingest::Ingest(const Config& config, j1939::AddressClaimer& claimer, NetworkFrames& network,
               DaemonCounters& counters)
    : config_(config),
      claimer_(claimer),
      network_(network),
      counters_(counters),
      speed_sources_(source_config(config.ingest.speed_source_address,
                                   config.ingest.speed_source_name, config.pose.speed_timeout_us)),
      navigation_sources_(source_config(config.ingest.heading_source_address,
                                        config.ingest.heading_source_name,
                                        config.pose.heading_timeout_us)),
      gnss_sources_(source_config(config.ingest.gnss_source_address, config.ingest.gnss_source_name,
                                  config.pose.gnss_quality_timeout_us)),
      implement_sources_(source_config(config.ingest.implement_source_address,
                                       config.ingest.implement_source_name,
                                       config.implement.process_data_timeout_us)) {}

void Ingest::on_frame(const bus::CanFrame& frame, core::TimeUs now_us) {
  if (!frame.extended) {
    counters_.rx_unknown_pgn.inc();
    return;
  }
  const j1939::Id id = j1939::decode_id(frame.id);
  if (id.pgn == j1939::kPgnAddressClaimed) {
    network_.on_address_claim(frame, now_us);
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
  // Process data is the task controller's (for the TC client) and the implement's section
  // states (the route below) alike.
  if (id.pgn == proto::kPgnProcessData) network_.on_network_frame(id, frame, now_us);
  switch (id.pgn) {
    case j1939::kPgnRequest:
    case summary::kPgnProprietaryA:
    case j1939::kPgnTpCm:
    case j1939::kPgnTpDt:
    case j1939::kPgnEtpCm:
    case j1939::kPgnEtpDt:
    case isobus::kPgnVtToEcu: network_.on_network_frame(id, frame, now_us); return;
    default: break;
  }
  for (const Route& route : kRoutes) {
    if (route.pgn != id.pgn) continue;
    if ((serial_gnss_ && route.group == Group::kGnss) ||
        (sensor_attitude_ && route.kind == Input::Kind::kAttitude)) {
      counters_.rx_foreign_source.inc();
      return;
    }
    Input& in = inputs_[static_cast<std::size_t>(input_count_)];  // one frame, at most one input
    SourceSelector::Sample sample;
    const Decoded d = (this->*route.decode)(frame, id, now_us, in, sample);
    if (d == Decoded::kDrop) return;
    if (!from_source(route, id, d == Decoded::kJudged ? &sample : nullptr, now_us)) return;
    in.kind = route.kind;
    in.t_us = input_time(frame, now_us);
    ++input_count_;
    if (in.kind == Input::Kind::kHeading) {
      have_bus_heading_ = true;
      bus_heading_us_ = in.t_us;
    }
    return;
  }
  counters_.rx_unknown_pgn.inc();
}

bool Ingest::malformed(proto::Decode d) {
  if (d == proto::Decode::kMalformed) counters_.rx_malformed.inc();
  if (d == proto::Decode::kNotAvailable) counters_.rx_not_available.inc();
  return d == proto::Decode::kMalformed;
}

// Speeds flagged not available are queued too (the estimator does not use them): the frame
// still speaks for its source.
Ingest::Decoded Ingest::decode_wbsd(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                    Input& in, SourceSelector::Sample& sample) {
  if (malformed(proto::decode_wbsd(frame, in.wheel))) return Decoded::kDrop;
  sample.a = signed_speed(in.wheel.speed_mps, in.wheel.direction);
  return in.wheel.speed_valid ? Decoded::kJudged : Decoded::kUnjudged;
}

Ingest::Decoded Ingest::decode_gbsd(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                    Input& in, SourceSelector::Sample& sample) {
  if (malformed(proto::decode_gbsd(frame, in.ground))) return Decoded::kDrop;
  sample.a = signed_speed(in.ground.speed_mps, in.ground.direction);
  return in.ground.speed_valid ? Decoded::kJudged : Decoded::kUnjudged;
}

Ingest::Decoded Ingest::decode_mss(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                   Input& in, SourceSelector::Sample& sample) {
  if (malformed(proto::decode_mss(frame, in.mss))) return Decoded::kDrop;
  sample.a = signed_speed(in.mss.speed_mps, in.mss.direction);
  return in.mss.speed_valid ? Decoded::kJudged : Decoded::kUnjudged;
}

Ingest::Decoded Ingest::decode_heading(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                       Input& in, SourceSelector::Sample& sample) {
  proto::VehicleHeading v;
  const proto::Decode d = proto::decode_vehicle_heading(frame, v);
  malformed(d);
  if (d != proto::Decode::kOk) return Decoded::kDrop;
  in.heading_rad = proto::true_heading_rad(v);
  sample.a = in.heading_rad;
  return Decoded::kJudged;
}

Ingest::Decoded Ingest::decode_rate(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                    Input& in, SourceSelector::Sample&) {
  const proto::Decode d = proto::decode_rate_of_turn(frame, in.rate);  // bounds checked
  malformed(d);
  return d == proto::Decode::kOk ? Decoded::kUnjudged : Decoded::kDrop;
}

Ingest::Decoded Ingest::decode_attitude(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                        Input& in, SourceSelector::Sample&) {
  const proto::Decode d = proto::decode_attitude(frame, in.attitude);
  malformed(d);
  return d == proto::Decode::kOk ? Decoded::kUnjudged : Decoded::kDrop;
}

Ingest::Decoded Ingest::decode_rapid(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                     Input& in, SourceSelector::Sample& sample) {
  const proto::Decode d = proto::decode_position_rapid(frame, in.rapid);
  malformed(d);
  if (d != proto::Decode::kOk) return Decoded::kDrop;
  sample = {in.rapid.latitude_deg, in.rapid.longitude_deg};
  return in.rapid.valid ? Decoded::kJudged : Decoded::kUnjudged;
}

// Judged by the whole message's value, so reassembled first: but only from a node that may be
// the source (others cannot take the assembler's sessions).
Ingest::Decoded Ingest::decode_gnss(const bus::CanFrame& frame, const j1939::Id& id,
                                    core::TimeUs now_us, Input& in,
                                    SourceSelector::Sample& sample) {
  if (!gnss_sources_.may_use(id.source, claimer_.name_at(id.source), now_us)) {
    counters_.rx_foreign_source.inc();
    return Decoded::kDrop;
  }
  proto::FastPacketMessage& m = fast_packet_;
  if (!fast_packets_.accept(frame, input_time(frame, now_us), m)) {
    return Decoded::kDrop;  // more frames to come (or aborted)
  }
  // Not available still counts: the quality (no fix) is used.
  if (malformed(proto::decode_gnss_position(m.data.data(), m.len, in.gnss))) return Decoded::kDrop;
  sample = {in.gnss.latitude_deg, in.gnss.longitude_deg};
  return in.gnss.position_valid ? Decoded::kJudged : Decoded::kUnjudged;
}

Ingest::Decoded Ingest::decode_sections(const bus::CanFrame& frame, const j1939::Id&, core::TimeUs,
                                        Input& in, SourceSelector::Sample&) {
  proto::ProcessData v;
  const proto::Decode d = proto::decode_process_data(frame, v);
  malformed(d);
  if (d != proto::Decode::kOk || v.command != proto::kPdCommandValue ||
      v.ddi != proto::kDdiActualCondensedWorkState1To16 ||
      (config_.implement.element_number >= 0 &&
       v.element_number != config_.implement.element_number)) {
    return Decoded::kDrop;  // other process data is legitimate traffic we do not use
  }
  std::uint16_t on = 0;
  for (unsigned s = 0; s < config_.implement.section_count; ++s) {
    const proto::SectionState st = proto::condensed_section(v.value, s);
    if (st == proto::SectionState::kError || st == proto::SectionState::kNotInstalled) {
      counters_.rx_not_available.inc();  // a configured section without a usable state:
      return Decoded::kDrop;             // the frame is ignored, the last states stand
    }
    if (st == proto::SectionState::kOn) on = static_cast<std::uint16_t>(on | (1u << s));
  }
  in.sections = on;
  return Decoded::kJudged;  // every frame counts for learning
}

SourceSelector& Ingest::group(Group g) {
  switch (g) {
    case Group::kSpeed: return speed_sources_;
    case Group::kNavigation: return navigation_sources_;
    case Group::kGnss: return gnss_sources_;
    case Group::kImplement: break;
  }
  return implement_sources_;
}

bool Ingest::from_source(const Route& route, const j1939::Id& id,
                         const SourceSelector::Sample* sample, core::TimeUs now_us) {
  using V = SourceSelector::Verdict;
  const Plausible check = route.plausible;
  const V v = group(route.group)
                  .offer(
                      id.source, claimer_.name_at(id.source), route.slot, route.key, sample, now_us,
                      [check](const SourceSelector::Sample& ref, const SourceSelector::Sample& s,
                              double dt_s) { return check(ref, s, dt_s); },
                      route.drop_implausible);
  switch (v) {
    case V::kUse: return true;
    case V::kUnclaimed: counters_.rx_unclaimed_source.inc(); return false;
    case V::kImplausible: return false;  // counted by the group (rx_implausible())
    case V::kLearning: return false;     // a candidate's frames while its group learns
    case V::kForeign:
    case V::kConflict: counters_.rx_foreign_source.inc(); return false;
  }
  return false;
}

core::TimeUs Ingest::input_time(const bus::CanFrame& frame, core::TimeUs now_us) {
  return ordered(received_at(frame, now_us));
}

core::TimeUs Ingest::ordered(core::TimeUs t_us) {
  if (t_us < last_input_us_) t_us = last_input_us_;
  last_input_us_ = t_us;
  return t_us;
}

void Ingest::on_sensor_attitude(const proto::Attitude& attitude, const bus::CanFrame& frame,
                                core::TimeUs now_us) {
  if (sensor_inputs_ == kMaxSensorInputsPerCycle) {
    counters_.canopen_inputs_dropped.inc();
    return;
  }
  ++sensor_inputs_;
  Input& in = inputs_[static_cast<std::size_t>(input_count_)];
  in.kind = Input::Kind::kAttitude;
  in.attitude = attitude;
  in.t_us = input_time(frame, now_us);
  ++input_count_;
}

void Ingest::on_gnss_bytes(const std::uint8_t* data, std::size_t n, core::TimeUs now_us) {
  for (std::size_t i = 0; i < n; ++i) {
    if (nmea_.push(data[i], sentence_)) on_sentence(sentence_, now_us);
  }
}

void Ingest::on_sentence(const proto::NmeaSentence& s, core::TimeUs now_us) {
  Input& in = inputs_[static_cast<std::size_t>(input_count_)];  // one sentence, at most one input
  switch (s.type) {
    case proto::NmeaType::kGga:
      in.kind = Input::Kind::kNmeaGga;
      in.nmea_gga = s.gga;
      in.gst_sigma_valid = have_gst_ && gst_quality_ == s.gga.quality &&
                           now_us - gst_us_ <= config_.pose.gnss_quality_timeout_us;
      in.gst_sigma_m = gst_sigma_m_;
      gga_quality_ = s.gga.quality;
      break;
    case proto::NmeaType::kHdt:
    case proto::NmeaType::kThs:
      if (!s.heading.valid) return;  // as a 127250 not available: no input
      if (have_bus_heading_ &&
          now_us - bus_heading_us_ <= config_.pose.heading_timeout_us) {  // one heading source
        counters_.gnss_heading_superseded.inc();
        return;
      }
      in.kind = Input::Kind::kHeading;
      in.heading_rad = core::deg_to_rad(s.heading.heading_deg);
      break;
    case proto::NmeaType::kGst:
      if (s.gst.valid) {
        have_gst_ = true;
        gst_us_ = now_us;
        gst_quality_ = gga_quality_;
        gst_sigma_m_ = std::sqrt(0.5 * (s.gst.sigma_latitude_m * s.gst.sigma_latitude_m +
                                        s.gst.sigma_longitude_m * s.gst.sigma_longitude_m));
      }
      return;
    case proto::NmeaType::kRmc:
    case proto::NmeaType::kVtg: return;
  }
  in.t_us = ordered(now_us);
  ++input_count_;
}

std::uint64_t Ingest::rx_implausible() const {
  return speed_sources_.counters().implausible.value() +
         navigation_sources_.counters().implausible.value() +
         gnss_sources_.counters().implausible.value() +
         implement_sources_.counters().implausible.value();
}

std::uint64_t Ingest::source_conflicts() const {
  return speed_sources_.counters().conflicts.value() +
         navigation_sources_.counters().conflicts.value() +
         gnss_sources_.counters().conflicts.value() +
         implement_sources_.counters().conflicts.value();
}

bool Ingest::conflict(core::TimeUs now_us) const {
  return speed_sources_.conflict(now_us) || navigation_sources_.conflict(now_us) ||
         gnss_sources_.conflict(now_us) || implement_sources_.conflict(now_us);
}

bool Ingest::erratic(core::TimeUs now_us) const {
  return speed_sources_.erratic(now_us) || navigation_sources_.erratic(now_us) ||
         gnss_sources_.erratic(now_us) || implement_sources_.erratic(now_us);
}

}  // namespace fg::app
