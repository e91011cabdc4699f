// The EKF never allocates: this binary compiles ekf.cc with EIGEN_RUNTIME_NO_MALLOC and
// asserts on (see CMakeLists.txt), forbids Eigen's heap with set_is_malloc_allowed(false) and
// counts every operator new, around a loaded steady state of every input and output.
#include <gtest/gtest.h>
#include <Eigen/Core>

#include <atomic>
#include <cstdlib>
#include <new>

#include "pose/inputs.h"

#include "pose/ekf.h"

#ifndef EIGEN_RUNTIME_NO_MALLOC
#error "this test needs EIGEN_RUNTIME_NO_MALLOC"
#endif
#ifdef NDEBUG
#error "this test needs asserts (eigen_assert) on"
#endif

namespace {
std::atomic<long> g_news{0};
}  // namespace

void* operator new(std::size_t n) {
  g_news.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace fg::pose {
namespace {

void drive(Ekf& ekf, core::TimeUs& t, int steps, const LocalEnu& enu) {
  for (int i = 0; i < steps; ++i) {
    t += 10'000;
    ekf.on_yaw_rate(-0.01 * (i % 3), t);
    ekf.on_speed({SpeedSensor::kMachineSelected, 2.0, SpeedSource::kGroundBased}, t);
    ekf.on_speed({SpeedSensor::kWheel, 2.1}, t);  // superseded
    ekf.on_heading(0.001 * (i % 5), t);
    ekf.on_attitude({true, 0.02, -0.01}, t);
    const Geodetic g = enu.to_geodetic({0.0, 0.02 * i, 0.0});
    if (i % 10 == 0) {
      GnssFix q;
      q.position_valid = true;
      q.method = GnssMethod::kRtkFixed;
      q.latitude_deg = g.latitude_deg;
      q.longitude_deg = g.longitude_deg;
      q.hdop_valid = true;
      q.hdop = 0.9;
      ekf.on_gnss_fix(q, t);
    }
    ekf.on_position_update({true, g.latitude_deg, g.longitude_deg}, t);
    ekf.tick(t);
    volatile double sink = ekf.odom_pose(t).covariance(0, 0) + ekf.map_pose(t).pose.yaw_rad +
                           ekf.map_from_odom().covariance(2, 2);
    (void)sink;
  }
  // A dropout and a resume, too.
  t += 2'000'000;
  ekf.tick(t);
  ekf.on_heading(0.0, t);
  ekf.on_speed({SpeedSensor::kGround, 1.0}, t);
}

TEST(EkfNoMalloc, SteadyStateNeverTouchesTheHeap) {
  Ekf::Config c;
  c.has_origin = true;
  c.origin = {48.7, 9.2, 300.0};
  Ekf ekf(c);
  const LocalEnu enu(c.origin);
  core::TimeUs t = 1'000'000;
  drive(ekf, t, 10, enu);  // warm-up (gtest may allocate around, not inside)
  const long before = g_news.load();
  Eigen::internal::set_is_malloc_allowed(false);
  drive(ekf, t, 5000, enu);
  Eigen::internal::set_is_malloc_allowed(true);
  EXPECT_EQ(g_news.load() - before, 0);
  EXPECT_TRUE(ekf.valid(t));
  EXPECT_EQ(ekf.counters().resumes.value(), 2u);
}

TEST(EkfNoMallocDeathTest, TheCheckIsLive) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_DEATH(
      {
        Eigen::internal::set_is_malloc_allowed(false);
        Eigen::MatrixXd m(16, 16);
        m.setZero();
      },
      "");
}

}  // namespace
}  // namespace fg::pose
