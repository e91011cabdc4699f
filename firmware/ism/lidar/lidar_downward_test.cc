#include "ism/lidar/lidar_downward.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <random>
#include <utility>
#include <vector>

#include "core/math.h"
#include "ism/geometry.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {
namespace {

using core::kPi;
// Monte Carlo samples: 200 k in optimised builds; fewer under the sanitizers (unoptimised Eigen),
// still ~6 standard errors inside the 5 % bound (relative s.e. of a variance = sqrt(2 / N)).
#ifdef NDEBUG
constexpr int kSamples = 200000;
constexpr int kRandomSplats = 300;
#else
constexpr int kSamples = 50000;
constexpr int kRandomSplats = 60;
#endif

BeamArgs random_args(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> s(0.2, 20.0), a(-kPi, kPi);
  return {s(rng), a(rng), a(rng), a(rng)};
}

// ---- Jacobians against central finite differences -------------------------------------------

TEST(LidarDownwardMath, Eq4JacobianMatchesFiniteDifferences) {
  std::mt19937_64 rng(4);
  const double h = 1e-6;
  for (int n = 0; n < 2000; ++n) {
    const BeamArgs a = random_args(rng);
    const Eigen::Matrix<double, 3, 4> j = eq4_jacobian(a);
    for (int c = 0; c < 4; ++c) {
      BeamArgs lo = a, hi = a;
      double* plo[] = {&lo.s_m, &lo.phi_rad, &lo.gamma_rad, &lo.xi_rad};
      double* phi[] = {&hi.s_m, &hi.phi_rad, &hi.gamma_rad, &hi.xi_rad};
      *plo[c] -= h;
      *phi[c] += h;
      const Eigen::Vector3d fd = (eq3_point(hi) - eq3_point(lo)) / (2 * h);
      for (int r = 0; r < 3; ++r) {
        ASSERT_NEAR(j(r, c), fd(r), 1e-7 * (1.0 + a.s_m)) << "row " << r << " col " << c;
      }
    }
  }
}

TEST(LidarDownwardMath, Eq6JacobianMatchesFiniteDifferences) {
  std::mt19937_64 rng(6);
  const double h = 1e-6;
  for (int n = 0; n < 2000; ++n) {
    const BeamArgs a = random_args(rng);
    const Eigen::Matrix<double, 2, 3> j = eq6_jacobian(a);
    for (int c = 0; c < 3; ++c) {
      BeamArgs lo = a, hi = a;
      double* plo[] = {&lo.s_m, &lo.phi_rad, &lo.gamma_rad};
      double* phi[] = {&hi.s_m, &hi.phi_rad, &hi.gamma_rad};
      *plo[c] -= h;
      *phi[c] += h;
      const Eigen::Vector3d fd = (eq6_point(hi) - eq6_point(lo)) / (2 * h);
      for (int r = 0; r < 2; ++r) ASSERT_NEAR(j(r, c), fd(r), 1e-7 * (1.0 + a.s_m));
    }
  }
}

TEST(LidarDownwardMath, Eq3IsRxRyRzAndEq6IsItWithoutRoll) {
  std::mt19937_64 rng(3);
  for (int n = 0; n < 200; ++n) {
    BeamArgs a = random_args(rng);
    // Rx(xi) Ry(phi) Rz(gamma) = rotation_rpy's building blocks in the order x, y, z.
    const Eigen::Matrix3d r = rotation_rpy(a.xi_rad, 0, 0) * rotation_rpy(0, a.phi_rad, 0) *
                              rotation_rpy(0, 0, a.gamma_rad);
    EXPECT_LT((eq3_point(a) - r.col(0) * a.s_m).norm(), 1e-12);
    a.xi_rad = 0.0;
    EXPECT_LT((eq3_point(a) - eq6_point(a)).norm(), 1e-12);
    EXPECT_LT((eq4_jacobian(a).topLeftCorner<2, 3>() - eq6_jacobian(a)).norm(), 1e-12);
  }
}

TEST(LidarDownwardMath, PoseJacobianMatchesFiniteDifferences) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  const double h = 1e-6;
  for (int n = 0; n < 1000; ++n) {
    pose::Pose3 p;
    p.position = {u(rng), u(rng), u(rng)};
    p.roll_rad = u(rng);
    p.pitch_rad = u(rng);
    p.yaw_rad = u(rng);
    const Eigen::Vector3d q(u(rng), u(rng), u(rng));
    const Eigen::Matrix<double, 3, 6> j = pose_jacobian(p, q);
    for (int c = 0; c < 6; ++c) {
      pose::Pose3 lo = p, hi = p;
      double* plo[] = {&lo.position.x(), &lo.position.y(), &lo.position.z(),
                       &lo.roll_rad,     &lo.pitch_rad,    &lo.yaw_rad};
      double* phi[] = {&hi.position.x(), &hi.position.y(), &hi.position.z(),
                       &hi.roll_rad,     &hi.pitch_rad,    &hi.yaw_rad};
      *plo[c] -= h;
      *phi[c] += h;
      auto f = [&q](const pose::Pose3& s) {
        return Eigen::Vector3d(rotation_rpy(s.roll_rad, s.pitch_rad, s.yaw_rad) * q + s.position);
      };
      const Eigen::Vector3d fd = (f(hi) - f(lo)) / (2 * h);
      for (int r = 0; r < 3; ++r) ASSERT_NEAR(j(r, c), fd(r), 1e-7);
    }
  }
}

TEST(LidarDownwardMath, PaperMountDecomposesTheUrdfRotation) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> u(-1.4, 1.4);
  for (int n = 0; n < 500; ++n) {
    const MountPose m{0, 0, 0, u(rng), u(rng), 2 * u(rng)};
    const PaperMount p = paper_mount(m);
    const Eigen::Matrix3d r = rotation_rpy(0, 0, p.psi_rad) * rotation_rpy(p.xi_rad, 0, 0) *
                              rotation_rpy(0, p.phi_rad, 0);
    EXPECT_LT((r - rotation_rpy(m.roll_rad, m.pitch_rad, m.yaw_rad)).norm(), 1e-12);
  }
  const PaperMount z = paper_mount({0, 0, 0, 0.0, 1.2, -0.4});
  EXPECT_NEAR(z.phi_rad, 1.2, 1e-12);
  EXPECT_NEAR(z.psi_rad, -0.4, 1e-12);
  EXPECT_NEAR(z.xi_rad, 0.0, 1e-12);
}

// ---- covariance against Monte Carlo ---------------------------------------------------------

template <int N>
Eigen::Matrix<double, N, N> sample_cov(const Eigen::Matrix<double, N, 1>& sum,
                                       const Eigen::Matrix<double, N, N>& sum_sq, int count) {
  const Eigen::Matrix<double, N, 1> mean = sum / count;
  return (sum_sq - count * mean * mean.transpose()) / (count - 1);
}

