// The TOML guard: a lexical pre-scan before toml++ sees the text.
//
// toml++ 3.3 (Debian's, header-only) reaches a failed assert (Debug) or undefined behaviour
// (Release: __builtin_unreachable / __builtin_assume) on some malformed input: a table header
// whose first character after '[' / '[[' is neither a key character nor a quote (`[[[a]]`,
// `[=]`), and every non-ASCII character in U+00A1..U+0499, U+1462..U+185B, U+1C56..U+204F or
// U+2D8E..U+3187 that reaches its Unicode-whitespace test: any such character outside strings
// and comments (after a bare key, a number, in a date-time lookahead ...), after a backslash,
// and first after a line-ending backslash. So the text must first be TOML on the lexical level:
// valid UTF-8 without 4-byte sequences or control characters (but tab, LF, CR LF), headers,
// keys, `=`, strings, value tokens, arrays and inline tables in their places, non-ASCII only
// inside strings and comments. toml++ then only builds the tree and checks what is left (number
// and date syntax, duplicate keys). Cost: one pass over the text, recursion at most
// kMaxNesting deep; start-up only. docs/configuration.md, "Limits of the TOML reader".
#include "app/config/toml_guard.h"

#include <cstdio>
#include <string>

namespace fg::app::schema {
namespace {

bool is_bare_key_char(unsigned char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
         c == '-';
}

}  // namespace

bool is_bare_key(std::string_view s) {
  if (s.empty()) return false;
  for (const char ch : s) {
    if (!is_bare_key_char(static_cast<unsigned char>(ch))) return false;
  }
  return true;
}

bool has_control_character(std::string_view s) {
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c == 0x7F) return true;
  }
  return false;
}

namespace {

constexpr int kMaxNesting = 16;     ///< arrays / inline tables within each other
constexpr int kMaxKeySegments = 8;  ///< a.b.c: toml++ recurses per segment (200000 overflow)

/// Characters of the unquoted values: numbers, booleans, inf / nan, dates and times.
bool is_token_char(unsigned char c) {
  return is_bare_key_char(c) || c == '+' || c == '.' || c == ':';
}

bool is_digit(char c) { return c >= '0' && c <= '9'; }
bool is_hex_digit(char c) {
  return is_digit(c) || (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F');
}
bool is_oct_digit(char c) { return c >= '0' && c <= '7'; }
bool is_bin_digit(char c) { return c == '0' || c == '1'; }

/// Digits `digit` at s[i..], underscores only between two digits; false when there is none.
bool digit_run(std::string_view s, std::size_t& i, bool (*digit)(char)) {
  if (i >= s.size() || !digit(s[i])) return false;
  for (++i; i < s.size();) {
    if (digit(s[i])) {
      ++i;
    } else if (s[i] == '_' && i + 1 < s.size() && digit(s[i + 1])) {
      i += 2;
    } else {
      break;
    }
  }
  return true;
}

/// Exactly n decimal digits at s[i..], then `then` (0: nothing).
bool fixed_digits(std::string_view s, std::size_t& i, std::size_t n, char then = 0) {
  for (std::size_t k = 0; k < n; ++k, ++i) {
    if (i >= s.size() || !is_digit(s[i])) return false;
  }
  if (then == 0) return true;
  if (i >= s.size() || s[i] != then) return false;
  ++i;
  return true;
}

/// HH:MM:SS[.fraction] at s[i..].
bool time_part(std::string_view s, std::size_t& i) {
  if (!fixed_digits(s, i, 2, ':') || !fixed_digits(s, i, 2, ':') || !fixed_digits(s, i, 2))
    return false;
  if (i < s.size() && s[i] == '.') {
    const std::size_t begin = ++i;
    while (i < s.size() && is_digit(s[i])) ++i;
    return i > begin;
  }
  return true;
}

/// An unquoted TOML 1.0 value: boolean, integer (decimal, 0x, 0o, 0b), float, inf / nan,
/// offset or local date-time, local date, local time. toml++ 3.3 asserts on some malformed ones
/// (`1979-05-27T:32:00`), so only these reach it; it checks the ranges (month 13) itself.
bool is_value_token(std::string_view s) {
  if (s == "true" || s == "false") return true;
  std::size_t i = 0;
  if (s.size() >= 10 && s[4] == '-') {  // a date, perhaps with a time
    if (!fixed_digits(s, i, 4, '-') || !fixed_digits(s, i, 2, '-') || !fixed_digits(s, i, 2))
      return false;
    if (i == s.size()) return true;
    if (s[i] != 'T' && s[i] != 't' && s[i] != ' ') return false;
    if (!time_part(s, ++i)) return false;
    if (i == s.size()) return true;
    if (s[i] == 'Z' || s[i] == 'z') return i + 1 == s.size();
    if (s[i] != '+' && s[i] != '-') return false;
    ++i;
    return fixed_digits(s, i, 2, ':') && fixed_digits(s, i, 2) && i == s.size();
  }
  if (s.size() >= 8 && s[2] == ':') return time_part(s, i) && i == s.size();
  const bool sign = !s.empty() && (s[0] == '+' || s[0] == '-');
  if (sign) ++i;
  if (s.substr(i) == "inf" || s.substr(i) == "nan") return true;
  if (!sign && s.size() > 2 && s[0] == '0' && (s[1] == 'x' || s[1] == 'o' || s[1] == 'b')) {
    i = 2;
    const bool ok = digit_run(s, i,
                              s[1] == 'x'   ? is_hex_digit
                              : s[1] == 'o' ? is_oct_digit
                                            : is_bin_digit);
    return ok && i == s.size();
  }
  if (i < s.size() && s[i] == '0') {
    ++i;  // no leading zeros: "0" alone, then '.', 'e' or the end
  } else if (!digit_run(s, i, is_digit)) {
    return false;
  }
  if (i == s.size()) return true;  // an integer
  if (s[i] == '.' && !digit_run(s, ++i, is_digit)) return false;
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    if (i < s.size() && (s[i] == '+' || s[i] == '-')) ++i;
    if (!digit_run(s, i, is_digit)) return false;
  }
  return i == s.size();
}

class TomlGuard {
 public:
  TomlGuard(std::string_view text, const std::string& source) : t_(text), source_(source) {}

