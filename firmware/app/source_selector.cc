#include "app/source_selector.h"

namespace fg::app {

int SourceSelector::candidate_for(std::uint8_t address, std::uint64_t name, core::TimeUs now_us) {
  int free = -1;
  for (std::size_t k = 0; k < kCandidates; ++k) {
    Candidate& c = candidates_[k];
    if (c.used && c.name == name) {
      c.address = address;  // a node that moved keeps its history
      return static_cast<int>(k);
    }
    if (free < 0 && !alive(c, now_us)) free = static_cast<int>(k);
  }
  if (free < 0) return -1;
  if (free == source_) source_ = -1;  // silent for the release time: forgotten
  candidates_[static_cast<std::size_t>(free)] = Candidate{};
  Candidate& c = candidates_[static_cast<std::size_t>(free)];
  c.used = true;
  c.address = address;
  c.name = name;
  return free;
}

int SourceSelector::source_address(core::TimeUs now_us) const {
  if (configured()) {
    const Candidate& c = candidates_[0];
    if (config_.name == 0) return config_.address;
    return alive(c, now_us) ? c.address : -1;
  }
  if (source_ < 0 || conflict(now_us)) return -1;
  const Candidate& c = candidates_[static_cast<std::size_t>(source_)];
  return alive(c, now_us) ? c.address : -1;
}

}  // namespace fg::app
