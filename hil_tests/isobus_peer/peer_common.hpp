// Shared plumbing of the ISOBUS test peers: the --can channel, AgIsoStack++ start-up, JSON
// event lines on stdout (one object a line, flushed per line), stdin command lines, signals.
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "isobus/hardware_integration/can_hardware_plugin.hpp"
#include "isobus/isobus/can_NAME.hpp"
#include "isobus/isobus/can_internal_control_function.hpp"

namespace fg::isobus_peer {

/// Monotonic time in seconds (CLOCK_MONOTONIC, the same clock as Python's time.monotonic()).
double mono_s();

/// JSON string literal of `s` (quotes included).
std::string json_str(const std::string &s);

/// Writes one JSON object as one line on stdout and flushes (thread-safe). `body` is the
/// object's members without braces, e.g. "\"event\":\"x\",\"n\":1"; "t" (mono_s) is appended.
void emit(const std::string &body);

/// Minimal lookups in one flat-ish JSON command line: the integer after "key": (anywhere in the
/// line, first occurrence) and whether "key" occurs.
bool json_int(const std::string &line, const std::string &key, long long &out);
bool json_has(const std::string &line, const std::string &key);

/// Reads stdin lines in a thread; pop() hands them over (any thread).
class StdinCommands {
 public:
  void start();
  bool pop(std::string &line);
  bool eof() const { return eof_; }

 private:
  std::mutex mutex_;
  std::deque<std::string> lines_;
  std::atomic<bool> eof_{false};
};

/// "udp_multicast:GROUP[:PORT]" (fieldgrid's plugin) or "socketcan:IF" (AgIsoStack++'s own).
/// Returns nullptr and sets `error` for anything else.
std::shared_ptr<isobus::CANHardwarePlugin> make_plugin(const std::string &channel, std::string &error);

/// One CAN channel (index 0) on `plugin`, AgIsoStack++'s hardware threads started; AgIsoStack++'s
/// own log goes to stderr at `log_level` (debug, info, warning, error). False with a message on
/// stderr when the channel does not open.
bool start_can(const std::shared_ptr<isobus::CANHardwarePlugin> &plugin, const std::string &log_level);
void stop_can();

/// What tells the peers' NAMEs apart (ISO 11783-5); the rest is the same for all: industry
/// group 2 (agriculture), every instance 0, manufacturer code 1407.
struct PeerName {
  bool arbitrary_address_capable = false;
  std::uint8_t device_class = 0;
  isobus::NAME::Function function = isobus::NAME::Function::VirtualTerminal;
  long long identity = 0;
};

/// A peer's start: the signal handlers, `channel` opened (make_plugin, start_can) and an
/// internal control function with `name` claiming `address`. nullptr on failure, with a message
/// on stderr and `exit_code` set (2: a bad channel, 1: it does not open).
std::shared_ptr<isobus::InternalControlFunction> start_peer(const std::string &channel,
                                                            const std::string &log_level,
                                                            const PeerName &name,
                                                            long long address, int &exit_code);

/// Set by SIGINT / SIGTERM.
extern std::atomic<bool> g_stop;
void install_signal_handlers();

/// Parses "0x26" / "38".
bool parse_number(const std::string &text, long long &out);

}  // namespace fg::isobus_peer
