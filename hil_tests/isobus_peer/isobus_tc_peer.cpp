// isobus_tc_peer: an ISO 11783-10 Task Controller server (TC version 4) on AgIsoStack++'s
// TaskControllerServer, as a test peer for fieldgrid's TC client. Events: JSON lines on stdout;
// commands: JSON lines on stdin; AgIsoStack++'s own log on stderr. See README.md beside this file.
#include <chrono>
#include <cstdio>
#include <map>
#include <thread>
#include <vector>

#include "isobus/hardware_integration/can_hardware_interface.hpp"
#include "isobus/isobus/can_network_manager.hpp"
#include "isobus/isobus/isobus_data_dictionary.hpp"
#include "isobus/isobus/isobus_device_descriptor_object_pool.hpp"
#include "isobus/isobus/isobus_task_controller_server.hpp"
#include "isobus/utility/system_timing.hpp"
#include "peer_common.hpp"

using namespace fg::isobus_peer;
namespace tco = isobus::task_controller_object;

namespace {

enum class TriggerKind { Time, Distance, OnChange };
struct Trigger {
  TriggerKind kind;
  long long element = -1;  // -1: the first element that has a DPD with this DDI
  long long ddi = 0;
  long long value = 0;  // ms, mm or change threshold
};

struct Options {
  std::string can = "udp_multicast:239.74.163.2";
  long long address = 0xF7;
  long long identity = 0x1F82;
  std::string log_level = "info";
  std::vector<Trigger> triggers;
  long long booms = 1, sections = 16, channels = 16;
};

/// "DDI:V" or "ELEMENT:DDI:V" (or "DDI" / "ELEMENT:DDI" for --on-change, threshold 1).
bool parse_trigger(const std::string &text, TriggerKind kind, Trigger &out) {
  std::vector<long long> parts;
  std::size_t start = 0;
  while (true) {
    auto colon = text.find(':', start);
    long long v = 0;
    if (!parse_number(text.substr(start, colon == std::string::npos ? std::string::npos : colon - start), v)) return false;
    parts.push_back(v);
    if (colon == std::string::npos) break;
    start = colon + 1;
  }
  out = Trigger{kind, -1, 0, 1};
  if (kind == TriggerKind::OnChange && parts.size() == 1) {
    out.ddi = parts[0];
  } else if (parts.size() == 2) {
    out.ddi = parts[0];
    out.value = parts[1];
  } else if (parts.size() == 3) {
    out.element = parts[0];
    out.ddi = parts[1];
    out.value = parts[2];
  } else {
    return false;
  }
  return true;
}

class PeerTcServer : public isobus::TaskControllerServer {
 public:
  PeerTcServer(std::shared_ptr<isobus::InternalControlFunction> cf, const Options &opts)
      : TaskControllerServer(cf, static_cast<std::uint8_t>(opts.booms), static_cast<std::uint8_t>(opts.sections),
                             static_cast<std::uint8_t>(opts.channels),
                             isobus::TaskControllerOptions().with_documentation().with_implement_section_control(),
                             TaskControllerVersion::SecondPublishedEdition),
        opts_(opts) {}

  bool activate_object_pool(std::shared_ptr<isobus::ControlFunction> client, ObjectPoolActivationError &activationError,
                            ObjectPoolErrorCodes &objectPoolError, std::uint16_t &parentObjectIDOfFaultyObject,
                            std::uint16_t &faultyObjectID) override {
    auto &c = clients_[client.get()];
    c.cf = client;
    c.pool = std::make_shared<isobus::DeviceDescriptorObjectPool>();
    bool ok = c.pool->deserialize_binary_object_pool(c.raw, client->get_NAME());
    parentObjectIDOfFaultyObject = 0xFFFF;
    faultyObjectID = 0xFFFF;
    if (!ok) {
      activationError = ObjectPoolActivationError::ThereAreErrorsInTheDDOP;
      objectPoolError = ObjectPoolErrorCodes::AnyOtherError;
      emit("\"event\":\"ddop\",\"ok\":false,\"address\":" + std::to_string(client->get_address()) + ",\"bytes\":" +
           std::to_string(c.raw.size()) + ",\"error\":\"deserialize_binary_object_pool failed\"");
      c.pool = nullptr;
      return false;
    }
    activationError = ObjectPoolActivationError::NoErrors;
    objectPoolError = ObjectPoolErrorCodes::NoErrors;
    report_ddop(client, c);
    c.active = true;
    c.triggers_at_ms = isobus::SystemTiming::get_timestamp_ms() + 250;  // after the activation response
    emit("\"event\":\"ddop_activated\",\"address\":" + std::to_string(client->get_address()));
    return true;
  }