  /// True when the text passes; else false and one message "source:line:column: problem".
  bool check(std::string& error) {
    if (t_.substr(0, 3) == "\xEF\xBB\xBF") i_ = 3;  // a leading BOM, skipped by toml++ too
    const bool ok = characters() && document();
    if (!ok) error = error_;
    return ok;
  }

 private:
  static constexpr const char* kLimit =
      " (a limit of fieldgridd's TOML reader, see docs/configuration.md)";

  bool eof() const { return i_ >= t_.size(); }
  unsigned char at(std::size_t k) const {
    return k < t_.size() ? static_cast<unsigned char>(t_[k]) : 0;
  }
  unsigned char cur() const { return at(i_); }
  bool newline() const { return cur() == '\n' || cur() == '\r'; }  // CR is always CR LF here

  /// Bytes of the (valid, by characters()) UTF-8 sequence starting with lead byte `c`.
  static std::size_t seq_len(unsigned char c) { return c < 0x80 ? 1u : c < 0xE0 ? 2u : 3u; }
  void next() { i_ += eof() ? 0u : seq_len(cur()); }
  void next_line() { i_ += cur() == '\r' ? 2u : 1u; }
  void skip_blank() {
    while (cur() == ' ' || cur() == '\t') ++i_;
  }

  bool fail(std::size_t at_byte, const std::string& what) {
    std::size_t line = 1, col = 1;
    for (std::size_t k = t_.substr(0, 3) == "\xEF\xBB\xBF" ? 3u : 0u; k < at_byte && k < t_.size();
         ++k) {
      const auto c = static_cast<unsigned char>(t_[k]);
      if (c == '\n') {
        ++line;
        col = 1;
      } else if ((c & 0xC0) != 0x80) {
        ++col;
      }
    }
    error_ = source_ + ":" + std::to_string(line) + ":" + std::to_string(col) + ": " + what;
    return false;
  }

  /// What is at the current position, for "expected X, saw Y".
  std::string seen() const {
    if (eof()) return "the end of the file";
    if (newline()) return "the end of the line";
    const unsigned char c = cur();
    if (c < 0x80) return std::string("'") + static_cast<char>(c) + "'";
    const unsigned c1 = at(i_ + 1) & 0x3Fu, c2 = at(i_ + 2) & 0x3Fu;
    const unsigned cp = seq_len(c) == 2 ? (c & 0x1Fu) << 6 | c1 : (c & 0x0Fu) << 12 | c1 << 6 | c2;
    char name[16];
    std::snprintf(name, sizeof name, "U+%04X '", cp);
    return name + std::string(t_.substr(i_, seq_len(c))) +
           "' (non-ASCII characters are allowed only in strings and comments)";
  }
  bool expected(const std::string& what) {
    return fail(i_, "expected " + what + ", saw " + seen());
  }

