// Fixed-period cyclic executive: runs Daemon::cycle on an absolute CLOCK_MONOTONIC grid,
// measures each whole cycle and counts deadline overruns.
#pragma once

#include <csignal>
#include <ctime>

#include "app/daemon.h"
#include "core/clock.h"

namespace fg::app {

struct CycleStats {
  StageStats cycle;       ///< elapsed time of whole cycles
  StageStats interval;    ///< start-to-start interval (jitter)
};

/// Runs until `stop` becomes non-zero (set from a signal handler). `on_cycle_end` is called
/// after each cycle outside the measured section (event reporting). Sleeps with
/// clock_nanosleep(TIMER_ABSTIME) so the period does not drift; after an overrun the grid is
/// re-anchored instead of bursting to catch up.
template <typename OnCycleEnd>
CycleStats run_executive(Daemon& daemon, const core::SteadyClock& clock, core::TimeUs period_us,
                         const volatile std::sig_atomic_t& stop, OnCycleEnd&& on_cycle_end) {
  CycleStats stats;
  core::TimeUs next_us = clock.now_us();
  core::TimeUs last_start_us = 0;
  while (stop == 0) {
    const core::TimeUs start_us = clock.now_us();
    if (last_start_us != 0) stats.interval.record(start_us - last_start_us);
    last_start_us = start_us;
    daemon.cycle(start_us);
    const core::TimeUs end_us = clock.now_us();
    stats.cycle.record(end_us - start_us);
    next_us += period_us;
    if (end_us > next_us) {  // missed the next slot: count it and re-anchor
      daemon.count_overrun();
      next_us = end_us;
    }
    on_cycle_end();
    timespec ts{};
    ts.tv_sec = static_cast<time_t>(next_us / 1'000'000u);
    ts.tv_nsec = static_cast<long>((next_us % 1'000'000u) * 1000u);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) != 0 && stop == 0) {
    }
  }
  return stats;
}

}  // namespace fg::app
