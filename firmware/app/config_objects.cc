#include "app/config_objects.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "app/od_index.h"

namespace fg::app {
namespace {

using canopen::DataType;
namespace ac = canopen::abort_code;

template <typename T>
std::string bytes_of(T v) {
  std::string s(sizeof v, '\0');
  std::memcpy(s.data(), &v, sizeof v);
  return s;
}

DataType type_of(const schema::Row<Config>& r) {
  switch (r.kind) {
    case schema::Kind::kInt: return r.min < 0 ? DataType::kInteger32 : DataType::kUnsigned32;
    case schema::Kind::kFloat: return DataType::kReal64;
    case schema::Kind::kBool: return DataType::kBoolean;
    case schema::Kind::kFloatArray:
    case schema::Kind::kString: return DataType::kVisibleString;
  }
  return DataType::kVisibleString;
}

/// A string key's text as shown ("\"processed\"") without its quotes.
std::string unquoted(const std::string& shown) {
  return shown.size() >= 2 && shown.front() == '"' ? shown.substr(1, shown.size() - 2) : shown;
}

/// `text` as a TOML basic string: quotes and backslashes escaped (control characters are
/// refused before).
std::string toml_string(const std::string& text) {
  std::string s = "\"";
  for (const char c : text) {
    if (c == '"' || c == '\\') s += '\\';
    s += c;
  }
  return s + "\"";
}

/// A double as TOML writes a float that parses back to the same value.
std::string toml_float(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  std::string s = buf;
  if (s.find_first_of(".eE") == std::string::npos) s += ".0";
  return s;
}

ConfigObjects::Object constant(std::uint8_t sub, DataType type, std::string name, std::string value,
                               ConfigObjects::Access access) {
  ConfigObjects::Object o;
  o.sub = sub;
  o.type = type;
  o.access = access;
  o.source = ConfigObjects::Source::kConst;
  o.name = std::move(name);
  o.value = std::move(value);
  return o;
}

ConfigObjects::Object live(std::uint8_t sub, DataType type, std::string name,
                           ConfigObjects::Source source, std::string unit = "",
                           ConfigObjects::Access access = ConfigObjects::Access::kRo) {
  ConfigObjects::Object o;
  o.sub = sub;
  o.type = type;
  o.access = access;
  o.source = source;
  o.name = std::move(name);
  o.unit = std::move(unit);
  return o;
}

ConfigObjects::Entry var(std::uint16_t index, ConfigObjects::Object o) {
  ConfigObjects::Entry e;
  e.index = index;
  e.object_type = 7;
  e.name = o.name;
  e.subs.push_back(std::move(o));
  return e;
}

/// A RECORD (or ARRAY): sub 0, the highest subindex, then `subs`.
ConfigObjects::Entry record(std::uint16_t index, std::string name,
                            std::vector<ConfigObjects::Object> subs, std::uint8_t object_type = 9,
                            ConfigObjects::Source count = ConfigObjects::Source::kConst) {
  ConfigObjects::Entry e;
  e.index = index;
  e.object_type = object_type;
  e.name = std::move(name);
  const auto highest = static_cast<std::uint8_t>(subs.empty() ? 0 : subs.back().sub);
  ConfigObjects::Object sub0 =
      constant(0, DataType::kUnsigned8, object_type == 8 ? "Number of errors" : "Highest sub-index",
               std::string(1, static_cast<char>(highest)), ConfigObjects::Access::kRo);
  sub0.source = count;
  e.subs.push_back(std::move(sub0));
  for (auto& o : subs) e.subs.push_back(std::move(o));
  return e;
}

}  // namespace

const char* product_version() { return FIELDGRID_VERSION; }

std::uint32_t revision_number() {
  unsigned major = 0, minor = 0, patch = 0;
  std::sscanf(product_version(), "%u.%u.%u", &major, &minor, &patch);
  return major << 16 | (minor & 0xFF) << 8 | (patch & 0xFF);
}

ConfigObjects::ConfigObjects(const Config& config, const Live* live_figures)
    : stored_(config),
      live_(live_figures),
      node_id_(config.canopen.node_id),
      unlock_timeout_us_(config.canopen.unlock_timeout_us),
      speed_timeout_us_(config.pose.speed_timeout_us),
      write_max_speed_mps_(config.canopen.write_max_speed_mps) {
  using S = Source;
  const Access ro = Access::kRo;
  entries_.push_back(var(
      0x1000, constant(0, DataType::kUnsigned32, "Device type", bytes_of(std::uint32_t{0}), ro)));
  entries_.push_back(
      var(0x1001, live(0, DataType::kUnsigned8, "Error register", S::kErrorRegister)));
  std::vector<Object> errors;
  for (std::size_t k = 1; k <= kErrorFieldLength; ++k) {
    errors.push_back(live(static_cast<std::uint8_t>(k), DataType::kUnsigned32,
                          "Standard error field " + std::to_string(k), S::kErrorField));
  }
  entries_.push_back(
      record(0x1003, "Pre-defined error field", std::move(errors), 8, S::kErrorCount));
  entries_.push_back(
      var(0x1017,
          constant(0, DataType::kUnsigned16, "Producer heartbeat time",
                   bytes_of(static_cast<std::uint16_t>(config.canopen.heartbeat_period_us / 1000)),
                   ro)));
  entries_.back().subs[0].unit = "ms";
  entries_.push_back(record(
      0x1018, "Identity object",
      {constant(1, DataType::kUnsigned32, "Vendor-ID", bytes_of(kVendorId), ro),
       constant(2, DataType::kUnsigned32, "Product code", bytes_of(kProductCode), ro),
       constant(3, DataType::kUnsigned32, "Revision number", bytes_of(revision_number()), ro),
       constant(4, DataType::kUnsigned32, "Serial number",
                bytes_of(config.j1939.name.identity_number), ro)}));

  // The configuration, section by section at od_index.h's places.
  for (std::size_t s = 0; s < kConfigSections.size(); ++s) {
    std::vector<Object> subs;
    for (const OdPlace& p : kConfigPlaces) {
      if (p.retired || p.index != 0x2000 + s) continue;
      for (const schema::Row<Config>& r : schema::schema().keys) {
        if (p.key != std::string_view(r.key)) continue;
        Object o;
        o.sub = p.sub;
        o.type = type_of(r);
        o.access = Access::kRw;
        o.source = S::kConfig;
        o.name = r.key;
        o.unit = r.kind == schema::Kind::kString ? "" : r.unit;
        o.description = std::string(r.doc) + " Allowed: " + schema::allowed_text(r, true) +
                        ". Takes effect at the next start.";
        o.row = &r;
        o.limits = r.kind == schema::Kind::kInt || r.kind == schema::Kind::kFloat;
        o.low = r.min;
        o.high = r.max;
        subs.push_back(std::move(o));
      }
    }
    std::sort(subs.begin(), subs.end(),
              [](const Object& a, const Object& b) { return a.sub < b.sub; });
    entries_.push_back(record(static_cast<std::uint16_t>(0x2000 + s),
                              std::string("Configuration [") + kConfigSections[s] + "]",
                              std::move(subs)));
  }
  entries_.push_back(record(kLiveIndex, "Live figures",
                            {live(1, DataType::kReal64, "Processed area", S::kProcessedArea, "m2"),
                             live(2, DataType::kReal64, "Overlap area", S::kOverlapArea, "m2"),
                             live(3, DataType::kUnsigned32, "Cycle time last", S::kCycleLast, "us"),
                             live(4, DataType::kUnsigned32, "Cycle time max", S::kCycleMax, "us"),
                             live(5, DataType::kUnsigned32, "Cycle time mean", S::kCycleMean, "us"),
                             live(6, DataType::kUnsigned32, "Cycles", S::kCycles),
                             live(7, DataType::kUnsigned32, "Deadline overruns", S::kOverruns),
                             live(8, DataType::kReal64, "Roll", S::kRoll, "deg"),
                             live(9, DataType::kReal64, "Pitch", S::kPitch, "deg")}));
  entries_.push_back(
      record(kAccessIndex, "Configuration access",
             {live(1, DataType::kUnsigned32, "Unlock key", S::kUnlockKey, "", Access::kWo),
              live(2, DataType::kUnsigned32, "Unlock remaining", S::kUnlockRemaining, "ms"),
              live(3, DataType::kBoolean, "Restart required", S::kRestartRequired),
              live(4, DataType::kUnsigned32, "Writes accepted", S::kWritesAccepted),
              live(5, DataType::kUnsigned32, "Writes refused", S::kWritesRefused)}));
  entries_.back().subs[1].description =
      "Write 0x6E65706F (\"open\") to accept configuration writes for canopen.unlock_timeout_s "
      "while the machine is stationary; any other value locks.";
  std::vector<std::string> values = encode(stored_);
  take_values(values);
}

ConfigObjects::~ConfigObjects() {
  if (!writer_.joinable()) return;
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_one();
  writer_.join();  // a write in progress or requested is finished first
}

void ConfigObjects::attach_file(ConfigFile* file) {
  file_ = file;
  if (file_ != nullptr && !writer_.joinable()) writer_ = std::thread([this] { run_writer(); });
}

void ConfigObjects::run_writer() {
  while (true) {
    std::unique_lock<std::mutex> lock(mutex_);
    wake_.wait(lock, [this] { return stopping_ || job_ == Job::kRequested; });
    // A write requested before the stop is still done (the client was told it is pending);
    // only then does the writer end.
    if (job_ != Job::kRequested) return;
    lock.unlock();  // the file work runs unlocked: the cycle never waits for it
    const std::uint32_t code = store(*job_object_, job_bytes_.data(), job_len_);
    lock.lock();
    job_code_ = code;
    job_ = Job::kDone;
  }
}

std::uint32_t ConfigObjects::write_result() {
  const std::lock_guard<std::mutex> lock(mutex_);  // held by the writer only for a state change
  if (job_ == Job::kRequested) return kWritePending;
  if (job_ == Job::kDone) {  // hand-over: swaps, no allocation
    if (job_code_ == 0) {
      std::swap(stored_, job_stored_);
      take_values(job_values_);
      restart_required_ = true;
      ++writes_accepted_;
    } else {
      ++writes_refused_;
    }
    outcome_ = job_code_;
    job_ = Job::kIdle;
  }
  return outcome_;
}

std::vector<std::string> ConfigObjects::encode(const Config& c) const {
  std::vector<std::string> values;
  for (const Entry& e : entries_) {
    for (const Object& o : e.subs) {
      if (o.source != Source::kConfig) continue;
      const schema::Row<Config>& r = *o.row;
      switch (o.type) {
        case DataType::kInteger32:
          values.push_back(bytes_of(static_cast<std::int32_t>(std::llround(r.value(c)))));
          break;
        case DataType::kUnsigned32:
          values.push_back(bytes_of(static_cast<std::uint32_t>(std::llround(r.value(c)))));
          break;
        case DataType::kReal64: values.push_back(bytes_of(r.value(c))); break;
        case DataType::kBoolean:
          values.push_back(std::string(1, r.value(c) != 0.0 ? '\1' : '\0'));
          break;
        default:
          values.push_back(r.kind == schema::Kind::kString ? unquoted(r.show(c)) : r.show(c));
      }
    }
  }
  return values;
}

void ConfigObjects::take_values(std::vector<std::string>& values) {
  std::size_t k = 0;
  for (Entry& e : entries_) {
    for (Object& o : e.subs) {
      if (o.source == Source::kConfig) o.value.swap(values[k++]);  // no allocation
    }
  }
}

const ConfigObjects::Object* ConfigObjects::find(std::uint16_t index, std::uint8_t sub,
                                                 std::uint32_t& code) const {
  const auto e = std::lower_bound(entries_.begin(), entries_.end(), index,
                                  [](const Entry& x, std::uint16_t i) { return x.index < i; });
  if (e == entries_.end() || e->index != index) {
    code = ac::kNoObject;
    return nullptr;
  }
  for (const Object& o : e->subs) {  // at most 256
    if (o.sub == sub) return &o;
  }
  code = ac::kNoSubindex;
  return nullptr;
}

std::uint32_t ConfigObjects::read(std::uint16_t index, std::uint8_t sub, std::uint8_t* out,
                                  std::size_t capacity, std::size_t& len) {
  std::uint32_t code = 0;
  const Object* o = find(index, sub, code);
  if (o == nullptr) return code;
  if (o->access == Access::kWo) return ac::kWriteOnly;
  std::uint8_t scratch[8] = {};
  const std::uint8_t* src = scratch;
  len = canopen::type_size(o->type);
  const auto put32 = [&scratch](std::uint32_t v) { std::memcpy(scratch, &v, 4); };
  const auto put64 = [&scratch](double v) { std::memcpy(scratch, &v, 8); };
  const j1939::FaultTable* faults = live_ != nullptr ? &live_->faults : nullptr;
  switch (o->source) {
    case Source::kConfig:
    case Source::kConst:
      src = reinterpret_cast<const std::uint8_t*>(o->value.data());
      len = o->value.size();
      break;
    case Source::kErrorRegister:  // bit 0: generic error, any DM1 fault active
      scratch[0] = faults != nullptr && faults->active_count() > 0 ? 0x01 : 0x00;
      break;
    case Source::kErrorCount:
      scratch[0] = static_cast<std::uint8_t>(faults != nullptr ? faults->active_count() : 0);
      break;
    case Source::kErrorField: {
      // Sub k: the k-th active fault in the DTC table's order, error code FF00h + its number.
      std::size_t seen = 0;
      for (std::size_t i = 0; faults != nullptr && i < faults->size(); ++i) {
        if (faults->active(i) && ++seen == sub) put32(0xFF00u + static_cast<std::uint32_t>(i));
      }
      break;
    }
    case Source::kProcessedArea:
      put64(live_ != nullptr ? live_->coverage.processed_area_m2() : 0.0);
      break;
    case Source::kOverlapArea:
      put64(live_ != nullptr ? live_->coverage.overlap_area_m2() : 0.0);
      break;
    case Source::kCycleLast:
      put32(live_ != nullptr ? static_cast<std::uint32_t>(live_->cycle.last_us) : 0);
      break;
    case Source::kCycleMax:
      put32(live_ != nullptr ? static_cast<std::uint32_t>(live_->cycle.max_us) : 0);
      break;
    case Source::kCycleMean:
      put32(live_ != nullptr && live_->cycle.runs != 0
                ? static_cast<std::uint32_t>(live_->cycle.total_us / live_->cycle.runs)
                : 0);
      break;
    case Source::kCycles:
      put32(live_ != nullptr ? static_cast<std::uint32_t>(live_->cycle.runs) : 0);
      break;
    case Source::kOverruns:
      put32(live_ != nullptr ? live_->counters.deadline_overruns.value() : 0);
      break;
    case Source::kRoll:
    case Source::kPitch: {
      // The pose's attitude (REP-103: roll right side down, pitch nose down positive); 0 while
      // no attitude is fresh (pose.attitude_timeout_ms).
      double rad = 0.0;
      if (live_ != nullptr) {
        const pose::Pose3 p = live_->pose.ekf().odom_pose(now_us_).pose;
        rad = o->source == Source::kRoll ? p.roll_rad : p.pitch_rad;
      }
      put64(core::rad_to_deg(rad));
      break;
    }
    case Source::kUnlockRemaining:
      put32(unlocked() ? static_cast<std::uint32_t>((unlocked_until_us_ - now_us_) / 1000) : 0);
      break;
    case Source::kRestartRequired: scratch[0] = restart_required_ ? 1 : 0; break;
    case Source::kWritesAccepted: put32(writes_accepted_); break;
    case Source::kWritesRefused: put32(writes_refused_); break;
    case Source::kUnlockKey: return ac::kWriteOnly;
  }
  if (len > capacity) return ac::kGeneral;
  std::memcpy(out, src, len);
  return 0;
}

std::size_t ConfigObjects::fixed_size(std::uint16_t index, std::uint8_t sub) {
  std::uint32_t code = 0;
  const Object* o = find(index, sub, code);
  return o == nullptr ? 0 : canopen::type_size(o->type);
}

std::uint32_t ConfigObjects::check_write(std::uint16_t index, std::uint8_t sub, std::size_t size) {
  std::uint32_t code = 0;
  const Object* o = find(index, sub, code);
  if (o == nullptr) return code;
  if (o->access == Access::kRo) return ac::kReadOnly;
  const std::size_t fixed = canopen::type_size(o->type);
  if (fixed != 0 && size != 0 && size != fixed) return ac::kLengthMismatch;
  return 0;
}

std::uint32_t ConfigObjects::write(std::uint16_t index, std::uint8_t sub, const std::uint8_t* data,
                                   std::size_t len) {
  std::uint32_t code = 0;
  const Object* found = find(index, sub, code);
  if (found == nullptr) return refuse(code);
  const Object& o = *found;
  if (o.access == Access::kRo) return refuse(ac::kReadOnly);
  const std::size_t fixed = canopen::type_size(o.type);
  if (fixed != 0 && len != fixed) return refuse(ac::kLengthMismatch);
  if (o.source == Source::kUnlockKey) {
    std::uint32_t key = 0;
    std::memcpy(&key, data, 4);
    const bool open = key == kUnlockKey;
    unlocked_until_us_ = open ? now_us_ + unlock_timeout_us_ : 0;
    return open ? 0 : refuse(ac::kInvalidValue);
  }
  return write_config(o, data, len);
}

bool ConfigObjects::moving() const {
  if (live_ == nullptr) return false;
  // As a new field: a speed older than the filter's timeout is no speed (app/new_field.cc).
  const bool fresh = now_us_ - live_->pose.last_speed_us() <= speed_timeout_us_;
  return fresh && std::abs(live_->pose.last_speed_mps()) > write_max_speed_mps_;
}

std::uint32_t ConfigObjects::write_config(const Object& o, const std::uint8_t* data,
                                          std::size_t len) {
  if (!unlocked() || moving()) return refuse(ac::kDeviceState);
  if (file_ == nullptr) return refuse(ac::kCannotStore);
  if (const std::uint32_t code = check_number(o, data)) return refuse(code);
  write_result();  // a write finished but not yet taken (the server was reset) is taken now
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    if (job_ != Job::kIdle) return refuse(ac::kDeviceState);  // one write at a time
    job_object_ = &o;
    std::memcpy(job_bytes_.data(), data, len);
    job_len_ = len;
    outcome_ = kWritePending;
    job_ = Job::kRequested;
  }
  wake_.notify_one();
  return kWritePending;
}

