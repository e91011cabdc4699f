// Schema rows of [ultrasonic] and [[ultrasonic.sensors]].
#include "app/config/schema.h"

namespace fg::app::schema {

std::vector<Row<Config>> ultrasonic_keys() {
  return {
      flag(
          "ultrasonic.enabled",
          "Map the ultrasonic / IR cone readings from the sensor bus ([[ultrasonic.sensors]]).",
          [](auto& c) -> auto& { return c.ultrasonic.enabled; }),
      number(
          "ultrasonic.source_address", -1, 253, kNone, "Source of the reading frames; -1 = any.",
          [](auto& c) -> auto& { return c.ultrasonic.source_address; }),
      text(
          "ultrasonic.layer", "a layer of grid.layers", "Layer the inverse particle filter writes.",
          [](auto& c) -> auto& { return c.ultrasonic.layer; }),
      choice("ultrasonic.model", "\"filter\" or \"cone\"",
             "`\"filter\"`: the SIR inverse particle filter, a particle set per sensor carried "
             "across its readings; `\"cone\"`: the one-reading Monte-Carlo cone model (the "
             "baseline, docs/ultrasonic.md).",
             [](auto& c) -> auto& { return c.ultrasonic.model; },
             {{"filter", ism::RangeModel::kFilter}, {"cone", ism::RangeModel::kCone}}),
      number(
          "ultrasonic.particles", 1, ism::kMaxParticles, kNone,
          "Particles per reading (the cone model) or per sensor's set (the filter); fixed "
          "cost per reading.",
          [](auto& c) -> auto& { return c.ultrasonic.particles; }),
      number(
          "ultrasonic.inject_share", 0, 1, kNone,
          "Filter: share of an echo's particles drawn fresh from its cone (recovers from a "
          "surface the set has not seen).",
          [](auto& c) -> auto& { return c.ultrasonic.inject_share; }),
      number(
          "ultrasonic.jitter_m", 0, 1, kM, "Filter: 1-sigma roughening of the resampled particles.",
          [](auto& c) -> auto& { return c.ultrasonic.jitter_m; }),
      number(
          "ultrasonic.reading_rate_hz", 0.1, 100, kHz,
          "Readings a second of each sensor the schedule check plans for.",
          [](auto& c) -> auto& { return c.ultrasonic.reading_rate_hz; }),
      number(
          "ultrasonic.occupied_probability", 0.51, 0.99, kNone,
          "ISM probability of a cell holding all particles of a reading.",
          [](auto& c) -> auto& { return c.ultrasonic.occupied_probability; }),
      number(
          "ultrasonic.free_probability", 0.01, 0.49, kNone,
          "ISM probability of the cone short of the echo.",
          [](auto& c) -> auto& { return c.ultrasonic.free_probability; }),
      flag(
          "ultrasonic.no_echo_clears",
          "A reading without an echo clears the cone up to the sensor's range.",
          [](auto& c) -> auto& { return c.ultrasonic.no_echo_clears; }),
  };
}

TableArray<UltrasonicSensorSettings> ultrasonic_sensors_table() {
  using S = UltrasonicSensorSettings;
  TableArray<S> t;
  t.key = "ultrasonic.sensors";
  t.max_count = ism::kMaxRangeSensors;
  t.about = "; the n-th table is sensor index n of the reading frames) takes:";
  t.rows = {
      choice<S>(
          "bearing", "`\"uniform\"`, `\"gaussian\"`", "where in the cone the echo is drawn",
          [](auto& s) -> auto& { return s.bearing; },
          {{"uniform", ism::BearingModel::kUniform}, {"gaussian", ism::BearingModel::kGaussian}}),
      number<S>(
          "mount_x_m", -20, 20, kM, "sensor ahead of the reference point",
          [](auto& s) -> auto& { return s.mount_x_m; }),
      number<S>(
          "mount_y_m", -20, 20, kM, "sensor left of the reference point",
          [](auto& s) -> auto& { return s.mount_y_m; }),
      number<S>(
          "mount_yaw_deg", -180, 180, kDeg, "cone axis, counter-clockwise from forward",
          [](auto& s) -> auto& { return s.mount_yaw_rad; }),
      number<S>(
          "half_angle_deg", 1, 80, kDeg,
          "half the beam width: the echo may come from anywhere inside",
          [](auto& s) -> auto& { return s.half_angle_rad; }),
      number<S>(
          "min_range_m", 0, 10, kM, "blind zone: never freed, shorter echoes dropped",
          [](auto& s) -> auto& { return s.min_range_m; }),
      number<S>(
          "max_range_m", 0.1, 20, kM, "longest echo",
          [](auto& s) -> auto& { return s.max_range_m; }),
      number<S>(
          "sigma_range_m", 0, 1, kM, "range 1-sigma, constant part",
          [](auto& s) -> auto& { return s.sigma_range_m; }),
      number<S>(
          "sigma_range_relative", 0, 0.5, kNone, "range 1-sigma, part proportional to the range",
          [](auto& s) -> auto& { return s.sigma_range_relative; }),
      number<S>(
          "bearing_sigma_deg", 0.1, 80, kDeg, "with bearing = \"gaussian\": spread about the axis",
          [](auto& s) -> auto& { return s.bearing_sigma_rad; }),
  };
  t.store = [](Config& c, std::vector<S>&& sensors) { c.ultrasonic.sensors = std::move(sensors); };
  return t;
}

}  // namespace fg::app::schema
