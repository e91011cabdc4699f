#include "udp_multicast_plugin.hpp"

#include <arpa/inet.h>
#include <poll.h>

#include <cstdio>
#include <cstring>

#include "bus/can_frame.h"

namespace fg::isobus_peer {

UdpMulticastPlugin::UdpMulticastPlugin(std::string group, std::uint16_t port)
    : group_(std::move(group)), port_(port) {}

UdpMulticastPlugin::~UdpMulticastPlugin() { close(); }

std::string UdpMulticastPlugin::get_name() const {
  return "fieldgrid udp_multicast " + group_ + ":" + std::to_string(port_);
}

bool UdpMulticastPlugin::get_is_valid() const { return port_impl_ != nullptr; }

void UdpMulticastPlugin::close() { port_impl_.reset(); }

void UdpMulticastPlugin::open() {
  if (port_impl_) return;
  in_addr addr{};
  if (inet_pton(AF_INET, group_.c_str(), &addr) != 1) {
    error_ = "udp_multicast: not an IPv4 group: " + group_;
    std::fprintf(stderr, "%s\n", error_.c_str());
    return;
  }
  port_impl_ = fg::bus::UdpMulticastPort::open(ntohl(addr.s_addr), port_, nullptr, 0, clock_, error_);
  if (!port_impl_) std::fprintf(stderr, "%s\n", error_.c_str());
}

bool UdpMulticastPlugin::read_frame(isobus::CANMessageFrame &canFrame) {
  if (!port_impl_) return false;
  fg::bus::CanFrame frame;
  for (int attempt = 0; attempt < 2; ++attempt) {
    if (port_impl_->receive(frame)) {
      if (frame.len > 8) return false;  // CAN FD: not ISOBUS
      canFrame.timestamp_us = frame.timestamp_us;
      canFrame.identifier = frame.id;
      canFrame.isExtendedFrame = frame.extended;
      canFrame.dataLength = frame.len;
      canFrame.channel = 0;
      std::memset(canFrame.data, 0, sizeof(canFrame.data));
      std::memcpy(canFrame.data, frame.data.data(), frame.len);
      return true;
    }
    if (attempt == 0) {
      pollfd pfd{port_impl_->fd(), POLLIN, 0};
      if (poll(&pfd, 1, 100) != 1) return false;
    }
  }
  return false;
}

bool UdpMulticastPlugin::write_frame(const isobus::CANMessageFrame &canFrame) {
  if (!port_impl_ || canFrame.dataLength > 8) return false;
  fg::bus::CanFrame frame;
  frame.id = canFrame.identifier;
  frame.extended = canFrame.isExtendedFrame;
  frame.len = canFrame.dataLength;
  std::memcpy(frame.data.data(), canFrame.data, canFrame.dataLength);
  return port_impl_->send(frame);
}

}  // namespace fg::isobus_peer
