// isobus_client_peer: AgIsoStack++'s own VT client and TC client on one working set master, the
// counterpart the self-tests (hil_tests/isobus/test_peers.py) use to prove that the VT and TC
// server peers work before fieldgrid has its own clients. It uploads a small hand-built object
// pool (8 objects) and a small DDOP built with AgIsoStack++'s DeviceDescriptorObjectPool API.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <map>
#include <thread>
#include <vector>

#include "isobus/hardware_integration/can_hardware_interface.hpp"
#include "isobus/isobus/can_network_manager.hpp"
#include "isobus/isobus/can_partnered_control_function.hpp"
#include "isobus/isobus/isobus_device_descriptor_object_pool.hpp"
#include "isobus/isobus/isobus_standard_data_description_indices.hpp"
#include "isobus/isobus/isobus_task_controller_client.hpp"
#include "isobus/isobus/isobus_virtual_terminal_client.hpp"
#include "peer_common.hpp"

using namespace fg::isobus_peer;
namespace tco = isobus::task_controller_object;

namespace {

// ---- the object pool (ISO 11783-6 binary, little endian) ----
constexpr std::uint16_t kWorkingSet = 0, kDataMask = 1000, kSoftKeyMask = 2000, kOutputNumber = 2100,
                        kKey1 = 3001, kKey2 = 3002, kFont = 4000, kNumberVariable = 5000;

void put16(std::vector<std::uint8_t> &v, std::uint16_t x) {
  v.push_back(static_cast<std::uint8_t>(x & 0xFF));
  v.push_back(static_cast<std::uint8_t>(x >> 8));
}
void put32(std::vector<std::uint8_t> &v, std::uint32_t x) {
  for (int i = 0; i < 4; ++i) v.push_back(static_cast<std::uint8_t>(x >> (8 * i)));
}
void header(std::vector<std::uint8_t> &v, std::uint16_t id, std::uint8_t type) {
  put16(v, id);
  v.push_back(type);
}

std::vector<std::uint8_t> build_pool(std::uint32_t initial_value) {
  std::vector<std::uint8_t> p;
  header(p, kWorkingSet, 0);  // Working Set: bg, selectable, active mask, 1 child, 0 macros, 0 languages
  p.push_back(1);
  p.push_back(1);
  put16(p, kDataMask);
  p.push_back(1);
  p.push_back(0);
  p.push_back(0);
  put16(p, kOutputNumber);
  put16(p, 0);
  put16(p, 0);
  header(p, kDataMask, 1);  // Data Mask: bg, soft key mask, 1 child, 0 macros
  p.push_back(0);
  put16(p, kSoftKeyMask);
  p.push_back(1);
  p.push_back(0);
  put16(p, kOutputNumber);
  put16(p, 10);
  put16(p, 10);
  header(p, kSoftKeyMask, 4);  // Soft Key Mask: bg, 2 keys, 0 macros
  p.push_back(0);
  p.push_back(2);
  p.push_back(0);
  put16(p, kKey1);
  put16(p, kKey2);
  for (auto [id, code] : {std::pair<std::uint16_t, std::uint8_t>{kKey1, 1}, {kKey2, 2}}) {
    header(p, id, 5);  // Key: bg, key code, 0 children, 0 macros
    p.push_back(0);
    p.push_back(code);
    p.push_back(0);
    p.push_back(0);
  }
  header(p, kOutputNumber, 12);  // Output Number
  put16(p, 200);
  put16(p, 40);
  p.push_back(0);  // background
  put16(p, kFont);
  p.push_back(0);  // options
  put16(p, kNumberVariable);
  put32(p, 0);  // value (the variable is used)
  put32(p, 0);  // offset
  float scale = 1.0f;
  std::uint32_t scale_bits = 0;
  std::memcpy(&scale_bits, &scale, 4);
  put32(p, scale_bits);
  p.push_back(0);  // decimals
  p.push_back(0);  // format
  p.push_back(0);  // justification
  p.push_back(0);  // macros
  header(p, kFont, 23);  // Font Attributes: colour, size, type, style, 0 macros
  p.push_back(1);
  p.push_back(3);
  p.push_back(0);
  p.push_back(0);
  p.push_back(0);
  header(p, kNumberVariable, 21);  // Number Variable
  put32(p, initial_value);
  return p;
}

// ---- the DDOP ----
std::shared_ptr<isobus::DeviceDescriptorObjectPool> build_ddop(std::uint64_t name) {
  auto ddop = std::make_shared<isobus::DeviceDescriptorObjectPool>();
  using DPD = tco::DeviceProcessDataObject;
  const auto settable = static_cast<std::uint8_t>(DPD::PropertiesBit::MemberOfDefaultSet) |
                        static_cast<std::uint8_t>(DPD::PropertiesBit::Settable);
  const auto triggers = static_cast<std::uint8_t>(DPD::AvailableTriggerMethods::TimeInterval) |
                        static_cast<std::uint8_t>(DPD::AvailableTriggerMethods::DistanceInterval) |
                        static_cast<std::uint8_t>(DPD::AvailableTriggerMethods::OnChange);
  bool ok = ddop->add_device("FG test implement", "1.0.0", "123", "FGTST01", {'e', 'n', 0x50, 0x00, 0x55, 0x55, 0xFF}, {}, name);
  ok = ok && ddop->add_device_element("Sprayer", 0, 0, tco::DeviceElementObject::Type::Device, 1);
  ok = ok && ddop->add_device_process_data("Actual Work State", 141, 0xFFFF, settable, triggers, 2);
  ok = ok && ddop->add_device_process_data("Actual Working Width", 67, 10, settable, triggers, 3);
  ok = ok && ddop->add_device_value_presentation("m", 0, 0.001f, 1, 10);
  ok = ok && ddop->add_device_element("Boom", 1, 1, tco::DeviceElementObject::Type::Function, 4);
  ok = ok && ddop->add_device_property("Offset X", -500, 134, 0xFFFF, 5);
  if (!ok) return nullptr;
  auto device_element = std::static_pointer_cast<tco::DeviceElementObject>(ddop->get_object_by_id(1));
  device_element->add_reference_to_child_object(2);
  device_element->add_reference_to_child_object(3);
  std::static_pointer_cast<tco::DeviceElementObject>(ddop->get_object_by_id(4))->add_reference_to_child_object(5);
  return ddop;
}

struct Options {
  std::string can = "udp_multicast:239.74.163.2";
  long long address = 0x81;
  long long identity = 0x1F81;
  std::string log_level = "info";
  std::string version_label;  // empty: upload every time
  bool vt = true, tc = true;
  bool truncated_pool = false;  // --truncated-pool: the last object cut short (a parse error)
  long long initial_value = 7;
  std::vector<std::pair<long long, long long>> numeric;  // sent once connected
  std::map<std::uint32_t, std::int32_t> tc_values = {{141, 1}, {67, 6000}};
};

Options g_opts;

bool on_request_value(std::uint16_t element, std::uint16_t ddi, std::int32_t &value, void *) {
  auto it = g_opts.tc_values.find(ddi);
  value = it == g_opts.tc_values.end() ? 0 : it->second;
  emit("\"event\":\"tc_value_requested\",\"element\":" + std::to_string(element) + ",\"ddi\":" + std::to_string(ddi) +
       ",\"value\":" + std::to_string(value));
  return true;
}

bool on_value_command(std::uint16_t element, std::uint16_t ddi, std::int32_t value, void *) {
  g_opts.tc_values[ddi] = value;
  emit("\"event\":\"tc_value_command\",\"element\":" + std::to_string(element) + ",\"ddi\":" + std::to_string(ddi) +
       ",\"value\":" + std::to_string(value));
  return true;
}

void usage() {
  std::fprintf(stderr,
               "usage: isobus_client_peer [--can CHANNEL] [--address A] [--identity N] [--version-label L]\n"
               "                          [--no-vt] [--no-tc] [--truncated-pool] [--initial-value V] [--numeric OBJECT:VALUE]...\n"
               "                          [--tc-value DDI:VALUE]... [--log-level L]\n");
}

}  // namespace