std::uint32_t ConfigObjects::check_number(const Object& o, const std::uint8_t* data) const {
  const schema::Row<Config>& r = *o.row;
  double v = 0;
  if (o.type == DataType::kInteger32) {
    std::int32_t x;
    std::memcpy(&x, data, 4);
    v = x;
  } else if (o.type == DataType::kUnsigned32) {
    std::uint32_t x;
    std::memcpy(&x, data, 4);
    v = x;
  } else if (o.type == DataType::kReal64) {
    std::memcpy(&v, data, 8);
  } else {
    return 0;
  }
  if (std::isnan(v)) return ac::kInvalidValue;
  if (v > r.max) return ac::kValueTooHigh;
  if (v < r.min) return ac::kValueTooLow;
  return 0;
}

std::uint32_t ConfigObjects::store(const Object& o, const std::uint8_t* data, std::size_t len) {
  const schema::Row<Config>& r = *o.row;
  schema::Input input;
  std::string literal;
  double v = 0;
  switch (o.type) {
    case DataType::kInteger32: {
      std::int32_t x;
      std::memcpy(&x, data, 4);
      v = x;
      break;
    }
    case DataType::kUnsigned32: {
      std::uint32_t x;
      std::memcpy(&x, data, 4);
      v = x;
      break;
    }
    case DataType::kReal64: std::memcpy(&v, data, 8); break;
    case DataType::kBoolean:
      if (data[0] > 1) return ac::kInvalidValue;
      v = data[0];
      literal = data[0] != 0 ? "true" : "false";
      break;
    default: {
      const std::string text(reinterpret_cast<const char*>(data), len);
      // VISIBLE_STRING is printable ASCII (0x20..0x7E): no control bytes, no bytes the file's
      // UTF-8 could not hold.
      const bool invisible = std::any_of(text.begin(), text.end(), [](char c) {
        const auto u = static_cast<unsigned char>(c);
        return u < 0x20 || u > 0x7E;
      });
      if (invisible) return ac::kInvalidValue;
      if (r.kind == schema::Kind::kString) {
        literal = toml_string(text);
        input.text = text;
        break;
      }
      // An array of floats, as TOML writes it: "[1.5, 1.5]"; only its characters pass.
      if (text.empty() || text.find_first_not_of("[]0123456789.,eE+- ") != std::string::npos ||
          text.front() != '[' || text.back() != ']' ||
          std::count(text.begin(), text.end(), '[') != 1) {
        return ac::kInvalidValue;
      }
      for (const char* p = text.c_str() + 1; *p != ']' && *p != '\0';) {
        char* end = nullptr;
        const double x = std::strtod(p, &end);
        if (end == p) return ac::kInvalidValue;
        if (x > r.max) return ac::kValueTooHigh;
        if (x < r.min) return ac::kValueTooLow;
        input.numbers.push_back(x);
        p = end + std::strspn(end, " ,");
      }
      if (input.numbers.empty() || input.numbers.size() > core::kMaxSections)
        return ac::kInvalidValue;
      literal = text;
    }
  }
  if (r.kind == schema::Kind::kInt || r.kind == schema::Kind::kFloat) {  // range: check_number
    literal = r.kind == schema::Kind::kInt ? std::to_string(std::llround(v)) : toml_float(v);
  }
  if (r.kind != schema::Kind::kString && r.kind != schema::Kind::kFloatArray) input.numbers = {v};
  std::string message;
  if (const std::uint32_t code = file_->set(r, literal, input, job_stored_, message)) {
    std::fprintf(stderr, "fieldgridd: canopen: write %s = %s refused (0x%08X): %s\n", r.key,
                 literal.c_str(), code, message.c_str());
    return code;
  }
  job_values_ = encode(job_stored_);
  std::fprintf(stderr,
               "fieldgridd: canopen: %s = %s written to %s by an SDO client of node %u on the "
               "sensor bus (takes effect at the next start)\n",
               r.key, literal.c_str(), file_->path().c_str(), static_cast<unsigned>(node_id_));
  return 0;
}

}  // namespace fg::app
