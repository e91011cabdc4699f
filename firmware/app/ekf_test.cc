// EKF behaviour tests and the committed change indicator (pose/testdata/ekf_change_indicator.csv),
// in app because every input goes through the wire codecs and app/pose_inputs.h.
//
// Change indicator: a deterministic 3-minute field pass (seeded, platform-independent noise;
// every input goes through the real codecs, GNSS 129029 through fast-packet frames) is fed
// through the EKF; the outputs sampled at 1 Hz must match the committed CSV to 1e-9 relative
// (absolute floor 1e-9). After an intended numerical change, regenerate it with
//   FIELDGRID_REGENERATE_CHANGE_INDICATOR=1 ctest --preset host -R ChangeIndicator
// and commit the new CSV with the change that caused it.
#include "pose/ekf.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "app/pose_inputs.h"
#include "core/math.h"
#include "proto/fast_packet.h"
#include "proto/messages.h"
#include "proto/navigation.h"

// Test-only scenario driver: truth at 1 kHz, sensors on their own periods. Noise is pure
// arithmetic (xorshift64* + Irwin-Hall), bit-identical on every platform.
namespace fg::pose::test {

class Rng {
 public:
  explicit Rng(std::uint64_t seed) : s_(seed ? seed : 0x9E3779B97F4A7C15ull) {}
  double uniform() {
    s_ ^= s_ >> 12;
    s_ ^= s_ << 25;
    s_ ^= s_ >> 27;
    return static_cast<double>((s_ * 0x2545F4914F6CDD1Dull) >> 11) * 0x1.0p-53;
  }
  /// Approximately standard normal (sum of 12 uniforms), arithmetic only.
  double normal() {
    double s = 0;
    for (int i = 0; i < 12; ++i) s += uniform();
    return s - 6.0;
  }

