#include "bus/channel_spec.h"

#include <arpa/inet.h>
#include <net/if.h>

#include "bus/socketcan_port.h"
#include "bus/udp_multicast_port.h"

namespace fg::bus {
namespace {

constexpr std::string_view kSocketCanPrefix = "socketcan:";
constexpr std::string_view kUdpPrefix = "udp_multicast:";

std::string quoted(std::string_view s) {
  std::string q = "'";
  q.append(s);
  q += '\'';
  return q;
}

bool parse_interface(std::string_view name, ChannelSpec& out, std::string& error) {
  if (name.empty()) {
    error = "socketcan: missing interface name (expected e.g. 'socketcan:can0')";
    return false;
  }
  if (name.size() >= IFNAMSIZ) {
    error = "socketcan: interface name " + quoted(name) + " is too long (at most " +
            std::to_string(IFNAMSIZ - 1) + " characters)";
    return false;
  }
  for (const char c : name) {
    if (c == '/' || c == ':' || c == ',' || c == ' ' || c == '\t' || c == '\n' ||
        static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7F) {
      error = "socketcan: interface name " + quoted(name) +
              " contains a character that is not allowed (no '/', ':', ',', spaces or "
              "control characters)";
      return false;
    }
  }
  out.interface.assign(name);
  return true;
}

bool parse_port(std::string_view text, std::uint16_t& port, std::string& error) {
  if (text.empty() || text.size() > 5) {
    error = "udp_multicast: port " + quoted(text) + " is not a number in 1..65535";
    return false;
  }
  std::uint32_t value = 0;
  for (const char c : text) {
    if (c < '0' || c > '9') {
      error = "udp_multicast: port " + quoted(text) + " is not a number in 1..65535";
      return false;
    }
    value = value * 10u + static_cast<std::uint32_t>(c - '0');
  }
  if (value == 0 || value > 65535u) {
    error = "udp_multicast: port " + quoted(text) + " is not a number in 1..65535";
    return false;
  }
  port = static_cast<std::uint16_t>(value);
  return true;
}

bool parse_group(std::string_view target, ChannelSpec& out, std::string& error) {
  if (target.empty()) {
    error =
        "udp_multicast: missing group address (expected e.g. 'udp_multicast:239.74.163.2' "
        "or 'udp_multicast:239.74.163.2:43113')";
    return false;
  }
  const std::size_t first_colon = target.find(':');
  if (first_colon != std::string_view::npos &&
      target.find(':', first_colon + 1) != std::string_view::npos) {
    error = "udp_multicast: group " + quoted(target) +
            " looks like IPv6; only IPv4 groups in 224.0.0.0/4 are supported "
            "(e.g. 239.74.163.2)";
    return false;
  }
  std::string_view address = target.substr(0, first_colon);
  out.port = kUdpMulticastDefaultPort;
  if (first_colon != std::string_view::npos &&
      !parse_port(target.substr(first_colon + 1), out.port, error)) {
    return false;
  }
  const std::string address_z(address);  // inet_pton wants a terminated string.
  in_addr addr{};
  if (inet_pton(AF_INET, address_z.c_str(), &addr) != 1) {
    error = "udp_multicast: group " + quoted(address) +
            " is not a dotted-quad IPv4 address (expected e.g. 239.74.163.2)";
    return false;
  }
  const std::uint32_t host = ntohl(addr.s_addr);
  if ((host & 0xF0000000u) != 0xE0000000u) {
    error = "udp_multicast: group " + quoted(address) +
            " is not a multicast address (allowed: 224.0.0.0 .. 239.255.255.255)";
    return false;
  }
  out.group_ipv4 = host;
  return true;
}

}  // namespace

bool parse_channel_spec(std::string_view text, ChannelSpec& out, std::string& error) {
  out = ChannelSpec{};
  const std::size_t comma = text.find(',');
  std::string_view head = text.substr(0, comma);
  std::string_view options =
      comma == std::string_view::npos ? std::string_view{} : text.substr(comma + 1);
  if (head.substr(0, kSocketCanPrefix.size()) == kSocketCanPrefix) {
    out.backend = Backend::kSocketCan;
    if (!parse_interface(head.substr(kSocketCanPrefix.size()), out, error)) return false;
  } else if (head.substr(0, kUdpPrefix.size()) == kUdpPrefix) {
    out.backend = Backend::kUdpMulticast;
    out.fd = true;
    if (!parse_group(head.substr(kUdpPrefix.size()), out, error)) return false;
  } else {
    error = "channel " + quoted(text) +
            ": unknown backend (allowed: 'socketcan:IFNAME[,fd]', "
            "'udp_multicast:IPV4_GROUP[:PORT]')";
    return false;
  }
  if (comma == std::string_view::npos) return true;
  // Options: a comma-separated list; only "fd" exists.
  while (true) {
    const std::size_t next = options.find(',');
    const std::string_view option = options.substr(0, next);
    if (option == "fd") {
      out.fd = true;
    } else {
      error = "channel " + quoted(text) + ": unknown option " + quoted(option) + " (allowed: 'fd')";
      return false;
    }
    if (next == std::string_view::npos) break;
    options = options.substr(next + 1);
  }
  return true;
}

std::string to_string(const ChannelSpec& spec) {
  if (spec.backend == Backend::kSocketCan) {
    return "socketcan:" + spec.interface + (spec.fd ? ",fd" : "");
  }
  in_addr addr{};
  addr.s_addr = htonl(spec.group_ipv4);
  char buf[INET_ADDRSTRLEN] = {};
  inet_ntop(AF_INET, &addr, buf, sizeof buf);
  std::string s = "udp_multicast:";
  s += buf;
  if (spec.port != kUdpMulticastDefaultPort) s += ":" + std::to_string(spec.port);
  return s;
}

std::unique_ptr<CanPort> open_can_port(const ChannelSpec& spec, const CanFilter* filters,
                                       std::size_t filter_count, const core::Clock& clock,
                                       std::string& error) {
  if (spec.backend == Backend::kSocketCan) {
    return SocketCanPort::open(spec.interface.c_str(), spec.fd, filters, filter_count, clock,
                               error);
  }
  return UdpMulticastPort::open(spec.group_ipv4, spec.port, filters, filter_count, clock, error);
}

}  // namespace fg::bus
