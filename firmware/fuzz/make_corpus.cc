// Writes the seed corpora of the parser fuzz targets (messages, fast_packet, lidar_frames,
// camera_frames, msgpack_frame) from real encodings made by the firmware's own encoders, in
// each target's input format (the header comment of <name>_fuzz.cc). Run after a format
// change and commit the files:
//   cmake --build build/<dir> --target make_fuzz_corpus &&
//   build/<dir>/firmware/fuzz/make_fuzz_corpus firmware/fuzz/corpus
// Not part of any build by default (EXCLUDE_FROM_ALL) and not a fuzz target.
#include <array>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "bus/msgpack_frame.h"
#include "proto/camera_frames.h"
#include "proto/fast_packet.h"
#include "proto/lidar_frames.h"
#include "proto/messages.h"
#include "proto/navigation.h"
#include "sensor/camera_frame.h"
#include "sensor/lidar_scan.h"

namespace {

using Bytes = std::vector<std::uint8_t>;
std::string g_root;
int g_files = 0;

void write(const std::string& target, const std::string& name, const Bytes& b) {
  const std::string path = g_root + "/" + target + "/" + name;
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr || std::fwrite(b.data(), 1, b.size(), f) != b.size()) {
    std::fprintf(stderr, "make_fuzz_corpus: cannot write %s\n", path.c_str());
    std::exit(1);
  }
  std::fclose(f);
  ++g_files;
}

void append(Bytes& b, const fg::bus::CanFrame& f) {
  b.insert(b.end(), f.data.begin(), f.data.begin() + f.len);
}
void u16(Bytes& b, unsigned v) {
  b.push_back(static_cast<std::uint8_t>(v & 0xFF));
  b.push_back(static_cast<std::uint8_t>(v >> 8));
}

using namespace fg::proto;

fg::proto::GnssPosition fix() {
  GnssPosition v;
  v.sid = 9;
  v.date_time_valid = true;
  v.days_since_1970 = 20000;
  v.seconds_since_midnight = 45296.1234;
  v.position_valid = true;
  v.latitude_deg = 48.123456789012345;
  v.longitude_deg = 11.987654321098765;
  v.altitude_valid = true;
  v.altitude_m = 512.345678;
  v.gnss_type = 2;
  v.method = GnssMethod::kRtkFixed;
  v.integrity = 1;
  v.satellites = 17;
  v.hdop_valid = v.pdop_valid = v.geoidal_separation_valid = true;
  v.hdop = 0.71;
  v.pdop = 1.32;
  v.geoidal_separation_m = 47.53;
  v.correction_age_valid = true;
  v.correction_age_s = 1.4;
  return v;
}

