#include "gpio/gpio_config.h"

#include <cctype>

namespace fg::gpio {

bool parse_line_ref(const std::string& text, LineRef& out) {
  if (text.empty()) return false;
  bool digits = true;
  for (const char ch : text) digits = digits && std::isdigit(static_cast<unsigned char>(ch)) != 0;
  out = LineRef{};
  if (!digits) {
    out.name = text;
    return true;
  }
  if (text.size() > 5) return false;
  const unsigned long v = std::stoul(text);
  if (v > 65535) return false;
  out.by_offset = true;
  out.offset = static_cast<unsigned>(v);
  return true;
}

void validate(const GpioConfig& c, std::vector<std::string>& errors) {
  if (!c.enabled) return;
  if (c.chip.empty())
    errors.push_back(
        "gpio.chip: missing; gpio.enabled = true needs a chip (name, path, number or label)");
  struct Key {
    const char* key;
    const std::string* text;
    bool required;
  };
  const Key keys[] = {{"gpio.work_switch_line", &c.work_switch_line, true},
                      {"gpio.led_line", &c.led_line, true},
                      {"gpio.watchdog_line", &c.watchdog_line, false}};
  LineRef refs[3];
  bool ok[3] = {false, false, false};
  for (int k = 0; k < 3; ++k) {
    const Key& key = keys[k];
    if (key.text->empty()) {
      if (key.required) {
        errors.push_back(std::string(key.key) +
                         ": missing; gpio.enabled = true needs it (a line name or offset)");
      }
      continue;
    }
    ok[k] = parse_line_ref(*key.text, refs[k]);
    if (!ok[k]) {
      errors.push_back(std::string(key.key) + " = \"" + *key.text +
                       "\": an offset must be 0 .. 65535");
    }
  }
  for (int a = 0; a < 3; ++a) {
    for (int b = a + 1; b < 3; ++b) {
      if (!ok[a] || !ok[b] || refs[a].by_offset != refs[b].by_offset) continue;
      if (refs[a].by_offset ? refs[a].offset == refs[b].offset : refs[a].name == refs[b].name) {
        errors.push_back(std::string(keys[b].key) + " = \"" + *keys[b].text +
                         "\": the same line as " + keys[a].key);
      }
    }
  }
}

}  // namespace fg::gpio