  bool change_designator(std::shared_ptr<isobus::ControlFunction>, std::uint16_t object, const std::vector<std::uint8_t> &designator) override {
    emit("\"event\":\"change_designator\",\"object\":" + std::to_string(object) + ",\"designator\":" +
         json_str(std::string(designator.begin(), designator.end())));
    return true;
  }
  bool deactivate_object_pool(std::shared_ptr<isobus::ControlFunction> client) override {
    clients_[client.get()].active = false;
    emit("\"event\":\"ddop_deactivated\",\"address\":" + std::to_string(client->get_address()));
    return true;
  }
  bool delete_device_descriptor_object_pool(std::shared_ptr<isobus::ControlFunction> client, ObjectPoolDeletionErrors &) override {
    clients_.erase(client.get());
    emit("\"event\":\"ddop_deleted\",\"address\":" + std::to_string(client->get_address()));
    return true;
  }
  bool get_is_stored_device_descriptor_object_pool_by_structure_label(std::shared_ptr<isobus::ControlFunction>,
                                                                       const std::vector<std::uint8_t> &label,
                                                                       const std::vector<std::uint8_t> &) override {
    emit("\"event\":\"structure_label_request\",\"label\":" + json_str(std::string(label.begin(), label.end())) + ",\"stored\":false");
    return false;
  }
  bool get_is_stored_device_descriptor_object_pool_by_localization_label(std::shared_ptr<isobus::ControlFunction>,
                                                                          const std::array<std::uint8_t, 7> &) override {
    return false;
  }
  bool get_is_enough_memory_available(std::uint32_t bytes) override { return bytes <= 1024u * 1024u; }
  void identify_task_controller(std::uint8_t number) override {
    emit("\"event\":\"identify_tc\",\"number\":" + std::to_string(number));
  }
  void on_client_timeout(std::shared_ptr<isobus::ControlFunction> client) override {
    emit("\"event\":\"client_timeout\",\"address\":" + std::to_string(client->get_address()));
    clients_.erase(client.get());
  }
  void on_process_data_acknowledge(std::shared_ptr<isobus::ControlFunction> client, std::uint16_t ddi, std::uint16_t element,
                                   std::uint8_t errors, ProcessDataCommands command) override {
    emit("\"event\":\"pdack\",\"address\":" + std::to_string(client->get_address()) + ",\"element\":" + std::to_string(element) +
         ",\"ddi\":" + std::to_string(ddi) + ",\"errors\":" + std::to_string(errors) + ",\"command\":" +
         std::to_string(static_cast<int>(command)));
  }
  void on_client_version_received(std::shared_ptr<isobus::ControlFunction> client, std::uint8_t version) override {
    emit("\"event\":\"client_version\",\"address\":" + std::to_string(client->get_address()) + ",\"version\":" + std::to_string(version));
  }
  bool on_value_command(std::shared_ptr<isobus::ControlFunction> client, std::uint16_t ddi, std::uint16_t element,
                        std::int32_t value, std::uint8_t &) override {
    emit("\"event\":\"value\",\"address\":" + std::to_string(client->get_address()) + ",\"element\":" + std::to_string(element) +
         ",\"ddi\":" + std::to_string(ddi) + ",\"value\":" + std::to_string(value));
    return true;
  }
  bool store_device_descriptor_object_pool(std::shared_ptr<isobus::ControlFunction> client, const std::vector<std::uint8_t> &data,
                                           bool append) override {
    auto &c = clients_[client.get()];
    c.cf = client;
    if (!append) c.raw.clear();
    c.raw.insert(c.raw.end(), data.begin(), data.end());
    emit("\"event\":\"ddop_stored\",\"address\":" + std::to_string(client->get_address()) + ",\"bytes\":" +
         std::to_string(data.size()) + ",\"append\":" + (append ? "true" : "false"));
    return true;
  }

