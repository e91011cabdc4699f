#include "gpio/gpiod_board.h"

#ifdef FIELDGRID_HAVE_LIBGPIOD
#include <gpiod.h>

#include <gpiod.hpp>

#include <cerrno>
#include <cstring>
#include <exception>
#include <system_error>
#include <utility>
#endif

namespace fg::gpio {

#ifndef FIELDGRID_HAVE_LIBGPIOD

bool gpiod_available() { return false; }

std::unique_ptr<Board> open_gpiod_board(const GpioConfig&, std::string& error) {
  error =
      "gpio.enabled = true: this fieldgridd was built without libgpiod (libgpiod-dev was not "
      "found at configure time); install libgpiod-dev and rebuild, or set gpio.enabled = false";
  return nullptr;
}

#else

namespace {

constexpr const char* kConsumer = "fieldgridd";

// The cycle's reads and writes use the C API on the requested line: the 1.6 C++ bindings
// line::get_value() / set_value() go through a heap-allocated line_bulk (3 allocations per call,
// measured on gpio-sim), gpiod_line_get_value() / _set_value() are one ioctl on a stack bulk.
class GpiodInput final : public InputLine {
 public:
  explicit GpiodInput(::gpiod_line* line) : line_(line) {}
  bool read(bool& active) override {
    const int v = ::gpiod_line_get_value(line_);
    if (v < 0) return false;  // the chip went away: counted by the caller
    active = v != 0;
    return true;
  }

 private:
  ::gpiod_line* line_;
};

class GpiodOutput final : public OutputLine {
 public:
  explicit GpiodOutput(::gpiod_line* line) : line_(line) {}
  bool write(bool active) override { return ::gpiod_line_set_value(line_, active ? 1 : 0) == 0; }

 private:
  ::gpiod_line* line_;
};

std::string chip_text(const gpiod::chip& chip) { return chip.name() + " [" + chip.label() + "]"; }

std::string quoted(const std::string& s) { return "\"" + s + "\""; }

/// "0 \"WORK\", 1 unnamed, ..." (at most 16 lines, then "...").
std::string line_list(const gpiod::chip& chip) {
  std::string s;
  const unsigned n = chip.num_lines();
  for (unsigned i = 0; i < n && i < 16; ++i) {
    const std::string name = chip.get_line(i).name();
    s += (i ? ", " : "") + std::to_string(i) + " " + (name.empty() ? "unnamed" : quoted(name));
  }
  return n > 16 ? s + ", ..." : s;
}

std::string chips_found() {
  std::string s;
  try {
    for (const gpiod::chip& c : gpiod::make_chip_iter()) {
      s += (s.empty() ? "" : ", ") + chip_text(c) + " " + std::to_string(c.num_lines()) + " lines";
    }
  } catch (const std::exception& e) {
    return std::string("cannot list chips: ") + e.what();
  }
  return s.empty() ? "none" : s;
}

/// The line `text` of `key` on `chip`; false and `error` when it is not there or in use.
bool find_line(const gpiod::chip& chip, const char* key, const std::string& text, gpiod::line& out,
               std::string& error) {
  LineRef ref;
  if (!parse_line_ref(text, ref)) {
    error = std::string(key) + " = " + quoted(text) + ": not a line name or offset";
    return false;
  }
  if (ref.by_offset) {
    if (ref.offset >= chip.num_lines()) {
      error = std::string(key) + " = " + quoted(text) + ": " + chip_text(chip) + " has " +
              std::to_string(chip.num_lines()) + " lines (offsets 0 .. " +
              std::to_string(chip.num_lines() == 0 ? 0 : chip.num_lines() - 1) + ")";
      return false;
    }
    out = chip.get_line(ref.offset);
  } else {
    out = chip.find_line(ref.name);
    if (!out) {
      error = std::string(key) + " = " + quoted(text) + ": no line of that name on " +
              chip_text(chip) + " (lines: " + line_list(chip) + ")";
      return false;
    }
  }
  if (out.is_used()) {
    error = std::string(key) + " = " + quoted(text) + ": line " + std::to_string(out.offset()) +
            " of " + chip_text(chip) + " is in use" +
            (out.consumer().empty() ? "" : " by " + quoted(out.consumer()));
    return false;
  }
  return true;
}

class GpiodBoard final : public Board {
 public:
  /// Takes `chip` (closed, and with it every requested line released, on destruction).
  GpiodBoard(::gpiod_chip* chip, ::gpiod_line* sw, ::gpiod_line* led, ::gpiod_line* wd,
             std::string text)
      : chip_(chip),
        sw_(sw),
        led_(led),
        wd_(wd),
        has_watchdog_(wd != nullptr),
        text_(std::move(text)) {}
  ~GpiodBoard() override {
    led_.write(false);  // dark after an orderly stop
    ::gpiod_chip_close(chip_);
  }
  GpiodBoard(const GpiodBoard&) = delete;
  GpiodBoard& operator=(const GpiodBoard&) = delete;
  InputLine& work_switch() override { return sw_; }
  OutputLine& led() override { return led_; }
  OutputLine* watchdog() override { return has_watchdog_ ? &wd_ : nullptr; }
  std::string describe() const override { return text_; }

