// isobus_vt_peer: an ISO 11783-6 Virtual Terminal server on AgIsoStack++'s VirtualTerminalServer,
// as a test peer for fieldgrid's VT client. Events: JSON lines on stdout; commands: JSON lines on
// stdin; AgIsoStack++'s own log on stderr. See README.md beside this file.
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <dirent.h>
#include <fstream>
#include <iterator>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "isobus/hardware_integration/can_hardware_interface.hpp"
#include "isobus/isobus/can_network_manager.hpp"
#include "isobus/isobus/isobus_virtual_terminal_objects.hpp"
#include "isobus/isobus/isobus_virtual_terminal_server.hpp"
#include "isobus/utility/system_timing.hpp"
#include "peer_common.hpp"

using namespace fg::isobus_peer;
using isobus::VirtualTerminalObjectType;
using WS = isobus::VirtualTerminalServerManagedWorkingSet;

namespace {

struct Options {
  std::string can = "udp_multicast:239.74.163.2";
  long long address = 0x26;
  std::string storage;
  std::string dump_pool;
  std::string log_level = "info";
  long long identity = 0x1F26;
  long long wsm_timeout_ms = 3000;
};

std::string hex(const std::uint8_t *data, std::size_t n) {
  static const char *digits = "0123456789abcdef";
  std::string s;
  for (std::size_t i = 0; i < n; ++i) {
    s += digits[data[i] >> 4];
    s += digits[data[i] & 0xF];
  }
  return s;
}

std::string name_hex(const isobus::NAME &name) {
  char buf[20];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(name.get_full_name()));
  return buf;
}

std::uint16_t u16(const std::vector<std::uint8_t> &d, std::size_t i) {
  return static_cast<std::uint16_t>(d[i] | (d[i + 1] << 8));
}
std::uint32_t u32(const std::vector<std::uint8_t> &d, std::size_t i) {
  return static_cast<std::uint32_t>(d[i]) | (static_cast<std::uint32_t>(d[i + 1]) << 8) |
         (static_cast<std::uint32_t>(d[i + 2]) << 16) | (static_cast<std::uint32_t>(d[i + 3]) << 24);
}

/// AgIsoStack++'s VirtualTerminalWorkingSetBase::get_object_by_id() is `vtObjectTree[id]`: looking
/// up an unknown ID inserts a null entry into the tree. So we look up without inserting, and
/// every walk over get_object_tree() skips null entries.
std::shared_ptr<isobus::VTObject> find_object(const std::shared_ptr<WS> &ws, std::uint16_t id) {
  const auto &tree = ws->get_object_tree();
  auto it = tree.find(id);
  return it == tree.end() ? nullptr : it->second;
}

class PeerVtServer : public isobus::VirtualTerminalServer {
 public:
  PeerVtServer(std::shared_ptr<isobus::InternalControlFunction> cf, Options opts)
      : VirtualTerminalServer(cf), opts_(std::move(opts)) {}

  // ---- capabilities: a 480x480 data mask, 64x64 soft keys, 6 physical soft keys, VT 4 ----
  bool get_is_enough_memory(std::uint32_t requested) const override { return requested <= 16u * 1024 * 1024; }
  VTVersion get_version() const override { return VTVersion::Version4; }
  std::uint8_t get_number_of_navigation_soft_keys() const override { return 0; }
  std::uint8_t get_soft_key_descriptor_x_pixel_width() const override { return 64; }
  std::uint8_t get_soft_key_descriptor_y_pixel_height() const override { return 64; }
  std::uint8_t get_number_of_possible_virtual_soft_keys_in_soft_key_mask() const override { return 64; }
  std::uint8_t get_number_of_physical_soft_keys() const override { return 6; }
  std::uint16_t get_data_mask_area_size_x_pixels() const override { return 480; }
  std::uint16_t get_data_mask_area_size_y_pixels() const override { return 480; }
  std::uint8_t get_supported_small_fonts_bitfield() const override { return 0xFF; }
  std::uint8_t get_supported_large_fonts_bitfield() const override { return 0xFF; }
  void suspend_working_set(std::shared_ptr<WS> ws) override {
    emit("\"event\":\"suspend_working_set\",\"address\":" + std::to_string(ws->get_control_function()->get_address()));
  }
  SupportedWideCharsErrorCode get_supported_wide_chars(std::uint8_t, std::uint16_t, std::uint16_t,
                                                       std::uint8_t &numberOfRanges,
                                                       std::vector<std::uint8_t> &) override {
    numberOfRanges = 0;
    return SupportedWideCharsErrorCode::AnyOtherError;
  }
  std::vector<std::uint8_t> get_supported_objects() const override {
    std::vector<std::uint8_t> v;
    for (std::uint8_t t = 0; t <= 37; ++t) v.push_back(t);
    return v;
  }