/// Every entry within 5 % of sqrt(S_ii S_jj) and every eigenvalue within 5 %.
template <int N>
void expect_cov_near(const Eigen::Matrix<double, N, N>& analytic,
                     const Eigen::Matrix<double, N, N>& mc) {
  for (int r = 0; r < N; ++r) {
    for (int c = 0; c < N; ++c) {
      const double scale = std::sqrt(analytic(r, r) * analytic(c, c));
      EXPECT_NEAR(mc(r, c), analytic(r, c), 0.05 * scale) << "entry " << r << "," << c;
    }
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>> ea(analytic), em(mc);
  for (int k = 0; k < N; ++k) {
    EXPECT_NEAR(em.eigenvalues()(k), ea.eigenvalues()(k), 0.05 * ea.eigenvalues()(k))
        << "eigenvalue " << k;
  }
}

LidarNoise test_noise() {
  LidarNoise n;
  n.sigma_s_m = 0.03;
  n.sigma_phi_rad = 0.012;
  n.sigma_gamma_rad = 0.02;
  n.sigma_xi_rad = 0.015;
  n.sigma_x_m = 0.01;
  n.sigma_y_m = 0.02;
  n.sigma_z_m = 0.015;
  return n;
}

TEST(LidarDownwardMath, Eq5MatchesMonteCarlo) {
  const LidarNoise n = test_noise();
  for (const BeamArgs a : {BeamArgs{2.5, 1.1, 0.3, 0.05}, BeamArgs{6.0, 0.6, -0.7, -0.2}}) {
    std::mt19937_64 rng(55);
    std::normal_distribution<double> g(0.0, 1.0);
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Matrix3d sq = Eigen::Matrix3d::Zero();
    const int count = kSamples;
    for (int k = 0; k < count; ++k) {
      const BeamArgs b{a.s_m + n.sigma_s_m * g(rng), a.phi_rad + n.sigma_phi_rad * g(rng),
                       a.gamma_rad + n.sigma_gamma_rad * g(rng),
                       a.xi_rad + n.sigma_xi_rad * g(rng)};
      const Eigen::Vector3d t(n.sigma_x_m * g(rng), n.sigma_y_m * g(rng), n.sigma_z_m * g(rng));
      const Eigen::Vector3d x = eq3_point(b) + t;
      sum += x;
      sq += x * x.transpose();
    }
    expect_cov_near<3>(eq5_covariance(a, n), sample_cov<3>(sum, sq, count));
  }
}

TEST(LidarDownwardMath, Eq6MatchesMonteCarloOfTheRollFreeModel) {
  const LidarNoise n = test_noise();
  const BeamArgs a{3.0, 1.0, 0.4, 0.0};
  std::mt19937_64 rng(66);
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  Eigen::Matrix2d sq = Eigen::Matrix2d::Zero();
  const int count = kSamples;
  for (int k = 0; k < count; ++k) {
    const BeamArgs b{a.s_m + n.sigma_s_m * g(rng), a.phi_rad + n.sigma_phi_rad * g(rng),
                     a.gamma_rad + n.sigma_gamma_rad * g(rng), 0.0};
    const Eigen::Vector2d x =
        eq6_point(b).head<2>() + Eigen::Vector2d(n.sigma_x_m * g(rng), n.sigma_y_m * g(rng));
    sum += x;
    sq += x * x.transpose();
  }
  expect_cov_near<2>(eq6_covariance(a, n), sample_cov<2>(sum, sq, count));
}

DownwardConfig test_config() {
  DownwardConfig c;
  c.geometry.beam_count = 541;
  c.geometry.start_angle_rad = -kPi / 4;
  c.geometry.angle_increment_rad = (kPi / 2) / 540;
  c.geometry.mount = {1.5, 0.2, 2.0, 0.03, 1.2, 0.1};  // ahead, 2 m high, 69 deg down
  c.geometry.noise = test_noise();
  c.geometry.max_range_m = 10.0;
  c.classes.count = 3;
  c.classes.entries[0] = {1, 0, 0.8};   // ground
  c.classes.entries[1] = {2, 1, 0.9};   // crop
  c.classes.entries[2] = {3, 2, 0.95};  // obstacle
  c.max_cells_per_splat = 100;
  return c;
}

pose::PoseEstimate test_pose() {
  pose::PoseEstimate p;
  p.valid = true;
  p.pose.position = {10.0, -4.0, 0.3};
  p.pose.roll_rad = 0.02;
  p.pose.pitch_rad = -0.03;
  p.pose.yaw_rad = 0.7;
  Eigen::Matrix<double, 6, 6> l = Eigen::Matrix<double, 6, 6>::Zero();
  const double sd[6] = {0.03, 0.05, 0.02, 0.004, 0.006, 0.01};
  for (int k = 0; k < 6; ++k) l(k, k) = sd[k];
  l(1, 0) = 0.02;   // x-y correlated
  l(5, 0) = 0.004;  // x-yaw correlated
  p.covariance = l * l.transpose();
  return p;
}

TEST(LidarDownwardIsm, FullChainMatchesMonteCarloOfBeamMountAndPoseNoise) {
  const DownwardConfig c = test_config();
  ASSERT_TRUE([&] {
    std::string e;
    return DownwardLidarIsm::validate(c, e);
  }());
  const DownwardLidarIsm ism(c);
  const pose::PoseEstimate pe = test_pose();
  const std::uint32_t beam = 400;
  const double range = 2.4;
  const PointEstimate est = ism.estimate(beam, range, pe);

  const PaperMount m = paper_mount(c.geometry.mount);
  const LidarNoise& n = c.geometry.noise;
  const Eigen::Matrix<double, 6, 6> chol = pe.covariance.llt().matrixL();
  const Eigen::Matrix3d rz = rotation_rpy(0, 0, m.psi_rad);
  const Eigen::Vector3d t(c.geometry.mount.x_m, c.geometry.mount.y_m, c.geometry.mount.z_m);
  const double gamma = c.geometry.start_angle_rad + beam * c.geometry.angle_increment_rad;
  std::mt19937_64 rng(77);
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  Eigen::Matrix3d sq = Eigen::Matrix3d::Zero();
  const int count = kSamples;
  for (int k = 0; k < count; ++k) {
    const BeamArgs b{range + n.sigma_s_m * g(rng), m.phi_rad + n.sigma_phi_rad * g(rng),
                     gamma + n.sigma_gamma_rad * g(rng), m.xi_rad + n.sigma_xi_rad * g(rng)};
    const Eigen::Vector3d vib(n.sigma_x_m * g(rng), n.sigma_y_m * g(rng), n.sigma_z_m * g(rng));
    const Eigen::Vector3d p_base = rz * eq3_point(b) + t + vib;
    Eigen::Matrix<double, 6, 1> z;
    for (int q = 0; q < 6; ++q) z(q) = g(rng);
    const Eigen::Matrix<double, 6, 1> d = chol * z;
    const pose::Pose3& p0 = pe.pose;
    const Eigen::Vector3d x =
        rotation_rpy(p0.roll_rad + d(3), p0.pitch_rad + d(4), p0.yaw_rad + d(5)) * p_base +
        p0.position + d.head<3>();
    sum += x;
    sq += x * x.transpose();
  }
  const Eigen::Matrix3d mc = sample_cov<3>(sum, sq, count);
  EXPECT_LT((sum / count - est.p_odom).norm(), 0.01);
  expect_cov_near<3>(est.cov_odom, mc);
  expect_cov_near<2>(est.cov_xy, Eigen::Matrix2d(mc.topLeftCorner<2, 2>()));
}

TEST(LidarDownwardIsm, SimplifiedModelIsEq6RotatedIntoOdom) {
  DownwardConfig c = test_config();
  c.geometry.mount.roll_rad = 0.0;
  c.geometry.mount.yaw_rad = 0.0;
  c.model = ErrorModel::kSimplified;
  c.add_pose_covariance = false;
  const DownwardLidarIsm ism(c);
  pose::PoseEstimate pe = test_pose();
  pe.pose.roll_rad = pe.pose.pitch_rad = 0.0;
  const std::uint32_t beam = 100;
  const PointEstimate est = ism.estimate(beam, 2.2, pe);
  const BeamArgs a{2.2, c.geometry.mount.pitch_rad,
                   c.geometry.start_angle_rad + beam * c.geometry.angle_increment_rad, 0.0};
  const Eigen::Matrix2d r = rotation_rpy(0, 0, pe.pose.yaw_rad).topLeftCorner<2, 2>();
  const Eigen::Matrix2d expected = r * eq6_covariance(a, c.geometry.noise) * r.transpose();
  EXPECT_LT((est.cov_xy - expected).norm(), 1e-15);
  // Same point as the full model; a smaller covariance than Eq. 5 (roll and z dropped).
  c.model = ErrorModel::kFull;
  const PointEstimate full = DownwardLidarIsm(c).estimate(beam, 2.2, pe);
  EXPECT_LT((full.p_odom - est.p_odom).norm(), 1e-12);
  EXPECT_GE(full.cov_xy.trace(), est.cov_xy.trace());
}

// ---- the splat ------------------------------------------------------------------------------

struct Cells {
  std::map<std::pair<std::int64_t, std::int64_t>, double> w;
  std::uint32_t visits = 0;
};

Cells splat(const Eigen::Vector2d& c, const Eigen::Matrix2d& cov, double k, std::uint32_t cap,
            const grid::Lattice& lat, bool* shrunk = nullptr, bool* capped = nullptr) {
  Cells out;
  bool s = false, cp = false;
  out.visits =
      splat_gaussian(c, cov, k, cap, lat, s, cp, [&](std::int64_t i, std::int64_t j, double w) {
        EXPECT_TRUE(out.w.emplace(std::make_pair(i, j), w).second) << "cell visited twice";
      });
  if (shrunk) *shrunk = s;
  if (capped) *capped = cp;
  return out;
}

TEST(LidarSplat, WeightIsOneAtThePointZeroAtTheBoundaryAndMonotone) {
  const double k2 = 9.0;
  EXPECT_DOUBLE_EQ(splat_weight(0.0, k2), 1.0);
  EXPECT_EQ(splat_weight(k2, k2), 0.0);
  EXPECT_EQ(splat_weight(2 * k2, k2), 0.0);
  EXPECT_LT(splat_weight(k2 * 0.999, k2), 1e-3);
  for (double d2 = 0.0; d2 < k2; d2 += 0.01)
    EXPECT_GT(splat_weight(d2, k2), splat_weight(d2 + 0.01, k2));
}

TEST(LidarSplat, VisitsExactlyTheCellsWithinKSigma) {
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(-1.0, 1.0), s(0.05, 0.6);
  const grid::Lattice lat{0.1, -0.3, 0.1};
  for (int n = 0; n < kRandomSplats; ++n) {
    const Eigen::Vector2d c(3 * u(rng), 3 * u(rng));
    const double sx = s(rng), sy = s(rng), rho = 0.9 * u(rng);
    Eigen::Matrix2d cov;
    cov << sx * sx, rho * sx * sy, rho * sx * sy, sy * sy;
    const double k = 2.5;
    const Cells got = splat(c, cov, k, 1u << 20, lat);
    const Eigen::Matrix2d info = cov.inverse();
    const auto ic =
        static_cast<std::int64_t>(std::floor((c.x() - lat.origin_x_m) / lat.resolution_m));
    const auto jc =
        static_cast<std::int64_t>(std::floor((c.y() - lat.origin_y_m) / lat.resolution_m));
    // Brute force over a box larger than the ellipse.
    std::uint32_t expected = 0;
    for (std::int64_t j = jc - 30; j <= jc + 30; ++j) {
      for (std::int64_t i = ic - 30; i <= ic + 30; ++i) {
        const Eigen::Vector2d d(lat.origin_x_m + (i + 0.5) * lat.resolution_m - c.x(),
                                lat.origin_y_m + (j + 0.5) * lat.resolution_m - c.y());
        const double d2 = d.dot(info * d);
        const auto it = got.w.find({i, j});
        if (i == ic && j == jc) {
          ASSERT_NE(it, got.w.end());
          EXPECT_EQ(it->second, 1.0);  // the peak: the cell of the measured point
          ++expected;
        } else if (d2 < k * k * (1 - 1e-9)) {
          ASSERT_NE(it, got.w.end()) << "missing cell at d = " << std::sqrt(d2);
          EXPECT_NEAR(it->second, splat_weight(d2, k * k), 1e-9);
          EXPECT_LT(it->second, 1.0);
          ++expected;
        } else if (d2 > k * k * (1 + 1e-9)) {
          EXPECT_EQ(it, got.w.end()) << "cell beyond k sigma written, d = " << std::sqrt(d2);
        }
      }
    }
    EXPECT_NEAR(static_cast<double>(got.visits), expected, 1.0);  // at most a boundary tie
  }
}

TEST(LidarSplat, CapIsRespectedAndShrinksTheRadius) {
  std::mt19937_64 rng(10);
  std::uniform_real_distribution<double> s(0.05, 3.0), u(-1.0, 1.0);
  const grid::Lattice lat{0.0, 0.0, 0.2};
  int shrunk_count = 0;
  for (int n = 0; n < 500; ++n) {
    const double sx = s(rng), sy = s(rng), rho = 0.95 * u(rng);
    Eigen::Matrix2d cov;
    cov << sx * sx, rho * sx * sy, rho * sx * sy, sy * sy;
    const std::uint32_t cap = 1 + static_cast<std::uint32_t>(n % 97);
    bool shrunk = false;
    const Cells got = splat({u(rng), u(rng)}, cov, 3.0, cap, lat, &shrunk);
    ASSERT_LE(got.visits, cap);
    ASSERT_EQ(got.visits, got.w.size());
    shrunk_count += shrunk;
  }
  EXPECT_GT(shrunk_count, 100);
}

TEST(LidarSplat, SymmetricForIsotropicCovariance) {
  const grid::Lattice lat{0.0, 0.0, 0.25};
  const Eigen::Vector2d c(5 * 0.25 + 0.125, -3 * 0.25 + 0.125);  // centre of cell (5, -3)
  const Cells got = splat(c, Eigen::Matrix2d::Identity() * 0.6 * 0.6, 3.0, 10000, lat);
  EXPECT_GT(got.visits, 100u);
  for (const auto& [ij, w] : got.w) {
    const std::int64_t di = ij.first - 5, dj = ij.second + 3;
    for (const auto& [mi, mj] : {std::pair<std::int64_t, std::int64_t>{-di, dj},
                                 {di, -dj},
                                 {-di, -dj},
                                 {dj, di},
                                 {-dj, di}}) {
      const auto it = got.w.find({5 + mi, -3 + mj});
      ASSERT_NE(it, got.w.end());
      EXPECT_EQ(it->second, w);
    }
  }
}

TEST(LidarSplat, MassMatchesTheIntegralOfTheTruncatedKernel) {
  // sum w * cell area ~ integral of w over the ellipse = 2 pi sqrt(det) [(1-c) - c k^2/2]/(1-c).
  const grid::Lattice lat{0.0, 0.0, 0.05};
  Eigen::Matrix2d cov;
  cov << 0.09, 0.03, 0.03, 0.04;
  for (const double k : {1.5, 2.0, 3.0}) {
    const Cells got = splat({0.013, -0.021}, cov, k, 60000, lat);
    double mass = 0.0;
    for (const auto& [ij, w] : got.w) mass += w * lat.resolution_m * lat.resolution_m;
    const double c = std::exp(-0.5 * k * k);
    const double expected =
        2 * kPi * std::sqrt(cov.determinant()) * ((1 - c) - c * k * k / 2) / (1 - c);
    EXPECT_NEAR(mass, expected, 0.02 * expected) << "k = " << k;
  }
}

TEST(LidarSplat, DegenerateCovarianceWritesThePointOnly) {
  const grid::Lattice lat{0.0, 0.0, 0.2};
  const Cells got = splat({1.01, 2.03}, Eigen::Matrix2d::Zero(), 3.0, 64, lat);
  ASSERT_EQ(got.visits, 1u);
  EXPECT_EQ(got.w.begin()->first, (std::pair<std::int64_t, std::int64_t>{5, 10}));
}

// ---- the fast splat against the straightforward one ------------------------------------------

/// The splat as first written: std::exp per cell (splat_weight), a division per row span;
/// cells other than the centre's that `accept` refuses are skipped before the cap counts them
/// (the visibility of DownwardLidarIsm).
template <typename Accept, typename Visit>
std::uint32_t reference_splat(const Eigen::Vector2d& centre, const Eigen::Matrix2d& cov, double k,
                              std::uint32_t max_cells, const grid::Lattice& lat, bool& shrunk,
                              bool& capped, Accept&& accept, Visit&& visit) {
  shrunk = capped = false;
  if (max_cells == 0) return 0;
  const double res = lat.resolution_m, inv_res = 1.0 / res;
  const auto ic = static_cast<std::int64_t>(std::floor((centre.x() - lat.origin_x_m) * inv_res));
  const auto jc = static_cast<std::int64_t>(std::floor((centre.y() - lat.origin_y_m) * inv_res));
  visit(ic, jc, 1.0);
  std::uint32_t visits = 1;
  const double sxx = cov(0, 0), syy = cov(1, 1), sxy = 0.5 * (cov(0, 1) + cov(1, 0));
  const double det = sxx * syy - sxy * sxy;
  if (!(sxx > 0.0) || !(syy > 0.0) || !(det > 1e-18) || !(k > 0.0)) return visits;
  const double cells = kPi * k * k * std::sqrt(det) * inv_res * inv_res;
  if (cells > static_cast<double>(max_cells)) {
    k *= std::sqrt(static_cast<double>(max_cells) / cells);
    shrunk = true;
  }
  const double k2 = k * k;
  const double a = syy / det, b = -sxy / det, c = sxx / det;
  const double hy = k * std::sqrt(syy);
  const auto j_lo =
      static_cast<std::int64_t>(std::ceil((centre.y() - hy - lat.origin_y_m) * inv_res - 0.5));
  const auto j_hi =
      static_cast<std::int64_t>(std::floor((centre.y() + hy - lat.origin_y_m) * inv_res - 0.5));
  const std::int64_t reach = std::max(j_hi - jc, jc - j_lo);
  for (std::int64_t r = 0; r <= reach; ++r) {
    for (int side = 0; side < (r == 0 ? 1 : 2); ++side) {
      const std::int64_t j = side == 0 ? jc + r : jc - r;
      if (j < j_lo || j > j_hi) continue;
      const double dy = lat.origin_y_m + (static_cast<double>(j) + 0.5) * res - centre.y();
      const double disc = b * b * dy * dy - a * (c * dy * dy - k2);
      if (disc < 0.0) continue;
      const double sq = std::sqrt(disc);
      const auto i_lo = static_cast<std::int64_t>(
          std::ceil((centre.x() + (-b * dy - sq) / a - lat.origin_x_m) * inv_res - 0.5));
      const auto i_hi = static_cast<std::int64_t>(
          std::floor((centre.x() + (-b * dy + sq) / a - lat.origin_x_m) * inv_res - 0.5));
      for (std::int64_t i = i_lo; i <= i_hi; ++i) {
        if (i == ic && j == jc) continue;
        const double dx = lat.origin_x_m + (static_cast<double>(i) + 0.5) * res - centre.x();
        const double d2 = a * dx * dx + 2.0 * b * dx * dy + c * dy * dy;
        const double w = splat_weight(d2, k2);
        if (!(w > 0.0) || !accept(i, j)) continue;
        if (visits >= max_cells) {
          capped = true;
          return visits;
        }
        visit(i, j, w);
        ++visits;
      }
    }
  }
  return visits;
}
template <typename Visit>
std::uint32_t reference_splat(const Eigen::Vector2d& centre, const Eigen::Matrix2d& cov, double k,
                              std::uint32_t max_cells, const grid::Lattice& lat, bool& shrunk,
                              bool& capped, Visit&& visit) {
  return reference_splat(
      centre, cov, k, max_cells, lat, shrunk, capped,
      [](std::int64_t, std::int64_t) { return true; }, visit);
}

TEST(LidarSplat, TableExpMatchesStdExp) {
  double worst = 0.0;
  for (double u = 0.0; u < kSplatExpMax; u += 1.0 / 4096 + 1e-7) {
    worst = std::max(worst, std::fabs(splat_exp(u) - std::exp(-u)) / std::exp(-u));
  }
  EXPECT_LT(worst, 1e-14);
  EXPECT_EQ(splat_exp(0.0), 1.0);
  EXPECT_EQ(splat_exp(40.0), std::exp(-40.0));  // beyond the table: std::exp
}

TEST(LidarSplat, ProbU8PairIsToProbU8BitForBit) {
  std::vector<double> ps;
  for (int n = 0; n <= 512; ++n) {  // every rounding tie (n / 512) and its neighbours
    const double t = n / 512.0;
    for (double p : {t, std::nextafter(t, 0.0), std::nextafter(t, 2.0)}) {
      if (p >= 0.5 && p <= 1.0) ps.push_back(p);
    }
  }
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> u(0.5, 1.0);
  for (int n = 0; n < 200000; ++n) ps.push_back(u(rng));
  for (const double p : ps) {
    grid::ProbU8 q, qc;
    prob_u8_pair(p, q, qc);
    ASSERT_EQ(q, grid::to_prob_u8(p)) << p;
    ASSERT_EQ(qc, grid::to_prob_u8(1.0 - p)) << p;
  }
}

// Cell by cell against the reference, over splats that are shrunk, capped and neither. The
// weights differ by the table's rounding only; the cells, their order, the flags and the
// ProbU8 the ISM derives (p = 0.5 + 0.3 w and its complement) are the same.
TEST(LidarSplat, FastSplatMatchesTheExpReferenceCellByCell) {
  std::mt19937_64 rng(13);
  std::uniform_real_distribution<double> u(-1.0, 1.0), s(0.01, 0.5), kk(0.5, 6.0);
  const grid::Lattice lats[] = {{0.0, 0.0, 0.02}, {0.1, -0.3, 0.1}, {0.0, 0.0, 0.25}};
  struct Visit {
    std::int64_t i, j;
    double w;
  };
  std::vector<Visit> fast, ref;
  long long cells = 0, q_diffs = 0;
  int shrunk_count = 0, capped_count = 0;
  double worst_w = 0.0;
  for (int n = 0; n < 30 * kRandomSplats; ++n) {
    const grid::Lattice& lat = lats[n % 3];
    const Eigen::Vector2d c(3 * u(rng), 3 * u(rng));
    const double sx = s(rng), sy = s(rng), rho = 0.95 * u(rng);
    Eigen::Matrix2d cov;
    cov << sx * sx, rho * sx * sy, rho * sx * sy, sy * sy;
    const double k = kk(rng);
    const std::uint32_t cap = n % 4 == 0 ? 1u << 20 : 1 + static_cast<std::uint32_t>(n % 200);
    fast.clear();
    ref.clear();
    bool fs = false, fc = false, rs = false, rc = false;
    const std::uint32_t fv =
        splat_gaussian(c, cov, k, cap, lat, fs, fc, [&](std::int64_t i, std::int64_t j, double w) {
          fast.push_back({i, j, w});
        });
    const std::uint32_t rv =
        reference_splat(c, cov, k, cap, lat, rs, rc, [&](std::int64_t i, std::int64_t j, double w) {
          ref.push_back({i, j, w});
        });
    ASSERT_EQ(fv, rv);
    ASSERT_EQ(fs, rs);
    ASSERT_EQ(fc, rc);
    ASSERT_EQ(fast.size(), ref.size());
    shrunk_count += fs;
    capped_count += fc;
    double mass_fast = 0.0, mass_ref = 0.0;
    for (std::size_t v = 0; v < ref.size(); ++v) {
      ASSERT_EQ(fast[v].i, ref[v].i);
      ASSERT_EQ(fast[v].j, ref[v].j);
      worst_w = std::max(worst_w, std::fabs(fast[v].w - ref[v].w));
      mass_fast += fast[v].w;
      mass_ref += ref[v].w;
      const double pf = 0.5 + 0.3 * fast[v].w, pr = 0.5 + 0.3 * ref[v].w;
      const int dq = std::abs(grid::to_prob_u8(pf) - grid::to_prob_u8(pr));
      const int dqc = std::abs(grid::to_prob_u8(1.0 - pf) - grid::to_prob_u8(1.0 - pr));
      ASSERT_LE(std::max(dq, dqc), 1);  // the stated bound: one quantum
      q_diffs += dq != 0 || dqc != 0;
      ++cells;
    }
    EXPECT_NEAR(mass_fast, mass_ref, 1e-9 * mass_ref);
  }
  EXPECT_GT(shrunk_count, 30 * kRandomSplats / 5);   // ~40 % of the splats
  EXPECT_GT(capped_count, 30 * kRandomSplats / 20);  // ~15 %
  EXPECT_LT(worst_w, 1e-11);
  EXPECT_EQ(q_diffs, 0) << "of " << cells << " cells";  // measured: none
  std::printf("fast splat vs exp reference: %lld cells, max |w diff| %.1e, %lld ProbU8 differ\n",
              cells, worst_w, q_diffs);
}

// ---- insert into a SemanticGrid ---------------------------------------------------------------

grid::GridSpec three_layers() {
  grid::GridSpec s;
  s.resolution_m = 0.1;
  s.side_cells = 256;
  s.layer_count = 3;
  s.layers[0].name = "ground";
  s.layers[1].name = "crop";
  s.layers[2].name = "obstacle";
  s.layers[2].kind = grid::LayerKind::kEvidence;
  for (int l = 0; l < 2; ++l) {  // clamps out of the way of single-scan checks
    s.layers[static_cast<std::size_t>(l)].clamp_min_p = 0.01;
    s.layers[static_cast<std::size_t>(l)].clamp_max_p = 0.99;
  }
  return s;
}

struct Rig {
  grid::SemanticGrid grid{three_layers()};
  std::unique_ptr<grid::IsmPatch> patch[3] = {std::make_unique<grid::IsmPatch>(),
                                              std::make_unique<grid::IsmPatch>(),
                                              std::make_unique<grid::IsmPatch>()};
  PatchSet set{};
  Rig() {
    for (int l = 0; l < 3; ++l) set[static_cast<std::size_t>(l)] = patch[l].get();
    grid.recenter(0.0, 0.0);
  }
  std::uint32_t run(DownwardLidarIsm& ism, const sensor::LidarScan& scan,
                    const pose::PoseEstimate& p) {
    for (int l = 0; l < 3; ++l) patch[l]->reset(static_cast<std::uint8_t>(l));
    const std::uint32_t n = ism.insert(scan, p, grid, set);
    for (int l = 0; l < 3; ++l) grid.fuse(*patch[l]);
    return n;
  }
};

/// Straight down (pitch 90 deg), 2 m high at the base_link origin; base at the odom origin,
/// yaw 0; beam b at angle gamma = (b - 4) * 0.1 rad, so the beams fan across y.
DownwardConfig down_config() {
  DownwardConfig c;
  c.geometry.beam_count = 9;
  c.geometry.start_angle_rad = -0.4;
  c.geometry.angle_increment_rad = 0.1;
  c.geometry.mount = {0.0, 0.0, 2.0, 0.0, kPi / 2, 0.0};
  c.geometry.noise = LidarNoise{};
  c.geometry.noise.sigma_s_m = 0.02;
  c.geometry.noise.sigma_gamma_rad = 0.01;
  c.geometry.noise.sigma_phi_rad = 0.02;
  c.geometry.max_range_m = 10.0;
  c.classes.count = 3;
  c.classes.entries[0] = {1, 0, 0.8};
  c.classes.entries[1] = {2, 1, 0.9};
  c.classes.entries[2] = {3, 2, 0.95};
  c.max_cells_per_splat = 200;
  return c;
}

pose::PoseEstimate origin_pose() {
  pose::PoseEstimate p;
  p.valid = true;
  p.pose.position = {0.05, 0.05, 0.0};  // the centre of cell (0, 0)
  p.pose.yaw_rad = 0.0;
  return p;
}

sensor::LidarScan one_beam(std::uint16_t index, std::uint16_t range_mm, std::uint8_t cls) {
  sensor::LidarScan s;
  s.first_beam = index;
  s.beam_count = 1;
  s.beams[0] = {range_mm, cls, sensor::BeamStatus::kValid};
  return s;
}

TEST(LidarDownwardIsm, SplatsTheClassAndTheComplementIntoTheGrid) {
  Rig r;
  DownwardLidarIsm ism(down_config());
  // Beam 4 (gamma 0) straight down from 2 m: the point (0, 0, 0), crop.
  const std::uint32_t written = r.run(ism, one_beam(4, 2000, 2), origin_pose());
  EXPECT_GT(written, 3u);
  EXPECT_EQ(ism.counters().beams_used.value(), 1u);
  // Peak in the point's cell: p_class for crop, the complement for ground and obstacle.
  EXPECT_NEAR(r.grid.probability(1, 0, 0), 0.9, 0.01);
  EXPECT_EQ(r.grid.state(1, 0, 0), grid::CellState::kOccupied);
  EXPECT_NEAR(r.grid.probability(0, 0, 0), 0.1, 0.01);
  EXPECT_EQ(r.grid.state(0, 0, 0), grid::CellState::kFree);
  EXPECT_NEAR(r.grid.probability(2, 0, 0), 0.1, 0.01);  // evidence: BetP = 1 - 0.9
  // sigma_x = S sigma_phi = 4 cm, sigma_y = S sigma_gamma = 2 cm: 3 sigma = 12 cm / 6 cm.
  EXPECT_GT(r.grid.probability(1, 1, 0), 0.5);
  EXPECT_EQ(r.grid.log_odds(1, 2, 0), 0);  // 20 cm: beyond 3 sigma in x
  EXPECT_EQ(r.grid.log_odds(1, 0, 1), 0);  // 10 cm: beyond 3 sigma in y
  EXPECT_EQ(r.grid.log_odds(1, 5, 5), 0);
}

TEST(LidarDownwardIsm, NoErrorPropagationWritesOneCellPerLayer) {
  Rig r;
  DownwardConfig c = down_config();
  c.model = ErrorModel::kNone;
  DownwardLidarIsm ism(c);
  EXPECT_EQ(r.run(ism, one_beam(4, 2000, 1), origin_pose()), 3u);
  EXPECT_NEAR(r.grid.probability(0, 0, 0), 0.8, 0.01);
  EXPECT_EQ(r.grid.log_odds(0, 1, 0), 0);
  c.other_layers = OtherLayers::kUntouched;
  DownwardLidarIsm only_class(c);
  EXPECT_EQ(r.run(only_class, one_beam(4, 2000, 1), origin_pose()), 1u);
}

TEST(LidarDownwardIsm, FullModelIsDenserThanTheSparseBaseline) {
  // A 541-beam scan across a 4 m swath: error propagation informs many more cells (Fig. 3).
  DownwardConfig c = down_config();
  c.geometry.beam_count = 541;
  c.geometry.start_angle_rad = -0.785;
  c.geometry.angle_increment_rad = 1.57 / 540;
  c.max_cells_per_splat = 100;
  c.geometry.noise.sigma_phi_rad = 0.05;  // sigma_x = 10 cm at 2 m
  sensor::LidarScan scan;
  scan.beam_count = 541;
  for (int b = 0; b < 541; ++b) {
    const double g = c.geometry.start_angle_rad + b * c.geometry.angle_increment_rad;
    scan.beams[static_cast<std::size_t>(b)] = {
        static_cast<std::uint16_t>(std::lround(2000.0 / std::cos(g))), 1,
        sensor::BeamStatus::kValid};
  }
  std::int64_t informed[2] = {0, 0};
  for (int m = 0; m < 2; ++m) {
    Rig r;
    c.model = m == 0 ? ErrorModel::kNone : ErrorModel::kFull;
    DownwardLidarIsm ism(c);
    for (int step = 0; step < 20; ++step) {  // 20 scans, 30 cm apart
      pose::PoseEstimate p = origin_pose();
      p.pose.position.x() = 0.3 * step;
      p.covariance(0, 0) = 0.02 * 0.02;
      p.covariance(1, 1) = 0.02 * 0.02;
      r.run(ism, scan, p);
    }
    informed[m] = r.grid.occupied_cells(0);
  }
  EXPECT_GT(informed[1], 2 * informed[0]) << informed[0] << " vs " << informed[1];
}

TEST(LidarDownwardIsm, ClassifiesByHeightWhenTheSensorSendsNoClass) {
  DownwardConfig c = down_config();
  c.height.enabled = true;
  c.height.ground_z_m = 0.1;
  c.height.crop_min_m = 0.05;
  c.height.obstacle_min_m = 1.0;
  DownwardLidarIsm ism(c);
  sensor::LidarBeam none{0, sensor::kNoClass, sensor::BeamStatus::kValid};
  EXPECT_EQ(ism.classify(none, {0, 0, 0.12}), 1);  // 2 cm above ground
  EXPECT_EQ(ism.classify(none, {0, 0, 0.6}), 2);   // 50 cm: crop
  EXPECT_EQ(ism.classify(none, {0, 0, 1.3}), 3);   // 1.2 m: obstacle
  sensor::LidarBeam sent{0, 3, sensor::BeamStatus::kValid};
  EXPECT_EQ(ism.classify(sent, {0, 0, 0.0}), 3);  // the sensor's class wins
  // Through insert: a return at 1.4 m from 2 m height, 0.6 m above odom z = 0, 0.5 above ground.
  Rig r;
  r.run(ism, one_beam(4, 1400, sensor::kNoClass), origin_pose());
  EXPECT_EQ(r.grid.state(1, 0, 0), grid::CellState::kOccupied);
  EXPECT_EQ(r.grid.state(0, 0, 0), grid::CellState::kFree);
  // The pose's z counts: base 0.9 m higher puts the same return at 1.5 m above ground.
  Rig r2;
  pose::PoseEstimate high = origin_pose();
  high.pose.position.z() = 0.9;
  r2.run(ism, one_beam(4, 1400, sensor::kNoClass), high);
  EXPECT_GT(r2.grid.probability(2, 0, 0), 0.9);
  // Without the height rule an unclassified beam is skipped and counted.
  DownwardLidarIsm plain(down_config());
  Rig r3;
  EXPECT_EQ(r3.run(plain, one_beam(4, 1400, sensor::kNoClass), origin_pose()), 0u);
  EXPECT_EQ(plain.counters().beams_unclassified.value(), 1u);
}

TEST(LidarDownwardIsm, SkipsInvalidBeamsAndPoses) {
  Rig r;
  DownwardLidarIsm ism(down_config());
  sensor::LidarScan s;
  s.beam_count = 4;
  s.first_beam = 6;
  s.beams[0] = {2000, 1, sensor::BeamStatus::kNoReturn};
  s.beams[1] = {2000, 1, sensor::BeamStatus::kMissing};
  s.beams[2] = {20, 1, sensor::BeamStatus::kValid};    // below min range
  s.beams[3] = {2000, 1, sensor::BeamStatus::kValid};  // index 9: beyond the geometry's 9 beams
  EXPECT_EQ(r.run(ism, s, origin_pose()), 0u);
  EXPECT_EQ(ism.counters().beams_no_return.value(), 2u);
  EXPECT_EQ(ism.counters().beams_missing.value(), 2u);
  pose::PoseEstimate invalid = origin_pose();
  invalid.valid = false;
  EXPECT_EQ(r.run(ism, one_beam(4, 2000, 1), invalid), 0u);
  EXPECT_EQ(ism.counters().pose_invalid.value(), 1u);
}

// The merge of a scan's overlapping splats leaves the fused map exactly as appending every
// splat cell did: per cell and layer the value fuse would have picked.
TEST(LidarDownwardIsm, MergedSplatsFuseLikeEverySplatCellAppended) {
  DownwardConfig c = test_config();  // 3 classes: two log-odds layers + one evidence layer
  c.max_cells_per_splat = 100;
  c.clip_occluded = false;  // the merge (visibility: FastPathMatchesThePerCellReference...)
  std::mt19937_64 rng(14);
  std::uniform_int_distribution<int> cls(1, 3);
  sensor::LidarScan scan;
  scan.beam_count = 541;
  for (int b = 0; b < 541; ++b) {
    scan.beams[static_cast<std::size_t>(b)] = {
        static_cast<std::uint16_t>(2300 + 10 * (b % 7)),
        static_cast<std::uint8_t>(b % 40 < 20 ? 1 : cls(rng)), sensor::BeamStatus::kValid};
  }
  pose::PoseEstimate pe = test_pose();
  pe.pose.position = {0.3, -0.2, 0.3};
  for (const OtherLayers other : {OtherLayers::kComplement, OtherLayers::kUntouched}) {
    c.other_layers = other;
    Rig fast, ref;
    DownwardLidarIsm ism(c);
    const DownwardLidarIsm est(c);
    for (int step = 0; step < 3; ++step) {
      fast.run(ism, scan, pe);
      // Reference: every splat cell appended to its patches, as before the merge.
      for (int l = 0; l < 3; ++l) ref.patch[l]->reset(static_cast<std::uint8_t>(l));
      for (int b = 0; b < 541; ++b) {
        const sensor::LidarBeam& beam = scan.beams[static_cast<std::size_t>(b)];
        const PointEstimate e = est.estimate(static_cast<std::uint32_t>(b), beam.range_m(), pe);
        const int layer = beam.class_id - 1;
        const double pc = c.classes.entries[static_cast<std::size_t>(layer)].probability;
        bool sh = false, cp = false;
        splat_gaussian(e.p_odom.head<2>(), e.cov_xy, c.truncation_sigma, c.max_cells_per_splat,
                       ref.grid.lattice(), sh, cp, [&](std::int64_t i, std::int64_t j, double w) {
                         if (!ref.grid.contains(i, j)) return;
                         const double p = 0.5 + (pc - 0.5) * w;
                         for (int l = 0; l < 3; ++l) {
                           if (l != layer && other == OtherLayers::kUntouched) continue;
                           const double pl = l == layer ? p : 1.0 - p;
                           if (l == 2) {
                             const grid::Mass m = grid::to_mass(2.0 * pl - 1.0, 1.0 - 2.0 * pl);
                             if (m.o != 0 || m.f != 0) ref.patch[l]->add(i, j, m);
                           } else if (grid::to_prob_u8(pl) != grid::kProbUnknown) {
                             ref.patch[l]->add(i, j, grid::to_prob_u8(pl));
                           }
                         }
                       });
      }
      for (int l = 0; l < 3; ++l) ref.grid.fuse(*ref.patch[l]);
      pe.pose.position.x() += 0.05;
    }
    EXPECT_LT(fast.patch[0]->size() * 3, ref.patch[0]->size());  // the merge saves entries
    EXPECT_GT(ism.counters().cells_merged.value(), ism.counters().splat_cells.value() / 2);
    long long compared = 0;
    for (std::int64_t j = fast.grid.window_j0(); j < fast.grid.window_j0() + fast.grid.side();
         ++j) {
      for (std::int64_t i = fast.grid.window_i0(); i < fast.grid.window_i0() + fast.grid.side();
           ++i) {
        for (int l = 0; l < 2; ++l)
          ASSERT_EQ(fast.grid.log_odds(l, i, j), ref.grid.log_odds(l, i, j));
        const grid::EvidenceCell& a = fast.grid.evidence(2, i, j);
        const grid::EvidenceCell& b = ref.grid.evidence(2, i, j);
        ASSERT_EQ(a.m.o, b.m.o);
        ASSERT_EQ(a.m.f, b.m.f);
        ASSERT_EQ(a.k, b.k);
        compared += fast.grid.log_odds(0, i, j) != 0 || fast.grid.log_odds(1, i, j) != 0 ||
                    a.m.o != 0 || a.m.f != 0;
      }
    }
    EXPECT_GT(compared, 100);
  }
}

// ---- the fast path against a straightforward reference, on the Fig. 3 scans -------------------

/// The Fig. 3 scanner of firmware/bench/workloads.h (541 beams over 90 deg, 1.5 m ahead and
/// 2 m up, pitched 30 deg down; the error model of the paper's experiment, truncation 2 sigma,
/// cap 121) over flat ground with crop rows (0.75 m pitch, 0.3 m wide, 0.5 m tall, running
/// north), driving north at 4 m/s, 50 Hz; ranges by ray casting plus N(0, 2 cm) noise.
DownwardConfig fig3_config() {
  DownwardConfig c;
  c.geometry.beam_count = 541;
  c.geometry.start_angle_rad = -kPi / 4;
  c.geometry.angle_increment_rad = (kPi / 2) / 540;
  c.geometry.mount = {1.5, 0.0, 2.0, 0.0, kPi / 6, 0.0};
  c.geometry.noise.sigma_s_m = 0.02;
  c.geometry.noise.sigma_phi_rad = 0.02;
  c.geometry.noise.sigma_gamma_rad = 0.005;
  c.geometry.noise.sigma_xi_rad = 0.01;
  c.geometry.noise.sigma_x_m = c.geometry.noise.sigma_y_m = c.geometry.noise.sigma_z_m = 0.01;
  c.truncation_sigma = 2.0;
  c.max_cells_per_splat = 121;
  c.classes.count = 2;
  c.classes.entries[0] = {1, 1, 0.8};  // ground
  c.classes.entries[1] = {2, 2, 0.8};  // crop
  return c;
}

pose::PoseEstimate fig3_pose(int k) {
  pose::PoseEstimate e;
  e.valid = true;
  e.pose.position = {0.0, -2.0 + 0.08 * k, 0.0};
  e.pose.yaw_rad = 0.5 * kPi;
  e.covariance(0, 0) = e.covariance(1, 1) = 0.05 * 0.05;
  e.covariance(5, 5) = (0.5 * kPi / 180) * (0.5 * kPi / 180);
  return e;
}

std::vector<sensor::LidarScan> fig3_scans(int count) {
  const DownwardConfig c = fig3_config();
  const Eigen::Matrix3d rs = rotation_rpy(0.0, 0.0, 0.5 * kPi) * rotation_rpy(0.0, kPi / 6, 0.0);
  const Eigen::Vector3d o = rotation_rpy(0.0, 0.0, 0.5 * kPi) * Eigen::Vector3d(1.5, 0.0, 2.0);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.02);
  std::vector<sensor::LidarScan> scans(static_cast<std::size_t>(count));
  for (sensor::LidarScan& scan : scans) {
    scan.beam_count = 541;
    for (int b = 0; b < 541; ++b) {
      const double g = c.geometry.start_angle_rad + b * c.geometry.angle_increment_rad;
      const Eigen::Vector3d d = rs * Eigen::Vector3d(std::cos(g), std::sin(g), 0.0);
      double range = -o.z() / d.z();  // the ground, or the nearest row box (slabs in x, z)
      std::uint8_t cls = 1;
      for (int row = 0; row < 22; ++row) {
        const double x = -8.25 + (row + 0.5) * 0.75;
        double t1 = (x - 0.15 - o.x()) / d.x(), t2 = (x + 0.15 - o.x()) / d.x();
        if (t1 > t2) std::swap(t1, t2);
        const double t_near = std::max((0.5 - o.z()) / d.z(), t1);
        if (t_near <= std::min(range, t2) && t_near < range) {
          range = t_near;
          cls = 2;
        }
      }
      scan.beams[static_cast<std::size_t>(b)] = {
          static_cast<std::uint16_t>(std::lround((range + noise(rng)) * 1000.0)), cls,
          sensor::BeamStatus::kValid};
    }
  }
  return scans;
}

