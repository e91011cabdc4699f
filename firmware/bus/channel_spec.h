// Channel strings in python-can's spirit, and the start-up factory that opens a CanPort for one.
//
// Grammar (no spaces, case-sensitive):
//   channel  := backend ":" target [ "," option ]*
//   backend  := "socketcan" | "udp_multicast"
//   target   := IFNAME                      (socketcan: 1..15 chars, no '/', ':', ',', space)
//             | IPV4_GROUP [ ":" PORT ]     (udp_multicast: dotted quad in 224.0.0.0/4,
//                                            PORT 1..65535, default 43113 like python-can)
//   option   := "fd"
//
// CAN FD: a socketcan channel is classic (CAN 2.0, 8-byte payloads) unless the option "fd" is
// given: "socketcan:can0,fd" sets CAN_RAW_FD_FRAMES and requires an FD interface (MTU 72).
// A udp_multicast channel always carries FD frames (python-can's default `fd=True`); "fd" is
// accepted there as a no-op so scripts can pass the same flag to every backend.
// IPv6 groups are rejected: in a network namespace holding only lo they are not delivered.
//
// Examples: "socketcan:can0", "socketcan:can1,fd", "udp_multicast:239.74.163.2",
//           "udp_multicast:239.74.163.3:43114".
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "core/clock.h"

namespace fg::bus {

inline constexpr std::uint16_t kUdpMulticastDefaultPort = 43113;

enum class Backend : std::uint8_t { kSocketCan, kUdpMulticast };

struct ChannelSpec {
  Backend backend = Backend::kSocketCan;
  std::string interface;         ///< socketcan: kernel interface name ("can0").
  std::uint32_t group_ipv4 = 0;  ///< udp_multicast: group address, host byte order.
  std::uint16_t port = kUdpMulticastDefaultPort;  ///< udp_multicast: UDP port.
  bool fd = false;  ///< Carries CAN FD frames (always true for udp_multicast).
};

/// Parses `text` into `out`. On failure returns false, leaves `out` unspecified and sets `error`
/// to a message naming the bad part and what is allowed. Start-up only: linear in the length of
/// `text`, allocates (std::string).
bool parse_channel_spec(std::string_view text, ChannelSpec& out, std::string& error);

/// Canonical text of `spec` (parses back to the same spec), for logs and health reports.
/// Start-up only: allocates.
std::string to_string(const ChannelSpec& spec);

/// Opens the backend `spec` names. `filters[0..filter_count)` are acceptance filters (a frame
/// passes if any filter matches; no filters = accept all): kernel filters on socketcan, software
/// filters on udp_multicast. The port copies the filters. `clock` stamps received frames and must
/// outlive the port. Returns nullptr and sets `error` ("socketcan: interface can0: ...",
/// "udp_multicast: 239.74.163.2:43113: ...") on failure.
/// Start-up only: allocates the port on the heap, opens sockets; the port itself does not
/// allocate afterwards.
std::unique_ptr<CanPort> open_can_port(const ChannelSpec& spec, const CanFilter* filters,
                                       std::size_t filter_count, const core::Clock& clock,
                                       std::string& error);

}  // namespace fg::bus
