// Fuzz target: LiDAR scan frames (proto/lidar_frames.h): the frame decoder and the
// LidarScanAssembler over frame sequences with time steps, against a reference model.
//
// Input: u16 configured beam count (1 .. 1081), then records until the input ends, each
//   ctrl u8: bit 0 well-formed (else the 64 data bytes come from the input), bit 1 the frame's
//            length from the input (else 64), bits 2-7 a time step in 1 ms units
//   well-formed: sequence u8, first beam u16 (mod 1081), beams u8 (1 .. 19, clipped to the
//            scan capacity), flags u8 (bit 0 last), then per beam range u16 + class u8.
//
// Checked: decoding reads nothing past the frame's length (the buffer's tail 0x00 and 0xFF
// decode alike); a kOk frame has 1..19 beams inside the capacity and re-encodes to the same
// bytes (header, beams); every scan the assembler completes equals the model's scan: the
// configured beam count from index 0, its first frame's time, every beam's status / range /
// class as the last frame of that scan set it (ranges <= 65000 mm when valid), and the
// counters frames, scans and scans_incomplete (a scan with a beam never received).
#include <array>
#include <cstdint>
#include <cstring>

#include "fuzz/fuzz_check.h"
#include "proto/lidar_frames.h"
#include "sensor/lidar_scan.h"

namespace fg::proto {
namespace {

bus::CanFrame with_tail(const bus::CanFrame& f, std::uint8_t fill) {
  bus::CanFrame g = f;
  for (std::size_t i = f.len; i < g.data.size(); ++i) g.data[i] = fill;
  return g;
}

bool same(const LidarFrame& a, const LidarFrame& b) {
  if (a.sequence != b.sequence || a.first_beam != b.first_beam || a.count != b.count ||
      a.last != b.last) {
    return false;
  }
  for (unsigned k = 0; k < a.count; ++k) {
    if (a.range_mm[k] != b.range_mm[k] || a.class_id[k] != b.class_id[k]) return false;
  }
  return true;
}

/// The assembler's documented behaviour, written plainly.
struct Model {
  std::uint16_t beam_count = 0;
  bool active = false;
  std::uint8_t sequence = 0;
  core::TimeUs stamp_us = 0;
  std::array<sensor::LidarBeam, sensor::kMaxLidarBeams> beams{};
  std::array<bool, sensor::kMaxLidarBeams> received{};
  std::uint64_t scans = 0;
  std::uint64_t incomplete = 0;

  void emit(sensor::LidarScan& out) {
    out.sequence = sequence;
    out.first_beam = 0;
    out.beam_count = beam_count;
    out.stamp_us = stamp_us;
    bool whole = true;
    for (std::uint16_t b = 0; b < beam_count; ++b) {
      out.beams[b] = beams[b];
      whole = whole && received[b];
    }
    ++scans;
    if (!whole) ++incomplete;
    active = false;
  }