/// 2 cm cells, 1024^2, layers processed (unused), ground, crop (optionally evidence).
struct Fig3Rig {
  explicit Fig3Rig(bool crop_evidence = false) : grid(spec(crop_evidence)) {
    for (int l = 1; l < 3; ++l) {
      patch[l] = std::make_unique<grid::IsmPatch>();
      set[static_cast<std::size_t>(l)] = patch[l].get();
    }
    grid.recenter(0.0, 0.0);
  }
  static grid::GridSpec spec(bool crop_evidence) {
    grid::GridSpec s;
    s.resolution_m = 0.02;
    s.side_cells = 1024;
    s.layer_count = 3;
    s.layers[0].name = "processed";
    s.layers[1].name = "ground";
    s.layers[2].name = "crop";
    if (crop_evidence) s.layers[2].kind = grid::LayerKind::kEvidence;
    return s;
  }
  void reset() {
    for (int l = 1; l < 3; ++l) patch[l]->reset(static_cast<std::uint8_t>(l));
  }
  void fuse() {
    for (int l = 1; l < 3; ++l) grid.fuse(*patch[l]);
  }
  grid::SemanticGrid grid;
  std::unique_ptr<grid::IsmPatch> patch[3];
  PatchSet set{};
};

/// Cell-by-cell equality of the two class layers; returns the cells either side informed.
long long expect_same_layers(const grid::SemanticGrid& a, const grid::SemanticGrid& b) {
  long long informed = 0;
  for (std::int64_t j = a.window_j0(); j < a.window_j0() + a.side(); ++j) {
    for (std::int64_t i = a.window_i0(); i < a.window_i0() + a.side(); ++i) {
      for (int l = 1; l < 3; ++l) {
        if (a.spec().layers[static_cast<std::size_t>(l)].kind == grid::LayerKind::kEvidence) {
          const grid::EvidenceCell& x = a.evidence(l, i, j);
          const grid::EvidenceCell& y = b.evidence(l, i, j);
          EXPECT_TRUE(x.m.o == y.m.o && x.m.f == y.m.f && x.k == y.k) << i << " " << j;
          if (x.m.o != y.m.o || x.m.f != y.m.f || x.k != y.k) return -1;
          informed += x.m.o != 0 || x.m.f != 0;
        } else {
          EXPECT_EQ(a.log_odds(l, i, j), b.log_odds(l, i, j)) << l << " " << i << " " << j;
          if (a.log_odds(l, i, j) != b.log_odds(l, i, j)) return -1;
          informed += a.log_odds(l, i, j) != 0;
        }
      }
    }
  }
  return informed;
}

