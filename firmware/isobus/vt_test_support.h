// Test support: a `.fgvp` image and a VT as AgIsoStack++'s server answers (VT status every
// second, the connection steps, the pool received by its own transport, commands answered and
// recorded), for the VT client's tests and the daemon's (docs/isobus-vt.md).
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "bus/fake_can_port.h"
#include "io/crc32.h"
#include "isobus/scripted_bus_test_support.h"
#include "isobus/vt_client.h"
#include "j1939/id.h"
#include "j1939/transport.h"

namespace fg::isobus::testing {

using Port = bus::BasicFakeCanPort<512, 512>;
inline constexpr std::uint8_t kEcu = 0x80;
inline constexpr std::uint8_t kVt = 0x26;

/// A `.fgvp` image: `pool_bytes` of pool (a ramp) for `sections` and picture side `side`.
inline std::vector<std::uint8_t> pool_file(std::size_t pool_bytes, int sections = 4, int side = 8,
                                    const char* label = "ABCDEF1") {
  std::vector<std::uint8_t> f(kPoolFileHeaderBytes + pool_bytes);
  std::memcpy(f.data(), "FGVP", 4);
  f[4] = 1;
  f[6] = kPoolFileHeaderBytes;
  std::memcpy(f.data() + 8, label, 7);
  f[15] = 3;
  f[16] = 480 & 0xFF;
  f[17] = 480 >> 8;
  f[18] = static_cast<std::uint8_t>(sections);
  f[19] = static_cast<std::uint8_t>(side);
  for (int k = 0; k < 4; ++k) f[20 + k] = static_cast<std::uint8_t>(pool_bytes >> (8 * k));
  for (std::size_t k = 0; k < pool_bytes; ++k)
    f[kPoolFileHeaderBytes + k] = static_cast<std::uint8_t>(k * 13);
  const std::uint32_t crc = io::crc32(f.data() + kPoolFileHeaderBytes, pool_bytes);
  std::memcpy(f.data() + 24, &crc, 4);
  return f;
}

/// A picture whose every cell is `fill`, or a checkerboard.
struct Picture final : PictureSource {
  Fill fill = Fill::kUnknown;
  bool checker = false;
  Fill cell(int i, int j) const override {
    return checker ? ((i + j) % 2 == 0 ? Fill::kProcessed : Fill::kFree) : fill;
  }
};

/// A VT as AgIsoStack++'s server answers (docs/isobus-vt.md): status every second, the
/// connection steps, the pool received by its own transport, commands answered.
struct FakeVt {
  Port* ecu_in = nullptr;  ///< what the VT sends, the client's receive side
  std::uint8_t ecu = kEcu;  ///< the client's address
  j1939::TransportProtocol tp{kVt};
  Port tp_out;  ///< the VT transport's frames (CTS, EoMA) to the ECU
  std::set<std::string> stored;
  bool answer = true;            ///< answer commands at all
  bool enough_memory = true;
  std::uint16_t mask_px = 480;
  std::uint16_t faulty_object = 0xFFFF;
  std::vector<std::uint8_t> pool;  ///< the last pool received (without 0x11)
  int pools_received = 0;
  int maintenance = 0, init_maintenance = 0, masters = 0;
  std::map<std::uint16_t, std::uint32_t> numbers, fills;
  std::vector<std::uint16_t> masks;
  std::string health;
  std::vector<std::array<std::uint8_t, 8>> echoes;
  std::vector<std::uint8_t> functions;  ///< every 0xE700 function byte from the ECU, in order

  void reply(const std::array<std::uint8_t, 8>& d) { reply_to(d, ecu); }
  void reply_to(const std::array<std::uint8_t, 8>& d, std::uint8_t to) {
    ecu_in->inject(frame(kPgnVtToEcu, kVt, to, d));
  }
  void status() { reply_to({0xFE, ecu, 0xE8, 0x03, 0xD0, 0x07, 0, 0}, j1939::kGlobalAddress); }

