#include "app/cost_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "app/config.h"
#include "core/math.h"
#include "sensor/camera_frame.h"

namespace fg::app {

namespace {

// Reference-host constants in µs (docs/performance.md, "Bounded time"): fg_bench_daemon runs
// the maximum configured load and prints each sensor's measured steps beside these estimates;
// they sit 1.3-1.7x above the measured mean, so that a slow step rarely ends after the budget.
// Downward LiDAR: a step of beams, per beam and per splat cell and write target (the merge);
// a scan's write-out (the merge cache into the patches, the patches fused), per beam and per
// splat cell and write target; the visibility pass of a scan's first step, per beam.
constexpr double kLidarStepUs = 5.0;
constexpr double kLidarBeamUs = 0.3;
constexpr double kLidarSplatCellUs = 0.005;
constexpr double kLidarWriteOutUs = 5.0;
constexpr double kLidarWriteOutCellUs = 0.0025;
constexpr double kLidarVisibilityBeamUs = 0.05;
// Planar LiDAR: one step a scan; per beam, and per cell of the largest free-space polygon.
constexpr double kPlanarScanUs = 5.0;
constexpr double kPlanarBeamUs = 0.05;
constexpr double kPlanarCellUs = 0.0004;
// Camera: per band and per footprint cell of the IPM and the contradicting IPM; per list and
// per blob cell of the detections.
constexpr double kIpmBandUs = 25.0;
constexpr double kIpmCellUs = 0.038;
constexpr double kContradictingBandUs = 25.0;
constexpr double kContradictingCellUs = 0.072;
constexpr double kListUs = 10.0;
constexpr double kBlobCellUs = 0.036;
// Ultrasonic: per reading and per particle.
constexpr double kReadingUs = 20.0;
constexpr double kParticleUs = 0.1;

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

/// Parts of `whole` (µs, fixed + per-part share) so that a part takes at most `limit`.
std::uint32_t parts_for(double fixed, double whole, double limit) {
  if (whole + fixed <= limit || limit <= fixed) return 1;
  return static_cast<std::uint32_t>(std::ceil(whole / (limit - fixed)));
}

}  // namespace

CostModel::CostModel(const Config& c)
    : scale_(c.cycle.cost_scale),
      budget_us_(static_cast<core::TimeUs>(static_cast<double>(c.cycle.period_us) *
                                           c.cycle.map_budget_percent / 100.0)) {
  const double step_limit = static_cast<double>(budget_us_) * kStepShare / scale_;
  if (c.lidar.enabled) {
    const double beams = c.lidar.beam_count;
    if (c.lidar.mounting == LidarMounting::kPlanar) {
      lidar_planar_ = true;
      const double fov = std::min(2.0 * core::kPi, beams * std::fabs(c.lidar.increment_rad));
      const double reach = c.lidar.max_range_m / c.grid.resolution_m;
      lidar_step_fixed_ = kPlanarScanUs + kPlanarCellUs * fov / 2.0 * reach * reach;
      lidar_beam_ = kPlanarBeamUs;
      lidar_beams_per_step_ = c.lidar.beam_count;
    } else {
      const ism::DownwardConfig& d = c.resolved.lidar_downward;
      const double cells = d.model == ism::ErrorModel::kNone ? 1.0 : d.max_cells_per_splat;
      const int targets = (c.lidar.ground_layer.empty() ? 0 : 1) +
                          (c.lidar.crop_layer.empty() ? 0 : 1) +
                          (c.lidar.obstacle_layer.empty() ? 0 : 1);
      const double cell_targets = cells * std::max(1, targets);
      lidar_step_fixed_ = kLidarStepUs;
      lidar_beam_ = kLidarBeamUs + kLidarSplatCellUs * cell_targets;
      lidar_write_out_ = kLidarWriteOutUs + beams * kLidarWriteOutCellUs * cell_targets;
      lidar_visibility_ = d.clip_occluded && d.model != ism::ErrorModel::kNone
                              ? beams * kLidarVisibilityBeamUs
                              : 0.0;
      // One step if the whole scan and its write-out fit; else ranges of beams, then the
      // write-out in a step of its own (a split scan keeps its own patches between steps).
      // The first step also makes the visibility pass over the whole scan.
      if (lidar_step_fixed_ + lidar_visibility_ + beams * lidar_beam_ + lidar_write_out_ <=
          step_limit) {
        lidar_beams_per_step_ = c.lidar.beam_count;
      } else {
        const double fit =
            std::floor((step_limit - lidar_step_fixed_ - lidar_visibility_) / lidar_beam_);
        lidar_beams_per_step_ =
            static_cast<std::uint32_t>(std::clamp(fit, 1.0, std::ceil(beams / 2.0)));
      }
    }
    const double steps = std::ceil(beams / lidar_beams_per_step_);
    sustained_us_per_s_ += c.lidar.scan_rate_hz * (steps * lidar_step_fixed_ + lidar_visibility_ +
                                                   beams * lidar_beam_ + lidar_write_out_);
    if (lidar_planar_) {
      consider(lidar_step_fixed_ + beams * lidar_beam_,
               "a planar scan (lidar.beam_count, lidar.max_range_m)");
    } else if (lidar_beams_per_step_ == c.lidar.beam_count) {
      consider(lidar_step_fixed_ + lidar_visibility_ + beams * lidar_beam_ + lidar_write_out_,
               "a scan (lidar.beam_count, lidar.max_cells_per_splat)");
    } else {
      consider(lidar_step_fixed_ + lidar_visibility_ + lidar_beams_per_step_ * lidar_beam_,
               "a step of one beam (lidar.max_cells_per_splat)");
      consider(lidar_write_out_,
               "a scan's write-out (lidar.beam_count, lidar.max_cells_per_splat)");
    }
  }
  if (c.camera.enabled) {
    const double ipm = kIpmCellUs * c.resolved.camera_ipm.max_cells;
    ipm_bands_ = parts_for(kIpmBandUs, ipm, step_limit);
    ipm_band_ = kIpmBandUs + ipm / ipm_bands_;
    double image = ipm_bands_ * ipm_band_;
    consider(ipm_band_, "an IPM band");
    if (c.camera.contradicting) {
      const double con = kContradictingCellUs * c.resolved.camera_contradicting.max_cells;
      contradicting_bands_ = parts_for(kContradictingBandUs, con, step_limit);
      contradicting_band_ = kContradictingBandUs + con / contradicting_bands_;
      image += contradicting_bands_ * contradicting_band_;
      consider(contradicting_band_, "a contradicting-IPM band");
    }
    sustained_us_per_s_ += c.camera.image_rate_hz * image;
    if (c.camera.detections) {
      list_ = kListUs +
              kBlobCellUs * sensor::kMaxDetections * c.resolved.camera_bbox.max_cells_per_blob;
      sustained_us_per_s_ += c.camera.detection_rate_hz * list_;
      consider(list_, "a detection list");
    }
  }
  if (c.ultrasonic.enabled) {
    reading_ = kReadingUs + kParticleUs * c.ultrasonic.particles;
    sustained_us_per_s_ +=
        c.ultrasonic.reading_rate_hz * static_cast<double>(c.ultrasonic.sensors.size()) * reading_;
    consider(reading_, "an ultrasonic reading (ultrasonic.particles)");
  }
  sustained_us_per_s_ *= scale_;
  largest_step_ *= scale_;
}

void CostModel::consider(double step, const char* name) {
  if (step <= largest_step_) return;
  largest_step_ = step;
  largest_step_name_ = name;
}

core::TimeUs CostModel::lidar_step_us(std::uint32_t beams) const {
  return us(lidar_step_fixed_ + beams * lidar_beam_);
}

core::TimeUs CostModel::lidar_write_out_us() const { return us(lidar_write_out_); }

core::TimeUs CostModel::lidar_visibility_us() const { return us(lidar_visibility_); }

core::TimeUs CostModel::us(double estimate) const {
  return static_cast<core::TimeUs>(std::ceil(estimate * scale_));
}

void check_schedule(const Config& c, std::vector<std::string>& errors) {
  const CostModel m(c);
  const double budget = static_cast<double>(m.budget_us());
  const double period = static_cast<double>(c.cycle.period_us);
  const std::string budget_text =
      "cycle.map_budget_percent = " + num(c.cycle.map_budget_percent) +
      " of cycle.period_ms = " + num(period / 1e3) + " (" + num(budget) +
      " us a cycle, cycle.cost_scale = " + num(c.cycle.cost_scale) + ")";
  if (m.largest_step_us() > budget) {
    errors.push_back(budget_text + ": " + m.largest_step() + " is estimated at " +
                     num(std::round(m.largest_step_us())) +
                     " us, more than the budget; raise the budget or make the step smaller");
  }
  const double capacity = CostModel::kMaxSustainedShare * budget * 1e6 / period;
  if (m.sustained_us_per_s() > capacity) {
    errors.push_back(budget_text + ": the sensors at their configured rates need an estimated " +
                     num(std::round(m.sustained_us_per_s())) + " us a second, allowed " +
                     num(std::round(capacity)) + " (" + num(CostModel::kMaxSustainedShare * 100.0) +
                     " % of the budget); raise the budget, lower lidar.scan_rate_hz, "
                     "camera.image_rate_hz, camera.detection_rate_hz, "
                     "ultrasonic.reading_rate_hz, or make the ISMs cheaper");
  }
  const double others = CostModel::kOtherStagesUs * c.cycle.cost_scale;
  if (budget + others > period) {
    errors.push_back(budget_text + " leaves the receive, pose and publish stages (estimated " +
                     num(std::round(others)) + " us) no room within the period");
  }
}

}  // namespace fg::app
