// ServiceNotifier against a real AF_UNIX datagram socket standing in for systemd's, and the
// executive loop's keep-alives through it. Own binary: it counts heap allocations.
#include "app/service_notify.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "app/executive.h"
#include "core/allocation_counter_test_support.h"
#include "core/clock.h"

namespace fg::app {
namespace {

/// The service manager's end: a bound datagram socket in a fresh temporary directory (or in
/// the abstract namespace), read without blocking.
class ManagerSocket {
 public:
  explicit ManagerSocket(bool abstract = false) {
    const char* tmp = std::getenv("TMPDIR");
    dir_ = std::string(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp") + "/fg-notify-XXXXXX";
    if (mkdtemp(dir_.data()) == nullptr) ADD_FAILURE() << "mkdtemp: " << std::strerror(errno);
    fd_ = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    socklen_t size = 0;
    if (abstract) {
      // Unique per directory, so parallel test runs do not collide.
      name_ = "@fieldgrid-test" + dir_.substr(dir_.rfind('-'));
      std::memcpy(a.sun_path + 1, name_.data() + 1, name_.size() - 1);
      size = static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + name_.size());
    } else {
      name_ = dir_ + "/notify";
      std::memcpy(a.sun_path, name_.data(), name_.size());
      size = static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + name_.size() + 1);
    }
    if (bind(fd_, reinterpret_cast<sockaddr*>(&a), size) != 0) {
      ADD_FAILURE() << "bind " << name_ << ": " << std::strerror(errno);
    }
  }
  ~ManagerSocket() {
    close(fd_);
    if (name_[0] == '/') unlink(name_.c_str());
    rmdir(dir_.c_str());
  }
  const char* name() const { return name_.c_str(); }

  /// Every datagram queued now, oldest first.
  std::vector<std::string> drain() {
    std::vector<std::string> out;
    char buf[1024];
    for (;;) {
      const ssize_t n = recv(fd_, buf, sizeof buf, MSG_DONTWAIT);
      if (n < 0) break;
      out.emplace_back(buf, static_cast<std::size_t>(n));
    }
    return out;
  }

  /// Reads and drops every queued datagram (allocation-free); returns how many.
  int discard() {
    char buf[1024];
    int n = 0;
    while (recv(fd_, buf, sizeof buf, MSG_DONTWAIT) >= 0) ++n;
    return n;
  }

 private:
  std::string dir_;
  std::string name_;
  int fd_ = -1;
};

int open_fd_count() {
  int n = 0;
  DIR* d = opendir("/proc/self/fd");
  while (readdir(d) != nullptr) ++n;
  closedir(d);
  return n;
}

TEST(ServiceNotifier, WithoutNotifySocketNothingIsOpenedOrSent) {
  ManagerSocket manager;
  unsetenv("NOTIFY_SOCKET");
  setenv("WATCHDOG_USEC", "100000", 1);  // a watchdog alone does not enable anything
  const int fds = open_fd_count();
  ServiceNotifier n;
  EXPECT_TRUE(n.configure_from_environment());
  unsetenv("WATCHDOG_USEC");
  EXPECT_FALSE(n.enabled());
  EXPECT_EQ(n.watchdog_interval_us(), 0u);
  EXPECT_STREQ(n.error(), "");
  EXPECT_EQ(open_fd_count(), fds);
  n.ready("started");
  for (core::TimeUs t = 0; t < 1'000'000; t += 10'000) n.keep_alive(t);
  n.status("address claimed 0x80 (128)");
  n.stopping("stopping");
  EXPECT_EQ(n.sent(), 0u);
  EXPECT_EQ(n.send_failures(), 0u);
  EXPECT_TRUE(manager.drain().empty());

  EXPECT_TRUE(n.configure("", "100000", nullptr));  // set but empty: also off
  EXPECT_FALSE(n.enabled());
}

TEST(ServiceNotifier, SendsReadyStatusAndStoppingAsOneDatagramEach) {
  ManagerSocket manager;
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), nullptr, nullptr)) << n.error();
  EXPECT_TRUE(n.enabled());
  EXPECT_EQ(n.watchdog_interval_us(), 0u);
  n.ready("cycling every 10 ms, isobus socketcan:can0");
  n.keep_alive(1'000'000);                   // no WATCHDOG_USEC: no keep-alives
  n.status("address claimed 0x80 (128)\n");  // an event line's newline is dropped
  n.status("two\nlines");                    // an inner one would start a new assignment
  n.status("");                              // nothing to say: nothing sent
  n.ready(nullptr);
  n.stopping("stopping: saving the map");
  const std::vector<std::string> got = manager.drain();
  const std::vector<std::string> want = {
      "READY=1\nSTATUS=cycling every 10 ms, isobus socketcan:can0",
      "STATUS=address claimed 0x80 (128)",
      "STATUS=two lines",
      "READY=1",
      "STOPPING=1\nSTATUS=stopping: saving the map",
  };
  EXPECT_EQ(got, want);
  EXPECT_EQ(n.sent(), 5u);
  EXPECT_EQ(n.send_failures(), 0u);
}

