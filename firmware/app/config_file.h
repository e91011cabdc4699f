// One configuration key changed in the TOML file the daemon was started with (--config), safe:
// the file's other content kept (the key's line rewritten, or the line added under its table),
// the new text parsed and validated whole by parse_config, proved to differ from the old one in
// that key alone, then written to a temporary file, fsync'ed and renamed over the old one (and
// the directory fsync'ed). Any failure leaves the file's bytes as they were.
//
// Start-up and SDO-write use only: it allocates and does file I/O (one read, one write, two
// fsyncs); the object dictionary calls it for an accepted configuration write, which it only
// accepts while the machine is stationary (docs/canopen.md).
#pragma once

#include <cstdint>
#include <string>

#include "app/config.h"
#include "app/config/schema.h"
#include "io/file_ops.h"

namespace fg::app {

class ConfigFile {
 public:
  ConfigFile(std::string path, io::FileOps& files) : path_(std::move(path)), files_(files) {}

  /// Sets row `r`'s key to `literal` (its TOML value text) where `input` is the same value as
  /// the schema's apply() takes it. On success returns 0 and `stored` is the file's new
  /// configuration. Else a CiA 301 abort code: 0x06090030 when the configuration with the
  /// value does not validate (a choice it does not allow, a check across keys), 0x08000020
  /// when the file cannot be read, does not parse as it is, or cannot be replaced; `message`
  /// says why.
  std::uint32_t set(const schema::Row<Config>& r, const std::string& literal,
                    const schema::Input& input, Config& stored, std::string& message);

  const std::string& path() const { return path_; }

 private:
  bool read(std::string& text, std::string& message);
  bool replace(const std::string& text, std::string& message);

  std::string path_;
  io::FileOps& files_;
};

/// `text` with `key` set to `literal`: the line that sets it (in its [table], or dotted from a
/// parent table) rewritten, its trailing comment kept, else the line added after the [table]
/// header, else the table appended. Exposed for the tests. Linear in the text.
std::string set_toml_key(const std::string& text, const std::string& key,
                         const std::string& literal);

}  // namespace fg::app
