#include "bus/udp_multicast_port.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "bus/msgpack_frame.h"
#include "bus/rx_time.h"

namespace fg::bus {

bool passes_filters(const CanFrame& frame, const CanFilter* filters, std::size_t count) {
  if (count == 0) return true;
  for (std::size_t i = 0; i < count; ++i) {
    const CanFilter& f = filters[i];
    if (f.extended == frame.extended && (frame.id & f.mask) == (f.id & f.mask)) return true;
  }
  return false;
}

namespace {

constexpr std::uint32_t kLoopback = 0x7F000001u;  // 127.0.0.1, host byte order

std::string endpoint_text(std::uint32_t group, std::uint16_t port) {
  in_addr a{};
  a.s_addr = htonl(group);
  char buf[INET_ADDRSTRLEN] = {};
  inet_ntop(AF_INET, &a, buf, sizeof buf);
  return std::string(buf) + ":" + std::to_string(port);
}

bool set_int(int fd, int level, int name, int value) {
  return ::setsockopt(fd, level, name, &value, sizeof value) == 0;
}

sockaddr_in make_addr(std::uint32_t host_addr, std::uint16_t port) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(host_addr);
  a.sin_port = htons(port);
  return a;
}

}  // namespace

std::unique_ptr<UdpMulticastPort> UdpMulticastPort::open(
    std::uint32_t group_ipv4, std::uint16_t port, const CanFilter* filters,
    std::size_t filter_count, const core::Clock& clock, std::string& error) {
  std::unique_ptr<UdpMulticastPort> p(new UdpMulticastPort(clock));  // dtor closes the fds
  const auto fail = [&](const char* what, int err) {
    error = "udp_multicast: " + endpoint_text(group_ipv4, port) + ": " + what;
    if (err != 0) {
      error += ": ";
      error += std::strerror(err);
    }
    return nullptr;
  };
  if ((group_ipv4 & 0xF0000000u) != 0xE0000000u) return fail("not an IPv4 multicast group", 0);
  if (port == 0) return fail("port 0 is not allowed", 0);
  if (filter_count > kMaxFilters) return fail("too many filters (at most 64)", 0);
  p->group_ipv4_ = group_ipv4;
  p->port_ = port;
  p->filter_count_ = filter_count;
  for (std::size_t i = 0; i < filter_count; ++i) p->filters_[i] = filters[i];

  // Receive socket: joined on loopback, bound to the group so it sees only its own group.
  p->rx_fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (p->rx_fd_ < 0) return fail("socket (receive)", errno);
  const int rx = p->rx_fd_;
  if (!set_int(rx, SOL_SOCKET, SO_REUSEADDR, 1)) return fail("SO_REUSEADDR", errno);
  if (!set_int(rx, SOL_SOCKET, SO_REUSEPORT, 1)) return fail("SO_REUSEPORT", errno);
  if (!set_int(rx, SOL_SOCKET, SO_RXQ_OVFL, 1)) return fail("SO_RXQ_OVFL", errno);
  if (!enable_rx_timestamps(rx)) return fail("SO_TIMESTAMPNS", errno);
  const sockaddr_in group_addr = make_addr(group_ipv4, port);
  if (::bind(rx, reinterpret_cast<const sockaddr*>(&group_addr), sizeof group_addr) < 0) {
    return fail("bind (receive) to the group address", errno);
  }
  ip_mreq mreq{};
  mreq.imr_multiaddr.s_addr = htonl(group_ipv4);
  mreq.imr_interface.s_addr = htonl(kLoopback);
  if (::setsockopt(rx, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq) < 0) {
    return fail("IP_ADD_MEMBERSHIP on 127.0.0.1 (is lo up?)", errno);
  }
  if (!set_int(rx, IPPROTO_IP, IP_MULTICAST_ALL, 0)) return fail("IP_MULTICAST_ALL", errno);

  // Send socket: loopback only by construction.
  for (int attempt = 0; attempt < 8 && p->tx_port_ == 0; ++attempt) {
    if (p->tx_fd_ >= 0) ::close(p->tx_fd_);
    p->tx_fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (p->tx_fd_ < 0) return fail("socket (send)", errno);
    const sockaddr_in local = make_addr(kLoopback, 0);
    if (::bind(p->tx_fd_, reinterpret_cast<const sockaddr*>(&local), sizeof local) < 0) {
      return fail("bind (send) to 127.0.0.1:0", errno);
    }
    sockaddr_in bound{};
    socklen_t bound_len = sizeof bound;
    if (::getsockname(p->tx_fd_, reinterpret_cast<sockaddr*>(&bound), &bound_len) < 0) {
      return fail("getsockname (send)", errno);
    }
    const std::uint16_t got = ntohs(bound.sin_port);
    // The ephemeral range contains 43113: never send from the data port, or a peer could not
    // tell our frames from a python-can peer's (and we would take its echo for ours).
    if (got != port) p->tx_port_ = got;
  }
  if (p->tx_port_ == 0) return fail("no ephemeral send port distinct from the data port", 0);
  const int tx = p->tx_fd_;
  in_addr loop_if{};
  loop_if.s_addr = htonl(kLoopback);
  if (::setsockopt(tx, IPPROTO_IP, IP_MULTICAST_IF, &loop_if, sizeof loop_if) < 0) {
    return fail("IP_MULTICAST_IF 127.0.0.1", errno);
  }
  if (!set_int(tx, IPPROTO_IP, IP_MULTICAST_TTL, 0)) return fail("IP_MULTICAST_TTL 0", errno);
  if (!set_int(tx, IPPROTO_IP, IP_MULTICAST_LOOP, 1)) return fail("IP_MULTICAST_LOOP", errno);
  return p;
}

