#include "peer_common.hpp"

#include <signal.h>
#include <time.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <thread>

#include "isobus/hardware_integration/can_hardware_interface.hpp"
#include "isobus/hardware_integration/socket_can_interface.hpp"
#include "isobus/isobus/can_network_manager.hpp"
#include "isobus/isobus/can_stack_logger.hpp"
#include "udp_multicast_plugin.hpp"

namespace fg::isobus_peer {

std::atomic<bool> g_stop{false};

double mono_s() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

std::string json_str(const std::string &s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (c < 0x20 || c >= 0x7F) {  // keep the line ASCII: ISO 8859-1 designators as \u00XX
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  return out + "\"";
}

namespace {
std::mutex g_out_mutex;
}

void emit(const std::string &body) {
  char t[32];
  std::snprintf(t, sizeof t, "%.6f", mono_s());
  std::lock_guard<std::mutex> lock(g_out_mutex);
  std::string line = "{" + body + ",\"t\":" + t + "}\n";
  std::fwrite(line.data(), 1, line.size(), stdout);
  std::fflush(stdout);
}

bool json_has(const std::string &line, const std::string &key) {
  return line.find("\"" + key + "\"") != std::string::npos;
}

bool json_int(const std::string &line, const std::string &key, long long &out) {
  auto pos = line.find("\"" + key + "\"");
  if (pos == std::string::npos) return false;
  pos = line.find(':', pos + key.size() + 2);
  if (pos == std::string::npos) return false;
  ++pos;
  while (pos < line.size() && (line[pos] == ' ' || line[pos] == '\t')) ++pos;
  const char *begin = line.c_str() + pos;
  char *end = nullptr;
  long long v = std::strtoll(begin, &end, 0);
  if (end == begin) return false;
  out = v;
  return true;
}

void StdinCommands::start() {
  std::thread([this] {
    std::string line;
    while (std::getline(std::cin, line)) {
      if (line.empty()) continue;
      std::lock_guard<std::mutex> lock(mutex_);
      lines_.push_back(line);
    }
    eof_ = true;
  }).detach();
}

bool StdinCommands::pop(std::string &line) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (lines_.empty()) return false;
  line = std::move(lines_.front());
  lines_.pop_front();
  return true;
}

bool parse_number(const std::string &text, long long &out) {
  if (text.empty()) return false;
  char *end = nullptr;
  out = std::strtoll(text.c_str(), &end, 0);
  return end != nullptr && *end == '\0';
}

std::shared_ptr<isobus::CANHardwarePlugin> make_plugin(const std::string &channel, std::string &error) {
  auto colon = channel.find(':');
  std::string backend = channel.substr(0, colon);
  std::string target = colon == std::string::npos ? "" : channel.substr(colon + 1);
  target = target.substr(0, target.find(','));  // options such as ",fd" are ignored
  if (backend == "udp_multicast") {
    std::string group = target.empty() ? "239.74.163.2" : target;
    long long port = 43113;
    auto pc = group.find(':');
    if (pc != std::string::npos) {
      if (!parse_number(group.substr(pc + 1), port) || port < 1 || port > 65535) {
        error = "bad udp_multicast port in " + channel;
        return nullptr;
      }
      group = group.substr(0, pc);
    }
    return std::make_shared<UdpMulticastPlugin>(group, static_cast<std::uint16_t>(port));
  }
  if (backend == "socketcan" && !target.empty()) {
    return std::make_shared<isobus::SocketCANInterface>(target);
  }
  error = "unknown --can channel '" + channel + "' (udp_multicast:GROUP[:PORT] or socketcan:IF)";
  return nullptr;
}

namespace {
class StderrLogger : public isobus::CANStackLogger {
 public:
  void sink_CAN_stack_log(LoggingLevel level, const std::string &text) override {
    static const char *names[] = {"debug", "info", "warning", "error", "critical"};
    std::fprintf(stderr, "[agisostack %s] %s\n", names[static_cast<int>(level)], text.c_str());
  }
};
StderrLogger g_logger;
}  // namespace

bool start_can(const std::shared_ptr<isobus::CANHardwarePlugin> &plugin, const std::string &log_level) {
  using L = isobus::CANStackLogger::LoggingLevel;
  isobus::CANStackLogger::set_can_stack_logger_sink(&g_logger);
  L level = L::Info;
  if (log_level == "debug") level = L::Debug;
  if (log_level == "warning") level = L::Warning;
  if (log_level == "error") level = L::Error;
  isobus::CANStackLogger::set_log_level(level);
  isobus::CANHardwareInterface::set_number_of_can_channels(1);
  isobus::CANHardwareInterface::assign_can_channel_frame_handler(0, plugin);
  if (!isobus::CANHardwareInterface::start() || !plugin->get_is_valid()) {
    std::fprintf(stderr, "cannot open CAN channel %s\n", plugin->get_name().c_str());
    return false;
  }
  return true;
}

void stop_can() { isobus::CANHardwareInterface::stop(); }

std::shared_ptr<isobus::InternalControlFunction> start_peer(const std::string &channel,
                                                            const std::string &log_level,
                                                            const PeerName &name,
                                                            long long address, int &exit_code) {
  install_signal_handlers();
  std::string error;
  auto plugin = make_plugin(channel, error);
  if (!plugin) {
    std::fprintf(stderr, "%s\n", error.c_str());
    exit_code = 2;
    return nullptr;
  }
  if (!start_can(plugin, log_level)) {
    exit_code = 1;
    return nullptr;
  }
  isobus::NAME n(0);
  n.set_arbitrary_address_capable(name.arbitrary_address_capable);
  n.set_industry_group(2);
  n.set_device_class(name.device_class);
  n.set_function_code(static_cast<std::uint8_t>(name.function));
  n.set_identity_number(static_cast<std::uint32_t>(name.identity));
  n.set_ecu_instance(0);
  n.set_function_instance(0);
  n.set_device_class_instance(0);
  n.set_manufacturer_code(1407);
  return isobus::CANNetworkManager::CANNetwork.create_internal_control_function(
      n, 0, static_cast<std::uint8_t>(address));
}

namespace {
void on_signal(int) { g_stop = true; }
}  // namespace

void install_signal_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
}

}  // namespace fg::isobus_peer
