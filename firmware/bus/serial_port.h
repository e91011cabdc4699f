// A serial port for a GNSS receiver's NMEA 0183 (`--gnss serial:/dev/ttyS1,115200`): termios
// raw mode (8N1, no flow control, no echo, no line editing), opened O_NONBLOCK and read in the
// daemon's receive stage without ever blocking.
//
// Grammar: "serial:" DEVICE "," BAUD, DEVICE an absolute path (no ','), BAUD one of
// kSerialBauds (the termios rates a GNSS receiver uses).
//
// Non-blocking reads: VMIN = 1 with O_NONBLOCK, so an empty port is EAGAIN (nothing to read)
// and a read of 0 bytes is a hang-up (a USB adapter unplugged, a pty whose master closed); a
// failing read (EIO) is an error too. Either way the port closes itself and the caller may
// reopen it (open() does not block either: O_NONBLOCK, CLOCAL, no carrier wait).
#pragma once

#include <sys/types.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace fg::bus {

/// The baud rates accepted, each a termios Bxxx constant.
inline constexpr std::array<std::uint32_t, 9> kSerialBauds = {4800,   9600,   19200,  38400, 57600,
                                                              115200, 230400, 460800, 921600};

struct SerialSpec {
  std::string device;  ///< "/dev/ttyS1"
  std::uint32_t baud = 0;
};

/// Parses `text`; false with `error` naming the bad field and what is allowed. Start-up only
/// (allocates).
bool parse_serial_spec(std::string_view text, SerialSpec& out, std::string& error);
/// "serial:/dev/ttyS1,115200". Allocates.
std::string to_string(const SerialSpec& spec);

class SerialPort {
 public:
  /// Copies the spec (the only allocation); opens nothing.
  explicit SerialPort(SerialSpec spec);
  ~SerialPort();
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;

  /// Opens and configures the device: 0, or the errno of the step that failed (failed_step()
  /// names it: "open", "not a terminal", "tcgetattr", "tcsetattr", "baud not taken"). Buffered
  /// input from before the open is discarded. A few system calls; no allocation.
  int open();
  void close();
  bool is_open() const { return fd_ >= 0; }
  const char* failed_step() const { return failed_step_; }
  const SerialSpec& spec() const { return spec_; }

  /// Reads at most `n` bytes without blocking (one read(2)): the count, 0 when nothing is
  /// waiting (or the port is closed), or -errno on an error or hang-up (-ENODEV), after which
  /// the port is closed. No allocation.
  ssize_t read(std::uint8_t* data, std::size_t n);

 private:
  SerialSpec spec_;
  int fd_ = -1;
  const char* failed_step_ = "";
};

}  // namespace fg::bus
