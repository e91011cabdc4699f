#include "core/clock.h"

#include <cerrno>
#include <ctime>

namespace fg::core {

TimeUs SteadyClock::now_us() const {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<TimeUs>(ts.tv_sec) * 1'000'000u + static_cast<TimeUs>(ts.tv_nsec) / 1000u;
}

bool SteadyClock::sleep_until_us(TimeUs t_us) const {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(t_us / 1'000'000u);
  ts.tv_nsec = static_cast<long>((t_us % 1'000'000u) * 1000u);
  return clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) != EINTR;
}

}  // namespace fg::core