// ---- messages: kind byte + the frame's 8 bytes (or the 129029 payload) --------------------
void messages() {
  const auto frame = [](const char* name, unsigned kind, const fg::bus::CanFrame& f) {
    Bytes b{static_cast<std::uint8_t>(kind)};
    append(b, f);
    write("messages", name, b);
  };
  WheelBasedSpeedDistance w;
  w.speed_valid = w.distance_valid = true;
  w.speed_mps = 3.2;
  w.distance_m = 1234.5;
  w.direction = Direction::kForward;
  frame("wbsd_forward", 0, encode_wbsd(w, 0xF0));
  w.direction = Direction::kError;
  frame("wbsd_direction_error", 0, encode_wbsd(w, 0xF0));
  w.distance_valid = false;
  w.direction = Direction::kReverse;
  frame("wbsd_distance_na", 0, encode_wbsd(w, 0xF0));
  VehicleHeading h;
  h.heading_valid = true;
  h.heading_rad = 1.5;
  h.reference = HeadingReference::kTrue;
  frame("heading_true", 1, encode_vehicle_heading(h, 0x1C));
  h.reference = HeadingReference::kMagnetic;
  h.variation_valid = h.deviation_valid = true;
  h.variation_rad = -0.05;
  h.deviation_rad = 0.01;
  frame("heading_magnetic", 1, encode_vehicle_heading(h, 0x1C));
  ProcessData pd;
  pd.element_number = 1;
  pd.ddi = kDdiActualCondensedWorkState1To16;
  pd.value = static_cast<std::int32_t>(0xFFFF5555u);
  frame("process_data_sections", 2, encode_process_data(pd, 0x86, 0x80));
  ProcessedAreaStatus st;
  st.processed_area_m2 = 3091;
  st.overlap_area_m2 = 198;
  st.sections_on = 0xFF;
  frame("area_status", 3, encode_processed_area_status(st, 0x80));
  Diagnostics dg;
  dg.rx_malformed = 3;
  dg.section_count = 8;
  dg.pose_valid = dg.mapping_active = true;
  frame("diagnostics", 4, encode_diagnostics(dg, 0x80));
  BusHealth bh;
  bh.rx_overflow = 1;
  bh.tx_failed = 4095;
  bh.pose_faults = 2;
  frame("bus_health", 5, encode_bus_health(bh, 0x80));
  LayerStats ls;
  ls.layer_index = 2;
  ls.occupied_cells = 12345;
  ls.free_cells = 54321;
  ls.patches_fused = 77;
  frame("layer_stats", 6, encode_layer_stats(ls, 0x80));
  CycleHealth ch;
  ch.cycle_mean_ms = 0.31;
  ch.cycle_max_ms = 2.5;
  ch.bus_load_percent = 23.4;
  ch.own_bus_load_percent = 4.1;
  ch.blocks_pending = 12;
  frame("cycle_health", 7, encode_cycle_health(ch, 0x80));
  SectionHints sh;
  sh.hints[0] = SectionHint::kProcessedAhead;
  sh.hints[15] = SectionHint::kNotInstalled;
  sh.look_ahead_m = 6.5;
  frame("section_hints", 8, encode_section_hints(sh, 0x80));
  MachinePose mp;
  mp.valid = true;
  mp.x_m = -120.25;
  mp.y_m = 311.5;
  mp.heading_rad = 4.0;
  frame("machine_pose", 9, encode_machine_pose(mp, 0x80));
  GroundBasedSpeedDistance g;
  g.speed_valid = g.distance_valid = true;
  g.speed_mps = 4.0;
  g.distance_m = 77.7;
  g.direction = Direction::kReverse;
  frame("gbsd_reverse", 10, encode_gbsd(g, 0xF0));
  MachineSelectedSpeed m;
  m.speed_valid = m.distance_valid = true;
  m.speed_mps = 2.2;
  m.distance_m = 10.0;
  m.direction = Direction::kForward;
  m.source = SpeedSource::kGroundBased;
  m.limit_status = 0;
  m.exit_reason_code = 0x3F;
  frame("mss_ground", 11, encode_mss(m, 0xF0));
  RateOfTurn r;
  r.sid = 1;
  r.rate_valid = true;
  r.rate_rad_s = -0.4;
  frame("rate_of_turn", 12, encode_rate_of_turn(r, 0x1C));
  r.rate_rad_s = kRateOfTurnMaxRadS;
  frame("rate_of_turn_max", 12, encode_rate_of_turn(r, 0x1C));
  Attitude a;
  a.yaw_valid = a.pitch_valid = a.roll_valid = true;
  a.yaw_rad = 1.0;
  a.pitch_rad = 0.05;
  a.roll_rad = -0.02;
  frame("attitude", 13, encode_attitude(a, 0x1C));
  PositionRapid p;
  p.valid = true;
  p.latitude_deg = 48.1234567;
  p.longitude_deg = 11.9876543;
  frame("position_rapid", 14, encode_position_rapid(p, 0x1C));
  p.valid = false;
  frame("position_rapid_na", 14, encode_position_rapid(p, 0x1C));
  MapIntegrity mi;
  mi.gnss_gated = 12;
  mi.sweeps_held_back = 3;
  mi.held_area_m2 = 120.0;
  mi.anchor = MapAnchor::kNotAnchored;
  frame("map_integrity", 16, encode_map_integrity(mi, 0x80));
  InputTrust it;
  it.address_violations = 2;
  it.rx_implausible = 40;
  it.speed_scale_percent = -4.35;
  it.sensor = SpeedSensorInUse::kWheel;
  frame("input_trust", 17, encode_input_trust(it, 0x80));
  LayerRefused lr;
  lr.layer_index = 2;
  lr.refused_cells = 100;
  lr.patches_refused = 1;
  frame("layer_refused", 18, encode_layer_refused(lr, 0x80));
  MapSchedule ms;
  ms.deferred_cycles = 120;
  ms.late_steps = 2;
  ms.latency_available = true;
  ms.latency_max_ms = 30.5;
  frame("map_schedule", 19, encode_map_schedule(ms, 0x80));
  frame("field_command_new_field", 20, encode_field_command(FieldCommand{}, 0xA0, 0x80));
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  const auto gnss = [&](const char* name, const GnssPosition& v) {
    const std::size_t len = encode_gnss_position(v, buf);
    Bytes b{15};
    b.insert(b.end(), buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(len));
    write("messages", name, b);
  };
  GnssPosition v = fix();
  gnss("gnss_rtk_fixed", v);
  v.correction_age_valid = false;
  v.method = GnssMethod::kGnssFix;
  v.satellites = 0xFF;
  v.altitude_m = kGnssAltitudeMaxM;
  gnss("gnss_fix_no_station", v);
  v.position_valid = false;
  v.hdop_valid = false;
  gnss("gnss_no_position", v);
}

