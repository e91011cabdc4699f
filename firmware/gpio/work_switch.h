// Implement work switch (lowered = the implement is in work and its sections may map), read
// once a cycle and debounced.
//
// Debounce: the state follows a new reading only after every reading for `debounce_us` agreed
// with it, so contact bounce and a glitch shorter than that never change it. A failed read
// counts as "raised" (fail safe: nothing is mapped as worked that may not have been) and is
// counted. The state starts raised; a switch already lowered at start-up is taken after one
// debounce interval.
#pragma once

#include "core/clock.h"
#include "core/counter.h"
#include "gpio/lines.h"

namespace fg::gpio {

class WorkSwitch {
 public:
  struct Counters {
    core::Counter read_errors;  ///< reads that failed (taken as raised)
    core::Counter changes;      ///< debounced state changes
  };

  WorkSwitch(InputLine& line, core::TimeUs debounce_us) : line_(line), debounce_us_(debounce_us) {}

  /// One read of the line at `now_us` (monotonic, not decreasing). Constant time, no allocation.
  void update(core::TimeUs now_us);
  /// The debounced state. Constant time.
  bool lowered() const { return lowered_; }
  const Counters& counters() const { return counters_; }

 private:
  InputLine& line_;
  core::TimeUs debounce_us_;
  bool lowered_ = false;
  bool candidate_ = false;  ///< the differing reading being timed
  bool timing_ = false;     ///< a differing reading is being timed since candidate_us_
  core::TimeUs candidate_us_ = 0;
  Counters counters_;
};

}  // namespace fg::gpio
