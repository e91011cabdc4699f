// The lexical guard in front of toml++ 3.3 (toml_guard.cc says why) and the key and string
// tests the parser shares with it. Internal to fg_app; start-up only.
#pragma once

#include <string>
#include <string_view>

namespace fg::app::schema {

/// True when `text` is TOML on the lexical level and safe to hand to toml++; else false and
/// one message "source:line:column: problem". One pass over the text.
bool toml_guard(std::string_view text, const std::string& source, std::string& error);

/// A bare TOML key: letters, digits, '_' and '-', at least one.
bool is_bare_key(std::string_view s);

/// A control character (U+0000..U+001F, U+007F) anywhere in `s`.
bool has_control_character(std::string_view s);

}  // namespace fg::app::schema