TEST(ServiceNotifier, LongStatusIsCutToTheMessageBuffer) {
  ManagerSocket manager;
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), nullptr, nullptr)) << n.error();
  n.status(std::string(1000, 'x').c_str());
  const std::vector<std::string> got = manager.drain();
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0], "STATUS=" + std::string(ServiceNotifier::kMaxMessage - 7, 'x'));
}

TEST(ServiceNotifier, ReachesAnAbstractSocket) {
  ManagerSocket manager(/*abstract=*/true);
  ASSERT_EQ(manager.name()[0], '@');
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), nullptr, nullptr)) << n.error();
  n.ready(nullptr);
  EXPECT_EQ(manager.drain(), std::vector<std::string>{"READY=1"});
}

TEST(ServiceNotifier, ReadsTheEnvironmentAndHalvesTheWatchdogTimeout) {
  ManagerSocket manager;
  setenv("NOTIFY_SOCKET", manager.name(), 1);
  setenv("WATCHDOG_USEC", "2000000", 1);
  setenv("WATCHDOG_PID", std::to_string(getpid()).c_str(), 1);
  ServiceNotifier n;
  const bool ok = n.configure_from_environment();
  unsetenv("NOTIFY_SOCKET");
  unsetenv("WATCHDOG_USEC");
  unsetenv("WATCHDOG_PID");
  ASSERT_TRUE(ok) << n.error();
  EXPECT_EQ(n.watchdog_interval_us(), 1'000'000u);
  n.keep_alive(5'000'000);
  n.keep_alive(5'999'999);  // not yet due
  n.keep_alive(6'000'000);
  EXPECT_EQ(manager.drain(), (std::vector<std::string>{"WATCHDOG=1", "WATCHDOG=1"}));
}

TEST(ServiceNotifier, WatchdogMeantForAnotherProcessIsLeftAlone) {
  ManagerSocket manager;
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), "100000", "1")) << n.error();  // PID 1 is not us
  EXPECT_TRUE(n.enabled());
  EXPECT_EQ(n.watchdog_interval_us(), 0u);
  n.keep_alive(1'000'000);
  n.ready(nullptr);
  EXPECT_EQ(manager.drain(), std::vector<std::string>{"READY=1"});
}

TEST(ServiceNotifier, RejectsMalformedVariablesAndStaysOff) {
  ManagerSocket manager;
  const int fds = open_fd_count();
  ServiceNotifier n;
  EXPECT_FALSE(n.configure("run/notify", nullptr, nullptr));
  EXPECT_STREQ(n.error(), "NOTIFY_SOCKET: not an absolute path or @abstract name");
  EXPECT_FALSE(n.configure(("/" + std::string(200, 'a')).c_str(), nullptr, nullptr));
  EXPECT_STREQ(n.error(), "NOTIFY_SOCKET: address too long");
  EXPECT_FALSE(n.configure(manager.name(), "12x", nullptr));
  EXPECT_STREQ(n.error(), "WATCHDOG_USEC: not a number");
  EXPECT_FALSE(n.configure(manager.name(), "-5", nullptr));
  EXPECT_FALSE(n.configure(manager.name(), "100000", "me"));
  EXPECT_STREQ(n.error(), "WATCHDOG_PID: not a number");
  EXPECT_FALSE(n.enabled());
  EXPECT_EQ(open_fd_count(), fds);
  n.ready(nullptr);
  EXPECT_TRUE(manager.drain().empty());
  // A later good configuration works and clears the error.
  ASSERT_TRUE(n.configure(manager.name(), nullptr, nullptr));
  EXPECT_STREQ(n.error(), "");
  n.ready(nullptr);
  EXPECT_EQ(manager.drain(), std::vector<std::string>{"READY=1"});
}

TEST(ServiceNotifier, AFullManagerQueueIsCountedNotWaitedFor) {
  ManagerSocket manager;  // never read while pinging: its queue fills up
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), "2", nullptr)) << n.error();  // 1 us interval
  constexpr int kPings = 5000;
  for (int i = 0; i < kPings; ++i) n.keep_alive(static_cast<core::TimeUs>(10 + i));
  EXPECT_GT(n.send_failures(), 0u);  // returned instead of blocking: the test got here
  EXPECT_EQ(n.sent() + n.send_failures(), static_cast<std::uint32_t>(kPings));
  EXPECT_EQ(manager.drain().size(), n.sent());
}

TEST(ServiceNotifier, KeepAliveAndStatusAllocateNothing) {
  ManagerSocket manager;
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), "20000", nullptr)) << n.error();
  int received = 0;
  testing::allocations_reset();
  testing::allocations_arm(true);
  for (core::TimeUs t = 0; t < 1'000'000; t += 1'000) {
    n.keep_alive(t);
    received += manager.discard();  // keep the manager's short queue from filling up
  }
  n.status("address claimed 0x80 (128)");
  n.stopping("stopping");
  testing::allocations_arm(false);
  received += manager.discard();
  EXPECT_EQ(testing::allocations(), 0);
  EXPECT_EQ(n.sent(), 102u);  // 100 pings (every 10 ms over 1 s), status, stopping
  EXPECT_EQ(received, 102);
}