int main(int argc, char **argv) {
  Options &opts = g_opts;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) { usage(); std::exit(2); }
      return argv[++i];
    };
    auto pair = [&](std::pair<long long, long long> &out) {
      std::string s = next();
      auto c = s.find(':');
      return c != std::string::npos && parse_number(s.substr(0, c), out.first) && parse_number(s.substr(c + 1), out.second);
    };
    std::pair<long long, long long> pv;
    if (a == "--can") opts.can = next();
    else if (a == "--address") { if (!parse_number(next(), opts.address)) { usage(); return 2; } }
    else if (a == "--identity") { if (!parse_number(next(), opts.identity)) { usage(); return 2; } }
    else if (a == "--initial-value") { if (!parse_number(next(), opts.initial_value)) { usage(); return 2; } }
    else if (a == "--version-label") opts.version_label = next();
    else if (a == "--log-level") opts.log_level = next();
    else if (a == "--no-vt") opts.vt = false;
    else if (a == "--no-tc") opts.tc = false;
    else if (a == "--truncated-pool") opts.truncated_pool = true;
    else if (a == "--numeric" && pair(pv)) opts.numeric.push_back(pv);
    else if (a == "--tc-value" && pair(pv)) opts.tc_values[static_cast<std::uint32_t>(pv.first)] = static_cast<std::int32_t>(pv.second);
    else { usage(); return 2; }
  }
  int exit_code = 0;
  auto cf = start_peer(opts.can, opts.log_level,
                       {true, 6 /* sprayers */, isobus::NAME::Function::RateControl, opts.identity},
                       opts.address,
                       exit_code);
  if (!cf) return exit_code;

  auto pool = build_pool(static_cast<std::uint32_t>(opts.initial_value));
  if (opts.truncated_pool) pool.resize(pool.size() - 2);
  std::shared_ptr<isobus::VirtualTerminalClient> vt;
  std::shared_ptr<isobus::TaskControllerClient> tc;
  std::shared_ptr<isobus::PartneredControlFunction> vt_partner, tc_partner;
  if (opts.vt) {
    vt_partner = isobus::CANNetworkManager::CANNetwork.create_partnered_control_function(
        0, {isobus::NAMEFilter(isobus::NAME::NAMEParameters::FunctionCode, static_cast<std::uint8_t>(isobus::NAME::Function::VirtualTerminal))});
    vt = std::make_shared<isobus::VirtualTerminalClient>(vt_partner, cf);
    vt->set_object_pool(0, pool.data(), static_cast<std::uint32_t>(pool.size()), opts.version_label);
    vt->get_vt_soft_key_event_dispatcher().add_listener([](const isobus::VirtualTerminalClient::VTKeyEvent &e) {
      emit("\"event\":\"soft_key\",\"object\":" + std::to_string(e.objectID) + ",\"parent\":" + std::to_string(e.parentObjectID) +
           ",\"key_number\":" + std::to_string(e.keyNumber) + ",\"activation\":" + std::to_string(static_cast<int>(e.keyEvent)));
    });
    vt->get_vt_button_event_dispatcher().add_listener([](const isobus::VirtualTerminalClient::VTKeyEvent &e) {
      emit("\"event\":\"button\",\"object\":" + std::to_string(e.objectID) + ",\"parent\":" + std::to_string(e.parentObjectID) +
           ",\"key_number\":" + std::to_string(e.keyNumber) + ",\"activation\":" + std::to_string(static_cast<int>(e.keyEvent)));
    });
    vt->get_vt_change_numeric_value_event_dispatcher().add_listener([](const isobus::VirtualTerminalClient::VTChangeNumericValueEvent &e) {
      emit("\"event\":\"vt_change_numeric_value\",\"object\":" + std::to_string(e.objectID) + ",\"value\":" + std::to_string(e.value));
    });
    vt->initialize(true);
  }
  if (opts.tc) {
    tc_partner = isobus::CANNetworkManager::CANNetwork.create_partnered_control_function(
        0, {isobus::NAMEFilter(isobus::NAME::NAMEParameters::FunctionCode, static_cast<std::uint8_t>(isobus::NAME::Function::TaskController))});
    tc = std::make_shared<isobus::TaskControllerClient>(tc_partner, cf, vt_partner);
    auto ddop = build_ddop(cf->get_NAME().get_full_name());
    if (!ddop) { std::fprintf(stderr, "cannot build the DDOP\n"); return 1; }
    tc->add_request_value_callback(on_request_value, nullptr);
    tc->add_value_command_callback(on_value_command, nullptr);
    tc->configure(ddop, 1, 1, 1, true, false, false, false, true);
    tc->initialize(true);
  }

  StdinCommands commands;
  commands.start();
  emit("\"event\":\"started\",\"peer\":\"client\",\"can\":" + json_str(opts.can) + ",\"pool_objects\":8,\"pool_bytes\":" +
       std::to_string(pool.size()));
  bool vt_connected = false, tc_connected = false, claimed = false;
  while (!g_stop) {
    if (!claimed && cf->get_address_valid()) {
      claimed = true;
      emit("\"event\":\"address_claimed\",\"address\":" + std::to_string(cf->get_address()));
    }
    if (vt && vt->get_is_connected() != vt_connected) {
      vt_connected = vt->get_is_connected();
      emit(std::string("\"event\":\"vt_") + (vt_connected ? "connected" : "disconnected") + "\"");
      if (vt_connected) {
        for (auto [object, value] : opts.numeric) {
          bool ok = vt->send_change_numeric_value(static_cast<std::uint16_t>(object), static_cast<std::uint32_t>(value));
          emit("\"event\":\"change_numeric_value_sent\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"object\":" +
               std::to_string(object) + ",\"value\":" + std::to_string(value));
        }
      }
    }
    if (tc && tc->get_is_connected() != tc_connected) {
      tc_connected = tc->get_is_connected();
      emit(std::string("\"event\":\"tc_") + (tc_connected ? "connected" : "disconnected") + "\"");
    }
    std::string line;
    while (commands.pop(line)) {
      long long object = 0, value = 0, ddi = 0;
      if (json_has(line, "change_numeric_value") && json_int(line, "object", object) && json_int(line, "value", value)) {
        bool ok = vt && vt->send_change_numeric_value(static_cast<std::uint16_t>(object), static_cast<std::uint32_t>(value));
        emit("\"event\":\"change_numeric_value_sent\",\"ok\":" + std::string(ok ? "true" : "false") + ",\"object\":" +
             std::to_string(object) + ",\"value\":" + std::to_string(value));
      } else if (json_has(line, "tc_value") && json_int(line, "ddi", ddi) && json_int(line, "value", value)) {
        long long element = 0;
        json_int(line, "element", element);
        opts.tc_values[static_cast<std::uint32_t>(ddi)] = static_cast<std::int32_t>(value);
        if (tc) tc->on_value_changed_trigger(static_cast<std::uint16_t>(element), static_cast<std::uint16_t>(ddi));
        emit("\"event\":\"tc_value_set\",\"element\":" + std::to_string(element) + ",\"ddi\":" + std::to_string(ddi) +
             ",\"value\":" + std::to_string(value));
      } else if (json_int(line, "distance", value)) {  // {"distance": mm}: the implement's travelled distance
        if (tc) tc->set_distance(static_cast<std::uint32_t>(value));
        emit("\"event\":\"distance_set\",\"ok\":" + std::string(tc ? "true" : "false") + ",\"distance\":" + std::to_string(value));
      } else {
        emit("\"event\":\"error\",\"error\":\"unknown command\",\"line\":" + json_str(line));
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (tc) tc->terminate();
  if (vt) vt->terminate();
  emit("\"event\":\"stopped\"");
  stop_can();
  std::_Exit(0);
}
