#include "bus/socketcan_port.h"

#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "bus/rx_time.h"

namespace fg::bus {

std::size_t to_kernel_frame(const CanFrame& in, canfd_frame& out) {
  std::memset(&out, 0, sizeof out);
  if (in.extended ? in.id > CAN_EFF_MASK : in.id > CAN_SFF_MASK) return 0;
  if (in.fd ? !is_valid_fd_len(in.len) : (in.len > kClassicMaxLen || in.brs)) return 0;
  out.can_id = in.id | (in.extended ? CAN_EFF_FLAG : 0u);
  out.len = in.len;
  if (in.fd) {
#ifdef CANFD_FDF
    out.flags = static_cast<std::uint8_t>(CANFD_FDF | (in.brs ? CANFD_BRS : 0));
#else
    out.flags = static_cast<std::uint8_t>(in.brs ? CANFD_BRS : 0);
#endif
  }
  std::memcpy(out.data, in.data.data(), in.len);
  return in.fd ? CANFD_MTU : CAN_MTU;
}

KernelFrameResult from_kernel_frame(const canfd_frame& in, std::size_t nbytes, CanFrame& out) {
  if (nbytes != CAN_MTU && nbytes != CANFD_MTU) return KernelFrameResult::kBadSize;
  if ((in.can_id & CAN_ERR_FLAG) != 0u) return KernelFrameResult::kError;
  if ((in.can_id & CAN_RTR_FLAG) != 0u) return KernelFrameResult::kRemote;
  const bool fd = nbytes == CANFD_MTU;
  if (fd ? !is_valid_fd_len(in.len) : in.len > kClassicMaxLen) {
    return KernelFrameResult::kBadLength;
  }
  out.extended = (in.can_id & CAN_EFF_FLAG) != 0u;
  out.id = in.can_id & (out.extended ? CAN_EFF_MASK : CAN_SFF_MASK);
  out.len = in.len;
  out.fd = fd;
  out.brs = fd && (in.flags & CANFD_BRS) != 0;
  out.timestamp_us = 0;
  out.data.fill(0);
  std::memcpy(out.data.data(), in.data, in.len);
  return KernelFrameResult::kOk;
}

can_filter to_kernel_filter(const CanFilter& f) {
  can_filter k{};
  const canid_t width_mask = f.extended ? CAN_EFF_MASK : CAN_SFF_MASK;
  k.can_id = (f.id & width_mask) | (f.extended ? CAN_EFF_FLAG : 0u);
  k.can_mask = (f.mask & width_mask) | CAN_EFF_FLAG | CAN_RTR_FLAG;
  return k;
}

std::uint32_t overflow_increment(std::uint32_t& last, std::uint32_t reported) {
  const std::uint32_t delta = reported - last;  // Unsigned: wraps like the kernel's counter.
  last = reported;
  return delta;
}

namespace {

std::unique_ptr<SocketCanPort> fail(std::string& error, const char* interface, const char* what,
                                    int err, int fd) {
  error = std::string("socketcan: interface ") + interface + ": " + what;
  if (err != 0) {
    error += ": ";
    error += std::strerror(err);
  }
  if (err == EAFNOSUPPORT) error += " (this kernel has no SocketCAN support)";
  if (fd >= 0) ::close(fd);
  return nullptr;
}

}  // namespace

std::unique_ptr<SocketCanPort> SocketCanPort::open(const char* interface, bool fd,
                                                   const CanFilter* filters,
                                                   std::size_t filter_count,
                                                   const core::Clock& clock, std::string& error) {
  const std::size_t name_len = std::strlen(interface);
  if (name_len == 0 || name_len >= IFNAMSIZ) {
    return fail(error, interface, "invalid interface name", 0, -1);
  }
  if (filter_count > kMaxFilters) {
    return fail(error, interface, "too many filters (at most 64)", 0, -1);
  }
  const int s = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (s < 0) return fail(error, interface, "socket(PF_CAN, SOCK_RAW, CAN_RAW)", errno, -1);

  ifreq ifr{};
  std::memcpy(ifr.ifr_name, interface, name_len);
  if (::ioctl(s, SIOCGIFINDEX, &ifr) < 0) {
    return fail(error, interface, "no such CAN interface (SIOCGIFINDEX)", errno, s);
  }
  const int ifindex = ifr.ifr_ifindex;

  if (fd) {
    if (::ioctl(s, SIOCGIFMTU, &ifr) < 0) {
      return fail(error, interface, "cannot read MTU (SIOCGIFMTU)", errno, s);
    }
    if (ifr.ifr_mtu != static_cast<int>(CANFD_MTU)) {
      return fail(error, interface,
                  ("option 'fd' needs a CAN FD interface (MTU 72), this one has MTU " +
                   std::to_string(ifr.ifr_mtu))
                      .c_str(),
                  0, s);
    }
    const int on = 1;
    if (::setsockopt(s, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) < 0) {
      return fail(error, interface, "setsockopt(CAN_RAW_FD_FRAMES)", errno, s);
    }
  }

  if (filter_count > 0) {
    can_filter kfilters[kMaxFilters];
    for (std::size_t i = 0; i < filter_count; ++i) kfilters[i] = to_kernel_filter(filters[i]);
    if (::setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, kfilters,
                     static_cast<socklen_t>(filter_count * sizeof(can_filter))) < 0) {
      return fail(error, interface, "setsockopt(CAN_RAW_FILTER)", errno, s);
    }
  }