/// A cycle target that takes `duration_us` of fake time (`stall_us` in cycle `stall_at`) and,
/// at the start of each cycle, collects the manager's datagrams stamped with the time they
/// were sent: the end of the previous cycle, where the executive calls keep_alive().
struct ObservingTarget {
  ObservingTarget(core::FakeClock& c, ManagerSocket& m, int n)
      : clock(c), manager(m), cycles_to_run(n) {}
  core::FakeClock& clock;
  ManagerSocket& manager;
  int cycles_to_run;
  core::TimeUs duration_us = 1'000;
  int stall_at = -1;
  core::TimeUs stall_us = 0;
  int cycles = 0;
  core::TimeUs last_end_us = 0;
  std::vector<core::TimeUs> pings_us;
  std::vector<std::string> others;
  std::size_t queued_after_stall = 99;
  volatile std::sig_atomic_t stop = 0;

  void collect(core::TimeUs sent_us) {
    for (const std::string& m : manager.drain()) {
      if (m == "WATCHDOG=1") {
        pings_us.push_back(sent_us);
      } else {
        others.push_back(m);
      }
    }
  }
  void cycle(core::TimeUs) {
    collect(last_end_us);
    if (cycles == stall_at) {
      // Hung for stall_us: whatever the manager received meanwhile is still queued at its end.
      clock.advance_us(stall_us);
      queued_after_stall = manager.drain().size();
    } else {
      clock.advance_us(duration_us);
    }
    last_end_us = clock.now_us();
    if (++cycles == cycles_to_run) stop = 1;
  }
  void count_overrun() {}
};

TEST(ServiceNotifier, ExecutivePingsAtHalfTheWatchdogTimeoutWhileCycling) {
  ManagerSocket manager;
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), "100000", nullptr)) << n.error();  // 50 ms pings
  core::FakeClock clock{1'000'000};
  ObservingTarget t{clock, manager, 100};
  n.ready("started");
  run_executive(
      t, clock, 10'000, t.stop, [] {}, n);
  n.stopping("stopping");
  t.collect(t.last_end_us);
  // Cycles end 1 ms after their 10 ms slots: a ping after cycle 0, 5, 10, ... 95.
  ASSERT_EQ(t.pings_us.size(), 20u);
  EXPECT_EQ(t.pings_us.front(), 1'001'000u);
  for (std::size_t i = 1; i < t.pings_us.size(); ++i) {
    EXPECT_EQ(t.pings_us[i] - t.pings_us[i - 1], 50'000u) << i;
  }
  // READY came before the first cycle's datagrams; STOPPING after the loop, nothing after it.
  EXPECT_EQ(t.others,
            (std::vector<std::string>{"READY=1\nSTATUS=started", "STOPPING=1\nSTATUS=stopping"}));
  EXPECT_TRUE(manager.drain().empty());
}

TEST(ServiceNotifier, NoKeepAliveWhileTheLoopStalls) {
  ManagerSocket manager;
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), "100000", nullptr)) << n.error();
  core::FakeClock clock{1'000'000};
  ObservingTarget t{clock, manager, 60};
  t.stall_at = 30;
  t.stall_us = 700'000;  // seven times WatchdogSec
  run_executive(
      t, clock, 10'000, t.stop, [] {}, n);
  t.collect(t.last_end_us);
  EXPECT_EQ(t.queued_after_stall, 0u);
  // Pings after cycles 0, 5, ... 25 (t0 + 1 .. 251 ms); none while cycle 30 hangs from t0 + 300
  // to t0 + 1000 ms (a 749 ms gap, > WATCHDOG_USEC: the manager's watchdog fires); one as soon
  // as it returns, then every 50 ms again from the re-anchored grid (cycles 36, 41, ... 56).
  const std::vector<core::TimeUs> want = {1'001'000, 1'051'000, 1'101'000, 1'151'000,
                                          1'201'000, 1'251'000, 2'000'000, 2'051'000,
                                          2'101'000, 2'151'000, 2'201'000, 2'251'000};
  EXPECT_EQ(t.pings_us, want);
}

TEST(ServiceNotifier, ExecutiveOnTheSteadyClockPingsAboutEveryInterval) {
  ManagerSocket manager;
  ServiceNotifier n;
  ASSERT_TRUE(n.configure(manager.name(), "100000", nullptr)) << n.error();
  core::SteadyClock clock;
  struct Quick {
    const core::SteadyClock& clock;
    core::TimeUs until_us;
    volatile std::sig_atomic_t stop = 0;
    void cycle(core::TimeUs now_us) {
      if (now_us >= until_us) stop = 1;
    }
    void count_overrun() {}
  } q{clock, clock.now_us() + 300'000};
  run_executive(
      q, clock, 2'000, q.stop, [] {}, n);
  // 300 ms at 50 ms: pings at 0, 50, ... 250 (and 300 when the last cycle lands on it); a
  // loaded host delays single pings, never adds any.
  const std::size_t pings = manager.drain().size();
  EXPECT_GE(pings, 4u);
  EXPECT_LE(pings, 7u);
}

}  // namespace
}  // namespace fg::app
