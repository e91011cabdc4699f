// The schema assembled from the sections' rows, and what is read from it alone: the key
// listing, a key's value as text, and the reference (docs/configuration.md).
#include "app/config/schema.h"

#include <cstdio>
#include <initializer_list>
#include <iomanip>
#include <sstream>

namespace fg::app::schema {

const char* kind_name(Kind k) {
  switch (k) {
    case Kind::kInt: return "integer";
    case Kind::kFloat: return "float";
    case Kind::kBool: return "bool";
    case Kind::kFloatArray: return "array of float";
    case Kind::kString: return "string";
  }
  return "?";
}

std::string num(double v) {
  std::ostringstream s;
  if (std::abs(v) < 1e15 && v == std::floor(v)) {
    s << static_cast<long long>(v);
  } else {
    s << std::setprecision(10) << v;
  }
  return s.str();
}

std::string choice_list(const std::vector<const char*>& texts) {
  std::string s;
  for (std::size_t k = 0; k < texts.size(); ++k) {
    s += (k == 0                  ? ""
          : k + 1 == texts.size() ? " or "
                                  : ", ") +
         ("\"" + std::string(texts[k]) + "\"");
  }
  return s;
}

bool parse_node_name(const std::string& text, std::uint64_t& name) {
  name = 0;
  if (text.empty()) return true;
  const bool hex = text.size() > 2 && text.size() <= 18 && text[0] == '0' &&
                   (text[1] == 'x' || text[1] == 'X') &&
                   text.find_first_not_of("0123456789abcdefABCDEF", 2) == std::string::npos;
  if (hex) name = std::stoull(text.substr(2), nullptr, 16);
  return name != 0;
}

std::string node_name_text(std::uint64_t name) {
  if (name == 0) return "";
  char text[24];
  std::snprintf(text, sizeof text, "0x%016llX", static_cast<unsigned long long>(name));
  return text;
}

const Schema& schema() {
  static const Schema s = [] {
    Schema built;
    for (const std::vector<Row<Config>>& part :
         {j1939_keys(), ingest_and_publish_keys(), source_name_keys(), pose_keys(),
          implement_grid_storage_keys(), lidar_geometry_keys(), lidar_model_keys(),
          ultrasonic_keys(), camera_geometry_keys(), camera_ism_keys(), global_map_and_gpio_keys(),
          canopen_keys(), vt_keys()}) {
      built.keys.insert(built.keys.end(), part.begin(), part.end());
    }
    built.grid_layers = grid_layers_table();
    built.camera_classes = camera_classes_table();
    built.ultrasonic_sensors = ultrasonic_sensors_table();
    built.canopen_sensors = canopen_sensors_table();
    built.global_layers = global_layers_table();
    return built;
  }();
  return s;
}

namespace {

constexpr const char* kTableHead =
    "| key | type | default | allowed | meaning |\n|---|---|---|---|---|\n";

/// One array of tables: its line, then a row per key (a required key has no default).
template <typename Entry>
std::string table_reference(const TableArray<Entry>& t) {
  std::string s = std::string("\nEach `[[") + t.key + "]]` table (1 .. " + num(t.max_count) +
                  t.about + "\n\n" + kTableHead;
  const Entry defaults{};
  for (const Row<Entry>& r : t.rows) {
    s += std::string("| `") + r.key + "` | " + kind_name(r.kind) + " | " +
         (r.required ? std::string("(required)") : "`" + r.show(defaults) + "`") + " | " +
         allowed_text(r, false) + " | " + r.doc + " |\n";
  }
  return s;
}

}  // namespace

}  // namespace fg::app::schema

namespace fg::app {

using schema::Row;

std::vector<ConfigKeyInfo> config_keys() {
  std::vector<ConfigKeyInfo> keys;
  for (const Row<Config>& r : schema::schema().keys) {
    keys.push_back({r.key, schema::kind_name(r.kind), r.min, r.max, schema::allowed_text(r, true)});
  }
  return keys;
}

std::string config_value_text(const Config& config, const std::string& key) {
  for (const Row<Config>& r : schema::schema().keys) {
    if (key == r.key) return r.show(config);
  }
  return "";
}

std::string config_reference_markdown() {
  const schema::Schema& s = schema::schema();
  const Config d = default_config();
  std::string md = schema::kTableHead;
  for (const Row<Config>& r : s.keys) {
    md += std::string("| `") + r.key + "` | " + schema::kind_name(r.kind) + " | `" + r.show(d) +
          "` | " + schema::allowed_text(r, true) + " | " + r.doc + " |\n";
  }
  s.for_each_table([&md](const auto& table) { md += schema::table_reference(table); });
  return md;
}

}  // namespace fg::app
