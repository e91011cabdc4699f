#include "app/pose_stage.h"

#include <cmath>

#include "app/pose_inputs.h"
#include "ism/implement/implement_footprint.h"

namespace fg::app {

PoseStage::PoseStage(const Config& config, AnchorGate& gate, DaemonCounters& counters)
    : config_(config), gate_(gate), counters_(counters), ekf_(config.pose) {}

void PoseStage::run(Ingest& ingest, const SensorChannels& channels, core::TimeUs now_us) {
  step_count_ = 0;
  for (int k = 0; k < ingest.input_count(); ++k) {
    const Input& in = ingest.inputs()[k];
    for (SensorChannel* c : channels) c->capture_poses(ekf_, in.t_us);
    apply(in);
  }
  // The rest, before the filter moves on to now.
  for (SensorChannel* c : channels) c->capture_poses(ekf_, ~core::TimeUs{0});
  ekf_.tick(now_us);
  ingest.advance_to(now_us);
  pose_valid_ = ekf_.valid(now_us);
  // The footprint is swept up to the latest speed reading, never extrapolated beyond it: when
  // the speed stops, the map stops where the last measurement put the machine.
  if (!pose_valid_) {
    push_step(now_us, 0);  // a break: the footprint restarts after the gap
  } else if (last_speed_us_ > last_step_us_) {
    push_step(last_speed_us_, sections_on(last_speed_us_));
  }
}

void PoseStage::apply(const Input& in) {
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
    case Input::Kind::kGnssPosition:
    case Input::Kind::kNmeaGga: apply_fix(in); break;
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

void PoseStage::apply_fix(const Input& in) {
  const pose::Ekf::Counters& c = ekf_.counters();
  const std::uint64_t applied = c.gnss_updates.value() + c.gnss_resets.value();
  const std::uint64_t gated = c.gnss_gated.value();
  if (in.kind == Input::Kind::kPositionRapid) {
    feed(ekf_, in.rapid, in.t_us);
  } else if (in.kind == Input::Kind::kNmeaGga) {
    feed(ekf_, in.nmea_gga, in.gst_sigma_valid, in.gst_sigma_m, in.t_us);
  } else {
    feed(ekf_, in.gnss, in.t_us);
  }
  // The anchor gate learns, in input order, what each fix did to map->odom.
  if (c.gnss_updates.value() + c.gnss_resets.value() != applied) {
    gate_.on_fix_accepted();
  } else if (c.gnss_gated.value() != gated) {
    gate_.on_fix_gated(in.t_us);
  }
}

std::uint16_t PoseStage::sections_on(core::TimeUs now_us) const {
  const bool fresh =
      have_sections_ && (now_us <= sections_at_us_ ||
                         now_us - sections_at_us_ <= config_.implement.process_data_timeout_us);
  const bool lowered = gpio_ == nullptr || gpio_->implement_lowered();  // docs/gpio.md
  return fresh && lowered ? sections_on_ : 0;
}

pose::Transform2 PoseStage::map_from_odom(bool& valid) const {
  if (config_.global_map.frame == MapFrame::kOdom) {
    valid = true;
    return {};
  }
  const pose::Transform2Estimate m = ekf_.map_from_odom();
  valid = m.valid;
  return m.transform;
}

// Where the machine is in the world: the map pose's covariance once the frame is anchored
// (GNSS: RTK keeps it at centimetres), else the odom pose's (dead reckoning, growing).
// Constant time.
ism::PoseSpread PoseStage::spread_at(const pose::PoseEstimate& odom, core::TimeUs t_us) const {
  const bool anchored = config_.global_map.frame != MapFrame::kOdom && ekf_.map_from_odom().valid;
  const pose::PoseEstimate world = anchored ? ekf_.map_pose(t_us) : odom;
  Eigen::Matrix3d cov;
  constexpr int kYaw = 5;  // of (x, y, z, roll, pitch, yaw)
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      cov(r, c) = world.covariance(r == 2 ? kYaw : r, c == 2 ? kYaw : c);
    }
  }
  return ism::pose_spread(cov, odom.pose.yaw_rad);
}

void PoseStage::push_step(core::TimeUs t_us, std::uint16_t sections) {
  if (t_us < last_step_us_) t_us = last_step_us_;
  last_step_us_ = t_us;
  const pose::PoseEstimate e = ekf_.odom_pose(t_us);
  Step step{};
  step.valid = e.valid;
  step.sections = sections;
  if (e.valid) {
    step.local = {e.pose.position.x(), e.pose.position.y(), e.pose.yaw_rad};
    step.spread = spread_at(e, t_us);
    const double moved_m = last_step_valid_ ? std::hypot(step.local.x_m - last_step_pose_.x_m,
                                                         step.local.y_m - last_step_pose_.y_m)
                                            : 0.0;
    gate_.on_step(step.local, sections, moved_m * ism::working_width_m(config_.implement, sections),
                  t_us);
    last_step_pose_ = step.local;
  } else {
    bool valid = false;
    const pose::Transform2 t = map_from_odom(valid);
    gate_.on_break(t, valid);
  }
  last_step_valid_ = e.valid;
  if (step_count_ == kMaxStepsPerCycle) {  // flood: extend the last sweep instead
    --step_count_;
    counters_.steps_coalesced.inc();
  }
  steps_[static_cast<std::size_t>(step_count_++)] = step;
}

}  // namespace fg::app