  /// Pass 1: UTF-8 without 4-byte sequences, no control characters but tab, LF and CR LF.
  bool characters() {
    for (std::size_t k = i_; k < t_.size();) {
      const unsigned char c = at(k);
      if (c == '\r' && at(k + 1) != '\n') {
        return fail(k, "a carriage return (CR) must be followed by a line feed");
      }
      if (c == 0) return fail(k, "a NUL byte (is this a text file?)");
      if ((c < 0x20 && c != '\t' && c != '\n' && c != '\r') || c == 0x7F) {
        char hex[8];
        std::snprintf(hex, sizeof hex, "U+%04X", static_cast<unsigned>(c));
        return fail(
            k, std::string("control character ") + hex + " (only tab and line ends are allowed)");
      }
      if (c < 0x80) {
        ++k;
        continue;
      }
      const unsigned char c1 = at(k + 1), c2 = at(k + 2);
      const auto cont = [](unsigned char b) { return (b & 0xC0) == 0x80; };
      if (c >= 0xC2 && c <= 0xDF && cont(c1)) {
        k += 2;
      } else if (c >= 0xE0 && c <= 0xEF && cont(c1) && cont(c2) && !(c == 0xE0 && c1 < 0xA0) &&
                 !(c == 0xED && c1 >= 0xA0)) {  // no overlong forms, no surrogates
        k += 3;
      } else if (c >= 0xF0 && c <= 0xF4) {
        return fail(k, std::string("a 4-byte UTF-8 sequence (a character above U+FFFF, e.g. an "
                                   "emoji)") +
                           kLimit);
      } else {
        char hex[8];
        std::snprintf(hex, sizeof hex, "0x%02X", static_cast<unsigned>(c));
        return fail(k,
                    std::string("invalid UTF-8 (byte ") + hex + "); the file must be UTF-8 text");
      }
    }
    return true;
  }

  /// Pass 2: the document, line by line.
  bool document() {
    while (true) {
      skip_blank();
      if (eof()) return true;
      if (newline()) {
        next_line();
        continue;
      }
      if (cur() == '#') {
        comment();
        continue;
      }
      if (cur() == '[') {
        if (!header()) return false;
      } else if (!key_value(0)) {
        return false;
      }
      skip_blank();
      if (cur() == '#') comment();
      if (!eof() && !newline()) return expected("the end of the line");
    }
  }

  void comment() {  // '#' to the end of the line; its characters passed characters()
    while (!eof() && !newline()) next();
  }

  bool header() {
    ++i_;  // '['
    const bool array_of_tables = cur() == '[';
    if (array_of_tables) ++i_;
    skip_blank();
    if (!key(array_of_tables ? "a key after '[['" : "a key after '['")) return false;
    if (cur() != ']') {
      return expected(array_of_tables ? "']]' to close the header" : "']' to close the header");
    }
    ++i_;
    if (array_of_tables) {
      if (cur() != ']') return expected("']]' to close the header");
      ++i_;
    }
    return true;
  }

  /// A key: bare or quoted (one line) segments joined by '.'; blanks after it are skipped.
  bool key(const char* what) {
    for (int segments = 1;; ++segments) {
      if (segments > kMaxKeySegments) {
        return fail(
            i_, "a dotted key of more than " + std::to_string(kMaxKeySegments) + " parts" + kLimit);
      }
      if (is_bare_key_char(cur())) {
        while (is_bare_key_char(cur())) ++i_;
      } else if (cur() == '"' || cur() == '\'') {
        if (at(i_ + 1) == cur() && at(i_ + 2) == cur()) {
          return fail(i_, "a key cannot be a multi-line string");
        }
        if (!(cur() == '"' ? basic_string() : literal_string())) return false;
      } else {
        return expected(what);
      }
      skip_blank();
      if (cur() != '.') return true;
      ++i_;
      skip_blank();
      what = "a key after '.'";
    }
  }

  bool key_value(int depth) {
    if (!key("a key, a [table] or a comment")) return false;
    if (cur() != '=') return expected("'=' after the key");
    ++i_;
    skip_blank();
    return value(depth);
  }

  bool value(int depth) {
    const unsigned char c = cur();
    const bool triple = at(i_ + 1) == c && at(i_ + 2) == c;
    if (c == '"') return triple ? multi_line_basic_string() : basic_string();
    if (c == '\'') return triple ? multi_line_literal_string() : literal_string();
    if (c == '[' || c == '{') {
      if (depth >= kMaxNesting) {
        return fail(i_, "arrays and inline tables nested more than " + std::to_string(kMaxNesting) +
                            " deep" + kLimit);
      }
      return c == '[' ? array(depth + 1) : inline_table(depth + 1);
    }
    if (!is_token_char(c)) return expected("a value");
    const std::size_t begin = i_;
    while (is_token_char(cur())) ++i_;
    // A date and a time may be separated by a space (1979-05-27 07:32:00).
    // toml++ then scans on past the space and asserts when the time is one digit (`... 0]`).
    const std::string_view token = t_.substr(begin, i_ - begin);
    const auto digit = [](char d) { return d >= '0' && d <= '9'; };
    bool date = token.size() == 10 && digit(token[0]) && token[4] == '-' && token[7] == '-';
    for (const char d : token) date = date && (digit(d) || d == '-');
    if (date && cur() == ' ' && digit(static_cast<char>(at(i_ + 1)))) {
      if (!is_token_char(at(i_ + 2)))
        return fail(i_ + 1, "expected a time after the date and the space");
      ++i_;
      while (is_token_char(cur())) ++i_;
    }
    if (!is_value_token(t_.substr(begin, i_ - begin))) {
      return fail(begin, "'" + std::string(t_.substr(begin, i_ - begin)) +
                             "' is not a value (a number, true or false, a date or time; a "
                             "string needs quotes)");
    }
    return true;
  }

