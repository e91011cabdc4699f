// The decoded navigation messages as inputs of the pose estimator: every conversion from the
// wire's terms (ISO 11783-7 / NMEA 2000 signs, validity flags, fix methods) to pose/inputs.h
// is here, so pose depends on no wire format. Each feed() hands one message received at
// `now_us` to the estimator; constant time, no allocation.
#pragma once

#include "core/clock.h"
#include "pose/ekf.h"
#include "proto/messages.h"
#include "proto/navigation.h"
#include "proto/nmea0183.h"

namespace fg::app {

/// A speed without a valid value (or sign) is no input at all.
void feed(pose::Ekf& ekf, const proto::WheelBasedSpeedDistance& v, core::TimeUs now_us);
void feed(pose::Ekf& ekf, const proto::GroundBasedSpeedDistance& v, core::TimeUs now_us);
/// Weighted by the sensor the tractor ECU names.
void feed(pose::Ekf& ekf, const proto::MachineSelectedSpeed& v, core::TimeUs now_us);
/// 127251 (clockwise positive) as the REP-103 yaw rate; a rate not valid is no input.
void feed(pose::Ekf& ekf, const proto::RateOfTurn& v, core::TimeUs now_us);
/// 127257 with REP-103 signs: roll = N2K roll, pitch = -N2K pitch (bow up is a negative
/// REP-103 pitch). Valid when pitch and roll are; the estimator advances either way.
void feed(pose::Ekf& ekf, const proto::Attitude& v, core::TimeUs now_us);
/// 129025: a position of the latest 129029's quality.
void feed(pose::Ekf& ekf, const proto::PositionRapid& v, core::TimeUs now_us);
/// 129029: position and quality.
void feed(pose::Ekf& ekf, const proto::GnssPosition& v, core::TimeUs now_us);
/// NMEA 0183 GGA, as a 129029: position, fix quality as the method (0 and 6..8: none; 1 GNSS,
/// 2 DGNSS, 3 precise, 4 RTK fixed, 5 RTK float), HDOP, ellipsoid altitude.
/// GGA, with the receiver's own sigma from its GST when `sigma_valid`.
void feed(pose::Ekf& ekf, const proto::NmeaGga& v, bool sigma_valid, double sigma_m,
          core::TimeUs now_us);

}  // namespace fg::app
