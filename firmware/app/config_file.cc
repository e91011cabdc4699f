#include "app/config_file.h"

#include <fcntl.h>

#include <cerrno>
#include <cstring>
#include <vector>

namespace fg::app {
namespace {

std::string trim(const std::string& s) {
  const std::size_t b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r") - b + 1);
}

/// A dotted key as written ("name . identity_number") without the blanks around its dots.
std::string squeeze(const std::string& s) {
  std::string out;
  for (const char c : s) {
    if (c != ' ' && c != '\t') out += c;
  }
  return out;
}

/// The comment ending a one-line value ("12 # slow" -> "# slow"), "" when none: the first '#'
/// outside a basic ("...", with escapes) or literal ('...') string.
std::string trailing_comment(const std::string& value) {
  char quote = 0;
  for (std::size_t k = 0; k < value.size(); ++k) {
    const char c = value[k];
    if (quote == '"' && c == '\\') {
      ++k;  // an escaped character, whatever it is
    } else if (quote != 0) {
      quote = c == quote ? 0 : quote;
    } else if (c == '"' || c == '\'') {
      quote = c;
    } else if (c == '#') {
      return value.substr(k);
    }
  }
  return "";
}

}  // namespace

std::string set_toml_key(const std::string& text, const std::string& key,
                         const std::string& literal) {
  const std::size_t dot = key.rfind('.');
  const std::string parent = key.substr(0, dot);
  const std::string leaf = key.substr(dot + 1);
  std::vector<std::string> lines;
  for (std::size_t b = 0; b < text.size();) {
    const std::size_t e = text.find('\n', b);
    const std::size_t end = e == std::string::npos ? text.size() : e + 1;
    lines.push_back(text.substr(b, end - b));
    b = end;
  }
  std::string table;  // the current [table]; "[[" marks an array of tables, which holds no key
  std::size_t header = lines.size();
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const std::string t = trim(lines[i].substr(0, lines[i].find_last_not_of('\n') + 1));
    if (t.rfind("[[", 0) == 0) {
      table = "[[";
      continue;
    }
    if (t.rfind('[', 0) == 0) {
      table = squeeze(t.substr(1, t.find(']') - 1));
      if (table == parent) header = i;
      continue;
    }
    const std::size_t eq = t.find('=');
    if (t.empty() || t[0] == '#' || eq == std::string::npos || table == "[[") continue;
    const std::string lhs = squeeze(t.substr(0, eq));
    if ((table.empty() ? lhs : table + "." + lhs) == key) {
      const std::string comment = trailing_comment(t.substr(eq + 1));
      lines[i] =
          trim(t.substr(0, eq)) + " = " + literal + (comment.empty() ? "" : "  " + comment) + "\n";
      std::string out;
      for (const std::string& l : lines) out += l;
      return out;
    }
  }
  std::string out;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    out += lines[i];
    if (i == header) {
      if (out.back() != '\n') out += '\n';
      out += leaf + " = " + literal + "\n";
    }
  }
  if (header == lines.size()) {
    if (!out.empty() && out.back() != '\n') out += '\n';
    out += "\n[" + parent + "]\n" + leaf + " = " + literal + "\n";
  }
  return out;
}

std::uint32_t ConfigFile::set(const schema::Row<Config>& r, const std::string& literal,
                              const schema::Input& input, Config& stored, std::string& message) {
  constexpr std::uint32_t kInvalidValue = 0x06090030;
  constexpr std::uint32_t kCannotStore = 0x08000020;
  std::string text;
  if (!read(text, message)) return kCannotStore;
  std::vector<std::string> errors;
  Config old;
  if (!parse_config(text, path_, old, errors)) {
    message = "the file does not validate as it is: " + errors.front();
    return kCannotStore;
  }
  const std::string changed = set_toml_key(text, r.key, literal);
  Config candidate;
  if (!parse_config(changed, path_, candidate, errors)) {
    message = errors.front();
    return kInvalidValue;
  }
  // The proof: the parsed file is the old configuration with this one value changed.
  Config expected = old;
  r.apply(expected, input);
  for (const schema::Row<Config>& other : schema::schema().keys) {
    if (other.show(candidate) != other.show(expected)) {
      message = std::string("rewriting the file would change ") + other.key;
      return kCannotStore;
    }
  }
  if (!replace(changed, message)) return kCannotStore;
  stored = std::move(candidate);
  return 0;
}

bool ConfigFile::read(std::string& text, std::string& message) {
  const int fd = files_.open(path_.c_str(), O_RDONLY | O_CLOEXEC, 0);
  if (fd < 0) {
    message = path_ + ": " + std::strerror(-fd);
    return false;
  }
  char buf[4096];
  while (true) {
    const std::int64_t n = files_.read(fd, buf, sizeof buf);
    if (n < 0 || text.size() > kMaxConfigBytes) {
      message =
          path_ + (n < 0 ? ": " + std::string(std::strerror(static_cast<int>(-n))) : ": too large");
      files_.close(fd);
      return false;
    }
    if (n == 0) break;
    text.append(buf, static_cast<std::size_t>(n));
  }
  files_.close(fd);
  return true;
}

bool ConfigFile::replace(const std::string& text, std::string& message) {
  const std::string tmp = path_ + ".sdo-tmp";
  const std::size_t slash = path_.rfind('/');
  const std::string dir = slash == std::string::npos ? "." : path_.substr(0, slash + 1);
  const int fd = files_.open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    message = tmp + ": " + std::strerror(-fd);
    return false;
  }
  const char* what = nullptr;
  int rc = 0;
  for (std::size_t done = 0; done < text.size() && what == nullptr;) {
    const std::int64_t n = files_.write(fd, text.data() + done, text.size() - done);
    if (n <= 0) {
      what = "write";
      rc = n < 0 ? static_cast<int>(-n) : EIO;
    }
    done += n > 0 ? static_cast<std::size_t>(n) : 0;
  }
  if (what == nullptr && (rc = -files_.fsync(fd)) != 0) what = "fsync";
  const int closed = files_.close(fd);
  if (what == nullptr && closed < 0) {
    what = "close";
    rc = -closed;
  }
  if (what == nullptr && (rc = -files_.rename(tmp.c_str(), path_.c_str())) != 0) what = "rename";
  if (what != nullptr) {
    files_.unlink(tmp.c_str());
    message = tmp + ": " + what + ": " + std::strerror(rc);
    return false;
  }
  // The new file is in place; a failed directory fsync leaves only the rename's durability
  // across a power cut to the kernel.
  files_.fsync_dir(dir.c_str());
  return true;
}

}  // namespace fg::app