// ---- fast_packet: records ctrl, dt u16 (50 us), 8 data bytes -------------------------------
void fast_packet() {
  std::array<std::uint8_t, kFastPacketMaxLen> payload{};
  const std::size_t len = encode_gnss_position(fix(), payload);
  fg::bus::CanFrame a[kFastPacketMaxFrames];
  fg::bus::CanFrame b[kFastPacketMaxFrames];
  const std::size_t na =
      encode_fast_packet(kPgnGnssPositionData, 3, 0x1C, 1, payload.data(), len, a, 32);
  std::array<std::uint8_t, 223> big{};
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<std::uint8_t>(i);
  const std::size_t nb =
      encode_fast_packet(kPgnGnssPositionData, 3, 0x1D, 2, big.data(), big.size(), b, 32);
  const auto record = [](Bytes& out, unsigned key, unsigned dt, const fg::bus::CanFrame& f) {
    out.push_back(static_cast<std::uint8_t>(key & 0x1Fu));  // pgn index | source index << 2
    u16(out, dt);
    append(out, f);
  };
  Bytes s;
  for (std::size_t k = 0; k < na; ++k) record(s, 0, 20, a[k]);
  write("fast_packet", "gnss_whole", s);
  s.clear();
  for (std::size_t k = 0; k < nb; ++k) record(s, 1 << 2, 20, b[k]);
  write("fast_packet", "longest_223", s);
  s.clear();
  for (std::size_t k = 0; k < nb; ++k) {  // two sources interleaved
    record(s, 1 << 2, 10, b[k]);
    if (k < na) record(s, 0, 10, a[k]);
  }
  write("fast_packet", "two_sources_interleaved", s);
  s.clear();
  for (std::size_t k = 0; k < na; ++k) {
    if (k != 3) record(s, 0, 20, a[k]);  // frame 3 lost
  }
  for (std::size_t k = 0; k < na; ++k) record(s, 0, 20, a[k]);
  write("fast_packet", "lost_frame_then_whole", s);
  s.clear();
  for (std::size_t k = 0; k < na; ++k) record(s, 0, k == 4 ? 16000 : 20, a[k]);  // 800 ms gap
  write("fast_packet", "timeout_gap", s);
  s.clear();
  const std::uint8_t tiny[3] = {1, 2, 3};
  fg::bus::CanFrame t[1];
  encode_fast_packet(kPgnGnssPositionData, 3, 0x80, 0, tiny, 3, t, 1);
  record(s, 3 << 2, 0, t[0]);
  write("fast_packet", "single_frame", s);
  s.clear();
  for (unsigned src = 0; src < 8; ++src) {  // nine messages started: the ninth finds no slot
    for (unsigned pgn = 0; pgn < 2; ++pgn) record(s, pgn | (src << 2), 5, a[0]);
  }
  write("fast_packet", "sessions_exhausted", s);
}