  /// After a value inside an array: blanks, line ends and comments.
  void skip_blank_lines() {
    while (true) {
      skip_blank();
      if (newline()) {
        next_line();
      } else if (cur() == '#') {
        comment();
      } else {
        return;
      }
    }
  }

  bool array(int depth) {
    ++i_;  // '['
    while (true) {
      skip_blank_lines();
      if (cur() == ']') break;
      if (!value(depth)) return false;
      skip_blank_lines();
      if (cur() == ',') {
        ++i_;
        continue;
      }
      if (cur() != ']') return expected("',' or ']' in the array");
      break;
    }
    ++i_;
    return true;
  }

  bool inline_table(int depth) {  // on one line (TOML 1.0), arrays inside may span lines
    ++i_;                         // '{'
    skip_blank();
    if (cur() == '}') {
      ++i_;
      return true;
    }
    while (true) {
      if (!key_value(depth)) return false;
      skip_blank();
      if (cur() == ',') {
        ++i_;
        skip_blank();
        continue;
      }
      if (cur() != '}') return expected("',' or '}' in the inline table");
      ++i_;
      return true;
    }
  }

  bool unterminated(std::size_t begin, const char* what) {
    return fail(begin, std::string("unterminated ") + what);
  }

  bool basic_string() {  // "...", escapes; toml++ checks what follows the backslash
    const std::size_t begin = i_++;
    while (true) {
      if (eof() || newline()) {
        return unterminated(begin,
                            "string (\"...\" ends on its line; \"\"\"...\"\"\" may span lines)");
      }
      if (cur() == '"') {
        ++i_;
        return true;
      }
      if (cur() == '\\') {
        ++i_;
        if (eof() || newline() || cur() >= 0x80) return expected("an escape sequence after '\\'");
      }
      next();
    }
  }

  bool multi_line_basic_string() {
    const std::size_t begin = i_;
    i_ += 3;
    while (true) {
      if (eof()) return unterminated(begin, "multi-line string");
      if (cur() == '"') {
        std::size_t run = 0;
        while (cur() == '"') {
          ++i_;
          ++run;
        }
        if (run >= 3) {
          i_ -= run > 5 ? run - 5 : 0;  // toml++ closes on the 5th quote at most
          return true;
        }
        continue;
      }
      if (cur() != '\\') {
        if (newline())
          next_line();
        else
          next();
        continue;
      }
      ++i_;                                              // '\'
      if (cur() == ' ' || cur() == '\t' || newline()) {  // a line-ending backslash
        skip_blank();
        if (!newline())
          return fail(i_, "a line-ending backslash must be the last character on its line");
        while (cur() == ' ' || cur() == '\t' || newline()) {
          if (newline())
            next_line();
          else
            ++i_;
        }
        if (cur() >= 0x80) {
          return fail(i_, std::string("a non-ASCII character first after a line-ending backslash") +
                              kLimit);
        }
        continue;
      }
      if (eof() || cur() >= 0x80) return expected("an escape sequence after '\\'");
      ++i_;
    }
  }

  bool literal_string() {  // '...', no escapes
    const std::size_t begin = i_++;
    while (true) {
      if (eof() || newline()) return unterminated(begin, "literal string ('...' ends on its line)");
      if (cur() == '\'') {
        ++i_;
        return true;
      }
      next();
    }
  }

  bool multi_line_literal_string() {
    const std::size_t begin = i_;
    i_ += 3;
    while (true) {
      if (eof()) return unterminated(begin, "multi-line literal string");
      if (cur() == '\'') {
        std::size_t run = 0;
        while (cur() == '\'') {
          ++i_;
          ++run;
        }
        if (run >= 3) {
          i_ -= run > 5 ? run - 5 : 0;
          return true;
        }
        continue;
      }
      if (newline())
        next_line();
      else
        next();
    }
  }

  std::string_view t_;
  const std::string& source_;
  std::size_t i_ = 0;
  std::string error_;
};

}  // namespace

bool toml_guard(std::string_view text, const std::string& source, std::string& error) {
  return TomlGuard(text, source).check(error);
}

}  // namespace fg::app::schema
