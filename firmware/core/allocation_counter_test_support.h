// Test support: counts every heap allocation of the process while armed, to prove that a
// steady state allocates nothing. Include it in exactly ONE translation unit of a test binary:
// it replaces malloc/calloc/realloc/aligned allocation (operator new goes through malloc in
// libstdc++), or, under AddressSanitizer, which owns malloc, installs the sanitizer's hooks.
//
//   fg::testing::allocations_reset();  fg::testing::allocations_arm(true);
//   ... loaded steady state ...
//   fg::testing::allocations_arm(false);  EXPECT_EQ(fg::testing::allocations(), 0);
//
// It also defines the self-check test AllocationCounter.SeesADeliberateAllocation.
#pragma once

#include <gtest/gtest.h>

#include <atomic>
#include <cerrno>
#include <cstddef>

namespace fg::testing {
namespace detail {
inline std::atomic<bool> g_armed{false};
inline std::atomic<long> g_count{0};
inline void note() {
  if (g_armed.load(std::memory_order_relaxed)) g_count.fetch_add(1);
}
}  // namespace detail

inline void allocations_reset() { detail::g_count = 0; }
inline void allocations_arm(bool armed) { detail::g_armed = armed; }
inline long allocations() { return detail::g_count.load(); }

}  // namespace fg::testing

#if defined(__SANITIZE_ADDRESS__)
extern "C" void __sanitizer_install_malloc_and_free_hooks(void (*)(const volatile void*,
                                                                   std::size_t),
                                                          void (*)(const volatile void*));
namespace fg::testing::detail {
inline void on_malloc(const volatile void*, std::size_t) { note(); }
inline void on_free(const volatile void*) {}
inline const bool g_hooks_installed = [] {
  __sanitizer_install_malloc_and_free_hooks(on_malloc, on_free);
  return true;
}();
}  // namespace fg::testing::detail
#else
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);

void* malloc(std::size_t n) {
  fg::testing::detail::note();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  fg::testing::detail::note();
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  fg::testing::detail::note();
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  fg::testing::detail::note();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  fg::testing::detail::note();
  *out = __libc_memalign(a, n);
  return *out != nullptr ? 0 : ENOMEM;
}
}
#endif

// Every binary that counts allocations first proves that its counter sees one.
TEST(AllocationCounter, SeesADeliberateAllocation) {
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  int* volatile p = new int(3);
  fg::testing::allocations_arm(false);
  delete p;
  EXPECT_GE(fg::testing::allocations(), 1);
}
