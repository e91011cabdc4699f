// Test helpers for the io module: temporary state directories and a file-ops wrapper that
// injects storage failures.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "io/file_ops.h"
#include "io/tile_store.h"

namespace fg::io::testing {

/// $TMPDIR/fieldgrid-test-<pid>-<n> (or /tmp/...), removed with everything in it.
class TempDir {
 public:
  TempDir() {
    static int counter = 0;
    const char* base = std::getenv("TMPDIR");
    path_ = std::string(base != nullptr && *base != 0 ? base : "/tmp") + "/fieldgrid-test-" +
            std::to_string(getpid()) + "-" + std::to_string(counter++);
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::string& path() const { return path_; }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

/// FG_PriorTile's run-length form of the tile file image `tile` (docs/maps.md), greedy: the
/// header with the magic "FGTR", runs of up to 255 equal cells, the file's CRC. What the
/// gateway's `prior send` makes.
inline std::vector<std::uint8_t> run_length_form(const std::vector<std::uint8_t>& tile) {
  const std::size_t width = tile.size() == tile_file_bytes(TileEncoding::kProbability8) ? 1 : 2;
  std::vector<std::uint8_t> out(tile.begin(), tile.begin() + kTileHeaderBytes);
  out[3] = 'R';
  const std::uint8_t* cells = tile.data() + kTileHeaderBytes;
  for (std::size_t c = 0; c < kMapTileCells;) {
    std::size_t n = 1;
    while (c + n < kMapTileCells && n < 255 &&
           std::equal(cells + c * width, cells + (c + 1) * width, cells + (c + n) * width))
      ++n;
    out.push_back(static_cast<std::uint8_t>(n));
    out.insert(out.end(), cells + c * width, cells + (c + 1) * width);
    c += n;
  }
  out.insert(out.end(), tile.end() - 4, tile.end());
  return out;
}

inline std::vector<std::uint8_t> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

inline void write_bytes(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()),
            static_cast<std::streamsize>(bytes.size()));
}

/// Real files, but writes/fsyncs fail on demand like a full or failing disk. The first failing
/// write still writes a few bytes (a torn block), later ones write nothing.
class FaultyFileOps : public PosixFileOps {
 public:
  std::atomic<bool> fail_writes{false};
  std::atomic<bool> fail_fsync{false};
  std::atomic<int> error{ENOSPC};
  std::atomic<long> writes{0};

  std::int64_t write(int fd, const void* buf, std::size_t n) override {
    ++writes;
    if (fail_writes) {
      if (!torn_) {
        torn_ = true;
        if (n > 7) return PosixFileOps::write(fd, buf, 7);
      }
      return -error;
    }
    torn_ = false;
    return PosixFileOps::write(fd, buf, n);
  }
  int fsync(int fd) override { return fail_fsync ? -error.load() : PosixFileOps::fsync(fd); }

 private:
  bool torn_ = false;
};

}  // namespace fg::io::testing