  bool accept(const LidarFrame& f, core::TimeUs now, sensor::LidarScan& out) {
    bool emitted = false;
    if (active && f.sequence != sequence) {
      emit(out);
      emitted = true;
    }
    if (!active) {
      active = true;
      sequence = f.sequence;
      stamp_us = now;
      beams.fill(sensor::LidarBeam{});
      received.fill(false);
    }
    for (unsigned k = 0; k < f.count; ++k) {
      const unsigned b = f.first_beam + k;
      if (b >= beam_count) break;
      sensor::LidarBeam& beam = beams[b];
      const std::uint16_t r = f.range_mm[k];
      beam.class_id = f.class_id[k];
      if (r == kRangeNoReturn) {
        beam.status = sensor::BeamStatus::kNoReturn;
      } else if (r == kRangeError || r > kRangeMaxValid) {
        beam.status = sensor::BeamStatus::kMissing;
      } else {
        beam.status = sensor::BeamStatus::kValid;
        beam.range_mm = r;
      }
      received[b] = true;
    }
    if (f.last && !emitted) {
      emit(out);
      return true;
    }
    return emitted;
  }
};

void check_same_scan(const sensor::LidarScan& got, const sensor::LidarScan& want) {
  FUZZ_CHECK(got.sequence == want.sequence && got.first_beam == 0 &&
             got.beam_count == want.beam_count && got.stamp_us == want.stamp_us);
  FUZZ_CHECK(got.beam_count >= 1 && got.beam_count <= sensor::kMaxLidarBeams);
  for (std::uint16_t b = 0; b < got.beam_count; ++b) {
    const sensor::LidarBeam& g = got.beams[b];
    const sensor::LidarBeam& w = want.beams[b];
    FUZZ_CHECK(static_cast<unsigned>(g.status) <= 2);
    FUZZ_CHECK(g.status == w.status && g.class_id == w.class_id);
    if (g.status == sensor::BeamStatus::kValid) {
      FUZZ_CHECK(g.range_mm == w.range_mm && g.range_mm <= kRangeMaxValid);
    }
  }
}

}  // namespace
}  // namespace fg::proto

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace fg::proto;
  fg::fuzz::Input in(data, size);
  const auto beam_count = static_cast<std::uint16_t>(1 + in.u16() % fg::sensor::kMaxLidarBeams);
  LidarScanAssembler assembler(beam_count);
  Model model;
  model.beam_count = beam_count;
  fg::core::TimeUs now = 5'000'000;
  std::uint64_t frames = 0;
  // Scans are ~4.3 KiB each: static, so the harness stays light on the stack.
  static fg::sensor::LidarScan got;
  static fg::sensor::LidarScan want;
  while (!in.empty()) {
    const std::uint8_t ctrl = in.u8();
    now += static_cast<fg::core::TimeUs>(ctrl >> 2) * 1000;
    fg::bus::CanFrame f;
    if ((ctrl & 0x01u) != 0) {
      LidarFrame v;
      v.sequence = in.u8();
      v.first_beam = static_cast<std::uint16_t>(in.u16() % fg::sensor::kMaxLidarBeams);
      unsigned n = 1 + in.u8() % kLidarBeamsPerFrame;
      if (v.first_beam + n > fg::sensor::kMaxLidarBeams)
        n = fg::sensor::kMaxLidarBeams - v.first_beam;
      v.count = static_cast<std::uint8_t>(n);
      v.last = (in.u8() & 1u) != 0;
      for (unsigned k = 0; k < n; ++k) {
        v.range_mm[k] = static_cast<std::uint16_t>(in.u16());
        v.class_id[k] = in.u8();
      }
      f = encode_lidar_frame(v, 0x40);
      LidarFrame back;
      FUZZ_CHECK(decode_lidar_frame(f, back) == Decode::kOk && same(back, v));
    } else {
      f.fd = true;
      f.len = 64;
      in.bytes(f.data.data(), 64);
    }
    if ((ctrl & 0x02u) != 0) f.len = static_cast<std::uint8_t>(in.u8() % 65);

    LidarFrame a;
    LidarFrame b;
    const Decode da = decode_lidar_frame(with_tail(f, 0x00), a);
    const Decode db = decode_lidar_frame(with_tail(f, 0xFF), b);
    FUZZ_CHECK(da == db);
    if (da != Decode::kOk) continue;  // the daemon counts it (sensor_rx_malformed) and drops it
    FUZZ_CHECK(same(a, b));
    FUZZ_CHECK(f.len == 64 && a.count >= 1 && a.count <= kLidarBeamsPerFrame);
    FUZZ_CHECK(a.first_beam + a.count <= fg::sensor::kMaxLidarBeams);
    const fg::bus::CanFrame g = encode_lidar_frame(a, 0x40);
    FUZZ_CHECK(std::memcmp(g.data.data(), f.data.data(), 5) == 0);
    FUZZ_CHECK((g.data[5] & 1u) == (f.data[5] & 1u));
    FUZZ_CHECK(std::memcmp(g.data.data() + 6, f.data.data() + 6, 3u * a.count) == 0);

    const bool done = assembler.accept(a, now, got);
    ++frames;
    const bool want_done = model.accept(a, now, want);
    FUZZ_CHECK(done == want_done);
    if (done) check_same_scan(got, want);
    FUZZ_CHECK(assembler.counters().frames.value() == frames);
    FUZZ_CHECK(assembler.counters().scans.value() == model.scans);
    FUZZ_CHECK(assembler.counters().scans_incomplete.value() == model.incomplete);
  }
  return 0;
}
