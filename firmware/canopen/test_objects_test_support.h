// A small dictionary for the protocol tests: 1000h (ro UNSIGNED32), 2000h sub 1 (rw
// UNSIGNED32, at most 1000), 2001h (rw VISIBLE_STRING), 2002h (wo UNSIGNED8); writes may be
// deferred (kWritePending) to test the server's wait.
#pragma once

#include <cstring>
#include <string>

#include "bus/fake_can_port.h"
#include "canopen/sdo_server.h"

namespace fg::canopen::test {

struct TestObjects : ObjectAccess {
  std::uint32_t device_type = 0x12345678;
  std::uint32_t value = 7;
  std::string text = "hello";
  int writes = 0;
  bool defer = false;  ///< write() answers kWritePending; write_result() returns `result`
  std::uint32_t result = kWritePending;

  std::uint32_t read(std::uint16_t index, std::uint8_t sub, std::uint8_t* out, std::size_t capacity,
                     std::size_t& len) override {
    if (const std::uint32_t code = find(index, sub)) return code;
    if (index == 0x2002) return abort_code::kWriteOnly;
    if (index == 0x2001) {
      len = text.size() < capacity ? text.size() : capacity;
      std::memcpy(out, text.data(), len);
      return 0;
    }
    const std::uint32_t v = index == 0x1000 ? device_type : value;
    std::memcpy(out, &v, 4);
    len = 4;
    return 0;
  }
  std::uint32_t check_write(std::uint16_t index, std::uint8_t sub, std::size_t size) override {
    if (const std::uint32_t code = find(index, sub)) return code;
    if (index == 0x1000) return abort_code::kReadOnly;
    if (index == 0x2000 && size != 0 && size != 4) return abort_code::kLengthMismatch;
    return 0;
  }
  std::uint32_t write(std::uint16_t index, std::uint8_t sub, const std::uint8_t* data,
                      std::size_t len) override {
    if (const std::uint32_t code = check_write(index, sub, len)) return code;
    if (defer) return kWritePending;
    if (index == 0x2001) {
      text.assign(reinterpret_cast<const char*>(data), len);
    } else if (index == 0x2000) {
      std::uint32_t v;
      std::memcpy(&v, data, 4);
      if (v > 1000) return abort_code::kValueTooHigh;
      value = v;
    }
    ++writes;
    return 0;
  }

  std::uint32_t write_result() override { return result; }

 private:
  static std::uint32_t find(std::uint16_t index, std::uint8_t sub) {
    if (index != 0x1000 && index != 0x2000 && index != 0x2001 && index != 0x2002)
      return abort_code::kNoObject;
    if ((index == 0x2000) != (sub == 1) || (index != 0x2000 && sub != 0))
      return abort_code::kNoSubindex;
    return 0;
  }
};

/// An 8-byte SDO request to node `node`.
inline bus::CanFrame request(std::uint8_t node, std::initializer_list<std::uint8_t> bytes) {
  bus::CanFrame f = make_frame(kSdoRxBase + node, 8);
  std::size_t k = 0;
  for (std::uint8_t b : bytes) f.data[k++] = b;
  return f;
}

inline std::uint32_t abort_of(const bus::CanFrame& f) {
  if (f.data[0] != 0x80) return 0;
  return std::uint32_t{f.data[4]} | std::uint32_t{f.data[5]} << 8 | std::uint32_t{f.data[6]} << 16 |
         std::uint32_t{f.data[7]} << 24;
}

}  // namespace fg::canopen::test
