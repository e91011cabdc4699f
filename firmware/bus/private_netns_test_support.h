// Test support: moves the calling (single-threaded) test process into a private network
// namespace that holds only `lo`, up and multicast-capable, so multicast tests can never reach a
// real network. Used by every test that opens a udp_multicast port.
#pragma once

#include <fcntl.h>
#include <net/if.h>
#include <sched.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <string>

namespace fg::bus::testing {

inline bool write_file(const char* path, const std::string& text) {
  const int fd = ::open(path, O_WRONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  ::close(fd);
  return ok;
}

// Returns "" on success, else why the process could not be isolated.
inline std::string isolate_network() {
  const uid_t uid = ::getuid();
  const gid_t gid = ::getgid();
  if (::unshare(CLONE_NEWNET) != 0) {
    const int e1 = errno;
    if (::unshare(CLONE_NEWUSER | CLONE_NEWNET) != 0) {
      return std::string("unshare(CLONE_NEWNET): ") + std::strerror(e1) +
             "; unshare(CLONE_NEWUSER|CLONE_NEWNET): " + std::strerror(errno);
    }
    write_file("/proc/self/setgroups", "deny");
    if (!write_file("/proc/self/uid_map", "0 " + std::to_string(uid) + " 1") ||
        !write_file("/proc/self/gid_map", "0 " + std::to_string(gid) + " 1")) {
      return "user namespace: cannot write uid/gid map";
    }
  }
  // The new namespace must hold exactly `lo`; anything else means we are not isolated.
  if (struct if_nameindex* names = ::if_nameindex()) {
    std::string others;
    for (struct if_nameindex* n = names; n->if_index != 0; ++n) {
      if (std::strcmp(n->if_name, "lo") != 0) others += std::string(" ") + n->if_name;
    }
    ::if_freenameindex(names);
    if (!others.empty()) return "namespace is not lo-only:" + others;
  }
  const int s = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (s < 0) return std::string("socket: ") + std::strerror(errno);
  ifreq ifr{};
  std::strcpy(ifr.ifr_name, "lo");
  std::string why;
  if (::ioctl(s, SIOCGIFFLAGS, &ifr) < 0) {
    why = std::string("SIOCGIFFLAGS lo: ") + std::strerror(errno);
  } else {
    ifr.ifr_flags = static_cast<short>(ifr.ifr_flags | IFF_UP | IFF_MULTICAST);
    if (::ioctl(s, SIOCSIFFLAGS, &ifr) < 0) {
      why = std::string("SIOCSIFFLAGS lo up+multicast: ") + std::strerror(errno);
    }
  }
  ::close(s);
  return why;
}

inline const std::string& isolation_failure() {
  static const std::string reason = isolate_network();  // once per process
  return reason;
}

/// FIELDGRID_REQUIRE_NETNS=1 (set by tools/test-all.sh) turns "cannot isolate" from a skip into
/// a failure, so CI never passes with the multicast tests silently skipped.
inline bool isolation_required() {
  const char* v = std::getenv("FIELDGRID_REQUIRE_NETNS");
  return v != nullptr && std::strcmp(v, "1") == 0;
}

}  // namespace fg::bus::testing
