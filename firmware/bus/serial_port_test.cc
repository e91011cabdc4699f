#include "bus/serial_port.h"

#include <gtest/gtest.h>
#include <poll.h>

#include <cerrno>
#include <string>

#include "bus/pty_test_support.h"

namespace fg::bus {
namespace {

/// Reads what arrives within `timeout_ms` (pty writes reach the slave through the kernel's
/// flip buffer), at most `n` bytes in one read.
ssize_t read_when_ready(SerialPort& port, std::uint8_t* buf, std::size_t n, int timeout_ms = 1000) {
  for (int waited = 0; waited < timeout_ms; ++waited) {
    const ssize_t r = port.read(buf, n);
    if (r != 0) return r;
    poll(nullptr, 0, 1);
  }
  return 0;
}

TEST(SerialSpec, ParsesDeviceAndBaud) {
  SerialSpec s;
  std::string error;
  ASSERT_TRUE(parse_serial_spec("serial:/dev/ttyS1,115200", s, error)) << error;
  EXPECT_EQ(s.device, "/dev/ttyS1");
  EXPECT_EQ(s.baud, 115200u);
  EXPECT_EQ(to_string(s), "serial:/dev/ttyS1,115200");
  for (const std::uint32_t b : kSerialBauds) {
    EXPECT_TRUE(parse_serial_spec("serial:/dev/ttyUSB0," + std::to_string(b), s, error)) << b;
  }
}

TEST(SerialSpec, ErrorsNameTheFieldAndTheAllowedValues) {
  SerialSpec s;
  std::string error;
  EXPECT_FALSE(parse_serial_spec("serial:/dev/ttyS1,12345", s, error));
  EXPECT_EQ(error,
            "serial: baud rate '12345' is not one of 4800, 9600, 19200, 38400, 57600, 115200, "
            "230400, 460800, 921600");
  EXPECT_FALSE(parse_serial_spec("serial:/dev/ttyS1,fast", s, error));
  EXPECT_NE(error.find("baud rate 'fast'"), std::string::npos) << error;
  EXPECT_FALSE(parse_serial_spec("serial:/dev/ttyS1", s, error));
  EXPECT_NE(error.find("missing baud rate"), std::string::npos) << error;
  EXPECT_FALSE(parse_serial_spec("serial:ttyS1,115200", s, error));
  EXPECT_NE(error.find("device 'ttyS1' is not an absolute path"), std::string::npos) << error;
  EXPECT_FALSE(parse_serial_spec("socketcan:can0", s, error));
  EXPECT_NE(error.find("is not a serial port"), std::string::npos) << error;
}

TEST(SerialPort, MissingDeviceOrNotATerminalFailsToOpen) {
  SerialPort missing({"/dev/fieldgrid-no-such-tty", 115200});
  EXPECT_EQ(missing.open(), ENOENT);
  EXPECT_STREQ(missing.failed_step(), "open");
  EXPECT_FALSE(missing.is_open());
  SerialPort null({"/dev/null", 115200});
  EXPECT_EQ(null.open(), ENOTTY);
  EXPECT_STREQ(null.failed_step(), "not a terminal");
}

TEST(SerialPort, ReadsWhatTheReceiverSendsWithoutBlockingAndBounded) {
  PtyPair pty;
  ASSERT_TRUE(pty.ok());
  SerialPort port({pty.slave_path(), 115200});
  ASSERT_EQ(port.open(), 0) << port.failed_step();
  std::uint8_t buf[512];
  EXPECT_EQ(port.read(buf, sizeof buf), 0);  // nothing waiting: no block, no error
  const std::string line = "$GPHDT,274.07,T*03\r\n";
  ASSERT_TRUE(pty.send(line));
  ASSERT_EQ(read_when_ready(port, buf, sizeof buf), static_cast<ssize_t>(line.size()));
  EXPECT_EQ(std::string(reinterpret_cast<char*>(buf), line.size()), line);  // raw: CR LF kept
  // More than one read's worth: the read is bounded, the rest waits.
  const std::string burst(700, 'x');
  ASSERT_TRUE(pty.send(burst));
  std::size_t total = 0;
  for (int k = 0; k < 10 && total < burst.size(); ++k) {
    const ssize_t r = read_when_ready(port, buf, sizeof buf);
    ASSERT_GT(r, 0);
    ASSERT_LE(r, 512);
    total += static_cast<std::size_t>(r);
  }
  EXPECT_EQ(total, burst.size());
}

TEST(SerialPort, AVanishedReceiverIsAnErrorAndThePortCloses) {
  PtyPair pty;
  ASSERT_TRUE(pty.ok());
  SerialPort port({pty.slave_path(), 115200});
  ASSERT_EQ(port.open(), 0) << port.failed_step();
  pty.close_master();
  std::uint8_t buf[64];
  EXPECT_EQ(port.read(buf, sizeof buf), -ENODEV);  // the slave reads as hung up
  EXPECT_FALSE(port.is_open());
  EXPECT_EQ(port.read(buf, sizeof buf), 0);  // closed: nothing, no second error
}

}  // namespace
}  // namespace fg::bus
