// Fuzz target: the daemon's configuration, parse_config() on the input as TOML text and
// load_config() on the same bytes as a file (a memfd named by /proc/self/fd/N: no disk). The
// goal (docs/configuration.md, "Limits of the TOML reader"): no input reaches an assert or
// undefined behaviour, in our code or in toml++ 3.3 behind the guard.
//
// Checked for every input:
// - parse_config() returns true exactly when it reported no error, and every error is a
//   non-empty line;
// - load_config() of the file gives the same result and the same messages (the daemon and
//   `--check-config` read files, tests and this target text: they must agree);
// - a valid configuration shows every schema key, and parsing the same text again gives the
//   same values (no state leaks between calls).
#include <sys/mman.h>
#include <unistd.h>

#include <cstdint>
#include <string>
#include <vector>

#include "app/config.h"
#include "fuzz/fuzz_check.h"

namespace {

/// The memfd, created once; its path is the source name of both calls.
int memfd() {
  static const int fd = ::memfd_create("fuzz_config", MFD_CLOEXEC);
  return fd;
}

bool write_file(const std::string& text) {
  const int fd = memfd();
  if (fd < 0 || ::ftruncate(fd, 0) != 0) return false;
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n =
        ::pwrite(fd, text.data() + done, text.size() - done, static_cast<off_t>(done));
    if (n <= 0) return false;
    done += static_cast<std::size_t>(n);
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const std::string path = "/proc/self/fd/" + std::to_string(memfd());
  fg::app::Config parsed = fg::app::default_config();
  std::vector<std::string> errors;
  const bool ok = fg::app::parse_config(text, path, parsed, errors);
  FUZZ_CHECK(ok == errors.empty());
  for (const std::string& e : errors) FUZZ_CHECK(!e.empty() && e.find('\n') == std::string::npos);

  if (write_file(text)) {
    fg::app::Config loaded = fg::app::default_config();
    std::vector<std::string> load_errors;
    FUZZ_CHECK(fg::app::load_config(path, loaded, load_errors) == ok);
    FUZZ_CHECK(load_errors == errors);
  }

  if (ok) {
    fg::app::Config again = fg::app::default_config();
    std::vector<std::string> again_errors;
    FUZZ_CHECK(fg::app::parse_config(text, path, again, again_errors));
    for (const fg::app::ConfigKeyInfo& k : fg::app::config_keys()) {
      const std::string shown = fg::app::config_value_text(parsed, k.key);
      FUZZ_CHECK(!shown.empty());
      FUZZ_CHECK(shown == fg::app::config_value_text(again, k.key));
    }
  }
  return 0;
}