  void tick() {
    update();
    const auto now = isobus::SystemTiming::get_timestamp_ms();
    for (auto &kv : clients_) {
      auto &c = kv.second;
      if (c.active && c.triggers_at_ms != 0 && now >= c.triggers_at_ms) {
        c.triggers_at_ms = 0;
        for (const auto &t : opts_.triggers) send_trigger(c, t);
      }
    }
  }

  void command(const std::string &line) {
    long long element = 0, ddi = 0;
    Client *c = any_client();
    if (json_has(line, "request_value") && json_int(line, "element", element) && json_int(line, "ddi", ddi)) {
      bool ok = c && send_request_value(c->cf, static_cast<std::uint16_t>(ddi), static_cast<std::uint16_t>(element));
      emit("\"event\":\"request_value_sent\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"element\":" +
           std::to_string(element) + ",\"ddi\":" + std::to_string(ddi));
    } else if (json_has(line, "set_value") && json_int(line, "element", element) && json_int(line, "ddi", ddi)) {
      long long value = 0;
      json_int(line, "value", value);
      bool ok = c && send_set_value(c->cf, static_cast<std::uint16_t>(ddi), static_cast<std::uint16_t>(element), static_cast<std::uint32_t>(value));
      emit("\"event\":\"set_value_sent\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"element\":" +
           std::to_string(element) + ",\"ddi\":" + std::to_string(ddi) + ",\"value\":" + std::to_string(value));
    } else if (json_has(line, "trigger")) {  // {"trigger":{"kind":"time"|"distance"|"on_change","element":n,"ddi":n,"value":v}}
      long long value = 1;
      json_int(line, "value", value);
      TriggerKind kind = line.find("\"distance\"") != std::string::npos ? TriggerKind::Distance
                         : line.find("\"on_change\"") != std::string::npos ? TriggerKind::OnChange : TriggerKind::Time;
      if (!json_int(line, "element", element)) element = -1;
      json_int(line, "ddi", ddi);
      if (c) send_trigger(*c, Trigger{kind, element, ddi, value});
      else emit("\"event\":\"trigger_sent\",\"ok\":false,\"error\":\"no client\"");
    } else if (json_has(line, "task_active")) {
      bool active = line.find("true") != std::string::npos;
      set_task_totals_active(active);
      emit("\"event\":\"task_active\",\"active\":" + std::string(active ? "true" : "false"));
    } else {
      emit("\"event\":\"error\",\"error\":\"unknown command\",\"line\":" + json_str(line));
    }
  }

 private:
  struct Client {
    std::shared_ptr<isobus::ControlFunction> cf;
    std::vector<std::uint8_t> raw;
    std::shared_ptr<isobus::DeviceDescriptorObjectPool> pool;
    std::map<std::uint16_t, std::uint16_t> element_of_object;  // DPD/DPT object id -> element number
    bool active = false;
    std::uint32_t triggers_at_ms = 0;
  };

  Client *any_client() {
    for (auto &kv : clients_) {
      if (kv.second.active) return &kv.second;
    }
    return nullptr;
  }