// ---- lidar_frames: beam count u16, then raw records ctrl (dt << 2), 64 bytes ---------------
void lidar_frames() {
  const auto scan = [](Bytes& out, unsigned beams, std::uint8_t sequence, int lose) {
    LidarFrame v;
    v.sequence = sequence;
    int frame = 0;
    for (unsigned first = 0; first < beams; first += kLidarBeamsPerFrame, ++frame) {
      v.first_beam = static_cast<std::uint16_t>(first);
      v.count = static_cast<std::uint8_t>(
          beams - first < kLidarBeamsPerFrame ? beams - first : kLidarBeamsPerFrame);
      v.last = first + v.count >= beams;
      for (unsigned k = 0; k < v.count; ++k) {
        const unsigned b = first + k;
        v.range_mm[k] = static_cast<std::uint16_t>(
            b % 97 == 0 ? kRangeNoReturn : (b % 89 == 0 ? kRangeError : 1500 + 3 * b));
        v.class_id[k] = static_cast<std::uint8_t>(b % 4);
      }
      if (frame == lose) continue;
      out.push_back(static_cast<std::uint8_t>(1u << 2));  // raw, 64 bytes, 1 ms later
      append(out, encode_lidar_frame(v, 0x40));
    }
  };
  Bytes s;
  u16(s, 40 - 1);
  scan(s, 40, 7, -1);
  scan(s, 40, 8, -1);
  write("lidar_frames", "scan_40_beams_twice", s);
  s.clear();
  u16(s, 40 - 1);
  scan(s, 40, 7, 2);  // the last frame lost: the next sequence closes the scan
  scan(s, 40, 8, 0);
  write("lidar_frames", "scan_lost_frames", s);
  s.clear();
  u16(s, fg::sensor::kMaxLidarBeams - 1);
  scan(s, fg::sensor::kMaxLidarBeams, 200, -1);
  write("lidar_frames", "scan_1081_beams", s);
  s.clear();
  u16(s, 19 - 1);
  scan(s, 19, 1, -1);  // single-frame scans
  scan(s, 19, 2, -1);
  scan(s, 25, 3, -1);  // more beams than configured
  write("lidar_frames", "single_frame_scans", s);
}

// ---- camera_frames: records ctrl (what | dt << 2), length, data; or episodes ----------------
void camera_frames() {
  fg::sensor::LabelImage img;
  img.width = 16;
  img.height = 12;
  for (std::uint16_t v = 0; v < img.height; ++v) {
    for (std::uint16_t u = 0; u < img.width; ++u) {
      img.labels[v * fg::sensor::kMaxLabelWidth + u] =
          static_cast<std::uint8_t>((u / 5 + v / 4) % 3);
    }
  }
  const auto raw = [](Bytes& out, unsigned what, const fg::bus::CanFrame& f) {
    out.push_back(static_cast<std::uint8_t>(what | (2u << 2)));
    out.push_back(f.len);
    append(out, f);
  };
  Bytes s;
  for (std::uint8_t seq : {1, 2}) {
    LabelImageEncoder enc(img, seq, 0x31);
    fg::bus::CanFrame f;
    while (enc.next(f)) raw(s, 0, f);
  }
  write("camera_frames", "label_image_16x12", s);
  s.clear();
  {
    LabelImageEncoder enc(img, 5, 0x31);
    fg::bus::CanFrame f;
    int k = 0;
    while (enc.next(f)) {
      if (k++ != 1) raw(s, 0, f);  // one frame lost
    }
  }
  write("camera_frames", "label_image_lost_frame", s);
  s.clear();
  fg::sensor::DetectionList list;
  list.count = 7;
  for (int i = 0; i < list.count; ++i) {
    fg::sensor::Detection& d = list.detections[static_cast<std::size_t>(i)];
    d.class_id = static_cast<std::uint8_t>(1 + i % 3);
    d.confidence = 0.5 + 0.05 * i;
    d.u_min = 10 + i;
    d.v_min = 20;
    d.u_max = 30 + 2 * i;
    d.v_max = 44.5;
    d.has_distance = i % 2 == 0;
    d.distance_m = 3.25 * i;
  }
  std::array<fg::bus::CanFrame, kMaxDetectionFrames> frames{};
  for (std::uint8_t seq : {1, 2}) {
    const std::size_t n = encode_detection_list(list, seq, 0x31, frames);
    for (std::size_t k = 0; k < n; ++k) raw(s, 1, frames[k]);
  }
  list.count = 0;  // an empty list: one frame
  encode_detection_list(list, 3, 0x31, frames);
  raw(s, 1, frames[0]);
  write("camera_frames", "detection_lists", s);
  s.clear();
  for (std::uint8_t seq = 0; seq < 6; ++seq) {
    UltrasonicFrame u;
    u.sensor = static_cast<std::uint8_t>(seq % 3);
    u.sequence = seq;
    u.status = seq % 3 == 0 ? UltrasonicStatus::kEcho
                            : (seq % 3 == 1 ? UltrasonicStatus::kNoEcho : UltrasonicStatus::kFault);
    u.range_mm = u.status == UltrasonicStatus::kEcho ? 1234 : kUltrasonicNoRange;
    raw(s, 2, encode_ultrasonic_frame(u, 0x32));
  }
  write("camera_frames", "ultrasonic_readings", s);
  s.clear();
  // Episodes: ctrl 3, sub (bit 0 list, bits 1-7 damage rate), the message, per-frame bytes.
  s = {3, 0x00, 40, 30};                                     // a 41 x 31 image, undamaged
  for (unsigned k = 0, pixels = 0; pixels < 41 * 31; ++k) {  // runs (class, length - 1)
    const unsigned run = 1 + (k * 53) % 120;
    s.push_back(static_cast<std::uint8_t>(k % 5));
    s.push_back(static_cast<std::uint8_t>(run - 1));
    pixels += run;
  }
  s.push_back(9);               // sequence
  s.insert(s.end(), 60, 0xFF);  // per-frame damage bytes: none below the rate
  write("camera_frames", "episode_image", s);
  s = {3, 0x81, 12};  // a list of 12 detections, damaged now and then
  for (int k = 0; k < 12 * 12; ++k) s.push_back(static_cast<std::uint8_t>(k * 37));
  s.push_back(4);
  for (int k = 0; k < 3; ++k) s.push_back(static_cast<std::uint8_t>(k * 60));
  write("camera_frames", "episode_list_damaged", s);
}

