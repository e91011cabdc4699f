// Fuzz target: the python-can udp_multicast datagram codec (bus/msgpack_frame.h).
//
// Every input is used twice:
// 1. as a datagram: decode_msgpack_frame must not read outside it (libFuzzer's buffer is exactly
//    its size) and, when it decodes, hand over only a frame a CanFrame can carry (11/29-bit id in
//    range, classic <= 8 bytes or a valid FD length, bit-rate switch only on FD); that frame and
//    the sender's timestamp re-encode to at most kMsgpackFrameMaxSize bytes and decode back to
//    the same frame and the same timestamp bits; and no strict prefix of the datagram decodes.
// 2. as the fields of a frame (id u32, flags u8, length u8, data): every frame the encoder
//    accepts decodes back equal, and every valid frame is accepted.
#include <cstdint>
#include <cstring>

#include "bus/msgpack_frame.h"
#include "fuzz/fuzz_check.h"

namespace fg::bus {
namespace {

bool same(const CanFrame& a, const CanFrame& b) {
  return a.id == b.id && a.len == b.len && a.extended == b.extended && a.fd == b.fd &&
         a.brs == b.brs && std::memcmp(a.data.data(), b.data.data(), a.len) == 0;
}

bool bits_equal(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

void check_frame(const CanFrame& f) {
  FUZZ_CHECK(f.extended ? f.id < 0x20000000u : f.id < 0x800u);
  FUZZ_CHECK(f.fd ? is_valid_fd_len(f.len) : f.len <= kClassicMaxLen);
  FUZZ_CHECK(!f.brs || f.fd);
  FUZZ_CHECK(f.timestamp_us == 0);
}

void as_datagram(const std::uint8_t* data, std::size_t size) {
  CanFrame f;
  double ts = -1.0;
  const MsgpackError e = decode_msgpack_frame(data, size, f, &ts);
  FUZZ_CHECK(to_string(e) != nullptr && to_string(e)[0] != '?');
  if (e != MsgpackError::kOk) return;
  check_frame(f);
  std::uint8_t buf[kMsgpackFrameMaxSize];
  const std::size_t n = encode_msgpack_frame(f, ts, buf, sizeof buf);
  FUZZ_CHECK(n > 0 && n <= kMsgpackFrameMaxSize);
  CanFrame g;
  double ts2 = 0.0;
  FUZZ_CHECK(decode_msgpack_frame(buf, n, g, &ts2) == MsgpackError::kOk);
  FUZZ_CHECK(same(f, g) && bits_equal(ts, ts2));
  // The map header promises its entries: a datagram cut short never decodes.
  for (std::size_t cut = 0; cut < size; ++cut) {
    CanFrame h;
    FUZZ_CHECK(decode_msgpack_frame(data, cut, h) != MsgpackError::kOk);
  }
}

void as_fields(const std::uint8_t* data, std::size_t size) {
  if (size < 6) return;
  CanFrame f;
  std::memcpy(&f.id, data, 4);
  const std::uint8_t flags = data[4];
  f.extended = (flags & 1u) != 0;
  f.fd = (flags & 2u) != 0;
  f.brs = (flags & 4u) != 0;
  if ((flags & 8u) != 0) f.id &= f.extended ? 0x1FFFFFFFu : 0x7FFu;  // mostly in range
  f.len = data[5] % 65;
  const std::size_t avail = size - 6;
  std::memcpy(f.data.data(), data + 6, f.len < avail ? f.len : avail);
  double ts = 0.0;
  if (size >= 14u + f.len) std::memcpy(&ts, data + 6 + f.len, 8);
  const bool valid = (f.extended ? f.id < 0x20000000u : f.id < 0x800u) &&
                     (f.fd ? is_valid_fd_len(f.len) : (f.len <= kClassicMaxLen && !f.brs));
  std::uint8_t buf[kMsgpackFrameMaxSize];
  const std::size_t n = encode_msgpack_frame(f, ts, buf, sizeof buf);
  FUZZ_CHECK((n > 0) == valid);
  if (n == 0) return;
  FUZZ_CHECK(n <= kMsgpackFrameMaxSize);
  // a buffer one byte short is refused, never overrun
  FUZZ_CHECK(encode_msgpack_frame(f, ts, buf, n - 1) == 0);
  CanFrame g;
  double ts2 = 0.0;
  FUZZ_CHECK(decode_msgpack_frame(buf, n, g, &ts2) == MsgpackError::kOk);
  FUZZ_CHECK(same(f, g) && bits_equal(ts, ts2));
}

}  // namespace
}  // namespace fg::bus

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fg::bus::as_datagram(data, size);
  fg::bus::as_fields(data, size);
  return 0;
}
