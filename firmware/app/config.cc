// Parsing and validation of the configuration text: the guard, toml++, then each key through
// its schema row (app/config/schema.h), the arrays of tables through theirs, unknown keys, and
// the checks across keys (app/config/resolve.cc).
#include "app/config.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <set>
#include <sstream>
#include <string_view>

#define TOML_EXCEPTIONS 0
#define TOML_HEADER_ONLY 1
#include <toml++/toml.h>

#include "app/config/resolve.h"
#include "app/config/schema.h"
#include "app/config/toml_guard.h"

namespace fg::app {
namespace {

using schema::has_control_character;
using schema::Input;
using schema::is_bare_key;
using schema::Kind;
using schema::num;
using schema::Row;

/// `bytes`: the size, or 0 when only "more than the limit" is known.
std::string too_large(const std::string& source, std::size_t bytes) {
  const std::string limit = num(static_cast<double>(kMaxConfigBytes));
  return source + ": too large (" +
         (bytes != 0 ? num(static_cast<double>(bytes)) : "more than " + limit) +
         " bytes), a configuration file is at most " + limit + " bytes (1 MiB)";
}

/// `text` as a one-line TOML basic string: "...", with escapes.
std::string quoted(std::string_view text) {
  std::string s = "\"";
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    const char* short_escape = c == '"'    ? "\\\""
                               : c == '\\' ? "\\\\"
                               : c == '\n' ? "\\n"
                               : c == '\t' ? "\\t"
                               : c == '\r' ? "\\r"
                                           : nullptr;
    if (short_escape != nullptr) {
      s += short_escape;
    } else if (c < 0x20 || c == 0x7F) {
      char escape[8];
      std::snprintf(escape, sizeof escape, "\\u%04X", static_cast<unsigned>(c));
      s += escape;
    } else {
      s += ch;
    }
  }
  return s + "\"";
}

/// A string value in a message, on one line: 'text' as toml++ writes it when it can, else
/// "..." with escapes (toml++ would write a multi-line string over several lines).
std::string string_text(std::string_view text) {
  if (text.find('\'') == std::string_view::npos && !has_control_character(text)) {
    return "'" + std::string(text) + "'";
  }
  return quoted(text);
}

/// A key segment as TOML would write it: bare, or in double quotes when it is not a bare key.
std::string key_text(std::string_view segment) {
  return is_bare_key(segment) ? std::string(segment) : quoted(segment);
}

/// The node at the schema key `dotted` ("pose.max_speed_mps"), found segment by segment with
/// exact names: a quoted key holding a dot ("pose.max_speed_mps" = 1) is one segment and does
/// not match. nullptr when absent (or a parent is not a table).
const toml::node* find_key(const toml::table& root, std::string_view dotted) {
  const toml::node* node = &root;
  while (true) {
    const std::size_t dot = dotted.find('.');
    const toml::table* table = node->as_table();
    if (table == nullptr) return nullptr;
    node = table->get(dotted.substr(0, dot));
    if (node == nullptr || dot == std::string_view::npos) return node;
    dotted.remove_prefix(dot + 1);
  }
}

bool read_number(const toml::node& n, Kind kind, double& out) {
  if (kind == Kind::kInt) {
    if (const auto v = n.value_exact<std::int64_t>()) {
      out = static_cast<double>(*v);
      return true;
    }
    return false;
  }
  if (const auto v = n.value<double>()) {  // integers are accepted where floats are
    out = *v;
    return true;
  }
  return false;
}

std::string show_node(const toml::node& n) {
  // Arrays and tables are written here, not by toml++ 3.3: its formatter sizes them with
  // size_t(log10(v)) of each float, undefined for |v| < 1 or a non-finite v (found by
  // fuzz_config: `section_widths_m = [1, 0.01]`). Strings too: toml++ writes a multi-line one
  // over several lines (fuzz_config), a message is one line. Depth: the guard's bounds.
  if (const toml::array* a = n.as_array()) {
    std::string s = "[";
    for (std::size_t k = 0; k < a->size(); ++k) s += (k ? ", " : " ") + show_node((*a)[k]);
    return s + (a->empty() ? "]" : " ]");
  }
  if (const toml::table* t = n.as_table()) {
    std::string s = "{";
    for (const auto& [k, v] : *t)
      s += (s.size() > 1 ? ", " : " ") + key_text(k.str()) + " = " + show_node(v);
    return s + (t->empty() ? "}" : " }");
  }
  if (const auto f = n.value_exact<double>()) return num(*f);  // shortest, not 17 digits
  if (const auto text = n.value_exact<std::string>()) return string_text(*text);
  std::ostringstream s;
  n.visit([&s](const auto& v) { s << v; });
  return s.str();
}

/// Where a row's key stands: in a table of its own section, or in one table of an array of
/// tables, whose messages say less (the key's table tells the unit) and allow "" in any string.
enum class Place { kSection, kArrayEntry };

/// A string key's value through its row: false and one message naming `key` when it is not a
/// string, empty where the row does not list "", holds a control character, or is not one of
/// the row's choices.
template <typename Owner>
bool read_text(const Row<Owner>& r, const toml::node& node, const std::string& key, Place place,
               Owner& owner, std::vector<std::string>& errors) {
  const auto text = node.value_exact<std::string>();
  const bool section = place == Place::kSection;
  const std::string allowed = section ? ", allowed " + schema::allowed_text(r, true) : "";
  if (!text) {
    errors.push_back(key + " = " + show_node(node) + ": expected a string" +
                     (r.choices.empty() ? "" : ", allowed " + r.choices));
  } else if (section && text->empty() && std::strstr(r.unit, "\"\"") == nullptr) {
    // An empty directory, device, line or layer name is a mistake, not "none".
    errors.push_back(key + " = \"\": empty" + allowed);
  } else if (has_control_character(*text)) {
    errors.push_back(key + " = " + show_node(node) + ": holds a control character" + allowed);
  } else if (!r.apply(owner, Input{{}, *text})) {
    errors.push_back(key + " = " + (section ? "\"" + *text + "\"" : show_node(node)) +
                     ": allowed " + r.choices);
  } else {
    return true;
  }
  return false;
}

/// The numbers of a number, bool or array key (a bool as 0 / 1); false and one message naming
/// `key` when the value has another type or a number is outside the row's range.
template <typename Owner>
bool read_numbers(const Row<Owner>& r, const toml::node& node, const std::string& key, Place place,
                  std::vector<double>& values, std::vector<std::string>& errors) {
  const bool section = place == Place::kSection;
  const std::string shown = key + " = " + show_node(node);
  const std::string allowed = schema::allowed_text(r, section);
  bool type_ok = true;
  if (r.kind == Kind::kBool) {
    const auto b = node.value_exact<bool>();
    type_ok = b.has_value();
    values.push_back(b.value_or(false) ? 1.0 : 0.0);
  } else if (r.kind == Kind::kFloatArray) {
    const toml::array* arr = node.as_array();
    if (arr == nullptr || arr->empty() || arr->size() > r.max_items) {
      errors.push_back(shown + ": must be an array of 1 .. " +
                       num(static_cast<double>(r.max_items)) + " numbers, each " + allowed);
      return false;
    }
    for (const toml::node& item : *arr) {
      double v = 0;
      type_ok = read_number(item, Kind::kFloat, v) && type_ok;
      values.push_back(v);
    }
  } else {
    double v = 0;
    type_ok = read_number(node, r.kind, v);
    values.push_back(v);
  }
  bool in_range = type_ok;
  for (double v : values) in_range = in_range && std::isfinite(v) && v >= r.min && v <= r.max;
  if (in_range) return true;
  if (!section) {
    errors.push_back(shown +
                     (r.kind == Kind::kBool ? ": expected true or false" : ": allowed " + allowed));
  } else if (!type_ok) {
    errors.push_back(shown + ": expected " + schema::kind_name(r.kind) + ", allowed " + allowed);
  } else {
    errors.push_back(shown + ": out of range, allowed " + allowed);
  }
  return false;
}

/// `node` through row `r` into `owner`: false and one message naming `key`, the value and what
/// is allowed when it does not pass.
template <typename Owner>
bool read_row(const Row<Owner>& r, const toml::node& node, const std::string& key, Place place,
              Owner& owner, std::vector<std::string>& errors) {
  if (r.kind == Kind::kString) return read_text(r, node, key, place, owner, errors);
  Input in;
  if (!read_numbers(r, node, key, place, in.numbers, errors)) return false;
  if (r.apply(owner, in)) return true;
  // A number row refuses a value its range allows only where it must be an integer.
  errors.push_back(key + " = " + show_node(node) + ": expected integers, allowed " +
                   schema::allowed_text(r, place == Place::kSection));
  return false;
}

/// One table of an array of tables (`where`: "camera.classes[2]"), key by key in the table's
/// order; then a message for each required key it does not set.
template <typename Entry>
Entry read_entry(const schema::TableArray<Entry>& t, const toml::table& table,
                 const std::string& where, std::vector<std::string>& errors) {
  Entry entry{};
  for (const auto& [k, value] : table) {
    const std::string name(k.str());
    const Row<Entry>* row = nullptr;
    for (const Row<Entry>& r : t.rows) row = name == r.key ? &r : row;
    if (row == nullptr) {
      errors.push_back(where + "." + key_text(name) + ": unknown key (see docs/configuration.md)");
    } else {
      read_row(*row, value, where + "." + name, Place::kArrayEntry, entry, errors);
    }
  }
  const Entry unset{};
  for (const Row<Entry>& r : t.rows) {
    if (r.required && r.show(entry) == r.show(unset)) {
      const bool vowel = std::strchr("aeiou", r.key[0]) != nullptr;
      errors.push_back(where + ": needs " + (vowel ? "an " : "a ") + r.key);
    }
  }
  return entry;
}

/// An array of tables ([[camera.classes]]) into `c`: 1 .. max_count tables.
template <typename Entry>
void read_table_array(const schema::TableArray<Entry>& t, const toml::node& node, Config& c,
                      std::vector<std::string>& errors) {
  const toml::array* arr = node.as_array();
  if (arr == nullptr || arr->empty() || arr->size() > static_cast<std::size_t>(t.max_count)) {
    errors.push_back(std::string(t.key) + ": must be 1 .. " + num(t.max_count) + " [[" + t.key +
                     "]] tables");
    return;
  }
  std::vector<Entry> entries;
  for (std::size_t k = 0; k < arr->size(); ++k) {
    const std::string where = std::string(t.key) + "[" + num(static_cast<double>(k)) + "]";
    if (const toml::table* table = (*arr)[k].as_table()) {
      entries.push_back(read_entry(t, *table, where, errors));
    } else {
      errors.push_back(where + ": must be a table ([[" + t.key + "]])");
    }
  }
  t.store(c, std::move(entries));
}

/// True when `path` ("pose", "j1939.name") holds schema keys: a table the schema knows.
bool is_schema_table(const std::string& path) {
  const std::string prefix = path + ".";
  const auto under = [&prefix](std::string_view key) {
    return key.substr(0, prefix.size()) == prefix;
  };
  bool known = false;
  for (const Row<Config>& r : schema::schema().keys) known = known || under(r.key);
  schema::schema().for_each_table([&](const auto& t) { known = known || under(t.key); });
  return known;
}

/// Every key of `table` (at `prefix`) that the schema did not read is an error naming it: an
/// unknown key or table, a quoted name that is not a bare key (a dot in it is not a path), a
/// value where the schema has a table. `read`: the schema keys found (applied, or their error
/// reported). Recursion: schema tables only (3 deep).
void check_keys(const toml::table& table, const std::string& prefix,
                const std::set<std::string>& read, std::vector<std::string>& errors) {
  for (const auto& [k, node] : table) {
    const std::string key = (prefix.empty() ? "" : prefix + ".") + key_text(k.str());
    if (!is_bare_key(k.str())) {
      errors.push_back(key +
                       ": unknown key; a key is letters, digits, '_' and '-', and a quoted "
                       "name is one key, its dots are no path (see docs/configuration.md)");
    } else if (read.count(key) != 0) {
      continue;
    } else if (is_schema_table(key)) {
      if (const toml::table* sub = node.as_table()) {
        check_keys(*sub, key, read, errors);
      } else {
        errors.push_back(key + " = " + show_node(node) + ": expected a table ([" + key + "])");
      }
    } else {
      errors.push_back(key + (node.is_table() ? ": unknown table" : ": unknown key") +
                       " (see docs/configuration.md)");
    }
  }
}

/// Every schema key and array of tables present in `root`, into `c`; `read` collects them.
void read_schema(const toml::table& root, Config& c, std::set<std::string>& read,
                 std::vector<std::string>& errors) {
  const schema::Schema& s = schema::schema();
  for (const Row<Config>& r : s.keys) {
    const toml::node* node = find_key(root, r.key);
    if (node == nullptr) continue;  // keep the default
    read.insert(r.key);
    read_row(r, *node, r.key, Place::kSection, c, errors);
  }
  s.for_each_table([&](const auto& t) {
    if (const toml::node* node = find_key(root, t.key)) {
      read.insert(t.key);
      read_table_array(t, *node, c, errors);
    }
  });
}

/// The file's text, at most kMaxConfigBytes: a regular file only, its size checked before it
/// is read, at most the bound + 1 bytes read (a file growing meanwhile, or one whose size
/// fstat does not tell, as in /proc, still stops there). O_NONBLOCK: opening a FIFO must not
/// wait for a writer. False and a message naming the path and the problem.
bool read_config_file(const std::string& path, std::string& text,
                      std::vector<std::string>& errors) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (fd < 0) {
    const int e = errno;  // a missing file keeps the short message it always had
    errors.push_back(path + ": cannot read the configuration file" +
                     (e == ENOENT ? std::string() : std::string(": ") + std::strerror(e)));
    return false;
  }
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    errors.push_back(path + ": cannot read the configuration file: " + std::strerror(errno));
    return false;
  }
  if (!S_ISREG(st.st_mode)) {
    const char* what = S_ISDIR(st.st_mode)    ? "a directory"
                       : S_ISFIFO(st.st_mode) ? "a FIFO"
                       : S_ISCHR(st.st_mode)  ? "a character device"
                       : S_ISBLK(st.st_mode)  ? "a block device"
                       : S_ISSOCK(st.st_mode) ? "a socket"
                                              : "not a file";
    errors.push_back(path + ": is " + what + "; the configuration must be a regular file");
    return false;
  }
  if (st.st_size > static_cast<off_t>(kMaxConfigBytes)) {
    errors.push_back(too_large(path, static_cast<std::size_t>(st.st_size)));
    return false;
  }
  // The size fstat gives + 1 (to see a file that grew meanwhile), doubled while it fills up,
  // to the bound + 1 at most: a small file costs a small buffer, not a zeroed MiB.
  text.assign(std::max<std::size_t>(4096, static_cast<std::size_t>(st.st_size) + 1), '\0');
  std::size_t total = 0;
  while (true) {
    if (total == text.size()) {
      if (text.size() > kMaxConfigBytes) break;  // bound + 1 bytes read: too large
      text.resize(std::min(2 * text.size(), kMaxConfigBytes + 1));
    }
    const ssize_t n = ::read(fd, &text[total], text.size() - total);
    if (n == 0) break;
    if (n < 0) {
      if (errno == EINTR) continue;
      errors.push_back(path + ": cannot read the configuration file: " + std::strerror(errno));
      return false;
    }
    total += static_cast<std::size_t>(n);
  }
  if (total > kMaxConfigBytes) {  // grew after fstat, or a size fstat did not tell
    errors.push_back(too_large(path, 0));
    return false;
  }
  text.resize(total);
  return true;
}

}  // namespace

