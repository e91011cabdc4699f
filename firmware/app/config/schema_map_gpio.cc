// Schema rows of [global_map], [[global_map.layers]] and [gpio].
#include "app/config/schema.h"

namespace fg::app::schema {

std::vector<Row<Config>> global_map_and_gpio_keys() {
  return {
      number(
          "global_map.resolution_m", 0.05, 5, kM, "Cell size of the global processed-area map.",
          [](auto& c) -> auto& { return c.global_map.resolution_m; }),
      number(
          "global_map.width_cells", 16, 65536, kCells,
          "East-west cells; width x height <= 16777216 (the compile-time capacity).",
          [](auto& c) -> auto& { return c.global_map.width_cells; }),
      number(
          "global_map.height_cells", 16, 65536, kCells,
          "North-south cells; width x height <= 16777216.",
          [](auto& c) -> auto& { return c.global_map.height_cells; }),
      choice(
          "global_map.frame", "\"map\" or \"odom\"",
          "Frame of the global map: \"map\" = ENU at the GNSS datum, drawn only while GNSS anchors "
          "map->odom (steps before the anchor, or after a pose gap, are held and re-projected); "
          "\"odom\" = a machine without GNSS: this run's odom frame, not persistable "
          "(docs/reliability.md).",
          [](auto& c) -> auto& { return c.global_map.frame; },
          {{"map", MapFrame::kMap}, {"odom", MapFrame::kOdom}}),
      number(
          "global_map.confirm_timeout_ms", 200, 60000, kMs,
          "A held step of an anchored epoch waits at most this long for a GNSS fix before it is "
          "drawn "
          "with the latest map->odom (dead reckoning through a GNSS outage).",
          [](auto& c) -> auto& { return c.global_map.confirm_timeout_us; }),
      number(
          "global_map.tile_margin_m", 1, 100, kM,
          "[[global_map.layers]]: tiles are loaded this far beyond the window (at 20 m/s, 10 m is "
          "0.5 s of lead; docs/maps.md).",
          [](auto& c) -> auto& { return c.global_map.tile_margin_m; }),
      number(
          "global_map.tile_flush_ms", 100, 10000, kMs,
          "[[global_map.layers]]: a changed tile is written at least this often (with a window "
          "sweep, what a power cut may lose).",
          [](auto& c) -> auto& { return c.global_map.tile_flush_us; }),
      number(
          "global_map.delivery_bus_percent", 1, 50, kPercent,
          "Share of the ISOBUS bit rate (summaries.bitrate) that transfers to the ECU (prior "
          "tiles) may take, shrunk like the summaries' on a busy bus: while it is spent the ECU "
          "holds the sender with CTS(0) (docs/maps.md).",
          [](auto& c) -> auto& { return c.global_map.delivery_bus_percent; }),
      flag(
          "gpio.enabled",
          "Drive the implement work switch, status LED and watchdog lines through libgpiod "
          "(docs/gpio.md).",
          [](auto& c) -> auto& { return c.gpio.enabled; }),
      text(
          "gpio.chip", "a chip name, path, number or label",
          "GPIO chip of the lines, e.g. \"gpiochip0\" or its label; a missing chip is a start-up "
          "error.",
          [](auto& c) -> auto& { return c.gpio.chip; }),
      text(
          "gpio.work_switch_line", "a line name, or an offset such as \"3\"",
          "Implement work switch input: sections map only while it reads lowered (and process data "
          "says so).",
          [](auto& c) -> auto& { return c.gpio.work_switch_line; }),
      flag(
          "gpio.work_switch_active_low",
          "The switch reads lowered at a low level (a switch to ground with a pull-up).",
          [](auto& c) -> auto& { return c.gpio.work_switch_active_low; }),
      number(
          "gpio.debounce_ms", 0, 1000, kMs,
          "The work switch changes state after its readings agreed this long.",
          [](auto& c) -> auto& { return c.gpio.debounce_us; }),
      text(
          "gpio.led_line", "a line name or offset",
          "Status LED output (active high): blink patterns for claiming, ready, mapping, fault.",
          [](auto& c) -> auto& { return c.gpio.led_line; }),
      text(
          "gpio.watchdog_line", "a line name or offset, or \"\"",
          "External watchdog output, toggled every cycle; \"\" = none.",
          [](auto& c) -> auto& { return c.gpio.watchdog_line; }),
  };
}

TableArray<GlobalLayerSettings> global_layers_table() {
  using S = GlobalLayerSettings;
  TableArray<S> t;
  t.key = "global_map.layers";
  t.max_count = io::kMaxGlobalLayers;
  t.about =
      "; grid layers kept beyond the window in the tile store, with their imported priors, "
      "docs/maps.md) takes:";
  t.rows = {
      required(text<S>(
          "layer", "a [[grid.layers]] name, once", "the grid layer kept in the map frame",
          [](auto& s) -> auto& { return s.layer; })),
      flag<S>(
          "write", "the ECU stores what it saw there (seen tiles); false: only the imported prior",
          [](auto& s) -> auto& { return s.write; }),
      flag<S>(
          "cache",
          "at max_tiles, the stored tile farthest from the machine is removed; false: new "
          "tiles are refused (counted) and kept only while in the window",
          [](auto& s) -> auto& { return s.cache; }),
      number<S>(
          "resolution_m", 0, 5, kM, "cell size of the layer's tiles; 0 = the grid's",
          [](auto& s) -> auto& { return s.resolution_m; }),
      choice<S>(
          "encoding", "`\"auto\"`, `\"probability8\"`, `\"log_odds16\"`, `\"mass8\"`",
          "tile cells: probability8 1 B (quantum 1/254) or log_odds16 2 B (exact) for a log_odds "
          "layer, mass8 2 B (m(O), m(F) in 1/255) for an evidence layer; auto: probability8 or "
          "mass8",
          [](auto& s) -> auto& { return s.encoding; },
          {{"auto", GlobalEncoding::kAuto},
           {"probability8", GlobalEncoding::kProbability8},
           {"log_odds16", GlobalEncoding::kLogOdds16},
           {"mass8", GlobalEncoding::kMass8}}),
      number<S>(
          "max_tiles", 16, 1048576, kNone,
          "tiles stored per kind (seen, prior): disk <= max_tiles x 4164 B (probability8) or "
          "8260 B (log_odds16, mass8); must hold the neighbourhood of the window",
          [](auto& s) -> auto& { return s.max_tiles; }),
  };
  t.store = [](Config& c, std::vector<S>&& layers) { c.global_map.layers = std::move(layers); };
  return t;
}

}  // namespace fg::app::schema
