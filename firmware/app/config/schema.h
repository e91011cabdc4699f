// The configuration schema as data: one Row per key, bound to its field by one accessor
// (`[](auto& c) -> auto& { return c.publish.hints_period_us; }`) and a Unit; the row's kind,
// how a checked value is set and how the field is shown all follow from the field's type. The
// parser (config.cc), the key listing and the reference (schema.cc) read only these rows.
// Internal to fg_app; start-up only.
#pragma once

#include <cmath>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "app/config.h"
#include "core/math.h"

namespace fg::app::schema {

enum class Kind { kInt, kFloat, kBool, kFloatArray, kString };
const char* kind_name(Kind k);

/// A number as the reference and the messages write it: an integer without a point, else up to
/// 10 significant digits.
std::string num(double v);

/// A key's unit: its text, and the factor from the TOML value to the field's value.
struct Unit {
  const char* text;
  double scale;
};
inline constexpr double kDegToRad = core::kDegToRad;
inline constexpr Unit kNone{"", 1.0};
inline constexpr Unit kMs{"ms", 1e3};          ///< field in µs
inline constexpr Unit kS{"s", 1e6};            ///< field in µs
inline constexpr Unit kDeg{"deg", kDegToRad};  ///< field in radians
inline constexpr Unit kGeoDeg{"deg", 1.0};     ///< latitude / longitude, kept in degrees
inline constexpr Unit kM{"m", 1.0};
inline constexpr Unit kMps{"m/s", 1.0};
inline constexpr Unit kPercent{"%", 1.0};
inline constexpr Unit kCells{"cells", 1.0};
inline constexpr Unit kPx{"px", 1.0};
inline constexpr Unit kHz{"Hz", 1.0};
inline constexpr Unit kBitPerS{"bit/s", 1.0};

/// A value that passed its row's kind and range checks: the numbers (one for a scalar, 0 or 1
/// for a bool), or the text of a string.
struct Input {
  std::vector<double> numbers;
  std::string text;
};

template <typename Owner>
struct Row {
  const char* key = "";  ///< "pose.max_speed_mps"; in an array of tables, the key in one table
  Kind kind = Kind::kInt;
  double min = 0, max = 0;  ///< numbers: the allowed range
  const char* unit = "";    ///< numbers: the unit; strings: what the value names or may be
  const char* doc = "";
  std::string choices;    ///< strings: the allowed values when apply() may refuse one
  bool required = false;  ///< array of tables: each table must set it
  std::size_t max_items = core::kMaxSections;       ///< arrays: at most this many numbers
  std::function<bool(Owner&, const Input&)> apply;  ///< false: a text `choices` rules out
  std::function<std::string(const Owner&)> show;    ///< as the reference writes a default
  /// numbers and bools: the value in the key's unit, exact (NaN: an optional key unset); the
  /// object dictionary reads it (app/config_objects.h).
  std::function<double(const Owner&)> value;
};

/// An array of tables ([[camera.classes]]): the rows of one table's keys, and where the
/// tables' entries go.
template <typename Entry>
struct TableArray {
  const char* key = "";  ///< "camera.classes"
  int max_count = 1;
  const char* about = "";  ///< the reference's words after "Each `[[key]]` table (1 .. N"
  std::vector<Row<Entry>> rows;
  std::function<void(Config&, std::vector<Entry>&&)> store;
};

struct Schema {
  std::vector<Row<Config>> keys;  ///< in the reference's order
  TableArray<grid::LayerSpec> grid_layers;
  TableArray<CameraClassSettings> camera_classes;
  TableArray<UltrasonicSensorSettings> ultrasonic_sensors;
  TableArray<CanopenSensorSettings> canopen_sensors;
  TableArray<GlobalLayerSettings> global_layers;

