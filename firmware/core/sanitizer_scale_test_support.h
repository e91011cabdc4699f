// Test support: under AddressSanitizer (the debug preset) the heaviest tests run 10-20x slower
// than in the release tier, which runs them in full. They shorten their loops here: a memory
// error shows in the first hundred loaded cycles as well as in the last, and the release tier
// keeps the long-run figures honest.
#pragma once

namespace fg::testing {

#if defined(__SANITIZE_ADDRESS__)
inline constexpr bool kSanitized = true;
#else
inline constexpr bool kSanitized = false;
#endif

/// `n` in an uninstrumented build, `n / divisor` (at least 1) under the sanitizers.
constexpr int sanitizer_scaled(int n, int divisor) {
  return kSanitized ? (n / divisor > 0 ? n / divisor : 1) : n;
}

}  // namespace fg::testing
