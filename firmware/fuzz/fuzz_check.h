// FUZZ_CHECK(cond): the fuzz targets' assertion. Unlike assert() it stays on in Release, so the
// standalone regression runs (ctest fuzz_regression.<name>, release tier) check the same
// properties as the libFuzzer build; a failure prints the condition and aborts, which libFuzzer
// reports as a crash and writes the input to its artifact.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#define FUZZ_CHECK(cond)                                                                 \
  do {                                                                                   \
    if (!(cond)) {                                                                       \
      std::fprintf(stderr, "%s:%d: FUZZ_CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                      \
    }                                                                                    \
  } while (0)

/// FUZZ_CHECK that `v` is finite and lo <= v <= hi.
#define FUZZ_CHECK_RANGE(v, lo, hi) FUZZ_CHECK(std::isfinite(v) && (v) >= (lo) && (v) <= (hi))

namespace fg::fuzz {

/// Reads the fuzz input front to back; past its end every read returns 0 (inputs of any length
/// are valid). No allocation.
class Input {
 public:
  Input(const unsigned char* data, std::size_t size) : data_(data), size_(size) {}
  bool empty() const { return pos_ >= size_; }
  std::size_t remaining() const { return pos_ < size_ ? size_ - pos_ : 0; }
  unsigned char u8() { return pos_ < size_ ? data_[pos_++] : 0; }
  unsigned u16() { return u8() | (static_cast<unsigned>(u8()) << 8); }
  std::uint32_t u32() { return u16() | (static_cast<std::uint32_t>(u16()) << 16); }
  /// Copies up to n bytes into out, returns how many were left.
  std::size_t bytes(unsigned char* out, std::size_t n) {
    std::size_t k = 0;
    for (; k < n && pos_ < size_; ++k) out[k] = data_[pos_++];
    return k;
  }

 private:
  const unsigned char* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

}  // namespace fg::fuzz