  const int on = 1;
  if (::setsockopt(s, SOL_SOCKET, SO_RXQ_OVFL, &on, sizeof on) < 0) {
    return fail(error, interface, "setsockopt(SO_RXQ_OVFL)", errno, s);
  }
  if (!enable_rx_timestamps(s))
    return fail(error, interface, "setsockopt(SO_TIMESTAMPNS)", errno, s);

  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifindex;
  if (::bind(s, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) < 0) {
    return fail(error, interface, "bind", errno, s);
  }
  return std::unique_ptr<SocketCanPort>(new SocketCanPort(s, fd, clock));
}

SocketCanPort::~SocketCanPort() {
  if (fd_ >= 0) ::close(fd_);
}

bool SocketCanPort::receive(CanFrame& out) {
  for (int attempt = 0; attempt <= kMaxDiscardsPerReceive; ++attempt) {
    canfd_frame kframe{};
    iovec iov{&kframe, sizeof kframe};
    alignas(cmsghdr) unsigned char control[CMSG_SPACE(sizeof(std::uint32_t)) + kRxTimestampSpace];
    msghdr msg{};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof control;
    const ssize_t n = ::recvmsg(fd_, &msg, MSG_DONTWAIT);
    if (n < 0) return false;  // EAGAIN: nothing pending; other errors are transient here.
    const core::TimeUs now = clock_.now_us();
    core::TimeUs received_us = now;  // without a kernel stamp: the dequeue time
    for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
      if (rx_time_from_cmsg(c, now, received_us)) continue;
      if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL &&
          c->cmsg_len >= CMSG_LEN(sizeof(std::uint32_t))) {
        std::uint32_t drops = 0;
        std::memcpy(&drops, CMSG_DATA(c), sizeof drops);
        counters_.rx_overflow.inc(overflow_increment(last_drops_, drops));
      }
    }
    if ((msg.msg_flags & MSG_TRUNC) != 0) {
      counters_.rx_malformed.inc();
      continue;
    }
    if (from_kernel_frame(kframe, static_cast<std::size_t>(n), out) != KernelFrameResult::kOk) {
      counters_.rx_malformed.inc();
      continue;
    }
    out.timestamp_us = received_us;
    counters_.rx_frames.inc();
    return true;
  }
  return false;
}

bool SocketCanPort::send(const CanFrame& frame) {
  canfd_frame kframe;
  const std::size_t nbytes = (frame.fd && !fd_enabled_) ? 0 : to_kernel_frame(frame, kframe);
  if (nbytes == 0) {
    counters_.tx_failed.inc();
    return false;
  }
  const ssize_t n = ::write(fd_, &kframe, nbytes);
  if (n != static_cast<ssize_t>(nbytes)) {  // EAGAIN/ENOBUFS (queue full), ENETDOWN, ...
    counters_.tx_failed.inc();
    return false;
  }
  counters_.tx_frames.inc();
  return true;
}

}  // namespace fg::bus
