#include "bus/channel_spec.h"

#include <gtest/gtest.h>

#include <string>

namespace fg::bus {
namespace {

// Suite names start with "Canbus" so that `ctest -R bus` selects them.

ChannelSpec parse_ok(const char* text) {
  ChannelSpec spec;
  std::string error;
  EXPECT_TRUE(parse_channel_spec(text, spec, error)) << text << ": " << error;
  EXPECT_EQ(to_string(spec), text) << "canonical text round trip";
  return spec;
}

std::string parse_error(const char* text) {
  ChannelSpec spec;
  std::string error;
  EXPECT_FALSE(parse_channel_spec(text, spec, error)) << text;
  EXPECT_FALSE(error.empty()) << text;
  return error;
}

TEST(CanbusChannelSpec, ParsesSocketCan) {
  const ChannelSpec a = parse_ok("socketcan:can0");
  EXPECT_EQ(a.backend, Backend::kSocketCan);
  EXPECT_EQ(a.interface, "can0");
  EXPECT_FALSE(a.fd);
  const ChannelSpec b = parse_ok("socketcan:vcan12,fd");
  EXPECT_EQ(b.interface, "vcan12");
  EXPECT_TRUE(b.fd);
  EXPECT_EQ(parse_ok("socketcan:abcdefghijklmno").interface, "abcdefghijklmno");  // 15 chars
}

TEST(CanbusChannelSpec, ParsesUdpMulticast) {
  const ChannelSpec a = parse_ok("udp_multicast:239.74.163.2");
  EXPECT_EQ(a.backend, Backend::kUdpMulticast);
  EXPECT_EQ(a.group_ipv4, 0xEF4AA302u);
  EXPECT_EQ(a.port, 43113);
  EXPECT_TRUE(a.fd) << "udp_multicast always carries FD, like python-can's default";
  const ChannelSpec b = parse_ok("udp_multicast:224.0.0.1:1");
  EXPECT_EQ(b.group_ipv4, 0xE0000001u);
  EXPECT_EQ(b.port, 1);
  EXPECT_EQ(parse_ok("udp_multicast:239.255.255.255:65535").port, 65535);

  ChannelSpec c;
  std::string error;
  ASSERT_TRUE(parse_channel_spec("udp_multicast:239.74.163.2:43113,fd", c, error)) << error;
  EXPECT_EQ(c.port, 43113);
  EXPECT_EQ(to_string(c), "udp_multicast:239.74.163.2");
}

TEST(CanbusChannelSpec, RejectsWithClearErrors) {
  auto contains = [](const std::string& haystack, const char* needle) {
    return haystack.find(needle) != std::string::npos;
  };
  std::string e = parse_error("virtual:foo");
  EXPECT_TRUE(contains(e, "'virtual:foo'")) << e;
  EXPECT_TRUE(contains(e, "socketcan:IFNAME")) << e;
  EXPECT_TRUE(contains(e, "udp_multicast:IPV4_GROUP")) << e;

  e = parse_error("");
  EXPECT_TRUE(contains(e, "unknown backend")) << e;
  e = parse_error("can0");
  EXPECT_TRUE(contains(e, "'can0'")) << e;

  e = parse_error("socketcan:");
  EXPECT_TRUE(contains(e, "missing interface name")) << e;
  e = parse_error("socketcan:abcdefghijklmnop");  // 16 chars
  EXPECT_TRUE(contains(e, "'abcdefghijklmnop' is too long (at most 15")) << e;
  e = parse_error("socketcan:can/0");
  EXPECT_TRUE(contains(e, "'can/0'")) << e;
  e = parse_error("socketcan:can0,xyz");
  EXPECT_TRUE(contains(e, "unknown option 'xyz' (allowed: 'fd')")) << e;
  e = parse_error("socketcan:can0,");
  EXPECT_TRUE(contains(e, "unknown option ''")) << e;
  e = parse_error("socketcan:can0,fd,classic");
  EXPECT_TRUE(contains(e, "'classic'")) << e;

  e = parse_error("udp_multicast:");
  EXPECT_TRUE(contains(e, "missing group address")) << e;
  e = parse_error("udp_multicast:10.0.0.1");
  EXPECT_TRUE(contains(e, "'10.0.0.1' is not a multicast address")) << e;
  EXPECT_TRUE(contains(e, "224.0.0.0 .. 239.255.255.255")) << e;
  e = parse_error("udp_multicast:240.0.0.1");
  EXPECT_TRUE(contains(e, "not a multicast address")) << e;
  e = parse_error("udp_multicast:239.74.163");
  EXPECT_TRUE(contains(e, "'239.74.163' is not a dotted-quad IPv4 address")) << e;
  e = parse_error("udp_multicast:localhost");
  EXPECT_TRUE(contains(e, "'localhost'")) << e;
  e = parse_error("udp_multicast:239.74.163.2:0");
  EXPECT_TRUE(contains(e, "port '0' is not a number in 1..65535")) << e;
  e = parse_error("udp_multicast:239.74.163.2:65536");
  EXPECT_TRUE(contains(e, "'65536'")) << e;
  e = parse_error("udp_multicast:239.74.163.2:12a");
  EXPECT_TRUE(contains(e, "'12a'")) << e;
  e = parse_error("udp_multicast:239.74.163.2:");
  EXPECT_TRUE(contains(e, "port ''")) << e;
  e = parse_error("udp_multicast:ff15:7079:7468:6f6e:6465:6d6f:6d63:6173");
  EXPECT_TRUE(contains(e, "looks like IPv6; only IPv4 groups")) << e;
  e = parse_error("udp_multicast:239.74.163.2,loud");
  EXPECT_TRUE(contains(e, "unknown option 'loud'")) << e;
}

TEST(CanbusChannelSpec, OpenSocketCanFailsClearly) {
  // This host's kernel has no CAN: socket(PF_CAN) fails. On a kernel with CAN the interface
  // does not exist. Either way the error names the backend and the interface.
  ChannelSpec spec;
  std::string error;
  ASSERT_TRUE(parse_channel_spec("socketcan:fgnocan0", spec, error));
  core::FakeClock clock;
  auto port = open_can_port(spec, nullptr, 0, clock, error);
  EXPECT_EQ(port, nullptr);
  EXPECT_EQ(error.rfind("socketcan: interface fgnocan0: ", 0), 0u) << error;
}

}  // namespace
}  // namespace fg::bus
