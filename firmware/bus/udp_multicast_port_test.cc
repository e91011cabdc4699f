// Multicast tests. SAFETY: before any socket is opened, each test process moves itself into a
// private network namespace (unshare) that holds only `lo`, and refuses to run otherwise, so no
// datagram can reach a real network. gtest_discover_tests runs each TEST in its own process;
// running the whole binary at once isolates once.
#include "bus/udp_multicast_port.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <net/if.h>
#include <netinet/in.h>
#include <poll.h>
#include <sched.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <thread>

#include "bus/channel_spec.h"
#include "bus/msgpack_frame.h"
#include "bus/private_netns_test_support.h"

// Counts global operator new calls while armed, to prove the hot paths do not allocate.
namespace {
std::atomic<bool> g_count_allocations{false};
std::atomic<int> g_allocations{0};
}  // namespace

void* operator new(std::size_t n) {
  if (g_count_allocations.load(std::memory_order_relaxed)) g_allocations.fetch_add(1);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace fg::bus {
namespace {

constexpr std::uint32_t kGroupA = 0xEF4AA302u;  // 239.74.163.2 (python-can's IPv4 default)
constexpr std::uint32_t kGroupB = 0xEF4AA303u;  // 239.74.163.3
constexpr std::uint16_t kPort = 43113;

class CanbusUdpMulticast : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!testing::isolation_failure().empty()) {
      if (testing::isolation_required())
        FAIL() << "cannot isolate the network: " << testing::isolation_failure();
      GTEST_SKIP() << "cannot isolate the network: " << testing::isolation_failure();
    }
  }

  std::unique_ptr<UdpMulticastPort> open(std::uint32_t group, const CanFilter* filters = nullptr,
                                         std::size_t n = 0) {
    std::string error;
    auto p = UdpMulticastPort::open(group, kPort, filters, n, clock_, error);
    EXPECT_NE(p, nullptr) << error;
    return p;
  }

  core::FakeClock clock_{5'000'000};
};

bool wait_readable(int fd, int timeout_ms) {
  pollfd p{fd, POLLIN, 0};
  return ::poll(&p, 1, timeout_ms) == 1;
}

// Waits (poll, bounded) until the port hands over a frame.
bool receive_within(CanPort& port, CanFrame& out, int timeout_ms = 2000) {
  for (int waited = 0; waited < timeout_ms; waited += 10) {
    if (port.receive(out)) return true;
    wait_readable(port.fd(), 10);
  }
  return port.receive(out);
}

// Waits until counters(port).*field >= n while receive() yields no frame. Loopback delivery
// is asynchronous (a backlog per CPU), so tests wait for each effect instead of assuming order.
bool wait_count(CanPort& port, core::Counter PortCounters::*field, std::uint32_t n,
                int timeout_ms = 2000) {
  CanFrame f;
  for (int waited = 0; waited <= timeout_ms; waited += 10) {
    if (port.receive(f)) {
      ADD_FAILURE() << "unexpected frame id 0x" << std::hex << f.id;
      return false;
    }
    if ((port.counters().*field).value() >= n) return true;
    wait_readable(port.fd(), 10);
  }
  return false;
}

CanFrame make_frame(std::uint32_t id, bool extended, bool fd, std::uint8_t len, bool brs = false) {
  CanFrame f;
  f.id = id;
  f.extended = extended;
  f.fd = fd;
  f.brs = brs;
  f.len = len;
  for (std::uint8_t i = 0; i < len; ++i) f.data[i] = static_cast<std::uint8_t>(id + i);
  return f;
}

void expect_same(const CanFrame& got, const CanFrame& want) {
  EXPECT_EQ(got.id, want.id);
  EXPECT_EQ(got.extended, want.extended);
  EXPECT_EQ(got.fd, want.fd);
  EXPECT_EQ(got.brs, want.brs);
  EXPECT_EQ(got.len, want.len);
  EXPECT_EQ(got.data, want.data);
}

