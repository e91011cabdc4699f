#include "bus/serial_port.h"

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <utility>

namespace fg::bus {
namespace {

constexpr std::string_view kPrefix = "serial:";

speed_t termios_speed(std::uint32_t baud) {
  switch (baud) {
    case 4800: return B4800;
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 921600: return B921600;
    default: return B0;
  }
}

std::string allowed_bauds() {
  std::string s;
  for (const std::uint32_t b : kSerialBauds) {
    if (!s.empty()) s += ", ";
    s += std::to_string(b);
  }
  return s;
}

}  // namespace

bool parse_serial_spec(std::string_view text, SerialSpec& out, std::string& error) {
  const std::string example = " (expected e.g. 'serial:/dev/ttyS1,115200')";
  if (text.substr(0, kPrefix.size()) != kPrefix) {
    error = "'" + std::string(text) + "' is not a serial port" + example;
    return false;
  }
  const std::string_view rest = text.substr(kPrefix.size());
  const std::size_t comma = rest.find(',');
  const std::string_view device = rest.substr(0, comma);
  if (device.empty() || device[0] != '/') {
    error = "serial: device '" + std::string(device) + "' is not an absolute path" + example;
    return false;
  }
  if (comma == std::string_view::npos) {
    error = "serial: missing baud rate after the device; one of " + allowed_bauds() + example;
    return false;
  }
  const std::string_view baud = rest.substr(comma + 1);
  std::uint32_t value = 0;
  bool digits = !baud.empty() && baud.size() <= 7;
  for (const char c : baud) {
    if (c < '0' || c > '9') {
      digits = false;
      break;
    }
    value = value * 10u + static_cast<std::uint32_t>(c - '0');
  }
  if (!digits || termios_speed(value) == B0) {
    error = "serial: baud rate '" + std::string(baud) + "' is not one of " + allowed_bauds();
    return false;
  }
  out.device.assign(device);
  out.baud = value;
  return true;
}

std::string to_string(const SerialSpec& spec) {
  return std::string(kPrefix) + spec.device + "," + std::to_string(spec.baud);
}

SerialPort::SerialPort(SerialSpec spec) : spec_(std::move(spec)) {}

SerialPort::~SerialPort() { close(); }

int SerialPort::open() {
  close();
  const int fd = ::open(spec_.device.c_str(), O_RDONLY | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    failed_step_ = "open";
    return errno;
  }
  const auto fail = [&](const char* step, int e) {
    ::close(fd);
    failed_step_ = step;
    return e;
  };
  if (!isatty(fd)) return fail("not a terminal", ENOTTY);
  termios t{};
  if (tcgetattr(fd, &t) != 0) return fail("tcgetattr", errno);
  cfmakeraw(&t);
  t.c_cflag |= CLOCAL | CREAD;
  t.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | CRTSCTS);
  t.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
  t.c_cc[VMIN] = 1;  // with O_NONBLOCK: empty = EAGAIN, a read of 0 = hang-up
  t.c_cc[VTIME] = 0;
  const speed_t speed = termios_speed(spec_.baud);
  cfsetispeed(&t, speed);
  cfsetospeed(&t, speed);
  if (tcsetattr(fd, TCSANOW, &t) != 0) return fail("tcsetattr", errno);
  termios check{};
  if (tcgetattr(fd, &check) != 0) return fail("tcgetattr", errno);
  if (cfgetispeed(&check) != speed) return fail("baud not taken", EINVAL);
  tcflush(fd, TCIFLUSH);  // what waited before the open is stale
  fd_ = fd;
  failed_step_ = "";
  return 0;
}

void SerialPort::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

ssize_t SerialPort::read(std::uint8_t* data, std::size_t n) {
  if (fd_ < 0) return 0;
  const ssize_t r = ::read(fd_, data, n);
  if (r > 0) return r;
  if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return 0;
  const int e = r == 0 ? ENODEV : errno;
  close();
  return -e;
}

}  // namespace fg::bus