 private:
  ::gpiod_chip* chip_;
  GpiodInput sw_;
  GpiodOutput led_;
  GpiodOutput wd_;
  bool has_watchdog_;
  std::string text_;
};

}  // namespace

bool gpiod_available() { return true; }

std::unique_ptr<Board> open_gpiod_board(const GpioConfig& c, std::string& error) {
  gpiod::chip chip;
  try {
    chip.open(c.chip, gpiod::chip::OPEN_LOOKUP);
  } catch (const std::exception& e) {
    const auto* se = dynamic_cast<const std::system_error*>(&e);
    const bool absent =
        se != nullptr && (se->code().value() == ENOENT || se->code().value() == ENODEV);
    error = "gpio.chip = " + quoted(c.chip) + ": " +
            (absent ? std::string("no such GPIO chip") : std::string("cannot open: ") + e.what()) +
            " (found: " + chips_found() + ")";
    return nullptr;
  }
  // The C++ bindings look the lines up and explain what is missing; the lines are requested
  // through the C API (see GpiodInput) on the chip the lookup resolved.
  gpiod::line sw, led, wd;
  const bool has_watchdog = !c.watchdog_line.empty();
  std::string text;
  try {
    if (!find_line(chip, "gpio.work_switch_line", c.work_switch_line, sw, error) ||
        !find_line(chip, "gpio.led_line", c.led_line, led, error) ||
        (has_watchdog && !find_line(chip, "gpio.watchdog_line", c.watchdog_line, wd, error))) {
      return nullptr;
    }
    auto describe = [](const gpiod::line& l) {
      return (l.name().empty() ? std::string("unnamed") : quoted(l.name())) + " (" +
             std::to_string(l.offset()) + ")";
    };
    text = chip_text(chip) + ": work switch " + describe(sw) +
           (c.work_switch_active_low ? " active-low" : "") + ", LED " + describe(led) +
           ", watchdog " + (has_watchdog ? describe(wd) : std::string("none"));
  } catch (const std::exception& e) {
    error = "gpio.chip = " + quoted(c.chip) + ": reading the lines of " + chip_text(chip) +
            " failed: " + e.what();
    return nullptr;
  }
  ::gpiod_chip* cchip = ::gpiod_chip_open_by_name(chip.name().c_str());
  if (cchip == nullptr) {
    error = "gpio.chip = " + quoted(c.chip) + ": cannot open " + chip.name() + ": " +
            std::strerror(errno);
    return nullptr;
  }
  auto request = [&](const char* key, const gpiod::line& l, bool input) -> ::gpiod_line* {
    ::gpiod_line* cl = ::gpiod_chip_get_line(cchip, l.offset());
    const int flags = input && c.work_switch_active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
    const int rc = cl == nullptr ? -1
                   : input       ? ::gpiod_line_request_input_flags(cl, kConsumer, flags)
                                 : ::gpiod_line_request_output(cl, kConsumer, 0);  // inactive
    if (rc != 0) {
      error = std::string(key) + ": requesting line " + std::to_string(l.offset()) + " of " +
              chip_text(chip) + " failed: " + std::strerror(errno);
      return nullptr;
    }
    return cl;
  };
  ::gpiod_line* csw = request("gpio.work_switch_line", sw, true);
  ::gpiod_line* cled = csw != nullptr ? request("gpio.led_line", led, false) : nullptr;
  ::gpiod_line* cwd =
      cled != nullptr && has_watchdog ? request("gpio.watchdog_line", wd, false) : nullptr;
  if (csw == nullptr || cled == nullptr || (has_watchdog && cwd == nullptr)) {
    ::gpiod_chip_close(cchip);  // releases what was requested
    return nullptr;
  }
  return std::make_unique<GpiodBoard>(cchip, csw, cled, cwd, std::move(text));
}

#endif

}  // namespace fg::gpio
