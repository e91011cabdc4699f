// Fuzz target: isobus::parse_pool_file() and the VT client under any VT-to-ECU traffic.
//
// Byte 0 bit 0 set: the rest is a `.fgvp` image for parse_pool_file() (invariants: a parsed
// file's pool lies inside the input and its fields are in range). Else the rest is records of
// 10 bytes [source: 0 our VT / 1 another node, destination: 0 us / 1 global, 8 data bytes],
// each fed to a client (a valid pool) with 20 ms of polling after it; a VT Status to all makes
// its sender our VT (again after a loss). Invariants: never more commands awaiting responses than the bound (sent
// - answered - timed out), "New field" only from our VT's soft key, a refusal only with its
// reason, and no read past the input (ASan).
#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include "bus/fake_can_port.h"
#include "fuzz/fuzz_check.h"
#include "io/crc32.h"
#include "isobus/vt_client.h"
#include "j1939/transport.h"

namespace {
using fg::isobus::Fill;
using fg::isobus::PoolFile;
using fg::isobus::VtClient;

struct Blank final : fg::isobus::PictureSource {
  Fill cell(int i, int j) const override { return (i + j) % 3 == 0 ? Fill::kProcessed : Fill::kFree; }
};

std::vector<std::uint8_t> valid_pool() {
  std::vector<std::uint8_t> f(fg::isobus::kPoolFileHeaderBytes + 2000, 0);
  std::memcpy(f.data(), "FGVP", 4);
  f[4] = 1;
  f[6] = 32;
  std::memcpy(f.data() + 8, "FUZZ001", 7);
  f[15] = 3;
  f[16] = 480 & 0xFF;
  f[17] = 480 >> 8;
  f[18] = 4;
  f[19] = 6;
  f[20] = 2000 & 0xFF;
  f[21] = 2000 >> 8;
  const std::uint32_t crc = fg::io::crc32(f.data() + 32, 2000);
  std::memcpy(f.data() + 24, &crc, 4);
  return f;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const bool pool_mode = (data[0] & 1u) != 0;
  ++data;
  --size;
  if (pool_mode) {
    std::unique_ptr<std::uint8_t[]> bytes(new std::uint8_t[size > 0 ? size : 1]);
    if (size > 0) std::memcpy(bytes.get(), data, size);
    PoolFile p;
    if (fg::isobus::parse_pool_file(bytes.get(), size, p) != fg::isobus::PoolFileError::kOk)
      return 0;
    FUZZ_CHECK(p.pool == bytes.get() + fg::isobus::kPoolFileHeaderBytes);
    FUZZ_CHECK(fg::isobus::kPoolFileHeaderBytes + p.pool_size == size);
    FUZZ_CHECK(p.sections >= 1 && p.sections <= fg::isobus::kMaxVtSections);
    FUZZ_CHECK(p.picture_side >= fg::isobus::kMinPictureSide &&
               p.picture_side <= fg::isobus::kMaxPictureSide);
    return 0;
  }
  static const std::vector<std::uint8_t> file = valid_pool();
  PoolFile pool;
  FUZZ_CHECK(fg::isobus::parse_pool_file(file.data(), file.size(), pool) ==
             fg::isobus::PoolFileError::kOk);
  fg::isobus::VtClientConfig config;
  auto client = std::make_unique<VtClient>(pool, config);
  fg::j1939::TransportProtocol tp(0x80);
  fg::bus::BasicFakeCanPort<64, 4096> out;
  fg::isobus::VtView view;
  Blank picture;
  fg::core::TimeUs now = 1'000'000;
  for (std::size_t at = 0; at + 10 <= size; at += 10) {
    fg::bus::CanFrame f;
    f.len = 8;
    std::memcpy(f.data.data(), data + at + 2, 8);
    const std::uint8_t source = (data[at] & 1u) == 0 ? 0x26 : 0x27;
    const std::uint8_t destination = (data[at + 1] & 1u) == 0 ? 0x80 : 0xFF;
    const std::uint8_t our_vt = client->vt_address();  // the VT this frame may speak for
    client->on_frame(f, source, destination, now);
    for (int k = 0; k < 2; ++k) {
      now += 10'000;
      view.numbers[0] = static_cast<std::uint32_t>(now / 10'000);
      client->poll(now, 0x80, view, picture, out, tp);
      tp.poll(now, out);
      out.clear_sent();
    }
    const VtClient::Counters& c = client->counters();
    // Each connected spell leaves at most max_outstanding unanswered when it ends.
    FUZZ_CHECK(c.commands_sent.value() <=
               c.responses.value() + c.response_timeouts.value() +
                   static_cast<std::uint64_t>(config.max_outstanding) * c.connects.value());
    if (client->take_new_field_press()) {
      FUZZ_CHECK(source == our_vt);
      FUZZ_CHECK(f.data[0] == 0x00 && f.data[1] == 0 && f.data[2] == 0xB8 && f.data[3] == 0x0B);
    }
    FUZZ_CHECK((client->state() == VtClient::State::kRefused) ==
               (client->refusal() != VtClient::Refusal::kNone));
  }
  return 0;
}