  void send_trigger(Client &c, const Trigger &t) {
    long long element = t.element;
    if (element < 0 && c.pool) {
      for (std::uint16_t i = 0; i < c.pool->size(); ++i) {
        auto obj = c.pool->get_object_by_index(i);
        if (obj && obj->get_object_type() == tco::ObjectTypes::DeviceProcessData &&
            std::static_pointer_cast<tco::DeviceProcessDataObject>(obj)->get_ddi() == t.ddi &&
            c.element_of_object.count(obj->get_object_id())) {
          element = c.element_of_object[obj->get_object_id()];
          break;
        }
      }
    }
    bool ok = false;
    const char *kind = t.kind == TriggerKind::Time ? "time" : t.kind == TriggerKind::Distance ? "distance" : "on_change";
    if (element >= 0) {
      const auto e = static_cast<std::uint16_t>(element);
      const auto d = static_cast<std::uint16_t>(t.ddi);
      const auto v = static_cast<std::uint32_t>(t.value);
      switch (t.kind) {
        case TriggerKind::Time: ok = send_time_interval_measurement_command(c.cf, d, e, v); break;
        case TriggerKind::Distance: ok = send_distance_interval_measurement_command(c.cf, d, e, v); break;
        case TriggerKind::OnChange: ok = send_change_threshold_measurement_command(c.cf, d, e, v); break;
      }
    }
    emit("\"event\":\"trigger_sent\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"kind\":\"" + kind + "\",\"element\":" +
         std::to_string(element) + ",\"ddi\":" + std::to_string(t.ddi) + ",\"value\":" + std::to_string(t.value));
  }

  void report_ddop(const std::shared_ptr<isobus::ControlFunction> &client, Client &c) {
    std::string elements, dpd, structure, localization, designator;
    c.element_of_object.clear();
    for (std::uint16_t i = 0; i < c.pool->size(); ++i) {
      auto obj = c.pool->get_object_by_index(i);
      if (!obj || obj->get_object_type() != tco::ObjectTypes::DeviceElement) continue;
      auto det = std::static_pointer_cast<tco::DeviceElementObject>(obj);
      std::string children;
      for (std::uint16_t k = 0; k < det->get_number_child_objects(); ++k) {
        auto child = det->get_child_object_id(k);
        c.element_of_object[child] = det->get_element_number();
        children += (children.empty() ? "" : ",") + std::to_string(child);
      }
      elements += std::string(elements.empty() ? "" : ",") + "{\"object\":" + std::to_string(det->get_object_id()) +
                  ",\"number\":" + std::to_string(det->get_element_number()) + ",\"type\":" +
                  std::to_string(static_cast<int>(det->get_type())) + ",\"parent\":" + std::to_string(det->get_parent_object()) +
                  ",\"name\":" + json_str(det->get_designator()) + ",\"children\":[" + children + "]}";
    }
    std::string properties;
    for (std::uint16_t i = 0; i < c.pool->size(); ++i) {
      auto obj = c.pool->get_object_by_index(i);
      if (!obj) continue;
      const std::string element = c.element_of_object.count(obj->get_object_id())
                                      ? std::to_string(c.element_of_object[obj->get_object_id()]) : "null";
      if (obj->get_object_type() == tco::ObjectTypes::Device) {
        auto dvc = std::static_pointer_cast<tco::DeviceObject>(obj);
        structure = dvc->get_structure_label();
        auto loc = dvc->get_localization_label();
        static const char *digits = "0123456789abcdef";
        for (auto b : loc) { localization += digits[b >> 4]; localization += digits[b & 0xF]; }
        designator = dvc->get_designator();
      } else if (obj->get_object_type() == tco::ObjectTypes::DeviceProcessData) {
        auto p = std::static_pointer_cast<tco::DeviceProcessDataObject>(obj);
        dpd += std::string(dpd.empty() ? "" : ",") + "{\"object\":" + std::to_string(p->get_object_id()) + ",\"element\":" + element +
               ",\"ddi\":" + std::to_string(p->get_ddi()) + ",\"name\":" + json_str(p->get_designator()) +
               ",\"properties\":" + std::to_string(p->get_properties_bitfield()) + ",\"triggers\":" +
               std::to_string(p->get_trigger_methods_bitfield()) + ",\"presentation\":" +
               std::to_string(p->get_device_value_presentation_object_id()) + "}";
      } else if (obj->get_object_type() == tco::ObjectTypes::DeviceProperty) {
        auto p = std::static_pointer_cast<tco::DevicePropertyObject>(obj);
        properties += std::string(properties.empty() ? "" : ",") + "{\"object\":" + std::to_string(p->get_object_id()) +
                      ",\"element\":" + element + ",\"ddi\":" + std::to_string(p->get_ddi()) + ",\"name\":" +
                      json_str(p->get_designator()) + ",\"value\":" + std::to_string(p->get_value()) + "}";
      }
    }
    emit("\"event\":\"ddop\",\"ok\":true,\"address\":" + std::to_string(client->get_address()) + ",\"bytes\":" +
         std::to_string(c.raw.size()) + ",\"objects\":" + std::to_string(c.pool->size()) + ",\"device\":" + json_str(designator) +
         ",\"structure_label\":" + json_str(structure) + ",\"localization_label\":\"" + localization + "\",\"elements\":[" +
         elements + "],\"dpd\":[" + dpd + "],\"properties\":[" + properties + "]");
  }

