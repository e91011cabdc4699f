// Schema rows of the node on the ISOBUS: [j1939], [ingest], [cycle], [publish], [summaries],
// [hints], [diagnostics] and the node on the sensor bus, [canopen] and [[canopen.sensors]].
#include <cstdio>

#include "app/config/schema.h"

namespace fg::app::schema {

std::vector<Row<Config>> j1939_keys() {
  return {
      number(
          "j1939.preferred_address", 0, 253, kNone, "Source address claimed first.",
          [](auto& c) -> auto& { return c.j1939.preferred_address; }),
      number(
          "j1939.name.identity_number", 0, 2097151, kNone, "NAME identity number (serial).",
          [](auto& c) -> auto& { return c.j1939.name.identity_number; }),
      number(
          "j1939.name.manufacturer_code", 0, 2047, kNone, "NAME manufacturer code.",
          [](auto& c) -> auto& { return c.j1939.name.manufacturer_code; }),
      number(
          "j1939.name.ecu_instance", 0, 7, kNone, "NAME ECU instance.",
          [](auto& c) -> auto& { return c.j1939.name.ecu_instance; }),
      number(
          "j1939.name.function_instance", 0, 31, kNone, "NAME function instance.",
          [](auto& c) -> auto& { return c.j1939.name.function_instance; }),
      number(
          "j1939.name.function", 0, 255, kNone, "NAME function.",
          [](auto& c) -> auto& { return c.j1939.name.function; }),
      number(
          "j1939.name.vehicle_system", 0, 127, kNone, "NAME vehicle system (device class).",
          [](auto& c) -> auto& { return c.j1939.name.vehicle_system; }),
      number(
          "j1939.name.vehicle_system_instance", 0, 15, kNone, "NAME vehicle system instance.",
          [](auto& c) -> auto& { return c.j1939.name.vehicle_system_instance; }),
      number(
          "j1939.name.industry_group", 0, 7, kNone, "NAME industry group (2 = agricultural).",
          [](auto& c) -> auto& { return c.j1939.name.industry_group; }),
      flag(
          "j1939.name.arbitrary_address_capable",
          "May move to a free address in 128..247 after losing a contention.",
          [](auto& c) -> auto& { return c.j1939.name.arbitrary_address_capable; }),
  };
}

std::vector<Row<Config>> ingest_and_publish_keys() {
  return {
      number(
          "ingest.speed_source_address", -1, 253, kNone,
          "Node whose WBSD, GBSD and MSS are used; -1 = learned: the node that claimed an address "
          "and sends plausible WBSD, alone (docs/reliability.md).",
          [](auto& c) -> auto& { return c.ingest.speed_source_address; }),
      number(
          "ingest.heading_source_address", -1, 253, kNone,
          "Node whose heading, rate of turn and attitude are used; -1 = learned from the heading "
          "(docs/reliability.md).",
          [](auto& c) -> auto& { return c.ingest.heading_source_address; }),
      number(
          "ingest.implement_source_address", -1, 253, kNone,
          "Node whose process data (DDI 161) is used; -1 = learned (docs/reliability.md).",
          [](auto& c) -> auto& { return c.ingest.implement_source_address; }),
      number(
          "cycle.period_ms", 2, 100, kMs, "Period of the cyclic executive.",
          [](auto& c) -> auto& { return c.cycle.period_us; }),
      number(
          "cycle.map_budget_percent", 1, 80, kPercent,
          "Share of the period the map stage spends on sensor ISMs; a step whose estimated cost "
          "does not fit waits for the next cycle (docs/performance.md, \"Bounded time\").",
          [](auto& c) -> auto& { return c.cycle.map_budget_percent; }),
      number(
          "cycle.cost_scale", 0.25, 20, kNone,
          "How many times longer this ECU takes for the ISMs than the host the cost model was "
          "calibrated on (docs/performance.md); scales every step's estimate.",
          [](auto& c) -> auto& { return c.cycle.cost_scale; }),
      number(
          "publish.status_period_ms", 50, 5000, kMs, "Period of FG_ProcessedAreaStatus.",
          [](auto& c) -> auto& { return c.publish.status_period_us; }),
      number(
          "publish.diagnostics_period_ms", 100, 60000, kMs, "Period of FG_Diagnostics.",
          [](auto& c) -> auto& { return c.publish.diagnostics_period_us; }),
      number(
          "publish.hints_period_ms", 50, 5000, kMs, "Period of FG_SectionHints.",
          [](auto& c) -> auto& { return c.publish.hints_period_us; }),
      number(
          "publish.pose_period_ms", 50, 5000, kMs, "Period of FG_MachinePose.",
          [](auto& c) -> auto& { return c.publish.pose_period_us; }),
      number(
          "publish.layer_stats_period_ms", 200, 60000, kMs,
          "Period of FG_LayerStats (one frame per grid layer).",
          [](auto& c) -> auto& { return c.publish.layer_stats_period_us; }),
      number(
          "summaries.coverage_cells", 1, 16, kCells,
          "Coverage-map cells per side of one summary cell of the tile view (docs/summaries.md).",
          [](auto& c) -> auto& { return c.summaries.coverage_cells; }),
      number(
          "summaries.tile_period_ms", 50, 10000, kMs,
          "At most one tile message per subscriber and period, outside full refreshes.",
          [](auto& c) -> auto& { return c.summaries.tile_period_us; }),
      number(
          "summaries.subscription_timeout_ms", 1000, 600000, kMs,
          "A tile subscription lapses this long after its last subscribe / renew / request.",
          [](auto& c) -> auto& { return c.summaries.subscription_timeout_us; }),
      number(
          "summaries.bus_budget_percent", 0.5, 50, kPercent,
          "Share of the ISOBUS all of fieldgridd's traffic stays within (tiles get what the "
          "periodic messages leave).",
          [](auto& c) -> auto& { return c.summaries.bus_budget_percent; }),
      number(
          "summaries.busy_bus_percent", 10, 100, kPercent,
          "Above this measured bus load the tile budget shrinks linearly, to a tenth at 100 %.",
          [](auto& c) -> auto& { return c.summaries.busy_bus_percent; }),
      number(
          "summaries.bitrate", 10000, 1000000, kBitPerS,
          "ISOBUS bitrate the load is measured against.",
          [](auto& c) -> auto& { return c.summaries.bitrate; }),
      number(
          "hints.latency_ms", 0, 10000, kMs,
          "Section switching latency: the hints look speed x latency ahead of the working line.",
          [](auto& c) -> auto& { return c.hints.latency_us; }),
      number(
          "hints.processed_fraction", 0.05, 1, kNone,
          "A section is 'processed ahead' when at least this share of its width there is in the "
          "global map.",
          [](auto& c) -> auto& { return c.hints.processed_fraction; }),
      number(
          "diagnostics.sensor_timeout_ms", 100, 60000, kMs,
          "DM1: an enabled LiDAR / camera / ultrasonic input silent this long is an active fault.",
          [](auto& c) -> auto& { return c.diagnostics.sensor_timeout_us; }),
      number(
          "ingest.gnss_source_address", -1, 253, kNone,
          "Node whose GNSS position (129025 / 129029) is used; -1 = learned (docs/reliability.md).",
          [](auto& c) -> auto& { return c.ingest.gnss_source_address; }),
  };
}

std::vector<Row<Config>> source_name_keys() {
  return {
      node_name(
          "ingest.speed_source_name",
          "J1939 NAME of the node whose WBSD, GBSD and MSS are used, wherever it claims (wins over "
          "the address); \"\" = none.",
          [](auto& c) -> auto& { return c.ingest.speed_source_name; }),
      node_name(
          "ingest.heading_source_name",
          "J1939 NAME of the node whose heading, rate of turn and attitude are used, wherever it "
          "claims (wins over the address); \"\" = none.",
          [](auto& c) -> auto& { return c.ingest.heading_source_name; }),
      node_name(
          "ingest.gnss_source_name",
          "J1939 NAME of the node whose 129025 and 129029 are used, wherever it claims (wins over "
          "the address); \"\" = none.",
          [](auto& c) -> auto& { return c.ingest.gnss_source_name; }),
      node_name(
          "ingest.implement_source_name",
          "J1939 NAME of the node whose process data are used, wherever it claims (wins over the "
          "address); \"\" = none.",
          [](auto& c) -> auto& { return c.ingest.implement_source_name; }),
  };
}

std::vector<Row<Config>> canopen_keys() {
  return {
      flag(
          "canopen.enabled",
          "The ECU is a CANopen node on the sensor bus (needs --sensor): NMT slave, heartbeat, "
          "SDO server over the object dictionary (docs/canopen.md).",
          [](auto& c) -> auto& { return c.canopen.enabled; }),
      number(
          "canopen.node_id", 1, 127, kNone, "CANopen node id on the sensor bus.",
          [](auto& c) -> auto& { return c.canopen.node_id; }),
      number(
          "canopen.heartbeat_period_ms", 0, 65535, kMs,
          "Producer heartbeat time (1017h); 0 = no heartbeat.",
          [](auto& c) -> auto& { return c.canopen.heartbeat_period_us; }),
      number(
          "canopen.unlock_timeout_s", 10, 3600, kS,
          "How long configuration writes stay unlocked after the unlock key is written "
          "(docs/canopen.md).",
          [](auto& c) -> auto& { return c.canopen.unlock_timeout_us; }),
      number(
          "canopen.write_max_speed_mps", 0, 2, kMps,
          "Configuration writes are refused (0x08000022) while a fresh speed is faster.",
          [](auto& c) -> auto& { return c.canopen.write_max_speed_mps; }),
  };
}

namespace {

/// [[canopen.sensors]] mapping: 1 .. 8 integers, as the sensor's EDS lists its 1A0xh entries.
Row<CanopenSensorSettings> pdo_mapping_row() {
  using S = CanopenSensorSettings;
  Row<S> r =
      row<S>("mapping", Kind::kFloatArray, 0, 4294967295.0, "",
             "the TPDO's mapping as the sensor's EDS lists it (1A0xh sub 1 ..: index * 65536 "
             "+ sub * 256 + bits, e.g. 0x60100010); unset: the kind's default");
  r.max_items = kMaxPdoMappingEntries;
  r.apply = [](S& s, const Input& in) {
    s.mapping.fill(0);
    s.mapping_count = static_cast<std::uint8_t>(in.numbers.size());
    for (std::size_t i = 0; i < in.numbers.size(); ++i) {
      s.mapping[i] = static_cast<std::uint32_t>(in.numbers[i]);
      if (static_cast<double>(s.mapping[i]) != in.numbers[i]) return false;  // not an integer
    }
    return true;
  };
  r.show = [](const S& s) {
    std::string t = "[";
    for (unsigned i = 0; i < s.mapping_count; ++i) {
      char hex[16];
      std::snprintf(hex, sizeof hex, "%s0x%08X", i ? ", " : "", s.mapping[i]);
      t += hex;
    }
    return t + "]";
  };
  return r;
}

}  // namespace

TableArray<CanopenSensorSettings> canopen_sensors_table() {
  using S = CanopenSensorSettings;
  TableArray<S> t;
  t.key = "canopen.sensors";
  t.max_count = kMaxCanopenSensors;
  t.about =
      "; CANopen sensor nodes on the sensor bus the ECU starts, watches and takes the "
      "TPDO of, docs/canopen.md) takes:";
  t.rows = {
      required(number<S>(
          "node_id", 1, 127, kNone, "the sensor's node id (not canopen.node_id)",
          [](auto& s) -> auto& { return s.node_id; })),
      choice<S>(
          "kind", "`\"inclinometer\"`, `\"distance\"`",
          "`inclinometer`: a CiA 410 sensor whose slopes (6010h / 6020h, or 6110h / 6120h) are "
          "the pose's pitch and roll; `distance`: its distance is a reading of the cone of "
          "`ultrasonic_sensor`",
          [](auto& s) -> auto& { return s.kind; },
          {{"inclinometer", CanopenSensorKind::kInclinometer},
           {"distance", CanopenSensorKind::kDistance}}),
      number<S>(
          "tpdo_cob_id", 0, 2047, kNone, "COB-id of the TPDO taken; 0 = 180h + node_id (TPDO1)",
          [](auto& s) -> auto& { return s.tpdo_cob_id; }),
      pdo_mapping_row(),
      number<S>(
          "heartbeat_timeout_ms", 0, 65535, kMs,
          "heartbeat consumer: silent this long is a loss (DM1 520213); 0 = not watched",
          [](auto& s) -> auto& { return s.heartbeat_timeout_us; }),
      number<S>(
          "resolution_deg", 0.0001, 1, kDeg,
          "inclinometer: degrees per count of a slope (its 6000h, in 0.001 deg: 10 = 0.01)",
          [](auto& s) -> auto& { return s.resolution_rad; }),
      number<S>(
          "mount_yaw_deg", -180, 180, kDeg,
          "inclinometer: its x axis (the longitudinal slope's), counter-clockwise from forward",
          [](auto& s) -> auto& { return s.mount_yaw_rad; }),
      number<S>(
          "ultrasonic_sensor", 0, ism::kMaxRangeSensors - 1, kNone,
          "distance: the [[ultrasonic.sensors]] index whose cone its readings are",
          [](auto& s) -> auto& { return s.ultrasonic_sensor; }),
      number<S>(
          "distance_index", 0x1000, 0xFFFF, kNone,
          "distance: object of the distance in the mapping (default 9130h, CiA 404 AI input PV)",
          [](auto& s) -> auto& { return s.distance_index; }),
      number<S>(
          "distance_subindex", 0, 255, kNone, "distance: its subindex",
          [](auto& s) -> auto& { return s.distance_subindex; }),
      number<S>(
          "distance_scale_m", 0.000001, 1, kM,
          "distance: metres per count (0.001: the sensor sends mm)",
          [](auto& s) -> auto& { return s.distance_scale_m; }),
  };
  t.store = [](Config& c, std::vector<S>&& sensors) { c.canopen.sensors = std::move(sensors); };
  return t;
}

}  // namespace fg::app::schema