// The ISM (row runs, exp by products along a row, merge cache) against the textbook path: per
// splat cell std::exp (reference_splat), to_prob_u8 / to_mass of p and 1 - p in doubles, every
// cell appended, then fused. Same fused layers cell by cell, same splat counters, over a drive
// of Fig. 3 scans; then with a log-odds and an evidence layer, with the class layer only, and
// with a huge pose covariance (k shrunk to ~1e-4: every row grazes, the cell-by-cell rows).
TEST(LidarDownwardIsm, FastPathMatchesThePerCellReferenceOnFig3Scans) {
  const std::vector<sensor::LidarScan> scans = fig3_scans(12);
  struct Case {
    bool crop_evidence;
    OtherLayers other;
    double pose_sigma_m;
    bool clip;
    std::uint16_t cap;
  };
  const Case cases[] = {{false, OtherLayers::kComplement, 0.05, true, 121},
                        {false, OtherLayers::kComplement, 0.05, false, 121},
                        {true, OtherLayers::kComplement, 0.05, true, 121},
                        {false, OtherLayers::kUntouched, 0.05, true, 121},
                        {false, OtherLayers::kComplement, 2000.0, true, 121},
                        {false, OtherLayers::kComplement, 0.05, true, 6}};
  for (const Case& cs : cases) {
    DownwardConfig c = fig3_config();
    c.other_layers = cs.other;
    c.clip_occluded = cs.clip;
    c.max_cells_per_splat = cs.cap;
    Fig3Rig fast(cs.crop_evidence), ref(cs.crop_evidence);
    DownwardLidarIsm ism(c);
    std::uint32_t shrunk = 0, capped = 0, inside = 0;
    for (int k = 0; k < static_cast<int>(scans.size()); ++k) {
      const sensor::LidarScan& scan = scans[static_cast<std::size_t>(k)];
      pose::PoseEstimate pose = fig3_pose(k);
      pose.covariance(0, 0) = pose.covariance(1, 1) = cs.pose_sigma_m * cs.pose_sigma_m;
      fast.reset();
      ism.insert(scan, pose, fast.grid, fast.set);
      fast.fuse();
      ref.reset();
      for (std::uint32_t b = 0; b < scan.beam_count; ++b) {
        const sensor::LidarBeam& beam = scan.beams[b];
        const PointEstimate e = ism.estimate(b, beam.range_m(), pose);
        const int layer = beam.class_id;  // class 1 -> layer 1, 2 -> 2
        const DownwardLidarIsm::VisibleSpan span = ism.visible_span(b);
        bool sh = false, cp = false;
        reference_splat(
            e.p_odom.head<2>(), e.cov_xy, c.truncation_sigma, c.max_cells_per_splat,
            ref.grid.lattice(), sh, cp,
            [&](std::int64_t i, std::int64_t j) { return ism.cell_visible(span, i, j); },
            [&](std::int64_t i, std::int64_t j, double w) {
              if (!ref.grid.contains(i, j)) return;
              ++inside;
              const double p = 0.5 + 0.3 * w;
              for (int l = 1; l < 3; ++l) {
                if (l != layer && cs.other == OtherLayers::kUntouched) continue;
                const double pl = l == layer ? p : 1.0 - p;
                if (ref.grid.spec().layers[static_cast<std::size_t>(l)].kind ==
                    grid::LayerKind::kEvidence) {
                  const grid::Mass m = grid::to_mass(2.0 * pl - 1.0, 1.0 - 2.0 * pl);
                  if (m.o != 0 || m.f != 0) ref.patch[l]->add(i, j, m);
                } else if (grid::to_prob_u8(pl) != grid::kProbUnknown) {
                  ref.patch[l]->add(i, j, grid::to_prob_u8(pl));
                }
              }
            });
        shrunk += sh;
        capped += cp;
      }
      ref.fuse();
    }
    const DownwardLidarIsm::Counters& n = ism.counters();
    EXPECT_EQ(n.splats_shrunk.value(), shrunk);
    EXPECT_EQ(n.splats_capped.value(), capped);
    EXPECT_EQ(n.splat_cells.value(), inside);
    // Clipped to their neighbours, the splats are strips of ~1/8 the cells: 121 is not reached.
    if (!cs.clip || cs.cap < 121) {
      EXPECT_GT(capped, cs.clip ? 10u : 100u);  // cap 6: most splats shrink to fit it first
    }
    const long long informed = expect_same_layers(fast.grid, ref.grid);
    EXPECT_GT(informed, cs.pose_sigma_m > 1.0 ? 1000 : 10000);
    EXPECT_EQ(n.occlusion_gaps.value() > 0, cs.clip);  // the rows' shadows
    std::printf(
        "fig3 %s%s%s, cap %u, pose sigma %.2f m: %u splat cells, %u shrunk, %u capped, %llu gaps, "
        "%lld "
        "cells same\n",
        cs.crop_evidence ? "evidence " : "",
        cs.other == OtherLayers::kComplement ? "complement" : "class only",
        cs.clip ? "" : ", no clip", cs.cap, cs.pose_sigma_m, inside, shrunk, capped,
        static_cast<unsigned long long>(n.occlusion_gaps.value()), informed);
  }
}

