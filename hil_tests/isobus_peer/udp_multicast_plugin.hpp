// AgIsoStack++ CAN hardware plugin on python-can's udp_multicast wire, built on fieldgrid's own
// fg::bus::UdpMulticastPort (firmware/bus): one msgpack datagram per frame, loopback only
// (IP_MULTICAST_IF 127.0.0.1, TTL 0), our own multicast echoes dropped by the port (it knows its
// send socket's source port), so AgIsoStack++ sees the bus as it would see SocketCAN, where a
// socket does not receive its own frames. Frames longer than 8 bytes (CAN FD) are not ISOBUS
// and are skipped on receive.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "bus/udp_multicast_port.h"
#include "core/clock.h"
#include "isobus/hardware_integration/can_hardware_plugin.hpp"

namespace fg::isobus_peer {

class UdpMulticastPlugin final : public isobus::CANHardwarePlugin {
 public:
  /// `group` dotted IPv4 in 224.0.0.0/4, `port` the UDP port (python-can: 43113).
  UdpMulticastPlugin(std::string group, std::uint16_t port);
  ~UdpMulticastPlugin() override;

  std::string get_name() const override;
  bool get_is_valid() const override;
  void close() override;
  void open() override;
  /// Waits up to 100 ms for a frame (as AgIsoStack++'s SocketCAN plugin does).
  bool read_frame(isobus::CANMessageFrame &canFrame) override;
  bool write_frame(const isobus::CANMessageFrame &canFrame) override;

  const std::string &error() const { return error_; }

 private:
  std::string group_;
  std::uint16_t port_;
  fg::core::SteadyClock clock_;
  std::unique_ptr<fg::bus::UdpMulticastPort> port_impl_;
  std::string error_;
};

}  // namespace fg::isobus_peer