  /// f(table) for each array of tables, in the reference's order.
  template <typename F>
  void for_each_table(F&& f) const {
    f(grid_layers);
    f(camera_classes);
    f(ultrasonic_sensors);
    f(canopen_sensors);
    f(global_layers);
  }
};
const Schema& schema();

/// What a row allows, as the reference and the messages write it. `with_unit`: the numbers of
/// a top-level key name their unit, those of an array of tables do not.
template <typename Owner>
std::string allowed_text(const Row<Owner>& r, bool with_unit) {
  if (r.kind == Kind::kBool) return "true or false";
  if (r.kind == Kind::kString) return r.unit;
  return num(r.min) + " .. " + num(r.max) +
         (with_unit && r.unit[0] ? std::string(" ") + r.unit : "");
}

// --- The sections' rows (config/schema_*.cc), in the reference's order -----------------------
std::vector<Row<Config>> j1939_keys();
std::vector<Row<Config>> vt_keys();
std::vector<Row<Config>> ingest_and_publish_keys();
std::vector<Row<Config>> source_name_keys();
std::vector<Row<Config>> pose_keys();
std::vector<Row<Config>> implement_grid_storage_keys();
TableArray<grid::LayerSpec> grid_layers_table();
std::vector<Row<Config>> lidar_geometry_keys();
std::vector<Row<Config>> lidar_model_keys();
std::vector<Row<Config>> ultrasonic_keys();
TableArray<UltrasonicSensorSettings> ultrasonic_sensors_table();
std::vector<Row<Config>> camera_geometry_keys();
std::vector<Row<Config>> camera_ism_keys();
TableArray<CameraClassSettings> camera_classes_table();
std::vector<Row<Config>> global_map_and_gpio_keys();
std::vector<Row<Config>> canopen_keys();
TableArray<CanopenSensorSettings> canopen_sensors_table();
TableArray<GlobalLayerSettings> global_layers_table();

// --- Row factories: one accessor each ---------------------------------------------------------

template <typename Owner, typename Access>
using FieldOf = std::remove_reference_t<std::invoke_result_t<Access, Owner&>>;

template <typename Owner>
Row<Owner> row(const char* key, Kind kind, double min, double max, const char* unit,
               const char* doc) {
  Row<Owner> r;
  r.key = key;
  r.kind = kind;
  r.min = min;
  r.max = max;
  r.unit = unit;
  r.doc = doc;
  return r;
}

/// `r` as the row of a key each table of an array must set (its default means "not set").
template <typename Owner>
Row<Owner> required(Row<Owner> r) {
  r.required = true;
  return r;
}

/// An integer key (integral field) or a float key (double field), TOML value x unit.scale.
template <typename Owner = Config, typename Access>
Row<Owner> number(const char* key, double min, double max, Unit unit, const char* doc,
                  Access field) {
  using T = FieldOf<Owner, Access>;
  static_assert(std::is_arithmetic_v<T> && !std::is_same_v<T, bool>);
  Row<Owner> r =
      row<Owner>(key, std::is_integral_v<T> ? Kind::kInt : Kind::kFloat, min, max, unit.text, doc);
  const double scale = unit.scale;
  r.apply = [field, scale](Owner& o, const Input& in) {
    if constexpr (std::is_integral_v<T>) {
      field(o) = static_cast<T>(std::llround(in.numbers[0] * scale));
    } else {
      field(o) = in.numbers[0] * scale;
    }
    return true;
  };
  r.show = [field, scale](const Owner& o) { return num(static_cast<double>(field(o)) / scale); };
  r.value = [field, scale](const Owner& o) { return static_cast<double>(field(o)) / scale; };
  return r;
}

/// A float key whose absence is a state of its own (std::optional field, shown "unset").
template <typename Owner = Config, typename Access>
Row<Owner> optional_number(const char* key, double min, double max, Unit unit, const char* doc,
                           Access field) {
  static_assert(std::is_same_v<FieldOf<Owner, Access>, std::optional<double>>);
  Row<Owner> r = row<Owner>(key, Kind::kFloat, min, max, unit.text, doc);
  const double scale = unit.scale;
  r.apply = [field, scale](Owner& o, const Input& in) {
    field(o) = in.numbers[0] * scale;
    return true;
  };
  r.show = [field, scale](const Owner& o) {
    return field(o).has_value() ? num(*field(o) / scale) : std::string("unset");
  };
  r.value = [field, scale](const Owner& o) {
    return field(o).has_value() ? *field(o) / scale : std::nan("");
  };
  return r;
}

template <typename Owner = Config, typename Access>
Row<Owner> flag(const char* key, const char* doc, Access field) {
  static_assert(std::is_same_v<FieldOf<Owner, Access>, bool>);
  Row<Owner> r = row<Owner>(key, Kind::kBool, 0, 1, "", doc);
  r.apply = [field](Owner& o, const Input& in) {
    field(o) = in.numbers[0] != 0.0;
    return true;
  };
  r.show = [field](const Owner& o) { return std::string(field(o) ? "true" : "false"); };
  r.value = [field](const Owner& o) { return field(o) ? 1.0 : 0.0; };
  return r;
}

/// A string key; `allowed` says what it names, and lists `""` where empty means "none".
template <typename Owner = Config, typename Access>
Row<Owner> text(const char* key, const char* allowed, const char* doc, Access field) {
  static_assert(std::is_same_v<FieldOf<Owner, Access>, std::string>);
  Row<Owner> r = row<Owner>(key, Kind::kString, 0, 0, allowed, doc);
  r.apply = [field](Owner& o, const Input& in) {
    field(o) = in.text;
    return true;
  };
  r.show = [field](const Owner& o) { return "\"" + field(o) + "\""; };
  return r;
}

/// One value of an enum key as the TOML writes it.
template <typename E>
struct Choice {
  const char* text;
  E value;
};

/// `"a", "b" or "c"`: the values a message allows.
std::string choice_list(const std::vector<const char*>& texts);

/// A string key parsed into an enum at load; `allowed` is the reference's text.
template <typename Owner = Config, typename Access, typename E = FieldOf<Owner, Access>>
Row<Owner> choice(const char* key, const char* allowed, const char* doc, Access field,
                  std::vector<Choice<E>> choices) {
  static_assert(std::is_enum_v<E>);
  Row<Owner> r = row<Owner>(key, Kind::kString, 0, 0, allowed, doc);
  std::vector<const char*> texts;
  for (const Choice<E>& c : choices) texts.push_back(c.text);
  r.choices = choice_list(texts);
  r.apply = [field, choices](Owner& o, const Input& in) {
    for (const Choice<E>& c : choices) {
      if (in.text == c.text) {
        field(o) = c.value;
        return true;
      }
    }
    return false;
  };
  r.show = [field, choices](const Owner& o) {
    for (const Choice<E>& c : choices) {
      if (field(o) == c.value) return "\"" + std::string(c.text) + "\"";
    }
    return std::string("?");
  };
  return r;
}

/// A J1939 NAME written as hex text ("0xA00086000C0001F0", "" = none, 0), parsed at load.
bool parse_node_name(const std::string& text, std::uint64_t& name);
std::string node_name_text(std::uint64_t name);

template <typename Owner = Config, typename Access>
Row<Owner> node_name(const char* key, const char* doc, Access field) {
  static_assert(std::is_same_v<FieldOf<Owner, Access>, std::uint64_t>);
  Row<Owner> r = row<Owner>(key, Kind::kString, 0, 0,
                            "\"\" or a NAME in hex, e.g. \"0xA00086000C0001F0\"", doc);
  r.choices = "\"\" or a non-zero 64-bit NAME in hex (\"0x\" and 1 .. 16 digits)";
  r.apply = [field](Owner& o, const Input& in) { return parse_node_name(in.text, field(o)); };
  r.show = [field](const Owner& o) { return "\"" + node_name_text(field(o)) + "\""; };
  return r;
}

/// The sections' widths: an array of 1 .. core::kMaxSections numbers into the geometry's
/// section_count and section_width_m (the one key that sets two members).
template <typename Owner = Config, typename Access>
Row<Owner> section_widths(const char* key, double min, double max, Unit unit, const char* doc,
                          Access geometry) {
  Row<Owner> r = row<Owner>(key, Kind::kFloatArray, min, max, unit.text, doc);
  r.apply = [geometry](Owner& o, const Input& in) {
    auto& g = geometry(o);
    g.section_count = static_cast<std::uint8_t>(in.numbers.size());
    g.section_width_m.fill(0.0);
    for (std::size_t i = 0; i < in.numbers.size(); ++i) g.section_width_m[i] = in.numbers[i];
    return true;
  };
  r.show = [geometry](const Owner& o) {
    const auto& g = geometry(o);
    std::string s = "[";
    for (unsigned i = 0; i < g.section_count; ++i) s += (i ? ", " : "") + num(g.section_width_m[i]);
    return s + "]";
  };
  return r;
}

}  // namespace fg::app::schema
