// Test helpers for the io module: temporary state directories and a file-ops wrapper that
// injects storage failures.
#pragma once

#include <unistd.h>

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