Config default_config() {
  Config c;
  c.j1939.name.identity_number = 1;
  c.j1939.name.manufacturer_code = 1407;
  c.j1939.name.function = 130;
  c.j1939.name.industry_group = 2;
  c.j1939.name.arbitrary_address_capable = true;
  c.implement.section_count = 8;
  for (unsigned i = 0; i < 8; ++i) c.implement.section_width_m[i] = 1.5;
  c.grid.layer_count = 1;
  c.grid.layers[0].name = "processed";
  return c;
}

bool parse_config(const std::string& toml_text, const std::string& source_name, Config& out,
                  std::vector<std::string>& errors) {
  const std::size_t errors_before = errors.size();
  if (toml_text.size() > kMaxConfigBytes) {
    errors.push_back(too_large(source_name, toml_text.size()));
    return false;
  }
  std::string guard_error;
  if (!schema::toml_guard(toml_text, source_name, guard_error)) {
    errors.push_back(guard_error);
    return false;
  }
  toml::parse_result parsed = toml::parse(toml_text, source_name);
  if (!parsed) {
    const auto& e = parsed.error();
    errors.push_back(source_name + ":" + num(e.source().begin.line) + ":" +
                     num(e.source().begin.column) + ": " + std::string(e.description()));
    return false;
  }
  Config c = default_config();
  std::set<std::string> read;  // schema keys present: applied, or their error reported
  read_schema(parsed.table(), c, read, errors);
  check_keys(parsed.table(), "", read, errors);
  if (errors.size() == errors_before) schema::check_and_resolve(c, errors);
  if (errors.size() != errors_before) return false;
  out = std::move(c);
  return true;
}

bool load_config(const std::string& path, Config& out, std::vector<std::string>& errors) {
  std::string text;
  return read_config_file(path, text, errors) && parse_config(text, path, out, errors);
}

double periodic_bits_per_s(const Config& c) {
  constexpr double kFrameBits =
      160.0;  // 8-byte extended frame, worst-case stuffing (bus/bus_load.h)
  auto per_s = [](core::TimeUs period_us) { return 1e6 / static_cast<double>(period_us); };
  const PublishSettings& p = c.publish;
  const double frames = 10.0  // heartbeat, 100 ms
                        + per_s(p.status_period_us) + per_s(p.hints_period_us) +
                        per_s(p.pose_period_us) +
                        6.0 * per_s(p.diagnostics_period_us)  // diagnostics, bus / cycle health,
                                                              // map integrity, input trust,
                                                              // map schedule
                        + 1.0                                 // DM1 (single frame), 1 s
                        + c.grid.layer_count * per_s(p.layer_stats_period_us);
  return frames * kFrameBits;
}

}  // namespace fg::app