/// One Fig. 3 scan (noise-free, mm ranges) over flat ground and, when row_h_m > 0, one crop
/// row x in [row_x0_m, row_x1_m] of that height running north.
sensor::LidarScan one_row_scan(double row_x0_m, double row_x1_m, double row_h_m) {
  const DownwardConfig c = fig3_config();
  const Eigen::Matrix3d rs = rotation_rpy(0.0, 0.0, 0.5 * kPi) * rotation_rpy(0.0, kPi / 6, 0.0);
  const Eigen::Vector3d o(0.0, 1.5 - 2.0, 2.0);  // fig3_pose(0): base at (0, -2), heading north
  sensor::LidarScan scan;
  scan.beam_count = 541;
  for (int b = 0; b < 541; ++b) {
    const double g = c.geometry.start_angle_rad + b * c.geometry.angle_increment_rad;
    const Eigen::Vector3d d = rs * Eigen::Vector3d(std::cos(g), std::sin(g), 0.0);
    double range = -o.z() / d.z();
    std::uint8_t cls = 1;
    if (row_h_m > 0.0) {  // slabs in x and z
      double t1 = (row_x0_m - o.x()) / d.x(), t2 = (row_x1_m - o.x()) / d.x();
      if (t1 > t2) std::swap(t1, t2);
      const double t_near = std::max((row_h_m - o.z()) / d.z(), t1);
      if (t_near <= std::min(range, t2) && t_near < range) {
        range = t_near;
        cls = 2;
      }
    }
    scan.beams[static_cast<std::size_t>(b)] = {static_cast<std::uint16_t>(std::lround(range * 1e3)),
                                               cls, sensor::BeamStatus::kValid};
  }
  return scan;
}