 private:
  std::uint64_t s_;
};

struct Segment {
  double duration_s;
  double speed_mps;       ///< signed
  double yaw_rate_rad_s;  ///< REP-103
};

struct Truth {
  double x = 0, y = 0, yaw = core::kHalfPi, v = 0, w = 0;
};

struct SensorPlan {
  // Periods in ms (0 = off) and phases.
  int rate_ms = 20, heading_ms = 100, mss_ms = 100, gbsd_ms = 50, wbsd_ms = 100;
  int attitude_ms = 100, rapid_ms = 100, gnss_ms = 1000;
  double rate_bias = 0.0, rate_noise = 0.0, heading_noise = 0.0, speed_noise = 0.0;
  double wheel_slip = 0.0;  ///< WBSD reads (1 + slip) x speed
  double gnss_noise_m = 0.0, gnss_offset_e_m = 0.0, gnss_offset_n_m = 0.0;
  proto::GnssMethod gnss_method = proto::GnssMethod::kRtkFixed;
  double antenna_x_m = 0.0;
  // Dropouts [from, to) in seconds.
  double heading_off_from = -1, heading_off_to = -1;
  double speed_off_from = -1, speed_off_to = -1;
  double mss_off_from = -1, mss_off_to = -1;
  std::uint64_t seed = 1;
};

/// Runs `segments` from `start` (map frame) at 1 kHz, feeding `ekf`. `sample` is called every
/// `sample_ms` with (time, truth).
template <typename Sample>
void run_scenario(Ekf& ekf, const std::vector<Segment>& segments, const SensorPlan& plan,
                  const Geodetic& geo_origin, Truth truth, core::TimeUs t0_us, int sample_ms,
                  Sample&& sample) {
  Rng rng(plan.seed);
  const LocalEnu enu(geo_origin);
  proto::FastPacketAssembler fp;
  std::uint8_t fp_seq = 0;
  std::uint8_t sid = 0;
  long total_ms = 0;
  for (const Segment& s : segments) total_ms += std::lround(s.duration_s * 1000.0);
  std::size_t seg = 0;
  long seg_end_ms = std::lround(segments[0].duration_s * 1000.0);
  for (long k = 0; k <= total_ms; ++k) {
    while (k >= seg_end_ms && seg + 1 < segments.size()) {
      ++seg;
      seg_end_ms += std::lround(segments[seg].duration_s * 1000.0);
    }
    truth.v = segments[seg].speed_mps;
    truth.w = segments[seg].yaw_rate_rad_s;
    const core::TimeUs now = t0_us + static_cast<core::TimeUs>(k) * 1000u;
    const double t = static_cast<double>(k) * 1e-3;
    const auto due = [k](int period, int phase) {
      return period > 0 && k % period == phase % period;
    };
    const bool heading_on = !(t >= plan.heading_off_from && t < plan.heading_off_to);
    const bool speed_on = !(t >= plan.speed_off_from && t < plan.speed_off_to);
    const bool mss_on = speed_on && !(t >= plan.mss_off_from && t < plan.mss_off_to);

    if (due(plan.rate_ms, 0)) {
      proto::RateOfTurn r;
      r.rate_valid = true;
      r.sid = sid;
      r.rate_rad_s = -(truth.w + plan.rate_bias + plan.rate_noise * rng.normal());
      proto::RateOfTurn d;
      if (proto::decode_rate_of_turn(proto::encode_rate_of_turn(r, 0x1C), d) ==
          proto::Decode::kOk) {
        app::feed(ekf, d, now);
      }
    }
    if (heading_on && due(plan.heading_ms, 5)) {
      proto::VehicleHeading h;
      h.heading_valid = true;
      h.reference = proto::HeadingReference::kTrue;
      double hd =
          std::fmod(core::kHalfPi - truth.yaw + plan.heading_noise * rng.normal(), core::kTwoPi);
      if (hd < 0) hd += core::kTwoPi;
      h.heading_rad = hd;
      proto::VehicleHeading d;
      if (proto::decode_vehicle_heading(proto::encode_vehicle_heading(h, 0x1C), d) ==
          proto::Decode::kOk) {
        ekf.on_heading(proto::true_heading_rad(d), now);
      }
    }
    const double speed = std::fabs(truth.v);
    const proto::Direction dir =
        truth.v < 0 ? proto::Direction::kReverse : proto::Direction::kForward;
    if (mss_on && due(plan.mss_ms, 10)) {
      proto::MachineSelectedSpeed m;
      m.speed_valid = true;
      m.speed_mps = std::fabs(speed + plan.speed_noise * rng.normal());
      m.direction = dir;
      m.source = proto::SpeedSource::kGroundBased;
      proto::MachineSelectedSpeed d;
      if (proto::decode_mss(proto::encode_mss(m, 0xF0), d) != proto::Decode::kMalformed) {
        app::feed(ekf, d, now);
      }
    }
    if (speed_on && due(plan.gbsd_ms, 30)) {
      proto::GroundBasedSpeedDistance g;
      g.speed_valid = true;
      g.speed_mps = std::fabs(speed + plan.speed_noise * rng.normal());
      g.direction = dir;
      proto::GroundBasedSpeedDistance d;
      if (proto::decode_gbsd(proto::encode_gbsd(g, 0xF0), d) != proto::Decode::kMalformed) {
        app::feed(ekf, d, now);
      }
    }
    if (speed_on && due(plan.wbsd_ms, 60)) {
      proto::WheelBasedSpeedDistance w;
      w.speed_valid = true;
      w.speed_mps = std::fabs(speed * (1.0 + plan.wheel_slip) + plan.speed_noise * rng.normal());
      w.direction = dir;
      proto::WheelBasedSpeedDistance d;
      if (proto::decode_wbsd(proto::encode_wbsd(w, 0xF0), d) != proto::Decode::kMalformed) {
        app::feed(ekf, d, now);
      }
    }
    if (due(plan.attitude_ms, 70)) {
      proto::Attitude a;
      a.pitch_valid = a.roll_valid = true;
      a.pitch_rad = 0.02 + 0.005 * std::sin(0.1 * t);
      a.roll_rad = 0.01 * std::sin(0.05 * t);
      proto::Attitude d;
      if (proto::decode_attitude(proto::encode_attitude(a, 0x1C), d) == proto::Decode::kOk) {
        app::feed(ekf, d, now);
      }
    }
    // GNSS antenna position in the map frame, with the offset and noise.
    const double ax = truth.x + std::cos(truth.yaw) * plan.antenna_x_m + plan.gnss_offset_e_m;
    const double ay = truth.y + std::sin(truth.yaw) * plan.antenna_x_m + plan.gnss_offset_n_m;
    if (due(plan.rapid_ms, 80)) {
      const Geodetic g = enu.to_geodetic(
          {ax + plan.gnss_noise_m * rng.normal(), ay + plan.gnss_noise_m * rng.normal(), 0.0});
      proto::PositionRapid p;
      p.valid = true;
      p.latitude_deg = g.latitude_deg;
      p.longitude_deg = g.longitude_deg;
      proto::PositionRapid d;
      if (proto::decode_position_rapid(proto::encode_position_rapid(p, 0x1C), d) ==
          proto::Decode::kOk) {
        app::feed(ekf, d, now);
      }
    }
    if (due(plan.gnss_ms, 85)) {
      const Geodetic g = enu.to_geodetic(
          {ax + plan.gnss_noise_m * rng.normal(), ay + plan.gnss_noise_m * rng.normal(), 0.0});
      proto::GnssPosition p;
      p.position_valid = p.altitude_valid = p.hdop_valid = true;
      p.latitude_deg = g.latitude_deg;
      p.longitude_deg = g.longitude_deg;
      p.altitude_m = g.height_m;
      p.method = plan.gnss_method;
      p.satellites = 14;
      p.hdop = 0.8;
      std::array<std::uint8_t, proto::kFastPacketMaxLen> buf{};
      const std::size_t len = proto::encode_gnss_position(p, buf);
      bus::CanFrame frames[proto::kFastPacketMaxFrames];
      const std::size_t n = proto::encode_fast_packet(proto::kPgnGnssPositionData, 3, 0x1C, fp_seq,
                                                      buf.data(), len, frames, 32);
      fp_seq = static_cast<std::uint8_t>((fp_seq + 1) & 7);
      proto::FastPacketMessage msg;
      for (std::size_t i = 0; i < n; ++i) {
        if (fp.accept(frames[i], now, msg)) {
          proto::GnssPosition d;
          if (proto::decode_gnss_position(msg.data.data(), msg.len, d) == proto::Decode::kOk) {
            app::feed(ekf, d, now);
          }
        }
      }
    }
    ekf.tick(now);
    if (sample_ms > 0 && k % sample_ms == 0) sample(now, truth);
    // Truth step (midpoint, 1 ms).
    const double dt = 1e-3;
    const double ym = truth.yaw + 0.5 * truth.w * dt;
    truth.x += truth.v * dt * std::cos(ym);
    truth.y += truth.v * dt * std::sin(ym);
    truth.yaw = core::wrap_angle(truth.yaw + truth.w * dt);
    sid = static_cast<std::uint8_t>(sid + 1);
  }
}

/// A field pass: `rows` straight rows of `row_s` seconds at `speed`, joined by U-turns of
/// `turn_s` seconds (alternating left and right).
inline std::vector<Segment> field_pass(int rows, double row_s, double speed, double turn_s,
                                       double turn_speed) {
  std::vector<Segment> s;
  const double w = core::kPi / turn_s;
  for (int r = 0; r < rows; ++r) {
    s.push_back({row_s, speed, 0.0});
    if (r + 1 < rows) s.push_back({turn_s, turn_speed, (r % 2 == 0) ? -w : w});
  }
  return s;
}

}  // namespace fg::pose::test

