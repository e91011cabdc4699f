// udp_multicast backend: python-can 4.6.1's `udp_multicast` bus over IPv4, loopback only.
//
// Wire format: one datagram per frame, see msgpack_frame.h. Peers: python-can buses
// (`can.Bus(interface="udp_multicast", channel="239.74.163.2")`) and other UdpMulticastPorts
// on the same group and port.
//
// Sockets (both non-blocking, close-on-exec):
// - receive: SO_REUSEADDR + SO_REUSEPORT, bound to GROUP:PORT (so it only gets datagrams sent
//   to its own group), IP_ADD_MEMBERSHIP on the loopback interface (127.0.0.1),
//   IP_MULTICAST_ALL 0, SO_RXQ_OVFL (kernel drop count -> rx_overflow; the kernel attaches the
//   count to the next datagram it queues after the drops, so they show when that one is read).
// - send: bound to 127.0.0.1:0 (an ephemeral port, never PORT itself), IP_MULTICAST_IF
//   127.0.0.1, IP_MULTICAST_TTL 0, IP_MULTICAST_LOOP 1: datagrams cannot leave the host even
//   outside a network namespace. (Still: run multi-process tests in a lo-only namespace.)
//
// Receive path: datagrams from our own send socket's address:port are our multicast echo and
// are dropped (rx_own_echo); python-can peers send from PORT, so theirs pass. Undecodable
// datagrams, remote and error frames: rx_malformed. Software acceptance filters: rx_filtered.
// Frames are stamped with the `core::Clock` given at open() when read.
//
// Send path: frames are encoded exactly as python-can encodes them; classic frames carry
// is_fd false. The timestamp field is the clock's time in seconds (python-can receivers
// replace it with their own receive time). fd_capable() is true.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "core/clock.h"

namespace fg::bus {

/// True if `filters[0..count)` is empty or any filter matches `frame` (CanFilter semantics).
/// Linear in `count`, no allocation.
bool passes_filters(const CanFrame& frame, const CanFilter* filters, std::size_t count);

class UdpMulticastPort final : public CanPort {
 public:
  static constexpr std::size_t kMaxFilters = 64;
  /// receive() discards at most this many unusable datagrams per call (bounded work).
  static constexpr int kMaxDiscardsPerReceive = 16;
  /// Receive buffer: larger datagrams are truncated by the kernel and counted rx_malformed.
  static constexpr std::size_t kRxBufferSize = 512;

  /// Opens a port on `group_ipv4` (host byte order, must be in 224.0.0.0/4) and `port`.
  /// Returns nullptr and sets `error` ("udp_multicast: 239.74.163.2:43113: <step>: <strerror>")
  /// on failure. Start-up only: allocates the port and the error text.
  static std::unique_ptr<UdpMulticastPort> open(std::uint32_t group_ipv4, std::uint16_t port,
                                                const CanFilter* filters, std::size_t filter_count,
                                                const core::Clock& clock, std::string& error);

  ~UdpMulticastPort() override;
  UdpMulticastPort(const UdpMulticastPort&) = delete;
  UdpMulticastPort& operator=(const UdpMulticastPort&) = delete;

  /// One recvmsg() per examined datagram, at most kMaxDiscardsPerReceive+1 per call; decode is
  /// linear in the datagram size, filters linear in their count. No allocation. Returns false
  /// when nothing is pending or after discarding that many (the fd then stays readable).
  bool receive(CanFrame& out) override;
  /// Encodes into a stack buffer and does one non-blocking sendto(). Invalid frames and OS
  /// refusals (EAGAIN, ENOBUFS, ...) count tx_failed. No allocation.
  bool send(const CanFrame& frame) override;
  /// The receive socket. Accessors: constant time, no allocation.
  int fd() const override { return rx_fd_; }
  const PortCounters& counters() const override { return counters_; }
  bool fd_capable() const override { return true; }

  /// Local port (host byte order) of our send socket, whose address is 127.0.0.1: the source
  /// of our datagrams. Constant time.
  std::uint16_t source_port() const { return tx_port_; }

 private:
  explicit UdpMulticastPort(const core::Clock& clock) : clock_(clock) {}

  int rx_fd_ = -1;
  int tx_fd_ = -1;
  std::uint32_t group_ipv4_ = 0;  // host byte order
  std::uint16_t port_ = 0;
  std::uint16_t tx_port_ = 0;  // host byte order; source address is 127.0.0.1
  const core::Clock& clock_;
  std::uint32_t last_drops_ = 0;
  std::size_t filter_count_ = 0;
  std::array<CanFilter, kMaxFilters> filters_{};
  std::array<std::uint8_t, kRxBufferSize> rx_buf_{};
  PortCounters counters_;
};

}  // namespace fg::bus
