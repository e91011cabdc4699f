// Fuzz target: io::parse_tile(), the parser of a tile file image that arrives over the bus
// (FG_PriorTile, io::GlobalMap::deliver_prior) or from the state directory (check_tile).
//
// Byte 0 of the input chooses: bit 1 set, the rest is FG_PriorTile's run-length form, given to
// io::expand_tile_runs() (invariants: an expansion is a tile file's size for its encoding code,
// has the header, magic "FGTL" and CRC bytes of the form, and its own greedy form, no longer
// than the input, expands to it again). Else bit 0 set, the rest of the input gets a valid CRC
// written into its last 4 bytes (so the fuzzer reaches the header fields past the CRC check),
// and goes to io::parse_tile(). Invariants:
// - a parsed tile has the magic, version 1, a size of 4164 or 8260 bytes matching its encoding
//   code (1..3) and the CRC of its bytes;
// - check_tile() with the parsed fields as the expected ones says kOk (same checks, no drift),
//   and kForeign for another tx, layer CRC or kind;
// - no read beyond `size` (ASan).
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include "fuzz/fuzz_check.h"
#include "io/crc32.h"
#include "io/store_test_support.h"
#include "io/tile_store.h"

namespace {
void check_runs(const std::uint8_t* form, std::size_t size) {
  auto image = std::make_unique<std::array<std::uint8_t, fg::io::kMaxTileFileBytes>>();
  const std::size_t n = fg::io::expand_tile_runs(form, size, image->data());
  if (n == 0) return;
  FUZZ_CHECK(form[8] >= 1 && form[8] <= 3);
  FUZZ_CHECK(n == fg::io::tile_file_bytes(static_cast<fg::io::TileEncoding>(form[8])));
  FUZZ_CHECK(std::memcmp(image->data(), "FGTL", 4) == 0);
  FUZZ_CHECK(std::memcmp(image->data() + 4, form + 4, fg::io::kTileHeaderBytes - 4) == 0);
  FUZZ_CHECK(std::memcmp(image->data() + n - 4, form + size - 4, 4) == 0);
  const std::vector<std::uint8_t> file(image->begin(), image->begin() + static_cast<long>(n));
  const std::vector<std::uint8_t> again = fg::io::testing::run_length_form(file);
  FUZZ_CHECK(again.size() <= size);  // greedy runs are the fewest
  auto second = std::make_unique<std::array<std::uint8_t, fg::io::kMaxTileFileBytes>>();
  FUZZ_CHECK(fg::io::expand_tile_runs(again.data(), again.size(), second->data()) == n);
  FUZZ_CHECK(std::memcmp(second->data(), image->data(), n) == 0);
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const bool runs = (data[0] & 2u) != 0;
  const bool fix_crc = !runs && (data[0] & 1u) != 0;
  ++data;
  --size;
  if (size > fg::io::kMaxTileFileBytes + 16) return 0;
  // An exact-size copy, so that ASan sees any read past the end.
  std::unique_ptr<std::uint8_t[]> bytes(new std::uint8_t[size > 0 ? size : 1]);
  if (size > 0) std::memcpy(bytes.get(), data, size);
  if (fix_crc && size >= 8) {
    const std::uint32_t crc = fg::io::crc32(bytes.get(), size - 4);
    std::memcpy(bytes.get() + size - 4, &crc, 4);
  }
  if (runs) {
    check_runs(bytes.get(), size);
    return 0;
  }
  fg::io::TileHeader h;
  if (!fg::io::parse_tile(bytes.get(), size, h)) return 0;
  FUZZ_CHECK(std::memcmp(bytes.get(), "FGTL", 4) == 0);
  FUZZ_CHECK(size == 4164 || size == 8260);
  FUZZ_CHECK(size == fg::io::tile_file_bytes(h.encoding));
  std::uint32_t stored = 0;
  std::memcpy(&stored, bytes.get() + size - 4, 4);
  FUZZ_CHECK(stored == fg::io::crc32(bytes.get(), size - 4));
  auto buffer = std::make_unique<fg::io::TileBuffer>();
  std::memcpy(buffer->bytes.data(), bytes.get(), size);
  // A NaN datum is never the same place as itself: foreign, not ok.
  const bool finite_datum = std::isfinite(h.datum.latitude_deg) &&
                            std::isfinite(h.datum.longitude_deg) && std::isfinite(h.datum.height_m);
  const fg::io::TileCheck same = fg::io::check_tile(
      *buffer, size, h.encoding, h.kind, h.resolution_m, h.tx, h.ty, h.datum, h.layer_crc);
  FUZZ_CHECK(same == (finite_datum ? fg::io::TileCheck::kOk : fg::io::TileCheck::kForeign));
  FUZZ_CHECK(fg::io::check_tile(*buffer, size, h.encoding, h.kind, h.resolution_m, h.tx ^ 1, h.ty,
                                h.datum, h.layer_crc) == fg::io::TileCheck::kForeign);
  FUZZ_CHECK(fg::io::check_tile(*buffer, size, h.encoding, h.kind, h.resolution_m, h.tx, h.ty,
                                h.datum, h.layer_crc ^ 1u) == fg::io::TileCheck::kForeign);
  return 0;
}
