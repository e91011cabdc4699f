// The input format of the store_restore fuzz target (firmware/fuzz/store_restore_fuzz.cc), shared
// with the test that writes its seed corpus from real store files. Test and fuzz support only
// (allocates).
//
//   byte 0     bits 0-1: mode (1 = generated, else raw); bit 2: require_datum
//   raw        sections to the end: kind u8 (0 snapshot, 1 journal, 2 datum, 3 fault record,
//              4 snapshot .tmp; others skipped), length u16 LE, that many bytes. A later
//              section of a kind replaces an earlier one; a missing kind is a missing file.
//   generated  seed u8, blocks u8, snapshot_after u8, then damage operations of 6 bytes each
//              (op u8, a u16, b u16, x u8): the target writes a state directory with the real
//              store, damages it as told and checks that restore keeps every intact block.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "io/coverage_store.h"

namespace fg::io::fuzzing {

constexpr std::int32_t kWidth = 16;
constexpr std::int32_t kHeight = 16;
constexpr std::size_t kCells = static_cast<std::size_t>(kWidth * kHeight);
constexpr const char* kDir = "state";

inline CoverageStore::Config config(bool require_datum) {
  CoverageStore::Config c;
  c.state_dir = kDir;
  c.resolution_m = 0.5;
  c.width_cells = kWidth;
  c.height_cells = kHeight;
  c.ring_capacity = 64;
  c.records_per_block = 8;
  c.snapshot_interval_us = 3'600'000'000;
  c.snapshot_journal_bytes = 1u << 30;
  c.snapshot_on_stop = false;
  c.require_datum = require_datum;
  return c;
}

enum FileKind : std::uint8_t { kSnapshot, kJournal, kDatum, kFaultRecord, kSnapshotTmp, kKinds };

inline const char* file_name(FileKind k) {
  switch (k) {
    case kSnapshot: return "state/coverage.snap";
    case kJournal: return "state/coverage.journal";
    case kDatum: return "state/map.datum";
    case kFaultRecord: return "state/storage.faults";
    case kSnapshotTmp: return "state/coverage.snap.tmp";
    case kKinds: break;
  }
  return "";
}

struct StateFiles {
  bool present[kKinds] = {};
  std::vector<std::uint8_t> bytes[kKinds];
};

inline std::vector<std::uint8_t> encode_raw(const StateFiles& f, bool require_datum) {
  std::vector<std::uint8_t> out{static_cast<std::uint8_t>(require_datum ? 4 : 0)};
  for (int k = 0; k < kKinds; ++k) {
    if (!f.present[k]) continue;
    const std::size_t n = f.bytes[k].size() > 0xFFFF ? 0xFFFF : f.bytes[k].size();
    out.push_back(static_cast<std::uint8_t>(k));
    out.push_back(static_cast<std::uint8_t>(n & 0xFF));
    out.push_back(static_cast<std::uint8_t>(n >> 8));
    out.insert(out.end(), f.bytes[k].begin(), f.bytes[k].begin() + static_cast<std::ptrdiff_t>(n));
  }
  return out;
}

/// Sections after byte 0; a section cut by the end of the input keeps what is there.
inline StateFiles decode_raw(const std::uint8_t* data, std::size_t size) {
  StateFiles f;
  std::size_t at = 1;
  while (at + 3 <= size) {
    const std::uint8_t kind = data[at];
    std::size_t n = static_cast<std::size_t>(data[at + 1] | data[at + 2] << 8);
    at += 3;
    if (n > size - at) n = size - at;
    if (kind < kKinds) {
      f.present[kind] = true;
      f.bytes[kind].assign(data + at, data + at + n);
    }
    at += n;
  }
  return f;
}

}  // namespace fg::io::fuzzing
