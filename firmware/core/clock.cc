#include "core/clock.h"

#include <ctime>

namespace fg::core {

TimeUs SteadyClock::now_us() const {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<TimeUs>(ts.tv_sec) * 1'000'000u + static_cast<TimeUs>(ts.tv_nsec) / 1000u;
}

}  // namespace fg::core
