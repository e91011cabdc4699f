#include "app/tc_display.h"

#include <cmath>

#include "ism/implement/implement_footprint.h"

namespace fg::app {
namespace {

std::int32_t mm(double m) { return static_cast<std::int32_t>(std::lround(m * 1000.0)); }

/// The device description's inputs: offsets from the vehicle's reference point (ISO 11783-10:
/// X forward, Y to the right), the sections side by side left to right as the footprint lays
/// them (docs/configuration.md, "Geometry conventions").
isobus::DdopConfig ddop_config(const Config& c, std::uint64_t name) {
  isobus::DdopConfig d;
  for (std::size_t k = 0; k < d.name.size(); ++k)
    d.name[k] = static_cast<std::uint8_t>((name >> (8 * k)) & 0xFF);
  d.software_version = FIELDGRID_VERSION;
  d.serial_number = "0";
  const ism::ImplementGeometry& g = c.implement;
  d.sections = g.section_count;
  d.boom_offset_x_mm = mm(g.offset_longitudinal_m);
  d.boom_offset_y_mm = mm(-g.offset_lateral_m);
  double total = 0.0;
  for (unsigned k = 0; k < g.section_count; ++k) total += g.section_width_m[k];
  double left = g.offset_lateral_m + total / 2.0;  // the left edge, left positive
  for (unsigned k = 0; k < g.section_count && k < isobus::kMaxTcSections; ++k) {
    const double w = g.section_width_m[k];
    d.section_offset_x_mm[k] = mm(g.offset_longitudinal_m);
    d.section_offset_y_mm[k] = mm(-(left - w / 2.0));
    d.section_width_mm[k] = mm(w);
    left -= w;
  }
  return d;
}

std::uint32_t rounded(double v) {
  return v <= 0.0 ? 0u : v >= 4.0e9 ? 4'000'000'000u : static_cast<std::uint32_t>(std::lround(v));
}
}  // namespace

TcDisplay::TcDisplay(const Config& config, std::uint64_t name, const MapStage& map,
                     const PoseStage& pose)
    : config_(config),
      map_(map),
      pose_(pose),
      ddop_(ddop_config(config, name)),
      client_(ddop_, isobus::TcClientConfig{
                         static_cast<std::uint32_t>(config.tc.bus_budget_percent / 100.0 *
                                                    config.summaries.bitrate),
                         6'000'000}) {}

void TcDisplay::poll(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx,
                     j1939::TransportProtocol& tp) {
  const std::uint16_t on = pose_.sections_on(now_us);
  const double dt_s = last_us_ == 0 ? 0.0 : static_cast<double>(now_us - last_us_) * 1e-6;
  last_us_ = now_us;
  if (on != 0) worked_s_ += dt_s;
  distance_mm_ += std::abs(pose_.last_speed_mps()) * dt_s * 1000.0;
  view_.total_area_m2 = rounded(map_.coverage().processed_area_m2());
  view_.effective_total_time_s = rounded(std::floor(worked_s_));
  view_.working_width_mm = rounded(ism::working_width_m(config_.implement, on) * 1000.0);
  view_.work_state = on != 0 ? 1 : 0;
  view_.section_control_state = 0;  // the sections are switched by the implement, not by us
  for (unsigned k = 0; k < isobus::kMaxTcSections; ++k)
    view_.sections[k] =
        static_cast<std::uint8_t>(k < config_.implement.section_count ? ((on >> k) & 1u) : 3u);
  view_.distance_mm = static_cast<std::uint64_t>(distance_mm_);
  client_.poll(now_us, sa, view_, tx, tp);
}

}  // namespace fg::app