// ---- msgpack_frame: datagrams ---------------------------------------------------------------
void msgpack_frame() {
  std::uint8_t buf[fg::bus::kMsgpackFrameMaxSize];
  const auto datagram = [&](const char* name, const fg::bus::CanFrame& f, double ts) {
    const std::size_t n = fg::bus::encode_msgpack_frame(f, ts, buf, sizeof buf);
    if (n == 0) std::exit(1);
    write("msgpack_frame", name, Bytes(buf, buf + n));
  };
  WheelBasedSpeedDistance w;
  w.speed_valid = w.distance_valid = true;
  w.speed_mps = 3.2;
  datagram("classic_extended", encode_wbsd(w, 0xF0), 1700000000.125);
  fg::bus::CanFrame f;
  f.extended = false;
  f.id = 0x123;
  f.len = 3;
  f.data[0] = 1;
  datagram("classic_standard", f, 0.0);
  f.len = 0;
  datagram("classic_empty", f, 12.5);
  LidarFrame v;
  v.count = 3;
  v.last = true;
  datagram("fd_64_brs", encode_lidar_frame(v, 0x40), 3.0);
  f = fg::bus::CanFrame{};
  f.id = 0x18FF2040;
  f.fd = true;
  f.len = 12;
  datagram("fd_12_no_brs", f, 5.0);
  // python-can's receiver also takes other forms: keys in another order, a str channel, an
  // int timestamp, uint16 dlc, is_rx.
  Bytes s = {0x86, 0xA4, 'd',  'a', 't', 'a', 0xC4, 0x02, 0xAB, 0xCD, 0xA3, 'd',  'l',  'c',  0xCD,
             0x00, 0x02, 0xA7, 'c', 'h', 'a', 'n',  'n',  'e',  'l',  0xA5, 'v',  'c',  'a',  'n',
             '0',  0xA9, 't',  'i', 'm', 'e', 's',  't',  'a',  'm',  'p',  0xD2, 0x00, 0x00, 0x01,
             0x00, 0xA5, 'i',  's', '_', 'r', 'x',  0xC3, 0xAE, 'a',  'r',  'b',  'i',  't',  'r',
             'a',  't',  'i',  'o', 'n', '_', 'i',  'd',  0xCE, 0x18, 0xEA, 0xFF, 0x80};
  write("msgpack_frame", "python_can_variant", s);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_fuzz_corpus <firmware/fuzz/corpus>\n");
    return 2;
  }
  g_root = argv[1];
  messages();
  fast_packet();
  lidar_frames();
  camera_frames();
  msgpack_frame();
  std::printf("make_fuzz_corpus: %d files\n", g_files);
  return 0;
}
