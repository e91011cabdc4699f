// Fuzz target: the TC client under any TC-to-ECU traffic.
//
// The input is records of 10 bytes [source: bit 0 clear our TC / set another node, bit 1 a
// transport-delivered message instead of a frame; destination: bit 0 clear us / set global;
// 8 data bytes], each fed to a client (a pool of 8 sections) with 20 ms of polling after it; a
// TC Status first makes the fuzzer's TC ours. The view changes every poll, so the triggers the
// input set up fire. Invariants: a poll sends at most kMaxValuesPerPoll values and the
// connection's few frames, every frame to our TC (or the Working Set Master to global), every
// Value of an (element, DDI) the pool has, at most kMaxTriggers triggers, a refusal only with
// its reason, and no read past the input (ASan).
#include <cstdint>
#include <cstring>
#include <memory>

#include "bus/fake_can_port.h"
#include "fuzz/fuzz_check.h"
#include "isobus/ddop.h"
#include "isobus/tc_client.h"
#include "isobus/vt_client.h"
#include "j1939/id.h"
#include "j1939/transport.h"

namespace {
using fg::isobus::TcClient;

const fg::isobus::Ddop& pool() {
  static const fg::isobus::Ddop ddop = [] {
    fg::isobus::DdopConfig c;
    c.sections = 8;
    for (std::size_t k = 0; k < 8; ++k) c.section_width_mm[k] = 3000;
    return fg::isobus::Ddop(c);
  }();
  return ddop;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const fg::isobus::Ddop& ddop = pool();
  fg::isobus::TcClientConfig config;
  auto client = std::make_unique<TcClient>(ddop, config);
  fg::j1939::TransportProtocol tp(0x80);
  fg::bus::BasicFakeCanPort<64, 4096> out;
  fg::isobus::TcView view;
  fg::core::TimeUs now = 1'000'000;
  bool status_to_all[2] = {false, false};  // 0xF7, 0xF6 sent a TC Status to all: a TC
  for (std::size_t at = 0; at + 10 <= size; at += 10) {
    fg::bus::CanFrame f;
    f.len = 8;
    std::memcpy(f.data.data(), data + at + 2, 8);
    const std::uint8_t source = (data[at] & 1u) == 0 ? 0xF7 : 0xF6;
    const std::uint8_t destination = (data[at + 1] & 1u) == 0 ? 0x80 : 0xFF;
    if ((data[at] & 2u) == 0) {
      if ((f.data[0] & 0x0F) == 0x0E && destination == 0xFF) status_to_all[source & 1u] = true;
      client->on_frame(f, source, destination, now);
    } else {
      fg::j1939::TransportMessage m;
      m.pgn = fg::isobus::kPgnProcessData;
      m.source = source;
      m.destination = destination;
      m.len = 8;
      m.data = f.data.data();
      client->on_message(m, 0x80, now);
    }
    for (int k = 0; k < 2; ++k) {
      now += 10'000;
      view.total_area_m2 += 3;
      view.effective_total_time_s = static_cast<std::uint32_t>(now / 1'000'000);
      view.work_state = static_cast<std::uint8_t>((now / 70'000) % 2);
      view.distance_mm += 25;
      client->poll(now, 0x80, view, out, tp);
      std::size_t values = 0;
      for (std::size_t i = 0; i < out.sent_count(); ++i) {
        const fg::bus::CanFrame& s = out.sent(i);
        const fg::j1939::Id id = fg::j1939::decode_id(s.id);
        FUZZ_CHECK(s.len == 8);
        if (id.pgn == fg::isobus::kPgnWorkingSetMaster) {
          FUZZ_CHECK(id.destination == 0xFF);
          continue;
        }
        FUZZ_CHECK(id.pgn == fg::isobus::kPgnProcessData);
        // Only to the TC we follow, which announced itself to all (after a loss: another).
        FUZZ_CHECK(id.destination == client->tc_address());
        FUZZ_CHECK(status_to_all[id.destination & 1u]);
        if ((s.data[0] & 0x0F) == 0x3) {
          ++values;
          const auto element = static_cast<std::uint16_t>((s.data[0] >> 4) | (s.data[1] << 4));
          const auto ddi = static_cast<std::uint16_t>(s.data[2] | (s.data[3] << 8));
          std::int32_t unused = 0;
          FUZZ_CHECK(ddop.find(element, ddi) != nullptr || ddop.property(element, ddi, unused));
        }
      }
      FUZZ_CHECK(values <= 2 * static_cast<std::size_t>(TcClient::kMaxValuesPerPoll));
      FUZZ_CHECK(out.sent_count() <= 2 * static_cast<std::size_t>(TcClient::kMaxValuesPerPoll) + 4);
      out.clear_sent();
      tp.poll(now, out);
      out.clear_sent();
    }
    FUZZ_CHECK(client->triggers() <= TcClient::kMaxTriggers);
    FUZZ_CHECK((client->state() == TcClient::State::kRefused) ==
               (client->refusal() != TcClient::Refusal::kNone));
  }
  return 0;
}
