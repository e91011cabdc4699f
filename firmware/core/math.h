// Angles: π and its multiples, degree conversion and wrapping, written once for every module
// (the same doubles everywhere, so results stay bit-identical across modules).
#pragma once

#include <cmath>

namespace fg::core {

inline constexpr double kPi = 3.141592653589793;
inline constexpr double kTwoPi = 2.0 * kPi;   // exact: a power-of-two scale
inline constexpr double kHalfPi = 0.5 * kPi;  // exact
inline constexpr double kDegToRad = kPi / 180.0;
inline constexpr double kRadToDeg = 180.0 / kPi;

constexpr double deg_to_rad(double deg) { return deg * kDegToRad; }
constexpr double rad_to_deg(double rad) { return rad * kRadToDeg; }

/// `a` wrapped to [-pi, pi] (exact: std::remainder has no rounding error).
inline double wrap_angle(double a) { return std::remainder(a, kTwoPi); }

}  // namespace fg::core