/// Cells of a class layer with information whose centre x lies in (x0, x1), y in 1.5 .. 3.5 m
/// (one_row_scan's line: the row's top at y ~ 2.1 m, the ground at ~ 3 m).
int informed_between(const grid::SemanticGrid& g, int layer, double x0, double x1) {
  int n = 0;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      const double x = (static_cast<double>(i) + 0.5) * 0.02,
                   y = (static_cast<double>(j) + 0.5) * 0.02;
      n += x > x0 && x < x1 && y > 1.5 && y < 3.5 && g.log_odds(layer, i, j) != 0;
    }
  }
  return n;
}

// The visibility-aware splat: a 0.5 m row at x 1.0-1.3 m, seen from x = 0 at 2 m, hides the
// ground x 1.3-1.733 m (the ray over its far corner). With clipping one gap is found and no
// splat writes a cell there (beyond a footprint of < 1 cm and half a cell), and the returns on
// the row's face (x = 1.0) lay no crop over the ground in front of it; without, the crop
// splats of the top and the face spill into both. On flat ground there is no gap, and the
// cells inside the fan (|x| < 3.9 m; it ends at 4 m) informed without clipping are informed
// with it, but for < 2 %: the neighbours' spans tile the line and the along-track extent is
// untouched; what is lost are the tips of ellipses tilted by the pose's yaw variance.
TEST(LidarDownwardIsm, OcclusionGapsClipTheSplats) {
  const double shadow_x0 = 1.3, shadow_x1 = 1.3 * 2.0 / 1.5;
  for (const bool clip : {true, false}) {
    DownwardConfig c = fig3_config();
    c.clip_occluded = clip;
    DownwardLidarIsm ism(c);
    Fig3Rig r;
    r.reset();
    ism.insert(one_row_scan(1.0, 1.3, 0.5), fig3_pose(0), r.grid, r.set);
    r.fuse();
    EXPECT_EQ(ism.counters().occlusion_gaps.value(), clip ? 1u : 0u);
    const int crop_in_shadow = informed_between(r.grid, 2, shadow_x0 + 0.02, shadow_x1 - 0.02);
    const int ground_in_shadow = informed_between(r.grid, 1, shadow_x0 + 0.02, shadow_x1 - 0.02);
    int crop_in_front = 0;  // crop more probable than ground, 3-30 cm in front of the face
    for (std::int64_t j = r.grid.window_j0(); j < r.grid.window_j0() + r.grid.side(); ++j) {
      for (std::int64_t i = r.grid.window_i0(); i < r.grid.window_i0() + r.grid.side(); ++i) {
        const double x = (static_cast<double>(i) + 0.5) * 0.02;
        crop_in_front += x > 0.7 && x < 0.97 && r.grid.log_odds(2, i, j) > r.grid.log_odds(1, i, j);
      }
    }
    if (clip) {
      EXPECT_EQ(crop_in_shadow, 0);
      EXPECT_EQ(ground_in_shadow, 0);
      EXPECT_EQ(crop_in_front, 0);
    } else {
      EXPECT_GT(crop_in_shadow, 50);
      EXPECT_GT(ground_in_shadow, 50);
      EXPECT_GT(crop_in_front, 50);
    }
    // The row's top (13 columns, ~10 rows of one scan) and the ground beyond the shadow.
    EXPECT_GT(informed_between(r.grid, 2, 1.02, 1.28), 100);
    EXPECT_GT(informed_between(r.grid, 1, 1.76, 2.5), 300);
  }
  Fig3Rig on, off;
  DownwardConfig c = fig3_config();
  DownwardLidarIsm clipping(c);
  c.clip_occluded = false;
  DownwardLidarIsm plain(c);
  const sensor::LidarScan flat = one_row_scan(0.0, 0.0, 0.0);
  on.reset();
  off.reset();
  clipping.insert(flat, fig3_pose(0), on.grid, on.set);
  on.fuse();
  plain.insert(flat, fig3_pose(0), off.grid, off.set);
  off.fuse();
  EXPECT_EQ(clipping.counters().occlusion_gaps.value(), 0u);
  int informed = 0, lost = 0;
  for (std::int64_t j = on.grid.window_j0(); j < on.grid.window_j0() + on.grid.side(); ++j) {
    for (std::int64_t i = on.grid.window_i0(); i < on.grid.window_i0() + on.grid.side(); ++i) {
      if (std::fabs((static_cast<double>(i) + 0.5) * 0.02) > 3.9 || off.grid.log_odds(1, i, j) == 0)
        continue;
      ++informed;
      lost += on.grid.log_odds(1, i, j) <= 0;  // ground, the class of every return
    }
  }
  EXPECT_GT(informed, 3000);
  EXPECT_LT(lost, informed / 50) << "of " << informed;  // measured 36 of 4722
}