UdpMulticastPort::~UdpMulticastPort() {
  if (rx_fd_ >= 0) ::close(rx_fd_);
  if (tx_fd_ >= 0) ::close(tx_fd_);
}

bool UdpMulticastPort::receive(CanFrame& out) {
  for (int attempt = 0; attempt <= kMaxDiscardsPerReceive; ++attempt) {
    sockaddr_in from{};
    iovec iov{rx_buf_.data(), rx_buf_.size()};
    alignas(cmsghdr) unsigned char control[CMSG_SPACE(sizeof(std::uint32_t)) + kRxTimestampSpace];
    msghdr msg{};
    msg.msg_name = &from;
    msg.msg_namelen = sizeof from;
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof control;
    const ssize_t n = ::recvmsg(rx_fd_, &msg, MSG_DONTWAIT);
    if (n < 0) return false;  // EAGAIN: nothing pending.
    const core::TimeUs now = clock_.now_us();
    core::TimeUs received_us = now;  // without a kernel stamp: the dequeue time
    for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
      if (rx_time_from_cmsg(c, now, received_us)) continue;
      if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL &&
          c->cmsg_len >= CMSG_LEN(sizeof(std::uint32_t))) {
        std::uint32_t drops = 0;
        std::memcpy(&drops, CMSG_DATA(c), sizeof drops);
        counters_.rx_overflow.inc(drops - last_drops_);  // cumulative -> increment (wraps)
        last_drops_ = drops;
      }
    }
    if (msg.msg_namelen >= sizeof from && from.sin_family == AF_INET &&
        ntohl(from.sin_addr.s_addr) == kLoopback && ntohs(from.sin_port) == tx_port_) {
      counters_.rx_own_echo.inc();
      continue;
    }
    if ((msg.msg_flags & MSG_TRUNC) != 0 ||
        decode_msgpack_frame(rx_buf_.data(), static_cast<std::size_t>(n), out) !=
            MsgpackError::kOk) {
      counters_.rx_malformed.inc();
      continue;
    }
    if (!passes_filters(out, filters_.data(), filter_count_)) {
      counters_.rx_filtered.inc();
      continue;
    }
    out.timestamp_us = received_us;
    counters_.rx_frames.inc();
    return true;
  }
  return false;
}

bool UdpMulticastPort::send(const CanFrame& frame) {
  std::uint8_t buf[kMsgpackFrameMaxSize];
  const double t_s = static_cast<double>(clock_.now_us()) * 1e-6;
  const std::size_t n = encode_msgpack_frame(frame, t_s, buf, sizeof buf);
  if (n == 0) {
    counters_.tx_failed.inc();
    return false;
  }
  const sockaddr_in to = make_addr(group_ipv4_, port_);
  const ssize_t sent =
      ::sendto(tx_fd_, buf, n, MSG_DONTWAIT, reinterpret_cast<const sockaddr*>(&to), sizeof to);
  if (sent != static_cast<ssize_t>(n)) {
    counters_.tx_failed.inc();
    return false;
  }
  counters_.tx_frames.inc();
  return true;
}

}  // namespace fg::bus
