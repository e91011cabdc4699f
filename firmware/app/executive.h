// Fixed-period cyclic executive: runs Daemon::cycle on an absolute CLOCK_MONOTONIC grid,
// measures each whole cycle and counts deadline overruns.
#pragma once

#include <csignal>
#include <utility>

#include "app/daemon.h"
#include "core/clock.h"

namespace fg::app {

struct CycleStats {
  StageStats cycle;     ///< elapsed time of whole cycles
  StageStats interval;  ///< start-to-start interval (jitter)
};

/// Runs `target.cycle(now)` until `stop` becomes non-zero (set from a signal handler) on an
/// absolute grid of `period_us`: the clock's sleep_until_us() (clock_nanosleep TIMER_ABSTIME
/// for SteadyClock) so the period does not drift. A cycle that ends after the next slot was due
/// is counted with target.count_overrun() and the grid is re-anchored instead of bursting to
/// catch up. `on_cycle_end` runs after each cycle, outside the measured span (event lines),
/// then `watchdog.keep_alive(end_us)` (ServiceNotifier: WATCHDOG=1 when due), so the service
/// manager's watchdog sees the loop itself: a cycle that hangs stops the keep-alives.
/// Templated on the clock so tests drive it with a FakeClock.
template <typename Target, typename ClockT, typename OnCycleEnd, typename Watchdog>
CycleStats run_executive(Target& target, ClockT& clock, core::TimeUs period_us,
                         const volatile std::sig_atomic_t& stop, OnCycleEnd&& on_cycle_end,
                         Watchdog& watchdog) {
  CycleStats stats;
  core::TimeUs next_us = clock.now_us();
  core::TimeUs last_start_us = 0;
  while (stop == 0) {
    const core::TimeUs start_us = clock.now_us();
    if (last_start_us != 0) stats.interval.record(start_us - last_start_us);
    last_start_us = start_us;
    target.cycle(start_us);
    const core::TimeUs end_us = clock.now_us();
    stats.cycle.record(end_us - start_us);
    next_us += period_us;
    if (end_us > next_us) {  // missed the next slot: count it and re-anchor
      target.count_overrun();
      next_us = end_us;
    }
    on_cycle_end();
    watchdog.keep_alive(end_us);
    while (!clock.sleep_until_us(next_us) && stop == 0) {
    }
  }
  return stats;
}

/// No service manager watchdog.
struct NoWatchdog {
  void keep_alive(core::TimeUs) {}
};

template <typename Target, typename ClockT, typename OnCycleEnd>
CycleStats run_executive(Target& target, ClockT& clock, core::TimeUs period_us,
                         const volatile std::sig_atomic_t& stop, OnCycleEnd&& on_cycle_end) {
  NoWatchdog none;
  return run_executive(target, clock, period_us, stop, std::forward<OnCycleEnd>(on_cycle_end),
                       none);
}

}  // namespace fg::app