// A scan spread over several add_beams calls fuses to the same map as one insert, cell by
// cell, whatever the split (the merge cache persists between the calls).
TEST(LidarDownwardIsm, BeamRangesFuseLikeOneInsert) {
  const std::vector<sensor::LidarScan> scans = fig3_scans(6);
  for (const bool evidence : {false, true}) {
    Fig3Rig whole(evidence);
    DownwardLidarIsm one(fig3_config());
    std::vector<std::uint32_t> written_whole;
    for (int k = 0; k < 6; ++k) {
      whole.reset();
      written_whole.push_back(
          one.insert(scans[static_cast<std::size_t>(k)], fig3_pose(k), whole.grid, whole.set));
      whole.fuse();
    }
    for (const std::uint32_t parts : {1u, 3u, 7u}) {
      Fig3Rig split(evidence);
      DownwardLidarIsm ism(fig3_config());
      for (int k = 0; k < 6; ++k) {
        const sensor::LidarScan& scan = scans[static_cast<std::size_t>(k)];
        split.reset();
        ism.begin(scan, fig3_pose(k), split.grid, split.set);
        EXPECT_TRUE(ism.scan_open());
        for (std::uint32_t q = 0; q < parts; ++q) {  // uneven ranges: 541 / 7 is not whole
          ism.add_beams(scan, q * scan.beam_count / parts, (q + 1) * scan.beam_count / parts);
        }
        EXPECT_EQ(ism.finish(), written_whole[static_cast<std::size_t>(k)]) << parts;
        EXPECT_FALSE(ism.scan_open());
        split.fuse();
      }
      EXPECT_EQ(ism.counters().splat_cells.value(), one.counters().splat_cells.value());
      EXPECT_EQ(ism.counters().cells_merged.value(), one.counters().cells_merged.value());
      EXPECT_GT(expect_same_layers(split.grid, whole.grid), 10000) << parts;
    }
  }
  // No scan open: add_beams and finish do nothing; an invalid pose opens none.
  Fig3Rig r;
  DownwardLidarIsm ism(fig3_config());
  ism.add_beams(scans[0], 0, 541);
  EXPECT_EQ(ism.finish(), 0u);
  pose::PoseEstimate invalid = fig3_pose(0);
  invalid.valid = false;
  ism.begin(scans[0], invalid, r.grid, r.set);
  EXPECT_FALSE(ism.scan_open());
  ism.add_beams(scans[0], 0, 541);
  EXPECT_EQ(ism.finish(), 0u);
  EXPECT_EQ(ism.counters().beams_used.value(), 0u);
  EXPECT_EQ(ism.counters().pose_invalid.value(), 1u);
}

TEST(LidarDownwardIsm, ValidateRejectsBadConfigurations) {
  std::string e;
  EXPECT_TRUE(DownwardLidarIsm::validate(down_config(), e)) << e;
  DownwardConfig c = down_config();
  c.geometry.beam_count = 1081;
  c.max_cells_per_splat = 64;  // 69 184 entries > one patch
  EXPECT_FALSE(DownwardLidarIsm::validate(c, e));
  EXPECT_NE(e.find("patch capacity"), std::string::npos) << e;
  c = down_config();
  c.classes.entries[1].probability = 0.4;
  EXPECT_FALSE(DownwardLidarIsm::validate(c, e));
  c = down_config();
  c.classes.entries[1].class_id = 1;
  EXPECT_FALSE(DownwardLidarIsm::validate(c, e));
  c = down_config();
  c.geometry.noise.sigma_s_m = -1;
  EXPECT_FALSE(DownwardLidarIsm::validate(c, e));
}

}  // namespace
}  // namespace fg::ism