  // ---- stored versions: DIR/<client NAME hex>/<label hex>.iop ----
  std::string client_dir(const isobus::NAME &name) const { return opts_.storage + "/" + name_hex(name); }

  std::vector<std::array<std::uint8_t, 7>> get_versions(isobus::NAME clientNAME) override {
    std::vector<std::array<std::uint8_t, 7>> out;
    std::string labels;
    if (!opts_.storage.empty()) {
      if (DIR *dir = opendir(client_dir(clientNAME).c_str())) {
        while (dirent *e = readdir(dir)) {
          std::string f = e->d_name;
          if (f.size() != 18 || f.substr(14) != ".iop") continue;
          std::array<std::uint8_t, 7> label{};
          for (int i = 0; i < 7; ++i) label[i] = static_cast<std::uint8_t>(std::stoi(f.substr(2 * i, 2), nullptr, 16));
          out.push_back(label);
        }
        closedir(dir);
      }
    }
    for (const auto &l : out) labels += (labels.empty() ? "" : ",") + json_str(std::string(l.begin(), l.end()));
    emit("\"event\":\"get_versions\",\"name\":\"" + name_hex(clientNAME) + "\",\"versions\":[" + labels + "]");
    return out;
  }

  std::vector<std::uint8_t> load_version(const std::vector<std::uint8_t> &label, isobus::NAME clientNAME) override {
    std::vector<std::uint8_t> pool;
    if (!opts_.storage.empty()) {
      std::ifstream in(client_dir(clientNAME) + "/" + hex(label.data(), label.size()) + ".iop", std::ios::binary);
      pool.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    emit("\"event\":\"version_loaded\",\"ok\":" + std::string(pool.empty() ? "false" : "true") + ",\"label\":" +
         json_str(std::string(label.begin(), label.end())) + ",\"bytes\":" + std::to_string(pool.size()));
    if (!pool.empty()) loading_ = true;
    return pool;
  }

  bool save_version(const std::vector<std::uint8_t> &pool, const std::vector<std::uint8_t> &label, isobus::NAME clientNAME) override {
    bool ok = false;
    if (!opts_.storage.empty()) {
      mkdir(opts_.storage.c_str(), 0755);
      mkdir(client_dir(clientNAME).c_str(), 0755);
      std::string path = client_dir(clientNAME) + "/" + hex(label.data(), label.size()) + ".iop";
      std::ofstream out(path, store_appending_ ? std::ios::binary | std::ios::app : std::ios::binary | std::ios::trunc);
      out.write(reinterpret_cast<const char *>(pool.data()), static_cast<std::streamsize>(pool.size()));
      ok = static_cast<bool>(out);
      store_appending_ = true;
    }
    emit("\"event\":\"version_stored\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"label\":" +
         json_str(std::string(label.begin(), label.end())) + ",\"bytes\":" + std::to_string(pool.size()));
    return ok;
  }

  bool delete_version(const std::vector<std::uint8_t> &label, isobus::NAME clientNAME) override {
    bool ok = !opts_.storage.empty() &&
              ::unlink((client_dir(clientNAME) + "/" + hex(label.data(), label.size()) + ".iop").c_str()) == 0;
    emit("\"event\":\"version_deleted\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"label\":" +
         json_str(std::string(label.begin(), label.end())));
    return ok;
  }
  bool delete_all_versions(isobus::NAME) override { return false; }
  bool delete_object_pool(isobus::NAME) override {
    emit("\"event\":\"delete_object_pool\"");
    return true;
  }

  // ---- observation of every ECU->VT message (registered before the server's own handler) ----
  static void observe(const isobus::CANMessage &message, void *parent) {
    static_cast<PeerVtServer *>(parent)->on_message(message);
  }

  void on_message(const isobus::CANMessage &message) {
    const auto &d = message.get_data();
    if (d.empty() || !message.get_source_control_function()) return;
    const unsigned address = message.get_source_control_function()->get_address();
    const std::string src = "\"address\":" + std::to_string(address);
    const std::uint8_t fn = d[0];
    if (d.size() < 8 && fn != 0x11) return;
    switch (fn) {
      case 0xFF: {  // working set maintenance
        auto &seen = wsm_seen_[address];
        bool init = d[1] & 0x01;
        if (seen.lost || seen.last_ms == 0 || init) {
          emit("\"event\":\"ws_maintenance\"," + src + ",\"init\":" + (init ? "true" : "false") +
               ",\"version\":" + std::to_string(d[2]));
          if (init) forget_working_set(message.get_source_control_function());
        }
        seen.last_ms = isobus::SystemTiming::get_timestamp_ms();
        seen.lost = false;
        return;
      }
      case 0x11:
        emit("\"event\":\"pool_transfer\"," + src + ",\"bytes\":" + std::to_string(d.size() - 1));
        return;
      case 0x12: emit("\"event\":\"end_of_object_pool\"," + src); return;
      case 0xA8:
        emit("\"event\":\"change_numeric_value\"," + src + ",\"object\":" + std::to_string(u16(d, 1)) +
             ",\"value\":" + std::to_string(u32(d, 4)));
        return;
      case 0xAF:
        emit("\"event\":\"change_attribute\"," + src + ",\"object\":" + std::to_string(u16(d, 1)) +
             ",\"attribute\":" + std::to_string(d[3]) + ",\"value\":" + std::to_string(u32(d, 4)));
        return;
      case 0xAD:
        emit("\"event\":\"change_active_mask\"," + src + ",\"working_set\":" + std::to_string(u16(d, 1)) +
             ",\"mask\":" + std::to_string(u16(d, 3)));
        return;
      case 0xAE:
        emit("\"event\":\"change_soft_key_mask\"," + src + ",\"mask_type\":" + std::to_string(d[1]) +
             ",\"mask\":" + std::to_string(u16(d, 2)) + ",\"soft_key_mask\":" + std::to_string(u16(d, 4)));
        return;
      case 0xB3: {
        std::size_t len = u16(d, 3);
        std::string value(d.begin() + 5, d.begin() + static_cast<long>(std::min(d.size(), 5 + len)));
        emit("\"event\":\"change_string_value\"," + src + ",\"object\":" + std::to_string(u16(d, 1)) +
             ",\"value\":" + json_str(value));
        return;
      }
      case 0xAC:
        emit("\"event\":\"change_fill_attributes\"," + src + ",\"object\":" + std::to_string(u16(d, 1)) +
             ",\"fill_type\":" + std::to_string(d[3]) + ",\"colour\":" + std::to_string(d[4]) +
             ",\"pattern\":" + std::to_string(u16(d, 5)));
        return;
      case 0xA7:
        emit("\"event\":\"change_background_colour\"," + src + ",\"object\":" + std::to_string(u16(d, 1)) +
             ",\"colour\":" + std::to_string(d[3]));
        return;
      case 0xA0:
        emit("\"event\":\"hide_show\"," + src + ",\"object\":" + std::to_string(u16(d, 1)) +
             ",\"show\":" + (d[3] ? "true" : "false"));
        return;
      case 0xA1:
        emit("\"event\":\"enable_disable\"," + src + ",\"object\":" + std::to_string(u16(d, 1)) +
             ",\"enable\":" + (d[3] ? "true" : "false"));
        return;
      case 0x00:
      case 0x01:  // the client's response to our soft key / button activation
        emit(std::string("\"event\":\"key_activation_response\",") + src + ",\"kind\":\"" + (fn == 0 ? "soft_key" : "button") +
             "\",\"activation\":" + std::to_string(d[1]) + ",\"object\":" + std::to_string(u16(d, 2)) +
             ",\"parent\":" + std::to_string(u16(d, 4)) + ",\"key_code\":" + std::to_string(d[6]));
        return;
      case 0xD0:
        store_appending_ = false;
        [[fallthrough]];
      default:
        emit("\"event\":\"vt_command\"," + src + ",\"function\":" + std::to_string(fn) + ",\"data\":\"" +
             hex(d.data(), std::min<std::size_t>(d.size(), 64)) + "\"");
    }
  }

  /// A client that (re)starts its working set gets a fresh managed working set: AgIsoStack++
  /// would otherwise append its new upload to the old pool data.
  void forget_working_set(const std::shared_ptr<isobus::ControlFunction> &cf) {
    for (auto it = managedWorkingSetList.begin(); it != managedWorkingSetList.end(); ++it) {
      auto state = (*it)->get_object_pool_processing_state();
      if ((*it)->get_control_function() == cf &&
          (state == WS::ObjectPoolProcessingThreadState::Joined || state == WS::ObjectPoolProcessingThreadState::None)) {
        if (activeWorkingSetMasterAddress == cf->get_address()) {
          activeWorkingSetMasterAddress = isobus::NULL_CAN_ADDRESS;
          activeWorkingSetDataMaskObjectID = isobus::NULL_OBJECT_ID;
          activeWorkingSetSoftkeyMaskObjectID = isobus::NULL_OBJECT_ID;
        }
        if (activeWorkingSet == *it) activeWorkingSet = nullptr;
        managedWorkingSetList.erase(it);
        return;
      }
    }
  }

  // ---- the periodic part (AgIsoStack++'s hardware thread, the same one that runs callbacks) ----
  void tick() {
    if (isobus::SystemTiming::time_expired_ms(statusMessageTimestamp_ms, 1000) && send_status_message()) {
      statusMessageTimestamp_ms = isobus::SystemTiming::get_timestamp_ms();
    }
    for (const auto &ws : managedWorkingSetList) {
      auto state = ws->get_object_pool_processing_state();
      if (state == WS::ObjectPoolProcessingThreadState::Success) {
        ws->join_parsing_thread();
        report_pool(ws, true);
        bool loaded = ws->get_was_object_pool_loaded_from_non_volatile_memory();
        if (loaded) {
          send_load_version_response(0, ws->get_control_function());
        } else {
          send_end_of_object_pool_response(true, isobus::NULL_OBJECT_ID, isobus::NULL_OBJECT_ID, 0, ws->get_control_function());
        }
        if (activeWorkingSetMasterAddress == isobus::NULL_CAN_ADDRESS) {
          activeWorkingSetMasterAddress = ws->get_control_function()->get_address();
          activeWorkingSet = ws;
        }
      } else if (state == WS::ObjectPoolProcessingThreadState::Fail) {
        ws->join_parsing_thread();
        report_pool(ws, false);
        if (ws->get_was_object_pool_loaded_from_non_volatile_memory()) {
          send_load_version_response(0x04, ws->get_control_function());
        } else {
          // Error in object pool (byte 2 bit 0), the faulting object, "any other error" (byte 7 bit 2).
          send_end_of_object_pool_response(false, isobus::NULL_OBJECT_ID, ws->get_object_pool_faulting_object_id(), 0x04,
                                            ws->get_control_function());
        }
      }
    }
    // Keep the VT status message's active mask current (the base class sets it only once).
    if (activeWorkingSet) {
      auto wso = std::static_pointer_cast<isobus::WorkingSet>(activeWorkingSet->get_working_set_object());
      if (wso) activeWorkingSetDataMaskObjectID = wso->get_active_mask();
    }
    const auto now = isobus::SystemTiming::get_timestamp_ms();
    for (auto &kv : wsm_seen_) {
      if (!kv.second.lost && kv.second.last_ms != 0 && now - kv.second.last_ms > static_cast<std::uint32_t>(opts_.wsm_timeout_ms)) {
        kv.second.lost = true;
        emit("\"event\":\"ws_maintenance_lost\",\"address\":" + std::to_string(kv.first));
      }
    }
  }

  void report_pool(const std::shared_ptr<WS> &ws, bool ok) {
    std::size_t bytes = 0;
    for (std::size_t i = 0; i < ws->get_number_iop_files(); ++i) bytes += ws->get_iop_raw_data(i).size();
    if (!opts_.dump_pool.empty()) {
      std::ofstream out(opts_.dump_pool, std::ios::binary | std::ios::trunc);
      for (std::size_t i = 0; i < ws->get_number_iop_files(); ++i) {
        const auto &raw = ws->get_iop_raw_data(i);
        out.write(reinterpret_cast<const char *>(raw.data()), static_cast<std::streamsize>(raw.size()));
      }
    }
    const bool loaded = ws->get_was_object_pool_loaded_from_non_volatile_memory();
    std::string common = "\"event\":\"pool_parsed\",\"ok\":" + std::string(ok ? "true" : "false") +
                         ",\"address\":" + std::to_string(ws->get_control_function()->get_address()) +
                         ",\"loaded\":" + (loaded ? "true" : "false") + ",\"bytes\":" + std::to_string(bytes);
    if (!ok) {
      emit(common + ",\"error\":\"parse failed\",\"faulting_object\":" + std::to_string(ws->get_object_pool_faulting_object_id()));
      return;
    }
    const auto &tree = ws->get_object_tree();
    std::string ids, types;
    std::size_t count = 0;
    for (const auto &kv : tree) {
      if (!kv.second) continue;
      ++count;
      ids += (ids.empty() ? "" : ",") + std::to_string(kv.first);
      types += std::string(types.empty() ? "" : ",") + "\"" + std::to_string(kv.first) + "\":" +
               std::to_string(static_cast<int>(kv.second->get_object_type()));
    }
    auto wso = ws->get_working_set_object();
    std::uint16_t ws_id = wso ? wso->get_id() : isobus::NULL_OBJECT_ID;
    std::uint16_t mask = wso ? std::static_pointer_cast<isobus::WorkingSet>(wso)->get_active_mask() : isobus::NULL_OBJECT_ID;
    emit(common + ",\"objects\":" + std::to_string(count) + ",\"working_set\":" + std::to_string(ws_id) +
         ",\"active_mask\":" + std::to_string(mask) + ",\"object_ids\":[" + ids + "],\"object_types\":{" + types + "}");
  }

  std::shared_ptr<WS> target_ws() {
    if (activeWorkingSet) return activeWorkingSet;
    return managedWorkingSetList.empty() ? nullptr : managedWorkingSetList.back();
  }

  /// The mask or container that lists `child` among its children, else NULL_OBJECT_ID.
  static std::uint16_t parent_of(const std::shared_ptr<WS> &ws, std::uint16_t child, VirtualTerminalObjectType wanted) {
    for (const auto &kv : ws->get_object_tree()) {
      if (!kv.second || kv.second->get_object_type() != wanted) continue;
      for (std::uint16_t i = 0; i < kv.second->get_number_children(); ++i) {
        if (kv.second->get_child_id(i) == child) return kv.first;
      }
    }
    return isobus::NULL_OBJECT_ID;
  }

  void command(const std::string &line) {
    long long v = 0;
    auto ws = target_ws();
    if (json_int(line, "press_soft_key", v) || json_int(line, "press_button", v)) {
      const bool soft = json_has(line, "press_soft_key");
      const auto id = static_cast<std::uint16_t>(v);
      bool ok = false;
      std::uint16_t parent = isobus::NULL_OBJECT_ID;
      std::uint8_t key_code = 0;
      if (ws) {
        auto obj = find_object(ws, id);
        bool matches = false;
        if (obj && soft && obj->get_object_type() == VirtualTerminalObjectType::Key) {
          matches = true;
          key_code = std::static_pointer_cast<isobus::Key>(obj)->get_key_code();
          parent = parent_of(ws, id, VirtualTerminalObjectType::SoftKeyMask);
        } else if (obj && !soft && obj->get_object_type() == VirtualTerminalObjectType::Button) {
          matches = true;
          key_code = std::static_pointer_cast<isobus::Button>(obj)->get_key_code();
          parent = parent_of(ws, id, VirtualTerminalObjectType::DataMask);
          if (parent == isobus::NULL_OBJECT_ID) parent = parent_of(ws, id, VirtualTerminalObjectType::Container);
        }
        if (matches) {
          auto dest = ws->get_control_function();
          auto send = [&](KeyActivationCode code) {
            return soft ? send_soft_key_activation_message(code, id, parent, key_code, dest)
                        : send_button_activation_message(code, id, parent, key_code, dest);
          };
          ok = send(KeyActivationCode::ButtonPressedOrLatched);
          ok = send(KeyActivationCode::ButtonUnlatchedOrReleased) && ok;
        }
      }
      emit(std::string("\"event\":\"") + (soft ? "soft_key_sent" : "button_sent") + "\",\"ok\":" + (ok ? "true" : "false") +
           ",\"object\":" + std::to_string(id) + ",\"parent\":" + std::to_string(parent) + ",\"key_code\":" + std::to_string(key_code));
    } else if (json_has(line, "dump_values")) {
      std::string values;
      if (ws) {
        for (const auto &kv : ws->get_object_tree()) {
          if (!kv.second) continue;
          std::uint32_t value = 0;
          auto type = kv.second->get_object_type();
          if (type == VirtualTerminalObjectType::NumberVariable) {
            value = std::static_pointer_cast<isobus::NumberVariable>(kv.second)->get_value();
          } else if (type == VirtualTerminalObjectType::OutputNumber || type == VirtualTerminalObjectType::InputNumber) {
            value = std::static_pointer_cast<isobus::NumberVTObject>(kv.second)->get_value();
          } else {
            continue;
          }
          values += std::string(values.empty() ? "" : ",") + "\"" + std::to_string(kv.first) + "\":" + std::to_string(value);
        }
      }
      emit("\"event\":\"values\",\"ok\":" + std::string(ws ? "true" : "false") + ",\"values\":{" + values + "}");
    } else if (json_has(line, "set_numeric_value")) {  // the operator entered a value
      long long object = 0, value = 0;
      bool ok = ws && json_int(line, "object", object) && json_int(line, "value", value) &&
                send_change_numeric_value_message(static_cast<std::uint16_t>(object), static_cast<std::uint32_t>(value),
                                                  ws->get_control_function());
      emit("\"event\":\"numeric_value_sent\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"object\":" +
           std::to_string(object) + ",\"value\":" + std::to_string(value));
    } else {
      emit("\"event\":\"error\",\"error\":\"unknown command\",\"line\":" + json_str(line));
    }
  }

 private:
  struct Seen {
    std::uint32_t last_ms = 0;
    bool lost = false;
  };
  Options opts_;
  std::map<unsigned, Seen> wsm_seen_;
  bool store_appending_ = false;
  bool loading_ = false;
};

void usage() {
  std::fprintf(stderr,
               "usage: isobus_vt_peer [--can udp_multicast:GROUP[:PORT]|socketcan:IF] [--address A] [--storage DIR]\n"
               "                      [--dump-pool FILE] [--identity N] [--wsm-timeout-ms MS] [--log-level L]\n");
}

}  // namespace

