#include "app/vt_display.h"

#include <cmath>
#include <cstdio>
#include <cstring>

#include "ism/implement/section_hints.h"

namespace fg::app {
namespace {

/// Short words for the health line (at most 24 characters, the rest says how many more).
const char* fault_words(Fault f) {
  switch (f) {
    case Fault::kSpeedMissing: return "Speed input missing";
    case Fault::kHeadingMissing: return "Heading missing";
    case Fault::kProcessDataMissing: return "Process data missing";
    case Fault::kLidarMissing: return "LiDAR missing";
    case Fault::kCameraMissing: return "Camera missing";
    case Fault::kUltrasonicMissing: return "Ultrasonic missing";
    case Fault::kPoseLost: return "Pose lost";
    case Fault::kDeadlineOverrun: return "Cycle overrun";
    case Fault::kStorage: return "Storage fault";
    case Fault::kSourceConflict: return "Two sources, none used";
    case Fault::kInputErratic: return "Implausible input";
    case Fault::kOdometryDisagrees: return "Odometry disagrees";
    case Fault::kMapNotAnchored: return "Map not anchored";
    case Fault::kAddressViolation: return "Address conflict";
    case Fault::kSnapshotSetAside: return "Snapshot set aside";
    case Fault::kJournalDamaged: return "Journal damaged";
    case Fault::kDatumSetAside: return "Datum set aside";
    case Fault::kFinalSaveFailed: return "Final save failed";
    case Fault::kStateDirLost: return "State directory lost";
    case Fault::kEvidenceRefused: return "Evidence refused";
    case Fault::kCanopenSensorLost: return "CANopen sensor lost";
    case Fault::kTilesSetAside: return "Tile set aside";
    case Fault::kTilesFailing: return "Tiles failing";
    case Fault::kCount: break;
  }
  return "Fault";
}

/// Which fault the health line names first: the ones that stop or falsify the map.
constexpr std::array<Fault, 8> kFirst{Fault::kPoseLost,       Fault::kMapNotAnchored,
                                      Fault::kStorage,        Fault::kStateDirLost,
                                      Fault::kLidarMissing,   Fault::kCameraMissing,
                                      Fault::kUltrasonicMissing, Fault::kCanopenSensorLost};

const char* refusal_words(std::uint16_t value) {
  switch (static_cast<NewField::Refusal>(value)) {
    case NewField::Refusal::kMoving: return "stop first";
    case NewField::Refusal::kBusy: return "busy";
    case NewField::Refusal::kStorageFailing: return "storage fault";
    case NewField::Refusal::kNoStorage: return "no storage";
    case NewField::Refusal::kArchiveFailed: return "not archived";
  }
  return "refused";
}

std::uint32_t rounded(double v) {
  return v <= 0.0 ? 0u : v >= 4.0e9 ? 4'000'000'000u : static_cast<std::uint32_t>(std::lround(v));
}
}  // namespace

VtDisplay::VtDisplay(const Config& config, const isobus::PoolFile& pool, const MapStage& map,
                     const PoseStage& pose, const FaultMonitor& faults)
    : config_(config),
      map_(map),
      pose_(pose),
      faults_(faults),
      client_(pool,
              isobus::VtClientConfig{
                  static_cast<std::uint32_t>(config.vt.bus_budget_percent / 100.0 *
                                             config.summaries.bitrate),
                  static_cast<std::uint32_t>(config.vt.upload_bus_percent / 100.0 *
                                             config.summaries.bitrate),
                  3'000'000, 4}),
      side_(pool.picture_side) {
  view_.health.fill(' ');
  view_.sections.fill(isobus::Fill::kSectionOff);
  view_.hints.fill(isobus::Fill::kHintNotAvailable);
}

void VtDisplay::show_new_field_answer(const NewField::Answer& a, core::TimeUs now_us) {
  answer_ = a;
  answer_until_us_ = now_us + kAnswerShownUs;
}

void VtDisplay::set_health(const char* text) {
  view_.health.fill(' ');
  const std::size_t n = std::strlen(text);
  std::memcpy(view_.health.data(), text, n < view_.health.size() ? n : view_.health.size());
}

void VtDisplay::build_view(core::TimeUs now_us) {
  using isobus::Fill;
  using isobus::VtView;
  const grid::CoverageMap& coverage = map_.coverage();
  const double processed = coverage.processed_area_m2();
  const double overlap = coverage.overlap_area_m2();
  view_.numbers[VtView::kProcessedM2] = rounded(processed);
  view_.numbers[VtView::kOverlapM2] = rounded(overlap);
  view_.numbers[VtView::kOverlapPermille] = processed > 0.0 ? rounded(1000.0 * overlap / processed)
                                                            : 0u;
  view_.numbers[VtView::kSpeedMmS] = rounded(std::abs(pose_.last_speed_mps()) * 1000.0);
  view_.numbers[VtView::kActiveFaults] =
      static_cast<std::uint32_t>(faults_.table().active_count());
  const std::uint16_t on = pose_.sections_on(now_us);
  const unsigned n = config_.implement.section_count;
  std::uint32_t working = 0;
  for (unsigned k = 0; k < n && k < isobus::kMaxVtSections; ++k) {
    const bool w = (on >> k) & 1u;
    working += w ? 1u : 0u;
    view_.sections[k] = w ? Fill::kSectionWorking : Fill::kSectionOff;
  }
  view_.numbers[VtView::kSectionsWorking] = working;
  picture_valid_ = pose_.pose_valid() && map_.have_global();
  if (!picture_valid_) {
    for (unsigned k = 0; k < n && k < isobus::kMaxVtSections; ++k)
      view_.hints[k] = Fill::kHintNotAvailable;
  } else {
    const double look_ahead_m = std::abs(pose_.last_speed_mps()) *
                                static_cast<double>(config_.hints.latency_us) / 1e6;
    std::array<ism::Ahead, core::kMaxSections> ahead{};
    ism::sample_ahead(config_.implement, coverage, map_.last_global(), look_ahead_m,
                      config_.hints.processed_fraction, ahead);
    for (unsigned k = 0; k < n && k < isobus::kMaxVtSections; ++k) {
      view_.hints[k] = ahead[k] == ism::Ahead::kProcessed     ? Fill::kHintOff
                       : ahead[k] == ism::Ahead::kUnprocessed ? Fill::kHintOn
                                                              : Fill::kHintNotAvailable;
    }
    const double cell = config_.vt.picture_cell_m;
    centre_i_ = std::llround(map_.last_global().x_m / cell);
    centre_j_ = std::llround(map_.last_global().y_m / cell);
  }
  view_.pose_lost = faults_.active(Fault::kPoseLost);
  view_.sensor_lost = faults_.active(Fault::kLidarMissing) ||
                      faults_.active(Fault::kCameraMissing) ||
                      faults_.active(Fault::kUltrasonicMissing) ||
                      faults_.active(Fault::kCanopenSensorLost);
  // The health line: a soft key's answer for a while, else the first fault, else the state.
  char text[64];  // set_health() keeps the first kHealthChars
  if (now_us < answer_until_us_) {
    if (answer_.control == j1939::AckControl::kAck)
      std::snprintf(text, sizeof text, "New field %u started", static_cast<unsigned>(answer_.value));
    else
      std::snprintf(text, sizeof text, "New field refused, %s", refusal_words(answer_.value));
  } else if (view_.numbers[VtView::kActiveFaults] > 0) {
    const char* first = nullptr;
    for (Fault f : kFirst)
      if (first == nullptr && faults_.active(f)) first = fault_words(f);
    for (std::size_t k = 0; first == nullptr && k < kFaultDtcs.size(); ++k)
      if (faults_.active(static_cast<Fault>(k))) first = fault_words(static_cast<Fault>(k));
    const unsigned more = view_.numbers[VtView::kActiveFaults] - 1;
    if (more > 0)
      std::snprintf(text, sizeof text, "%s (+%u)", first != nullptr ? first : "Fault", more);
    else
      std::snprintf(text, sizeof text, "%s", first != nullptr ? first : "Fault");
  } else {
    std::snprintf(text, sizeof text, "%s", working > 0 ? "Working" : "Ready");
  }
  set_health(text);
}

isobus::Fill VtDisplay::cell(int i, int j) const {
  if (!picture_valid_) return isobus::Fill::kUnknown;
  // Column i from the west, row j from the north; the machine within half a cell of the
  // picture's centre.
  const double size = config_.vt.picture_cell_m;
  const double x = (static_cast<double>(centre_i_ - side_ / 2 + i) + 0.5) * size;
  const double y = (static_cast<double>(centre_j_ + side_ / 2 - 1 - j) + 0.5) * size;
  const grid::CoverageMap& coverage = map_.coverage();
  const grid::Lattice& lat = coverage.lattice();
  const auto ci = static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m));
  const auto cj = static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) / lat.resolution_m));
  if (ci < 0 || cj < 0 || ci >= coverage.width() || cj >= coverage.height())
    return isobus::Fill::kUnknown;  // beyond the global map
  const std::uint8_t passes = coverage.passes(ci, cj);
  return passes >= 2 ? isobus::Fill::kOverlap
         : passes == 1 ? isobus::Fill::kProcessed
                       : isobus::Fill::kFree;
}

void VtDisplay::poll(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx,
                     j1939::TransportProtocol& tp) {
  build_view(now_us);
  client_.poll(now_us, sa, view_, *this, tx, tp);
}

}  // namespace fg::app
