// A pseudo-terminal pair for serial-port tests: the master is the test's receiver, the slave's
// path is what the port under test opens. posix_openpt(3); no hardware, no allocation after
// construction.
#pragma once

#include <fcntl.h>
#include <stdlib.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include <cstddef>
#include <string>
#include <string_view>

namespace fg::bus {

class PtyPair {
 public:
  PtyPair() {
    master_ = posix_openpt(O_RDWR | O_NOCTTY);
    if (master_ < 0 || grantpt(master_) != 0 || unlockpt(master_) != 0) return;
    const char* name = ptsname(master_);
    if (name != nullptr) slave_path_ = name;
    // A slave held open here keeps the pair alive while the port under test reopens it; and
    // without any open slave the master's writes fail with EIO.
    hold_ = ::open(slave_path_.c_str(), O_RDWR | O_NOCTTY);
  }
  ~PtyPair() {
    release_slave();
    close_master();
  }
  PtyPair(const PtyPair&) = delete;
  PtyPair& operator=(const PtyPair&) = delete;

  bool ok() const { return master_ >= 0 && hold_ >= 0 && !slave_path_.empty(); }
  const std::string& slave_path() const { return slave_path_; }
  /// Writes `bytes` into the master (what the receiver sends); true when all went. The kernel
  /// hands a pty's bytes to the slave from a work queue, so a read right after the write may
  /// not see them yet (seen under load): this waits (at most 1 s) until the slave holds at
  /// least as many unread bytes, so a test's next cycle reads them.
  bool send(std::string_view bytes) {
    int before = 0;
    if (hold_ >= 0 && ::ioctl(hold_, FIONREAD, &before) != 0) before = 0;
    if (::write(master_, bytes.data(), bytes.size()) != static_cast<ssize_t>(bytes.size())) {
      return false;
    }
    const int want = before + static_cast<int>(bytes.size());
    for (int waited_ms = 0; hold_ >= 0 && waited_ms < 1000; ++waited_ms) {
      int unread = 0;
      if (::ioctl(hold_, FIONREAD, &unread) != 0 || unread >= want) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return true;
  }
  /// The receiver goes away: the slave side reads EIO from now on.
  void close_master() {
    if (master_ >= 0) ::close(master_);
    master_ = -1;
  }
  void release_slave() {
    if (hold_ >= 0) ::close(hold_);
    hold_ = -1;
  }

 private:
  int master_ = -1;
  int hold_ = -1;
  std::string slave_path_;
};

}  // namespace fg::bus