  void on_command(const std::uint8_t* d, std::size_t len, core::TimeUs now) {
    functions.push_back(d[0]);
    std::array<std::uint8_t, 8> r;
    r.fill(0xFF);
    r[0] = d[0];
    switch (d[0]) {
      case 0xFF:
        ++maintenance;
        if (d[1] & 1) ++init_maintenance;
        return;
      case 0xC0: r[1] = 4; r[2] = enough_memory ? 0 : 1; break;
      case 0xC2: r[1] = 0; r[4] = 64; r[5] = 64; r[6] = 6; r[7] = 6; break;
      case 0xC3: r[5] = 0xFF; r[6] = 0x7F; r[7] = 0x8F; break;
      case 0xC7: r[1] = 0; r[2] = 2; r[3] = 0x0F; r[4] = mask_px & 0xFF; r[5] = mask_px >> 8;
                 r[6] = mask_px & 0xFF; r[7] = mask_px >> 8; break;
      case 0xDF: {
        std::vector<std::uint8_t> m{0xE0, static_cast<std::uint8_t>(stored.size())};
        for (const std::string& s : stored) m.insert(m.end(), s.begin(), s.end());
        while (m.size() < 8) m.push_back(0xFF);
        if (m.size() == 8) {
          std::array<std::uint8_t, 8> a;
          std::copy(m.begin(), m.end(), a.begin());
          reply(a);
        } else {
          EXPECT_TRUE(tp.send(kPgnVtToEcu, ecu, m.data(), m.size(), now).valid());
        }
        return;
      }
      case 0xD1: r[5] = stored.count(std::string(reinterpret_cast<const char*>(d + 1), 7)) ? 0 : 2;
                 break;
      case 0xD0: stored.insert(std::string(reinterpret_cast<const char*>(d + 1), 7)); r[5] = 0;
                 break;
      case 0x12: r[1] = 0; r[2] = r[3] = 0xFF; r[4] = faulty_object & 0xFF;
                 r[5] = faulty_object >> 8; r[6] = 0; break;
      case 0x11: pool.assign(d + 1, d + len); ++pools_received; return;
      case 0xA8: {
        const std::uint16_t id = static_cast<std::uint16_t>(d[1] | d[2] << 8);
        std::uint32_t v;
        std::memcpy(&v, d + 4, 4);
        numbers[id] = v;
        r[1] = d[1]; r[2] = d[2]; r[3] = 0; std::memcpy(r.data() + 4, d + 4, 4);
        break;
      }
      case 0xAF: {
        const std::uint16_t id = static_cast<std::uint16_t>(d[1] | d[2] << 8);
        std::uint32_t v;
        std::memcpy(&v, d + 4, 4);
        EXPECT_EQ(d[3], 5) << "the fill attributes AID";
        fills[id] = v;
        r[1] = d[1]; r[2] = d[2]; r[3] = d[3]; r[4] = 0;
        break;
      }
      case 0xAD: masks.push_back(static_cast<std::uint16_t>(d[3] | d[4] << 8));
                 r[1] = d[3]; r[2] = d[4]; r[3] = 0; break;
      case 0xB3: {
        const std::size_t n = static_cast<std::size_t>(d[3] | d[4] << 8);
        health.assign(reinterpret_cast<const char*>(d + 5), std::min(n, len - 5));
        r[1] = r[2] = 0xFF; r[3] = d[1]; r[4] = d[2]; r[5] = 0;
        break;
      }
      case 0x00:  // the answers to what the VT initiated: soft key, button, pointing event,
      case 0x01:  // VT Change Active Mask, user-layout hide / show
      case 0x02:
      case 0x06:
      case 0x09: {
        std::array<std::uint8_t, 8> e;
        std::memcpy(e.data(), d, 8);
        echoes.push_back(e);
        return;
      }
      default: return;
    }
    if (answer) reply(r);
  }
  /// Takes the ECU's frames (from its port) as the VT sees them.
  void hear(const Port& ecu_out, core::TimeUs now) {
    for (std::size_t i = 0; i < ecu_out.sent_count(); ++i) {
      const bus::CanFrame& f = ecu_out.sent(i);
      const j1939::Id id = j1939::decode_id(f.id);
      if (id.pgn == kPgnWorkingSetMaster) ++masters;
      if (id.pgn == kPgnEcuToVt && id.destination == kVt) on_command(f.data.data(), f.len, now);
      tp.on_frame(f, now, tp_out);
    }
    while (const j1939::TransportMessage* m = tp.front_message()) {
      if (m->pgn == kPgnEcuToVt) on_command(m->data, m->len, now);
      tp.pop_message();
    }
  }
};

}  // namespace fg::isobus::testing