namespace fg::pose {
namespace {

using test::field_pass;
using test::run_scenario;
using test::Segment;
using test::SensorPlan;
using test::Truth;

constexpr core::TimeUs kT0 = 1'000'000;
const Geodetic kOrigin{48.7, 9.2, 300.0};
using core::kPi;

Ekf::Config base_config() {
  Ekf::Config c;
  c.has_origin = true;
  c.origin = kOrigin;
  return c;
}

/// Only heading + the given speed stream: the minimal valid set.
SensorPlan minimal_plan() {
  SensorPlan p;
  p.rate_ms = 0;
  p.mss_ms = 0;
  p.gbsd_ms = 0;
  p.attitude_ms = 0;
  p.rapid_ms = 0;
  p.gnss_ms = 0;
  return p;
}

Truth start_at(double x, double y, double yaw) {
  Truth t;
  t.x = x;
  t.y = y;
  t.yaw = yaw;
  return t;
}

bool symmetric_psd(const Eigen::MatrixXd& m) {
  if ((m - m.transpose()).cwiseAbs().maxCoeff() > 1e-12) return false;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(m);
  return es.eigenvalues().minCoeff() >= -1e-12;
}

TEST(Ekf, InvalidUntilSpeedAndHeading) {
  Ekf ekf(base_config());
  EXPECT_FALSE(ekf.valid(kT0));
  EXPECT_FALSE(ekf.odom_pose(kT0).valid);
  ekf.on_heading(0.0, kT0);
  EXPECT_FALSE(ekf.valid(kT0));
  ekf.on_speed({SpeedSensor::kWheel, 1.0}, kT0 + 1000);
  EXPECT_TRUE(ekf.valid(kT0 + 1000));
  EXPECT_NEAR(ekf.odom_pose(kT0 + 1000).pose.yaw_rad, kPi / 2, 1e-12);  // north
  EXPECT_EQ(ekf.odom_pose(kT0 + 1000).pose.position.norm(), 0.0);       // odom starts at 0
  EXPECT_EQ(ekf.counters().pose_invalidations.value(), 0u);
}

TEST(Ekf, StraightLineNorth) {
  Ekf ekf(base_config());
  SensorPlan plan = minimal_plan();
  plan.speed_noise = 0.02;
  plan.heading_noise = 0.005;
  run_scenario(ekf, {{10.0, 2.0, 0.0}}, plan, kOrigin, start_at(0, 0, kPi / 2), kT0, 0,
               [](core::TimeUs, const Truth&) {});
  const core::TimeUs end = kT0 + 10'000'000;
  const PoseEstimate e = ekf.odom_pose(end);
  ASSERT_TRUE(e.valid);
  // Started at the first heading+speed (t = 0.06 s), so ~19.88 m.
  EXPECT_NEAR(e.pose.position.y(), 20.0 - 0.12, 0.15);
  EXPECT_NEAR(e.pose.position.x(), 0.0, 0.15);
  EXPECT_NEAR(e.pose.yaw_rad, kPi / 2, 0.01);
  EXPECT_NEAR(ekf.state()(Ekf::kV), 2.0, 0.05);
}

TEST(Ekf, ReverseDrivingMovesBackwards) {
  Ekf ekf(base_config());
  run_scenario(ekf, {{5.0, -1.0, 0.0}}, minimal_plan(), kOrigin, start_at(0, 0, kPi / 2), kT0, 0,
               [](core::TimeUs, const Truth&) {});
  const PoseEstimate e = ekf.odom_pose(kT0 + 5'000'000);
  EXPECT_NEAR(e.pose.position.y(), -5.0 + 0.06, 0.1);
  EXPECT_NEAR(e.pose.yaw_rad, kPi / 2, 1e-3);  // still facing north
}

TEST(Ekf, CircleClosesWithGyroAndHeading) {
  Ekf ekf(base_config());
  SensorPlan plan = minimal_plan();
  plan.rate_ms = 20;
  plan.rate_bias = 0.01;  // estimated through the heading
  plan.rate_noise = 0.002;
  plan.heading_noise = 0.005;
  plan.speed_noise = 0.02;
  const double w = 0.2;  // 2 m/s -> radius 10 m, period 31.4 s
  const double period = 2 * kPi / w;
  Truth first{};
  bool have_first = false;
  double max_err = 0.0;
  Eigen::Vector2d offset = Eigen::Vector2d::Zero();  // truth - odom at the start
  run_scenario(ekf, {{period + 0.06, 2.0, w}}, plan, kOrigin, start_at(0, 0, 0), kT0, 100,
               [&](core::TimeUs now, const Truth& truth) {
                 if (!ekf.valid(now)) return;
                 const PoseEstimate e = ekf.odom_pose(now);
                 if (!have_first) {
                   first = truth;
                   have_first = true;
                   offset = Eigen::Vector2d(truth.x, truth.y) - e.pose.position.head<2>();
                 }
                 const Eigen::Vector2d err =
                     Eigen::Vector2d(truth.x, truth.y) - e.pose.position.head<2>() - offset;
                 max_err = std::max(max_err, err.norm());
               });
  EXPECT_LT(max_err, 0.5);  // 63 m of arc
  const PoseEstimate e = ekf.odom_pose(kT0 + static_cast<core::TimeUs>((period + 0.06) * 1e6));
  EXPECT_NEAR(std::remainder(e.pose.yaw_rad, 2 * kPi), std::remainder(w * (period + 0.06), 2 * kPi),
              0.02);
  EXPECT_NEAR(ekf.state()(Ekf::kBias), 0.01, 0.003);
}

TEST(Ekf, NoisyHeadingIsFiltered) {
  Ekf::Config c = base_config();
  c.heading_sigma_rad = 0.05;
  Ekf ekf(c);
  SensorPlan plan = minimal_plan();
  plan.rate_ms = 20;
  plan.rate_noise = 0.002;
  plan.heading_noise = 0.05;
  double sum2 = 0.0;
  int n = 0;
  run_scenario(ekf, field_pass(2, 20.0, 2.0, 8.0, 1.5), plan, kOrigin, start_at(0, 0, kPi / 2), kT0,
               100, [&](core::TimeUs now, const Truth& truth) {
                 if (now < kT0 + 5'000'000) return;  // after convergence
                 const double err =
                     std::remainder(ekf.odom_pose(now).pose.yaw_rad - truth.yaw, 2 * kPi);
                 sum2 += err * err;
                 ++n;
               });
  const double rms = std::sqrt(sum2 / n);
  EXPECT_LT(rms, 0.02) << "raw heading noise sigma is 0.05";
}

TEST(Ekf, GnssOffsetMovesMapFromOdomButNeverOdom) {
  SensorPlan plan;  // every sensor
  plan.gnss_noise_m = 0.02;
  plan.antenna_x_m = 1.2;
  Ekf::Config c = base_config();
  c.antenna_x_m = 1.2;
  Ekf::Config fixed = c;  // speeds taken as reported: GNSS cannot reach odom at all
  fixed.odometry.estimate_scale = false;
  Ekf a(c), b(c), a_fixed(fixed), none(fixed);
  SensorPlan no_gnss = plan;
  no_gnss.rapid_ms = no_gnss.gnss_ms = 0;
  SensorPlan offset = plan;
  offset.gnss_offset_e_m = 3.0;
  offset.gnss_offset_n_m = -1.0;
  const auto segments = field_pass(2, 20.0, 2.5, 10.0, 1.5);
  const Truth start = start_at(25, -40, kPi / 2);
  Truth end_truth;
  run_scenario(a, segments, plan, kOrigin, start, kT0, 0, [](core::TimeUs, const Truth&) {});
  run_scenario(b, segments, offset, kOrigin, start, kT0, 1,
               [&](core::TimeUs, const Truth& t) { end_truth = t; });
  run_scenario(a_fixed, segments, plan, kOrigin, start, kT0, 0, [](core::TimeUs, const Truth&) {});
  run_scenario(none, segments, no_gnss, kOrigin, start, kT0, 0, [](core::TimeUs, const Truth&) {});
  // With speeds as reported, odom is bit-identical with and without GNSS. With the speed scale
  // estimated from GNSS (the default), a constant offset of GNSS still changes nothing of odom
  // (the chords it measures are the same), and the calibration moves odom by well under 1 %.
  EXPECT_EQ(a_fixed.state(), none.state());
  EXPECT_EQ(a_fixed.covariance(), none.covariance());
  EXPECT_LT((a.state() - b.state()).norm(), 1e-6);
  EXPECT_LT((a.state().head<2>() - none.state().head<2>()).norm(), 0.005 * 100.0);
  EXPECT_FALSE(none.map_from_odom().valid);
  ASSERT_TRUE(a.map_from_odom().valid);
  ASSERT_TRUE(b.map_from_odom().valid);
  const Transform2 ta = a.map_from_odom().transform;
  const Transform2 tb = b.map_from_odom().transform;
  EXPECT_NEAR(tb.x_m - ta.x_m, 3.0, 0.05);
  EXPECT_NEAR(tb.y_m - ta.y_m, -1.0, 0.05);
  // The map pose follows the (offset) GNSS truth; odom started at 0.
  const core::TimeUs end = kT0 + 50'000'000;
  const PoseEstimate ma = a.map_pose(end);
  ASSERT_TRUE(ma.valid);
  EXPECT_NEAR(ma.pose.position.x(), end_truth.x, 0.1);
  EXPECT_NEAR(ma.pose.position.y(), end_truth.y, 0.1);
  const PoseEstimate mb = b.map_pose(end);
  EXPECT_NEAR(mb.pose.position.x(), end_truth.x + 3.0, 0.1);
  EXPECT_NEAR(mb.pose.position.y(), end_truth.y - 1.0, 0.1);
  EXPECT_TRUE(symmetric_psd(a.map_from_odom().covariance));
  EXPECT_TRUE(symmetric_psd(ma.covariance));
  EXPECT_GT(a.counters().gnss_updates.value(), 400u);
  EXPECT_EQ(a.counters().gnss_gated.value(), 0u);
}

TEST(Ekf, DropoutInvalidatesFreezesAndResumesWithoutJump) {
  Ekf ekf(base_config());
  SensorPlan plan = minimal_plan();
  plan.heading_off_from = 5.0;
  plan.heading_off_to = 7.0;
  bool was_invalid = false;
  PoseEstimate before, frozen_late, after;
  bool have_after = false;
  run_scenario(ekf, {{10.0, 2.0, 0.0}}, plan, kOrigin, start_at(0, 0, kPi / 2), kT0, 1,
               [&](core::TimeUs now, const Truth&) {
                 const double t = static_cast<double>(now - kT0) * 1e-6;
                 if (std::fabs(t - 4.999) < 5e-4) before = ekf.odom_pose(now);
                 if (std::fabs(t - 6.9) < 5e-4) {
                   frozen_late = ekf.odom_pose(now);
                   EXPECT_FALSE(ekf.valid(now));
                   was_invalid = true;
                 }
                 if (was_invalid && !have_after && ekf.valid(now)) {
                   after = ekf.odom_pose(now);
                   have_after = true;
                 }
               });
  ASSERT_TRUE(was_invalid);
  ASSERT_TRUE(have_after);
  EXPECT_FALSE(frozen_late.valid);
  // Frozen: at most the timeout (0.5 s) of motion was predicted after the last heading.
  EXPECT_LT(frozen_late.pose.position.y() - before.pose.position.y(), 2.0 * 0.51 + 0.01);
  // Resume: no jump in odom...
  EXPECT_LT((after.pose.position - frozen_late.pose.position).norm(), 1e-9);
  // ...and the covariance grew by the unknown motion of the gap (~2 m/s x 1.5 s).
  EXPECT_GT(after.covariance(0, 0), frozen_late.covariance(0, 0) + 8.0);
  EXPECT_EQ(ekf.counters().pose_invalidations.value(), 1u);
  EXPECT_EQ(ekf.counters().heading_timeouts.value(), 1u);
  EXPECT_EQ(ekf.counters().speed_timeouts.value(), 0u);
  EXPECT_EQ(ekf.counters().resumes.value(), 1u);
  EXPECT_TRUE(ekf.valid(kT0 + 10'000'000));
  EXPECT_TRUE(symmetric_psd(ekf.covariance()));
}

TEST(Ekf, SpeedLossInvalidatesAndCounts) {
  Ekf ekf(base_config());
  SensorPlan plan = minimal_plan();
  plan.speed_off_from = 3.0;
  plan.speed_off_to = 4.0;
  run_scenario(ekf, {{6.0, 2.0, 0.0}}, plan, kOrigin, start_at(0, 0, kPi / 2), kT0, 0,
               [](core::TimeUs, const Truth&) {});
  EXPECT_EQ(ekf.counters().pose_invalidations.value(), 1u);
  EXPECT_EQ(ekf.counters().speed_timeouts.value(), 1u);
  EXPECT_EQ(ekf.counters().resumes.value(), 1u);
  EXPECT_TRUE(ekf.valid(kT0 + 6'000'000));
  // valid() is a pure function of time: without a call in between it already says stale.
  EXPECT_FALSE(ekf.valid(kT0 + 6'000'000 + 600'000));
}

TEST(Ekf, CovarianceSymmetricPsdAndGrowsWithoutPositionUpdates) {
  Ekf ekf(base_config());
  SensorPlan plan = minimal_plan();
  plan.rate_ms = 20;
  plan.rate_noise = 0.002;
  plan.heading_noise = 0.01;
  plan.speed_noise = 0.03;
  double last_trace = -1.0;
  int checks = 0;
  run_scenario(ekf, field_pass(2, 15.0, 2.0, 8.0, 1.5), plan, kOrigin, start_at(0, 0, 0), kT0, 1000,
               [&](core::TimeUs now, const Truth&) {
                 if (!ekf.valid(now)) return;
                 const Eigen::MatrixXd P = ekf.covariance();
                 EXPECT_TRUE(symmetric_psd(P));
                 const PoseEstimate e = ekf.odom_pose(now);
                 EXPECT_TRUE(symmetric_psd(e.covariance));
                 const double trace = e.covariance(0, 0) + e.covariance(1, 1);
                 EXPECT_GT(trace, last_trace);
                 last_trace = trace;
                 ++checks;
               });
  EXPECT_GT(checks, 30);
  // Prediction alone (no update at all) grows every variance.
  const core::TimeUs t = kT0 + 38'000'000;
  const PoseEstimate a = ekf.odom_pose(t);
  const PoseEstimate b = ekf.odom_pose(t + 300'000);
  EXPECT_GT(b.covariance(0, 0) + b.covariance(1, 1), a.covariance(0, 0) + a.covariance(1, 1));
  EXPECT_GE(b.covariance(5, 5), a.covariance(5, 5));
}

TEST(Ekf, BestSpeedSourceWins) {
  Ekf ekf(base_config());
  SensorPlan plan = minimal_plan();
  plan.mss_ms = 100;  // MSS (ground based) correct; WBSD slips 10 %
  plan.wheel_slip = 0.10;
  plan.mss_off_from = 5.0;
  plan.mss_off_to = 100.0;
  double v_mss = 0, v_wheel = 0;
  run_scenario(ekf, {{10.0, 2.0, 0.0}}, plan, kOrigin, start_at(0, 0, kPi / 2), kT0, 1,
               [&](core::TimeUs now, const Truth&) {
                 if (now == kT0 + 4'900'000) v_mss = ekf.state()(Ekf::kV);
                 if (now == kT0 + 9'900'000) v_wheel = ekf.state()(Ekf::kV);
               });
  EXPECT_NEAR(v_mss, 2.0, 0.01);    // WBSD was superseded
  EXPECT_NEAR(v_wheel, 2.2, 0.01);  // MSS gone: WBSD is the best left
  EXPECT_GT(ekf.counters().speed_superseded.value(), 40u);
  EXPECT_EQ(ekf.counters().pose_invalidations.value(), 0u);
  ekf.on_speed({SpeedSensor::kGround, 1e6}, kT0 + 10'000'001);
  EXPECT_EQ(ekf.counters().speed_rejected.value(), 1u);
}

TEST(Ekf, GnssQualityThresholdAndOriginFromFirstGoodFix) {
  Ekf::Config c;  // no configured origin
  c.min_gnss_rank = proto::gnss_method_rank(proto::GnssMethod::kDgnssFix);
  SensorPlan plan = minimal_plan();
  plan.rapid_ms = 100;
  plan.gnss_ms = 1000;
  plan.gnss_method = proto::GnssMethod::kGnssFix;  // below DGNSS
  {
    Ekf ekf(c);
    run_scenario(ekf, {{5.0, 2.0, 0.0}}, plan, kOrigin, start_at(10, 20, kPi / 2), kT0, 0,
                 [](core::TimeUs, const Truth&) {});
    EXPECT_FALSE(ekf.has_origin());
    EXPECT_FALSE(ekf.map_from_odom().valid);
    EXPECT_GT(ekf.counters().gnss_below_threshold.value(), 40u);
    EXPECT_GT(ekf.counters().gnss_no_quality.value(), 0u);  // 129025 before the first 129029
  }
  plan.gnss_method = proto::GnssMethod::kRtkFloat;
  Ekf ekf(c);
  run_scenario(ekf, {{5.0, 2.0, 0.0}}, plan, kOrigin, start_at(10, 20, kPi / 2), kT0, 0,
               [](core::TimeUs, const Truth&) {});
  ASSERT_TRUE(ekf.has_origin());
  // The first good fix is the origin: the first 129029 (0.085 s) brings the quality, but its
  // position is not used while 129025 streams; the next 129025 (0.18 s, antenna at (10, 20.36)
  // in kOrigin's ENU) becomes the origin.
  const Eigen::Vector3d o = LocalEnu(kOrigin).to_enu(ekf.origin());
  EXPECT_NEAR(o.x(), 10.0, 0.01);
  EXPECT_NEAR(o.y(), 20.36, 0.01);
  const PoseEstimate m = ekf.map_pose(kT0 + 5'000'000);
  EXPECT_NEAR(m.pose.position.y(), 30.0 - 20.36, 0.1);
  EXPECT_EQ(ekf.counters().gnss_below_threshold.value(), 0u);
}

TEST(Ekf, RtkGetsTighterTransformThanDgnss) {
  SensorPlan plan;
  plan.gnss_noise_m = 0.02;
  double var[2];
  int i = 0;
  for (auto method : {proto::GnssMethod::kRtkFixed, proto::GnssMethod::kDgnssFix}) {
    plan.gnss_method = method;
    Ekf ekf(base_config());
    run_scenario(ekf, {{10.0, 2.0, 0.0}}, plan, kOrigin, start_at(0, 0, kPi / 2), kT0, 0,
                 [](core::TimeUs, const Truth&) {});
    // The map pose's horizontal variance (t and theta alone are correlated through the lever
    // of the odom position: compare what the map uses).
    const PoseEstimate m = ekf.map_pose(kT0 + 10'000'000);
    var[i++] = m.covariance(0, 0) + m.covariance(1, 1);
  }
  EXPECT_LT(var[0] * 10, var[1]);
}

TEST(Ekf, GnssJumpIsGatedThenReanchored) {
  Ekf ekf(base_config());
  SensorPlan plan;
  plan.gnss_noise_m = 0.01;
  run_scenario(ekf, {{10.0, 2.0, 0.0}}, plan, kOrigin, start_at(0, 0, kPi / 2), kT0, 0,
               [](core::TimeUs, const Truth&) {});
  const Transform2 before = ekf.map_from_odom().transform;
  // The receiver jumps by 5 m (a wrong fix): rejected 9 times, the 10th re-anchors map->odom.
  const LocalEnu enu(kOrigin);
  core::TimeUs t = kT0 + 10'000'000;
  for (int k = 0; k < 12; ++k) {
    t += 100'000;
    ekf.on_speed({SpeedSensor::kMachineSelected, 2.0, SpeedSource::kGroundBased}, t);
    ekf.on_heading(0.0, t);
    const Eigen::Vector2d odom = ekf.odom_pose(t).pose.position.head<2>();
    const Eigen::Vector2d map =
        Eigen::Rotation2Dd(before.yaw_rad) * odom + Eigen::Vector2d(before.x_m, before.y_m);
    const Geodetic g = enu.to_geodetic({map.x() + 5.0, map.y(), 0.0});
    proto::PositionRapid p{true, g.latitude_deg, g.longitude_deg};
    const Eigen::Vector3d odom_before = ekf.state().head<3>();
    app::feed(ekf, p, t);
    EXPECT_EQ(ekf.state().head<3>(), odom_before);  // never the odom pose
    if (k < 9) {
      EXPECT_NEAR(ekf.map_from_odom().transform.x_m, before.x_m, 1e-3) << k;
    }
  }
  EXPECT_EQ(ekf.counters().gnss_gated.value(), 10u);
  EXPECT_EQ(ekf.counters().gnss_resets.value(), 1u);
  EXPECT_NEAR(ekf.map_from_odom().transform.x_m, before.x_m + 5.0, 0.05);
}

TEST(Ekf, LateInputsAreCountedNotRewound) {
  Ekf ekf(base_config());
  ekf.on_heading(0.0, kT0);
  ekf.on_speed({SpeedSensor::kWheel, 1.0}, kT0);
  ekf.tick(kT0 + 100'000);
  ekf.on_heading(0.0, kT0 + 50'000);
  EXPECT_EQ(ekf.counters().late_inputs.value(), 1u);
  EXPECT_TRUE(ekf.valid(kT0 + 100'000));
}

TEST(Ekf, AttitudeFeedsThe3dPose) {
  Ekf ekf(base_config());
  ekf.on_heading(0.0, kT0);
  ekf.on_speed({SpeedSensor::kWheel, 1.0}, kT0);
  PoseEstimate e = ekf.odom_pose(kT0);
  EXPECT_EQ(e.pose.roll_rad, 0.0);
  EXPECT_NEAR(e.covariance(3, 3), 0.05 * 0.05, 1e-15);  // missing: configured sigma
  proto::Attitude a;
  a.pitch_valid = a.roll_valid = true;
  a.pitch_rad = 0.1;  // bow up
  a.roll_rad = 0.05;  // starboard down
  app::feed(ekf, a, kT0 + 10'000);
  e = ekf.odom_pose(kT0 + 20'000);
  EXPECT_DOUBLE_EQ(e.pose.roll_rad, 0.05);
  EXPECT_DOUBLE_EQ(e.pose.pitch_rad, -0.1);  // REP-103: nose up is negative pitch
  EXPECT_NEAR(e.covariance(4, 4), 0.01 * 0.01, 1e-15);
  EXPECT_NEAR(e.covariance(2, 2), 0.05 * 0.05, 1e-15);
  e = ekf.odom_pose(kT0 + 10'000 + 600'000);  // attitude stale
  EXPECT_EQ(e.pose.pitch_rad, 0.0);
}

TEST(Ekf, CostAndSize) {
  Ekf ekf(base_config());
  ekf.on_heading(0.0, kT0);
  ekf.on_speed({SpeedSensor::kGround, 2.0}, kT0);
  const LocalEnu enu(kOrigin);
  proto::GnssPosition q;
  q.position_valid = true;
  q.method = proto::GnssMethod::kRtkFixed;
  const Geodetic g0 = enu.to_geodetic({0, 0, 0});
  q.latitude_deg = g0.latitude_deg;
  q.longitude_deg = g0.longitude_deg;
  app::feed(ekf, q, kT0);
#ifdef NDEBUG
  // Under qemu-user (the aarch64 tier) the figure means little and costs 25 s: a tenth of it.
  const int kN = std::getenv("FIELDGRID_EMULATOR") != nullptr ? 20'000 : 200'000;
#else
  constexpr int kN = 2'000;  // unoptimised sanitizer builds: the figures mean nothing there
#endif
  core::TimeUs t = kT0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < kN; ++i) {  // 2 calls an iteration
    t += 10'000;
    ekf.on_speed({SpeedSensor::kGround, 2.0}, t);
    ekf.on_heading(0.001 * (i % 7), t);
  }
  const auto t1 = std::chrono::steady_clock::now();
  for (int i = 0; i < kN; ++i) {  // prediction alone (on a copy, const)
    volatile double sink =
        ekf.odom_pose(t + 1000 + static_cast<core::TimeUs>(i % 100)).pose.yaw_rad;
    (void)sink;
  }
  const auto t2 = std::chrono::steady_clock::now();
  for (int i = 0; i < kN; ++i) {  // 3 calls an iteration
    t += 10'000;
    ekf.on_speed({SpeedSensor::kGround, 2.0}, t);
    ekf.on_heading(0.0, t);
    q.latitude_deg = g0.latitude_deg + 1e-9 * (i % 5);
    app::feed(ekf, q, t);
  }
  const auto t3 = std::chrono::steady_clock::now();
  for (int i = 0; i < kN; ++i) {
    volatile double sink = ekf.map_pose(t + static_cast<core::TimeUs>(i % 100)).pose.yaw_rad;
    (void)sink;
  }
  const auto t4 = std::chrono::steady_clock::now();
  EXPECT_EQ(ekf.counters().pose_invalidations.value(), 0u);
  const auto ns = [kN](auto a, auto b) {
    return std::chrono::duration<double, std::nano>(b - a).count() / kN;
  };
  std::printf("ekf: sizeof(Ekf) = %zu bytes\n", sizeof(Ekf));
  const double both = ns(t0, t1);
  const double predict = ns(t1, t2);
  const double with_gnss = ns(t2, t3);
  std::printf(
      "ekf: predict + scalar update %.0f ns a call (speed/heading), odom_pose "
      "(predict on a copy) %.0f ns, GNSS map->odom update %.0f ns, map_pose %.0f ns\n",
      both / 2, predict, with_gnss - both, ns(t3, t4));
  EXPECT_TRUE(ekf.valid(t));
  EXPECT_LT(sizeof(Ekf), 4096u);
  RecordProperty("sizeof_ekf", static_cast<int>(sizeof(Ekf)));
}

// ---- change indicator ------------------------------------------------------------------------
std::string change_indicator_csv() {
  SensorPlan plan;  // every sensor, the rates of the brief
  plan.rate_bias = 0.004;
  plan.rate_noise = 0.002;
  plan.heading_noise = 0.008;
  plan.speed_noise = 0.03;
  plan.wheel_slip = 0.06;
  plan.gnss_noise_m = 0.015;
  plan.gnss_offset_e_m = 1.5;
  plan.gnss_offset_n_m = -0.8;
  plan.antenna_x_m = 1.1;
  plan.mss_off_from = 60.0;  // GBSD takes over
  plan.mss_off_to = 90.0;
  plan.heading_off_from = 120.0;  // a dropout: invalid, then resume
  plan.heading_off_to = 121.5;
  plan.seed = 20240611;
  Ekf::Config c = base_config();
  c.antenna_x_m = 1.1;
  Ekf ekf(c);
  std::ostringstream out;
  out << "t_s,valid,x_m,y_m,yaw_rad,v_mps,bias_rad_s,pxx,pyy,pyawyaw,map_tx_m,map_ty_m,"
         "map_theta_rad,mxx,map_x_m,map_y_m,truth_x_m,truth_y_m\n";
  char line[512];
  // 6 rows of 25 s with 12 s U-turns: ~3 minutes.
  run_scenario(ekf, field_pass(6, 25.0, 2.5, 12.0, 1.6), plan, kOrigin, start_at(25, -40, kPi / 2),
               kT0, 1000, [&](core::TimeUs now, const Truth& truth) {
                 const PoseEstimate o = ekf.odom_pose(now);
                 const PoseEstimate m = ekf.map_pose(now);
                 const Transform2Estimate t = ekf.map_from_odom();
                 const auto& s = ekf.state();
                 std::snprintf(line, sizeof line,
                               "%.3f,%d,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,"
                               "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n",
                               static_cast<double>(now - kT0) * 1e-6, o.valid ? 1 : 0,
                               o.pose.position.x(), o.pose.position.y(), o.pose.yaw_rad, s(Ekf::kV),
                               s(Ekf::kBias), o.covariance(0, 0), o.covariance(1, 1),
                               o.covariance(5, 5), t.transform.x_m, t.transform.y_m,
                               t.transform.yaw_rad, t.covariance(0, 0), m.pose.position.x(),
                               m.pose.position.y(), truth.x, truth.y);
                 out << line;
               });
  return out.str();
}

std::vector<std::vector<double>> parse_csv(const std::string& text, std::string& header) {
  std::vector<std::vector<double>> rows;
  std::istringstream in(text);
  std::getline(in, header);
  std::string l;
  while (std::getline(in, l)) {
    std::vector<double> row;
    std::istringstream ls(l);
    std::string cell;
    while (std::getline(ls, cell, ',')) row.push_back(std::strtod(cell.c_str(), nullptr));
    rows.push_back(row);
  }
  return rows;
}

TEST(Ekf, ChangeIndicator) {
  const std::string path = std::string(FIELDGRID_POSE_TESTDATA_DIR) + "/ekf_change_indicator.csv";
  const std::string got = change_indicator_csv();
  const char* regen = std::getenv("FIELDGRID_REGENERATE_CHANGE_INDICATOR");
  if (regen != nullptr && std::string(regen) == "1") {
    std::ofstream f(path, std::ios::binary);
    f << got;
    ASSERT_TRUE(f.good()) << path;
    GTEST_SKIP() << "regenerated " << path;
  }
  std::ifstream f(path, std::ios::binary);
  ASSERT_TRUE(f.good()) << path << " missing: run with FIELDGRID_REGENERATE_CHANGE_INDICATOR=1";
  std::stringstream ss;
  ss << f.rdbuf();
  std::string want_header, got_header;
  const auto want = parse_csv(ss.str(), want_header);
  const auto have = parse_csv(got, got_header);
  ASSERT_EQ(want_header, got_header);
  ASSERT_EQ(want.size(), have.size());
  ASSERT_GT(want.size(), 170u);
  for (std::size_t r = 0; r < want.size(); ++r) {
    ASSERT_EQ(want[r].size(), have[r].size()) << "row " << r;
    for (std::size_t c = 0; c < want[r].size(); ++c) {
      const double a = want[r][c], b = have[r][c];
      const double tol = 1e-9 * std::max({1.0, std::fabs(a), std::fabs(b)});
      if (std::fabs(a - b) > tol) {
        std::ostringstream row;
        row.precision(17);
        for (double v : have[r]) row << v << ',';
        FAIL() << "first difference at line " << r + 2 << " (t = " << want[r][0] << " s), column "
               << c << ": committed " << a << ", now " << b << "\nline now: " << row.str();
      }
    }
  }
  // Sanity of the scenario itself (so a regenerated file is still a meaningful one).
  int valid = 0;
  double max_map_err = 0;
  for (const auto& row : have) {
    valid += row[1] > 0.5 ? 1 : 0;
    if (row[1] > 0.5 && row[0] > 5.0) {
      max_map_err =
          std::max(max_map_err, std::hypot(row[14] - row[16] - 1.5, row[15] - row[17] + 0.8));
    }
  }
  EXPECT_GT(valid, 170);
  EXPECT_LT(max_map_err, 0.3);
}

}  // namespace
}  // namespace fg::pose

namespace fg::pose {
namespace {

TEST(Ekf, AHeadingJumpRestartsTheYawInsteadOfAveragingAcrossIt) {
  Ekf ekf(Ekf::Config{});
  core::TimeUs t = 1'000'000;
  for (int k = 0; k < 10; ++k) {
    ekf.on_heading(0.0, t += 100'000);  // north
    ekf.on_speed({SpeedSensor::kWheel, 1.0}, t + 10);
  }
  ekf.on_heading(kPi, t += 100'000);  // south, at once
  EXPECT_NEAR(ekf.odom_pose(t).pose.yaw_rad, -kPi / 2, 1e-9);
  EXPECT_EQ(ekf.counters().heading_resets.value(), 1u);
  ekf.on_heading(kPi - 0.01, t += 100'000);  // small changes are filtered again
  EXPECT_EQ(ekf.counters().heading_resets.value(), 1u);
  EXPECT_TRUE(ekf.valid(t));
}

TEST(Ekf, ASpeedStepRestartsTheSpeedInsteadOfTrailingIt) {
  Ekf ekf(Ekf::Config{});
  core::TimeUs t = 1'000'000;
  for (int k = 0; k < 20; ++k) {
    ekf.on_heading(0.0, t += 100'000);
    ekf.on_speed({SpeedSensor::kWheel, 4.0}, t + 10);
  }
  ekf.on_speed({SpeedSensor::kWheel, 0.0}, t += 100'000);  // an instant stop
  EXPECT_EQ(ekf.state()(Ekf::kV), 0.0);
  EXPECT_EQ(ekf.counters().speed_resets.value(), 1u);
  ekf.on_speed({SpeedSensor::kWheel, 0.3}, t += 100'000);  // small changes are filtered again
  EXPECT_GT(ekf.state()(Ekf::kV), 0.0);
  EXPECT_LT(ekf.state()(Ekf::kV), 0.3);
  EXPECT_EQ(ekf.counters().speed_resets.value(), 1u);
}

TEST(Ekf, AStepInSpeedIsPlacedByTheSensorsDistance) {
  // A simulator's start: standing, then 4 m/s from one reading to the next, and an instant stop
  // later. The machine moved off right after a reading, so the first 4 m/s reading comes a
  // whole interval (0.4 m) after the start; the wheel distance says so, and odom must end
  // where the distance says: 20 readings at 0.4 m = 8 m north. Without the distance the
  // filter advanced the first interval with the old speed (0) and the last with 4 m/s after
  // the stop: it ends where it should, but 0.4 m too far back while driving.
  for (const bool with_distance : {true, false}) {
    Ekf ekf(Ekf::Config{});
    core::TimeUs t = 1'000'000;
    double distance = 100.0;
    auto wheel = [&](double v) {
      SpeedReading r{SpeedSensor::kWheel, v};
      r.distance_valid = with_distance;
      r.distance_m = distance;
      r.distance_wrap_m = proto::kWbsdDistanceWrapM;
      ekf.on_heading(0.0, t);
      ekf.on_speed(r, t);
    };
    for (int k = 0; k < 5; ++k, t += 100'000) wheel(0.0);
    const Eigen::Vector2d start = ekf.odom_pose(t - 100'000).pose.position.head<2>();
    for (int k = 0; k < 20; ++k, t += 100'000) {
      distance += 0.4;
      wheel(4.0);
    }
    const Eigen::Vector2d driving = ekf.odom_pose(t - 100'000).pose.position.head<2>();
    wheel(0.0);  // stopped right after the last 4 m/s reading: no travel in this interval
    const Eigen::Vector2d stopped = ekf.odom_pose(t).pose.position.head<2>();
    if (with_distance) {
      EXPECT_NEAR((driving - start).norm(), 8.0, 1e-3);
      EXPECT_NEAR((stopped - start).norm(), 8.0, 1e-3);
      EXPECT_EQ(ekf.counters().speed_steps_placed.value(), 2u);
    } else {
      EXPECT_NEAR((driving - start).norm(), 7.6, 1e-3);  // one interval behind
      EXPECT_NEAR((stopped - start).norm(), 8.0, 1e-3);  // ran on after the stop
      EXPECT_EQ(ekf.counters().speed_steps_placed.value(), 0u);
    }
    EXPECT_EQ(ekf.counters().speed_resets.value(), 2u);
  }
}

TEST(Ekf, ADistanceThatWrapsOrJumpsStillPlacesOrSaysNothing) {
  Ekf::Config config;
  for (const auto& [from, to, placed] :
       {std::tuple{proto::kWbsdDistanceWrapM - 0.1, 0.3, true},  // wrapped: 0.4 m
        std::tuple{50.0, 49.0, false},                           // went back: a restart
        std::tuple{50.0, 60.0, false}}) {                        // beyond the speed limit
    Ekf ekf(config);
    core::TimeUs t = 1'000'000;
    auto wheel = [&](double v, double d) {
      SpeedReading r{SpeedSensor::kWheel, v};
      r.distance_valid = true;
      r.distance_m = d;
      r.distance_wrap_m = proto::kWbsdDistanceWrapM;
      ekf.on_heading(kPi / 2, t);  // east: REP-103 yaw 0
      ekf.on_speed(r, t);
      t += 100'000;
    };
    for (int k = 0; k < 5; ++k) wheel(0.0, from);
    const double x0 = ekf.odom_pose(t - 100'000).pose.position.x();
    wheel(4.0, to);
    EXPECT_EQ(ekf.counters().speed_steps_placed.value(), placed ? 1u : 0u) << from << " " << to;
    EXPECT_NEAR(ekf.odom_pose(t - 100'000).pose.position.x() - x0, placed ? 0.4 : 0.0, 1e-6);
  }
}

TEST(Ekf, AnInstantStopIsPulledBackByGnssInsteadOfGated) {
  // Driving north at 4 m/s with RTK fixes, the machine stops just after a speed reading: the
  // odom pose runs on at 4 m/s until the next reading (0.4 m past the stop). The fixes that
  // follow at the stopped position are taken, not gated into a re-anchor.
  Ekf ekf(base_config());
  SensorPlan plan;
  plan.gnss_noise_m = 0.01;
  run_scenario(ekf, {{10.0, 4.0, 0.0}}, plan, kOrigin, start_at(0, 0, kPi / 2), kT0, 0,
               [](core::TimeUs, const Truth&) {});
  const LocalEnu enu(kOrigin);
  core::TimeUs t = kT0 + 10'000'000;
  ekf.on_speed({SpeedSensor::kMachineSelected, 4.0, SpeedSource::kGroundBased}, t);
  const Eigen::Vector2d stopped = ekf.map_pose(t).pose.position.head<2>();
  for (int k = 0; k < 12; ++k) {
    t += 100'000;
    ekf.on_speed({SpeedSensor::kMachineSelected, 0.0, SpeedSource::kGroundBased}, t);
    ekf.on_heading(0.0, t);
    const Geodetic g = enu.to_geodetic({stopped.x(), stopped.y(), 0.0});
    app::feed(ekf, proto::PositionRapid{true, g.latitude_deg, g.longitude_deg}, t);
  }
  EXPECT_EQ(ekf.counters().speed_resets.value(), 1u);
  EXPECT_EQ(ekf.counters().gnss_gated.value(), 0u);
  EXPECT_EQ(ekf.counters().gnss_resets.value(), 0u);
  EXPECT_LT((ekf.map_pose(t).pose.position.head<2>() - stopped).norm(), 0.05);
}

}  // namespace
}  // namespace fg::pose