int main(int argc, char **argv) {
  Options opts;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) { usage(); std::exit(2); }
      return argv[++i];
    };
    if (a == "--can") opts.can = next();
    else if (a == "--address") { if (!parse_number(next(), opts.address)) { usage(); return 2; } }
    else if (a == "--storage") opts.storage = next();
    else if (a == "--dump-pool") opts.dump_pool = next();
    else if (a == "--identity") { if (!parse_number(next(), opts.identity)) { usage(); return 2; } }
    else if (a == "--wsm-timeout-ms") { if (!parse_number(next(), opts.wsm_timeout_ms)) { usage(); return 2; } }
    else if (a == "--log-level") opts.log_level = next();
    else { usage(); return 2; }
  }
  int exit_code = 0;
  auto cf = start_peer(opts.can, opts.log_level,
                       {false, 0, isobus::NAME::Function::VirtualTerminal, opts.identity}, opts.address,
                       exit_code);
  if (!cf) return exit_code;

  auto server = std::make_shared<PeerVtServer>(cf, opts);
  isobus::CANNetworkManager::CANNetwork.add_any_control_function_parameter_group_number_callback(
      static_cast<std::uint32_t>(isobus::CANLibParameterGroupNumber::ECUtoVirtualTerminal), PeerVtServer::observe, server.get());
  server->initialize();
  server->get_language_command_interface().set_language_code("en");
  server->get_language_command_interface().set_country_code("US");

  StdinCommands commands;
  commands.start();
  bool claimed = false;
  auto handle = isobus::CANHardwareInterface::get_periodic_update_event_dispatcher().add_listener([&]() {
    if (!claimed && cf->get_address_valid()) {
      claimed = true;
      emit("\"event\":\"address_claimed\",\"address\":" + std::to_string(cf->get_address()) + ",\"name\":\"" + name_hex(cf->get_NAME()) + "\"");
      // The base class constructs its language command interface but never initializes it, so a
      // client's request for the language command would go unanswered. And it registers its
      // responder only if the control function's PGN request protocol exists, which the network
      // manager creates in its first update: so this is done here, in the stack's own thread.
      server->get_language_command_interface().initialize();
    }
    if (!claimed) return;
    server->tick();
    std::string line;
    while (commands.pop(line)) server->command(line);
  });
  emit("\"event\":\"started\",\"peer\":\"vt\",\"can\":" + json_str(opts.can) + ",\"version\":4");
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  isobus::CANHardwareInterface::get_periodic_update_event_dispatcher().remove_listener(handle);
  emit("\"event\":\"stopped\"");
  stop_can();
  std::_Exit(0);
}