  Options opts_;
  std::map<const isobus::ControlFunction *, Client> clients_;
};

void usage() {
  std::fprintf(stderr,
               "usage: isobus_tc_peer [--can udp_multicast:GROUP[:PORT]|socketcan:IF] [--address A] [--identity N]\n"
               "                      [--time-trigger [ELEM:]DDI:MS]... [--distance-trigger [ELEM:]DDI:MM]...\n"
               "                      [--on-change [ELEM:]DDI[:THRESHOLD]]... [--log-level L]\n");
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
    Trigger t{};
    if (a == "--can") opts.can = next();
    else if (a == "--address") { if (!parse_number(next(), opts.address)) { usage(); return 2; } }
    else if (a == "--identity") { if (!parse_number(next(), opts.identity)) { usage(); return 2; } }
    else if (a == "--log-level") opts.log_level = next();
    else if (a == "--time-trigger" && parse_trigger(next(), TriggerKind::Time, t)) opts.triggers.push_back(t);
    else if (a == "--distance-trigger" && parse_trigger(next(), TriggerKind::Distance, t)) opts.triggers.push_back(t);
    else if (a == "--on-change" && parse_trigger(next(), TriggerKind::OnChange, t)) opts.triggers.push_back(t);
    else { usage(); return 2; }
  }
  int exit_code = 0;
  auto cf = start_peer(opts.can, opts.log_level,
                       {false, 0, isobus::NAME::Function::TaskController, opts.identity}, opts.address,
                       exit_code);
  if (!cf) return exit_code;
  auto server = std::make_shared<PeerTcServer>(cf, opts);
  server->get_language_command_interface().set_language_code("en");
  server->get_language_command_interface().set_country_code("US");

  StdinCommands commands;
  commands.start();
  bool claimed = false;
  auto handle = isobus::CANHardwareInterface::get_periodic_update_event_dispatcher().add_listener([&]() {
    if (!claimed && cf->get_address_valid()) {
      claimed = true;
      char buf[20];
      std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(cf->get_NAME().get_full_name()));
      emit("\"event\":\"address_claimed\",\"address\":" + std::to_string(cf->get_address()) + ",\"name\":\"" + buf + "\"");
      // Only now: the language command interface inside registers its request responder only if
      // the control function's PGN request protocol exists (made in the network manager's first
      // update); earlier, a client's language request goes unanswered and it waits 6 s.
      server->initialize();
    }
    if (!claimed) return;
    server->tick();
    std::string line;
    while (commands.pop(line)) server->command(line);
  });
  emit("\"event\":\"started\",\"peer\":\"tc\",\"can\":" + json_str(opts.can) + ",\"version\":4");
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  isobus::CANHardwareInterface::get_periodic_update_event_dispatcher().remove_listener(handle);
  server->terminate();
  emit("\"event\":\"stopped\"");
  stop_can();
  std::_Exit(0);
}
