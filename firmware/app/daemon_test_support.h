// Test support: the rig that cycles a Daemon on fake ISOBUS and sensor ports with a fake clock
// (DaemonRig), fed by the simulated tractor + implement and navigation node of
// sim_nodes_test_support.h (included: the tests use both through this header).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "app/daemon.h"
#include "app/sim_nodes_test_support.h"
#include "bus/fake_can_port.h"
#include "core/clock.h"

namespace fg::app::testing {

/// A daemon on fake ISOBUS and sensor ports with a fake clock, driven as the daemon, network,
/// trust and allocation tests drive it: 10 ms cycles; each cycle whose clock, in 10 ms units,
/// is `feed_phase` modulo 10, the navigation node (`feed_navigation`) and then the tractor
/// (`feed_tractor`) send 100 ms of frames.
template <typename Port = bus::BasicFakeCanPort<256, 256>>
class DaemonRig {
 public:
  static constexpr core::TimeUs kCycleUs = 10'000;

  /// The daemon comes with create(): the nodes, ports and clock can be set up first.
  DaemonRig() = default;
  explicit DaemonRig(const Config& config, bool with_sensor = false, core::TimeUs phase = 0)
      : feed_phase(phase) {
    create(config, with_sensor);
  }
  /// The daemon on the rig's ports (the sensor port only `with_sensor`). Once.
  Daemon& create(const Config& config, bool with_sensor = false) {
    daemon_ = std::make_unique<Daemon>(config, isobus, with_sensor ? &sensor : nullptr, clock);
    return *daemon_;
  }

  /// `toml` parsed as the daemon parses its file (a test fails on an error), the simulated
  /// nodes configured as the sources (configure_sources).
  static Config config_from(const std::string& toml) {
    Config c;
    std::vector<std::string> errors;
    if (!parse_config(toml, "rig.toml", c, errors)) {
      for (const std::string& e : errors) ADD_FAILURE() << e;
    }
    configure_sources(c);
    return c;
  }

  Daemon& daemon() { return *daemon_; }
  void start() { daemon_->start(clock.now_us()); }
  /// Whether the current cycle is one the nodes send on.
  bool feeding() const { return (clock.now_us() / kCycleUs) % 10 == feed_phase; }

  /// `cycles` cycles: the clock moves 10 ms, the nodes send (on feeding cycles), `before(k)`
  /// may inject more (k counts from 0 in this call), the daemon cycles, `after(k)` may read
  /// what it sent on the ISOBUS port, and the port forgets it.
  template <typename Before, typename After>
  void run(int cycles, Before&& before, After&& after) {
    for (int k = 0; k < cycles; ++k) {
      clock.advance_us(kCycleUs);
      if (feeding()) {
        if (feed_navigation) nav.tick(isobus, tractor, clock.now_us());
        if (feed_tractor) tractor.tick(isobus, 100'000, clock.now_us());
      }
      before(k);
      daemon_->cycle(clock.now_us());
      after(k);
      isobus.clear_sent();
    }
  }
  template <typename Before>
  void run(int cycles, Before&& before) {
    run(cycles, std::forward<Before>(before), [](int) {});
  }
  void run(int cycles) {
    run(cycles, [](int) {});
  }

  core::FakeClock clock{10'000'000};
  Port isobus;
  Port sensor;
  Tractor tractor;
  Navigation nav;
  bool feed_tractor = true;
  bool feed_navigation = false;
  core::TimeUs feed_phase = 0;  ///< feeding cycles: clock / 10 ms = this, modulo 10

 private:
  std::unique_ptr<Daemon> daemon_;
};

}  // namespace fg::app::testing