// A plain UDP sender on loopback, like a python-can peer or a misbehaving tool.
class RawSender {
 public:
  explicit RawSender(std::uint16_t local_port) {
    fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    const int one = 1;
    ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    ::setsockopt(fd_, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one);
    sockaddr_in local{};
    local.sin_family = AF_INET;
    local.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    local.sin_port = htons(local_port);
    ok_ = ::bind(fd_, reinterpret_cast<sockaddr*>(&local), sizeof local) == 0;
    in_addr lo{};
    lo.s_addr = htonl(INADDR_LOOPBACK);
    ok_ = ok_ && ::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_IF, &lo, sizeof lo) == 0;
    const int ttl = 0;
    ok_ = ok_ && ::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl) == 0;
  }
  ~RawSender() { ::close(fd_); }
  bool ok() const { return ok_; }
  bool send(std::uint32_t group, const void* data, std::size_t n) {
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_addr.s_addr = htonl(group);
    to.sin_port = htons(kPort);
    return ::sendto(fd_, data, n, 0, reinterpret_cast<sockaddr*>(&to), sizeof to) ==
           static_cast<ssize_t>(n);
  }

 private:
  int fd_ = -1;
  bool ok_ = false;
};

TEST_F(CanbusUdpMulticast, TwoPortsExchangeClassicAndFdBothWays) {
  auto a = open(kGroupA);
  auto b = open(kGroupA);
  ASSERT_TRUE(a && b);
  EXPECT_TRUE(a->fd_capable());
  EXPECT_NE(a->source_port(), b->source_port());

  const CanFrame classic = make_frame(0x18FEF180u, true, false, 8);
  const CanFrame fd = make_frame(0x0CF00400u, true, true, 64, true);
  const CanFrame std11 = make_frame(0x7E8u, false, false, 3);
  const CanFrame fd12 = make_frame(0x123u, false, true, 12);

  CanFrame got;
  ASSERT_TRUE(a->send(classic));
  ASSERT_TRUE(receive_within(*b, got));
  expect_same(got, classic);
  // Kernel receive time on the injected clock: at most the real time the frame waited earlier.
  EXPECT_LE(got.timestamp_us, 5'000'000u);
  EXPECT_GE(got.timestamp_us, 5'000'000u - 200'000u);
  ASSERT_TRUE(a->send(fd));
  ASSERT_TRUE(receive_within(*b, got));
  expect_same(got, fd);

  clock_.advance_us(250);
  ASSERT_TRUE(b->send(std11));
  ASSERT_TRUE(receive_within(*a, got));
  expect_same(got, std11);
  EXPECT_LE(got.timestamp_us, 5'000'250u);
  EXPECT_GE(got.timestamp_us, 5'000'250u - 200'000u);
  ASSERT_TRUE(b->send(fd12));
  ASSERT_TRUE(receive_within(*a, got));
  expect_same(got, fd12);

  // Each port also saw its own two frames come back and dropped them.
  EXPECT_TRUE(wait_count(*a, &PortCounters::rx_own_echo, 2));
  EXPECT_TRUE(wait_count(*b, &PortCounters::rx_own_echo, 2));
  EXPECT_FALSE(a->receive(got));
  EXPECT_FALSE(b->receive(got));
  EXPECT_EQ(a->counters().rx_own_echo.value(), 2u);
  EXPECT_EQ(b->counters().rx_own_echo.value(), 2u);
  EXPECT_EQ(a->counters().rx_frames.value(), 2u);
  EXPECT_EQ(b->counters().rx_frames.value(), 2u);
  EXPECT_EQ(a->counters().tx_frames.value(), 2u);
  EXPECT_EQ(a->counters().rx_malformed.value(), 0u);
  EXPECT_EQ(a->counters().tx_failed.value(), 0u);
}

TEST_F(CanbusUdpMulticast, FramesCarryTheirKernelReceiveTimeNotTheDequeueTime) {
  auto a = open(kGroupA);
  auto b = open(kGroupA);
  ASSERT_TRUE(a && b);
  // The kernel switches receive stamping on (a static key) from a work queue shortly after the
  // first socket asks for it; until then it stamps at dequeue. Give it that moment.
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  ASSERT_TRUE(a->send(make_frame(0x18FEF180u, true, false, 8)));
  // The frame waits 40 ms (real time) in b's queue; the injected clock stands still, so the
  // frame must come out stamped about 40 ms before "now".
  std::this_thread::sleep_for(std::chrono::milliseconds(40));
  CanFrame got;
  ASSERT_TRUE(receive_within(*b, got));
  EXPECT_LE(got.timestamp_us, 5'000'000u - 35'000u);
  EXPECT_GE(got.timestamp_us, 5'000'000u - 200'000u);
}

TEST_F(CanbusUdpMulticast, PortDoesNotReceiveItsOwnFrames) {
  auto a = open(kGroupA);
  ASSERT_TRUE(a);
  ASSERT_TRUE(a->send(make_frame(0x100u, true, false, 1)));
  ASSERT_TRUE(a->send(make_frame(0x101u, true, false, 1)));
  EXPECT_TRUE(wait_count(*a, &PortCounters::rx_own_echo, 2));
  CanFrame got;
  EXPECT_FALSE(a->receive(got));
  EXPECT_EQ(a->counters().rx_own_echo.value(), 2u);
  EXPECT_EQ(a->counters().rx_frames.value(), 0u);
}

TEST_F(CanbusUdpMulticast, OtherGroupDoesNotReceive) {
  auto a = open(kGroupA);
  auto b = open(kGroupA);
  auto c = open(kGroupB);
  auto d = open(kGroupB);
  ASSERT_TRUE(a && b && c && d);
  const CanFrame on_a = make_frame(0x0AAu, true, false, 2);
  const CanFrame on_b = make_frame(0x0BBu, true, false, 2);
  CanFrame got;
  ASSERT_TRUE(a->send(on_a));
  ASSERT_TRUE(receive_within(*b, got));  // the kernel delivers one datagram to all members at once
  expect_same(got, on_a);
  ASSERT_TRUE(d->send(on_b));  // so a leak of on_a into c would be queued before on_b
  ASSERT_TRUE(receive_within(*c, got));
  expect_same(got, on_b);
  EXPECT_FALSE(c->receive(got));
  EXPECT_FALSE(b->receive(got));
  EXPECT_EQ(c->counters().rx_frames.value(), 1u);
  EXPECT_EQ(c->counters().rx_own_echo.value(), 0u);
  EXPECT_EQ(c->counters().rx_malformed.value(), 0u);
}

TEST_F(CanbusUdpMulticast, SoftwareFiltersApply) {
  // PGN 0xFEF1 from any source (extended), plus the standard id 0x7E8 exactly.
  const CanFilter filters[] = {{0x00FEF100u, 0x03FFFF00u, true}, {0x7E8u, 0x7FFu, false}};
  auto tx = open(kGroupA);
  auto rx = open(kGroupA, filters, 2);
  ASSERT_TRUE(tx && rx);
  CanFrame got;
  ASSERT_TRUE(tx->send(make_frame(0x18FEF200u, true, false, 8)));  // other PGN
  ASSERT_TRUE(wait_count(*rx, &PortCounters::rx_filtered, 1));
  ASSERT_TRUE(tx->send(make_frame(0x7E8u, true, false, 8)));  // right id, wrong width
  ASSERT_TRUE(wait_count(*rx, &PortCounters::rx_filtered, 2));
  ASSERT_TRUE(tx->send(make_frame(0x18FEF117u, true, false, 8)));  // passes
  ASSERT_TRUE(receive_within(*rx, got));
  EXPECT_EQ(got.id, 0x18FEF117u);
  EXPECT_TRUE(got.extended);
  ASSERT_TRUE(tx->send(make_frame(0x7E9u, false, false, 8)));  // other standard id
  ASSERT_TRUE(wait_count(*rx, &PortCounters::rx_filtered, 3));
  ASSERT_TRUE(tx->send(make_frame(0x7E8u, false, false, 8)));  // passes
  ASSERT_TRUE(receive_within(*rx, got));
  EXPECT_EQ(got.id, 0x7E8u);
  EXPECT_FALSE(got.extended);
  EXPECT_EQ(rx->counters().rx_filtered.value(), 3u);
  EXPECT_EQ(rx->counters().rx_frames.value(), 2u);
  EXPECT_FALSE(rx->receive(got));
}

TEST_F(CanbusUdpMulticast, GarbageIsCountedAndDoesNotStopLaterFrames) {
  auto a = open(kGroupA);
  auto b = open(kGroupA);
  ASSERT_TRUE(a && b);
  RawSender raw(0);
  ASSERT_TRUE(raw.ok());
  const char garbage[] = "definitely not msgpack";
  ASSERT_TRUE(raw.send(kGroupA, garbage, sizeof garbage));
  const std::uint8_t empty_map_trailing[] = {0x80, 0x00};
  ASSERT_TRUE(raw.send(kGroupA, empty_map_trailing, sizeof empty_map_trailing));
  std::uint8_t big[1500] = {};
  ASSERT_TRUE(raw.send(kGroupA, big, sizeof big));  // larger than the receive buffer
  ASSERT_TRUE(wait_count(*b, &PortCounters::rx_malformed, 3));
  const CanFrame good = make_frame(0x1234u, true, true, 16);
  ASSERT_TRUE(a->send(good));
  CanFrame got;
  ASSERT_TRUE(receive_within(*b, got));
  expect_same(got, good);
  EXPECT_EQ(b->counters().rx_malformed.value(), 3u);
  EXPECT_EQ(b->counters().rx_frames.value(), 1u);
}

TEST_F(CanbusUdpMulticast, RemoteAndErrorFramesCountAsMalformed) {
  auto b = open(kGroupA);
  ASSERT_TRUE(b);
  RawSender raw(0);
  ASSERT_TRUE(raw.ok());
  // {"is_remote_frame": True}, {"is_error_frame": True}
  const std::uint8_t remote[] = {0x81, 0xAF, 'i', 's', '_', 'r', 'e', 'm', 'o',
                                 't',  'e',  '_', 'f', 'r', 'a', 'm', 'e', 0xC3};
  const std::uint8_t error[] = {0x81, 0xAE, 'i', 's', '_', 'e', 'r', 'r', 'o',
                                'r',  '_',  'f', 'r', 'a', 'm', 'e', 0xC3};
  ASSERT_TRUE(raw.send(kGroupA, remote, sizeof remote));
  ASSERT_TRUE(raw.send(kGroupA, error, sizeof error));
  ASSERT_TRUE(wait_count(*b, &PortCounters::rx_malformed, 2));
  std::uint8_t buf[kMsgpackFrameMaxSize];
  const std::size_t n =
      encode_msgpack_frame(make_frame(0x55u, true, false, 1), 0.0, buf, sizeof buf);
  ASSERT_TRUE(raw.send(kGroupA, buf, n));
  CanFrame got;
  ASSERT_TRUE(receive_within(*b, got));
  EXPECT_EQ(got.id, 0x55u);
  EXPECT_EQ(b->counters().rx_malformed.value(), 2u);
}

TEST_F(CanbusUdpMulticast, PeerSendingFromTheDataPortPasses) {
  // python-can peers send from their bound port 43113: not an echo of ours.
  auto b = open(kGroupA);
  ASSERT_TRUE(b);
  EXPECT_NE(b->source_port(), kPort);
  RawSender python_like(kPort);
  ASSERT_TRUE(python_like.ok());
  std::uint8_t buf[kMsgpackFrameMaxSize];
  const CanFrame f = make_frame(0x18EAFFFEu, true, false, 3);
  const std::size_t n = encode_msgpack_frame(f, 1.0, buf, sizeof buf);
  ASSERT_TRUE(python_like.send(kGroupA, buf, n));
  CanFrame got;
  ASSERT_TRUE(receive_within(*b, got));
  expect_same(got, f);
  EXPECT_EQ(b->counters().rx_own_echo.value(), 0u);
}

TEST_F(CanbusUdpMulticast, ClassicFramesGoOutAsClassic) {
  auto a = open(kGroupA);
  ASSERT_TRUE(a);
  // A plain receiver joined to the group sees the raw datagram.
  const int s = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  const int one = 1;
  ::setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  ::setsockopt(s, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one);
  sockaddr_in bind_addr{};
  bind_addr.sin_family = AF_INET;
  bind_addr.sin_addr.s_addr = htonl(kGroupA);
  bind_addr.sin_port = htons(kPort);
  ASSERT_EQ(::bind(s, reinterpret_cast<sockaddr*>(&bind_addr), sizeof bind_addr), 0);
  ip_mreq mreq{};
  mreq.imr_multiaddr.s_addr = htonl(kGroupA);
  mreq.imr_interface.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::setsockopt(s, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq), 0);

  const CanFrame f = make_frame(0x18FEF100u, true, false, 8);
  ASSERT_TRUE(a->send(f));
  ASSERT_TRUE(wait_readable(s, 2000));
  std::uint8_t buf[512];
  sockaddr_in from{};
  socklen_t from_len = sizeof from;
  const ssize_t n =
      ::recvfrom(s, buf, sizeof buf, 0, reinterpret_cast<sockaddr*>(&from), &from_len);
  ::close(s);
  ASSERT_GT(n, 0);
  EXPECT_EQ(ntohl(from.sin_addr.s_addr), INADDR_LOOPBACK);
  EXPECT_EQ(ntohs(from.sin_port), a->source_port());
  // Same bytes as python-can would send, apart from the sender timestamp (5.0 s here).
  std::uint8_t want[kMsgpackFrameMaxSize];
  const std::size_t want_n = encode_msgpack_frame(f, 5.0, want, sizeof want);
  ASSERT_EQ(static_cast<std::size_t>(n), want_n);
  EXPECT_EQ(std::memcmp(buf, want, want_n), 0);
  CanFrame decoded;
  ASSERT_EQ(decode_msgpack_frame(buf, want_n, decoded), MsgpackError::kOk);
  EXPECT_FALSE(decoded.fd);
}

TEST_F(CanbusUdpMulticast, KernelDropsAreCountedAsOverflow) {
  auto a = open(kGroupA);
  auto b = open(kGroupA);
  ASSERT_TRUE(a && b);
  // b does not read while a sends far more than a default receive buffer (~212 KiB) holds.
  constexpr std::uint32_t kSent = 4000;
  for (std::uint32_t i = 0; i < kSent; ++i) {
    if (!a->send(make_frame(i, true, true, 64))) wait_readable(b->fd(), 1);  // EAGAIN: retry
  }
  const std::uint32_t sent = a->counters().tx_frames.value();
  ASSERT_GT(sent, 1000u);
  CanFrame got;
  while (receive_within(*b, got, 200)) {
  }
  // The kernel reports its drop count with the next datagram queued after the drops.
  EXPECT_EQ(b->counters().rx_overflow.value(), 0u);
  ASSERT_TRUE(a->send(make_frame(0x1234u, true, false, 1)));
  ASSERT_TRUE(receive_within(*b, got));
  EXPECT_EQ(got.id, 0x1234u);
  const PortCounters& c = b->counters();
  EXPECT_GT(c.rx_overflow.value(), 0u) << "received " << c.rx_frames.value() << " of " << sent;
  EXPECT_LE(c.rx_frames.value() + c.rx_overflow.value(), sent + 1)
      << "drops are counted once (cumulative kernel count converted to increments)";
}

TEST_F(CanbusUdpMulticast, SendAndReceiveDoNotAllocate) {
  auto a = open(kGroupA);
  auto b = open(kGroupA);
  ASSERT_TRUE(a && b);
  RawSender raw(0);
  ASSERT_TRUE(raw.ok());
  const CanFrame f = make_frame(0x18FEF100u, true, true, 64, true);
  CanFrame got;
  int received = 0;
  // The hook sees allocations at all:
  g_allocations = 0;
  g_count_allocations = true;
  {
    std::string probe(100, 'x');
    __asm__ __volatile__("" : : "r"(probe.data()) : "memory");
  }
  g_count_allocations = false;
  ASSERT_GT(g_allocations.load(), 0);

  g_allocations = 0;
  g_count_allocations = true;
  for (int i = 0; i < 50; ++i) {
    a->send(f);                                    // valid frame
    raw.send(kGroupA, "junk", 4);                  // malformed path
    a->send(make_frame(0x800u, false, false, 0));  // rejected frame
    bool ok = false;
    for (int spin = 0; spin < 1000 && !(ok = b->receive(got)); ++spin) {
      wait_readable(b->fd(), 1);
    }
    if (ok) ++received;
    while (a->receive(got)) {  // a's own echoes and the junk
    }
  }
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_EQ(received, 50);
  EXPECT_EQ(b->counters().rx_frames.value(), 50u);
}

TEST_F(CanbusUdpMulticast, InvalidFramesFailToSend) {
  auto a = open(kGroupA);
  ASSERT_TRUE(a);
  EXPECT_FALSE(a->send(make_frame(0x800u, false, false, 0)));
  EXPECT_FALSE(a->send(make_frame(0x1u, true, false, 9)));
  EXPECT_FALSE(a->send(make_frame(0x1u, true, true, 9)));
  EXPECT_EQ(a->counters().tx_failed.value(), 3u);
  EXPECT_EQ(a->counters().tx_frames.value(), 0u);
}

TEST_F(CanbusUdpMulticast, OpensThroughChannelSpec) {
  ChannelSpec spec;
  std::string error;
  ASSERT_TRUE(parse_channel_spec("udp_multicast:239.74.163.2", spec, error)) << error;
  auto port = open_can_port(spec, nullptr, 0, clock_, error);
  ASSERT_NE(port, nullptr) << error;
  EXPECT_TRUE(port->fd_capable());
  EXPECT_GE(port->fd(), 0);

  std::string bad;
  EXPECT_EQ(UdpMulticastPort::open(0x0A000001u, kPort, nullptr, 0, clock_, bad), nullptr);
  EXPECT_EQ(bad, "udp_multicast: 10.0.0.1:43113: not an IPv4 multicast group");
}

}  // namespace
}  // namespace fg::bus
