// fieldgridd: the fieldgrid mapping ECU daemon.
//
//   fieldgridd --config /etc/fieldgrid/fieldgridd.toml --isobus socketcan:can0 --sensor
//   socketcan:can1,fd
//              [--gnss serial:/dev/ttyS1,115200] [--state-dir /var/lib/fieldgrid]
//   fieldgridd --check-config FILE      validate and exit (0 = valid)
//   fieldgridd --print-config-reference markdown table of every key (docs/configuration.md)
//   fieldgridd --print-eds              the CANopen EDS of the object dictionary (docs/canopen.md)
//   fieldgridd --version                product version, git describe and build type
//   fieldgridd --state-dir DIR --set-datum LAT,LON,HEIGHT
//                                       write the datum of a map restored by hand (refused while
//                                       a valid one exists; docs/deployment.md)
// Exit status: 0 stopped with the map saved; 1 start-up failure; 2 usage or configuration
// error; 3 the final save of the map failed (the previous snapshot is kept).
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "app/config.h"
#include "app/daemon.h"
#include "app/eds.h"
#include "app/executive.h"
#include "app/service_notify.h"
#include "bus/channel_spec.h"
#include "bus/serial_port.h"
#include "core/clock.h"
#include "gpio/gpiod_board.h"
#include "gpio/panel.h"
#include "io/coverage_link.h"
#include "io/coverage_store.h"
#include "io/file_ops.h"
#include "io/global_map.h"
#include "io/tile_store.h"
#include "isobus/vt_client.h"

namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void on_signal(int) { g_stop = 1; }

constexpr const char* kUsage =
    "usage: fieldgridd --config FILE --isobus CHANNEL [--sensor CHANNEL] [--state-dir DIR]\n"
    "                  [--gnss serial:DEVICE,BAUD]  (NMEA 0183 receiver, e.g. /dev/ttyS1,115200)\n"
    "                  [--dump-grid FILE]   (write the semantic grid's cell states at exit)\n"
    "                  [--dump-tiles FILE]  (write the tile view subscribers mirror, at exit)\n"
    "       fieldgridd --check-config FILE\n"
    "       fieldgridd (--state-dir DIR | --config FILE) --set-datum LAT,LON,HEIGHT\n"
    "       fieldgridd --print-config-reference\n"
    "       fieldgridd --print-eds\n"
    "       fieldgridd --version\n"
    "CHANNEL is python-can style: socketcan:can0, socketcan:can1,fd, udp_multicast:239.74.163.2\n";

/// Event lines (rare: state changes, start, stop) go to stderr; never from inside a cycle.
void event(const char* text) {
  const std::size_t n = std::strlen(text);
  if (write(STDERR_FILENO, text, n) < 0) return;
}

const char* claim_state_name(fg::j1939::AddressClaimer::State s) {
  using S = fg::j1939::AddressClaimer::State;
  switch (s) {
    case S::kIdle: return "idle";
    case S::kWaitingToClaim: return "waiting";
    case S::kClaiming: return "claiming";
    case S::kClaimed: return "claimed";
    case S::kCannotClaim: return "cannot-claim";
  }
  return "?";
}

/// The window's cells, for tests and field analysis (not the operator path):
///   "FGGRID 2\n" "<i0> <j0> <side> <resolution_m> <layers>\n" then per layer
///   "<name> <log_odds|evidence>\n", side x side bytes (row-major from (i0, j0), CellState
///   0..3) and, for a log-odds layer, side x side int16 little-endian log-odds (1/1024 units:
///   0 = no information).
bool dump_grid(const fg::grid::SemanticGrid& g, const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return false;
  std::fprintf(f, "FGGRID 2\n%lld %lld %d %.9g %d\n", static_cast<long long>(g.window_i0()),
               static_cast<long long>(g.window_j0()), g.side(), g.lattice().resolution_m,
               g.spec().layer_count);
  const auto side = static_cast<std::size_t>(g.side());
  std::vector<unsigned char> row(side);
  std::vector<unsigned char> values(2 * side);
  for (int l = 0; l < g.spec().layer_count; ++l) {
    const fg::grid::LayerSpec& spec = g.spec().layers[static_cast<std::size_t>(l)];
    const bool log_odds = spec.kind == fg::grid::LayerKind::kLogOdds;
    std::fprintf(f, "%s %s\n", spec.name.c_str(), log_odds ? "log_odds" : "evidence");
    for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
      for (std::size_t i = 0; i < side; ++i) {
        row[i] =
            static_cast<unsigned char>(g.state(l, g.window_i0() + static_cast<std::int64_t>(i), j));
      }
      std::fwrite(row.data(), 1, row.size(), f);
    }
    if (!log_odds) continue;
    for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
      for (std::size_t i = 0; i < side; ++i) {
        const auto v = static_cast<std::uint16_t>(
            g.log_odds(l, g.window_i0() + static_cast<std::int64_t>(i), j));
        values[2 * i] = static_cast<unsigned char>(v & 0xFF);
        values[2 * i + 1] = static_cast<unsigned char>(v >> 8);
      }
      std::fwrite(values.data(), 1, values.size(), f);
    }
  }
  return std::fclose(f) == 0;
}

/// --set-datum: writes map.datum for a map the operator moved back by hand (its cells are ENU
/// cells at that origin). Refused while a valid datum exists or the text is not three numbers.
int set_datum_command(const std::string& dir, const std::string& text) {
  fg::io::CoverageStore::Datum d;
  char* end = nullptr;
  const char* p = text.c_str();
  d.latitude_deg = std::strtod(p, &end);
  bool ok = end != p && *end == ',';
  if (ok) d.longitude_deg = std::strtod(p = end + 1, &end);
  ok = ok && end != p && *end == ',';
  if (ok) d.height_m = std::strtod(p = end + 1, &end);
  ok = ok && end != p && *end == 0 && std::isfinite(d.latitude_deg) &&
       std::isfinite(d.longitude_deg) && std::isfinite(d.height_m) &&
       std::fabs(d.latitude_deg) <= 90.0 && std::fabs(d.longitude_deg) <= 180.0 &&
       std::fabs(d.height_m) <= 20000.0;
  if (!ok) {
    std::fprintf(stderr,
                 "fieldgridd: --set-datum '%s': want LAT,LON,HEIGHT (degrees, degrees, "
                 "metres above the ellipsoid)\n",
                 text.c_str());
    return 2;
  }
  fg::io::PosixFileOps files;
  fg::io::CoverageStore::Datum old;
  switch (fg::io::CoverageStore::read_datum_file(files, dir, old)) {
    case fg::io::CoverageStore::DatumFile::kValid:
      std::fprintf(stderr,
                   "fieldgridd: %s/map.datum already holds a valid datum %.9f, %.9f, "
                   "%.2f: not replaced (move it aside first if it is not this map's)\n",
                   dir.c_str(), old.latitude_deg, old.longitude_deg, old.height_m);
      return 1;
    case fg::io::CoverageStore::DatumFile::kCorrupt:
      std::fprintf(stderr, "fieldgridd: %s/map.datum is corrupt: move it aside first\n",
                   dir.c_str());
      return 1;
    case fg::io::CoverageStore::DatumFile::kUnreadable:
      std::fprintf(stderr, "fieldgridd: %s/map.datum cannot be read\n", dir.c_str());
      return 1;
    case fg::io::CoverageStore::DatumFile::kMissing: break;
  }
  if (files.exists((dir + "/coverage.snap").c_str()) != 1 &&
      files.exists((dir + "/coverage.journal").c_str()) != 1) {
    std::fprintf(stderr,
                 "fieldgridd: note: %s holds no coverage.snap or coverage.journal: the "
                 "datum will be the origin of the next map\n",
                 dir.c_str());
  }
  if (const int r = fg::io::CoverageStore::write_datum_file(files, dir, d); r < 0) {
    std::fprintf(stderr, "fieldgridd: cannot write %s/map.datum: %s\n", dir.c_str(),
                 std::strerror(-r));
    return 1;
  }
  std::fprintf(stderr,
               "fieldgridd: wrote %s/map.datum: %.9f, %.9f, %.2f m; the map there is "
               "placed at this origin at the next start\n",
               dir.c_str(), d.latitude_deg, d.longitude_deg, d.height_m);
  return 0;
}

/// "journal damaged 2, write errors 1" (the kinds on record), or empty.
std::string recorded_text(const fg::io::CoverageStore::FaultCounts& f) {
  std::string out;
  for (std::size_t k = 0; k < fg::io::CoverageStore::kFaultKinds; ++k) {
    if (f.count[k] == 0) continue;
    if (!out.empty()) out += ", ";
    out += fg::io::CoverageStore::fault_kind_name(static_cast<fg::io::CoverageStore::FaultKind>(k));
    out += " " + std::to_string(f.count[k]);
  }
  return out;
}

int fail(const std::vector<std::string>& errors) {
  for (const std::string& e : errors)
    std::fprintf(stderr, "fieldgridd: config error: %s\n", e.c_str());
  return 2;
}

/// Exit code of a step that did not fail: go on.
constexpr int kContinue = -1;

struct Options {
  std::string config_path, isobus_text, sensor_text, gnss_text, check_path, state_dir, dump_path,
      tiles_path, set_datum_text;
  bool print_reference = false;
  bool print_eds = false;
};

/// kContinue, or the exit code (0 for --help).
int parse_args(int argc, char** argv, Options& o) {
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    std::string* value = nullptr;
    if (arg == "--config")
      value = &o.config_path;
    else if (arg == "--isobus")
      value = &o.isobus_text;
    else if (arg == "--sensor")
      value = &o.sensor_text;
    else if (arg == "--gnss")
      value = &o.gnss_text;
    else if (arg == "--check-config")
      value = &o.check_path;
    else if (arg == "--state-dir")
      value = &o.state_dir;
    else if (arg == "--dump-grid")
      value = &o.dump_path;
    else if (arg == "--dump-tiles")
      value = &o.tiles_path;
    else if (arg == "--set-datum")
      value = &o.set_datum_text;
    else if (arg == "--print-config-reference")
      o.print_reference = true;
    else if (arg == "--print-eds")
      o.print_eds = true;
    else if (arg == "--version") {
      std::printf("fieldgridd %s (%s, %s)\n", FIELDGRID_VERSION, FIELDGRID_GIT_DESCRIBE,
                  FIELDGRID_BUILD_TYPE);
      return 0;
    } else if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    } else {
      std::fprintf(stderr, "fieldgridd: unknown argument '%s'\n%s", arg.c_str(), kUsage);
      return 2;
    }
    if (value == nullptr) continue;
    if (i + 1 >= argc) {
      std::fprintf(stderr, "fieldgridd: %s needs a value\n%s", arg.c_str(), kUsage);
      return 2;
    }
    *value = argv[++i];
  }
  return kContinue;
}

struct Ports {
  fg::bus::ChannelSpec isobus_spec, sensor_spec;
  std::unique_ptr<fg::bus::CanPort> isobus, sensor;
  std::unique_ptr<fg::bus::SerialPort> gnss;
};

/// Opens --isobus (29-bit identifiers only: ISOBUS is classic extended CAN) and --sensor.
int open_ports(const Options& o, const fg::core::Clock& clock, Ports& p) {
  std::string error;
  if (!fg::bus::parse_channel_spec(o.isobus_text, p.isobus_spec, error)) {
    std::fprintf(stderr, "fieldgridd: --isobus: %s\n", error.c_str());
    return 2;
  }
  const fg::bus::CanFilter extended_only{0, 0, true};
  p.isobus = fg::bus::open_can_port(p.isobus_spec, &extended_only, 1, clock, error);
  if (!p.isobus) {
    std::fprintf(stderr, "fieldgridd: --isobus: %s\n", error.c_str());
    return 1;
  }
  if (o.sensor_text.empty()) return kContinue;
  if (!fg::bus::parse_channel_spec(o.sensor_text, p.sensor_spec, error)) {
    std::fprintf(stderr, "fieldgridd: --sensor: %s\n", error.c_str());
    return 2;
  }
  p.sensor = fg::bus::open_can_port(p.sensor_spec, nullptr, 0, clock, error);
  if (!p.sensor) {
    std::fprintf(stderr, "fieldgridd: --sensor: %s\n", error.c_str());
    return 1;
  }
  return kContinue;
}

/// Opens --gnss: a receiver missing at start stops the start (a vanished one later is reopened
/// by the daemon, docs/pose.md).
int open_gnss(const Options& o, Ports& p) {
  if (o.gnss_text.empty()) return kContinue;
  fg::bus::SerialSpec spec;
  std::string error;
  if (!fg::bus::parse_serial_spec(o.gnss_text, spec, error)) {
    std::fprintf(stderr, "fieldgridd: --gnss: %s\n", error.c_str());
    return 2;
  }
  p.gnss = std::make_unique<fg::bus::SerialPort>(spec);
  if (const int e = p.gnss->open(); e != 0) {
    std::fprintf(stderr, "fieldgridd: --gnss: serial %s: %s: %s\n", spec.device.c_str(),
                 p.gnss->failed_step(), std::strerror(e));
    return 1;
  }
  return kContinue;
}

struct Gpio {
  std::unique_ptr<fg::gpio::Board> board;
  std::unique_ptr<fg::gpio::Panel> panel;
};

/// GPIO lines are requested at start-up, so a missing chip or line stops it (docs/gpio.md).
int open_gpio(const fg::app::Config& config, Gpio& g) {
  if (!config.gpio.enabled) return kContinue;
  std::string error;
  g.board = fg::gpio::open_gpiod_board(config.gpio, error);
  if (!g.board) {
    std::fprintf(stderr, "fieldgridd: gpio: %s\n", error.c_str());
    return 1;
  }
  g.panel = std::make_unique<fg::gpio::Panel>(*g.board, config.gpio.debounce_us);
  std::fprintf(stderr, "fieldgridd: gpio %s, debounce %llu ms\n", g.board->describe().c_str(),
               static_cast<unsigned long long>(config.gpio.debounce_us / 1000));
  return kContinue;
}

struct Storage {
  fg::io::PosixFileOps files;
  std::unique_ptr<fg::io::CoverageStore> store;
  std::unique_ptr<fg::io::TileStore> tiles;  ///< [[global_map.layers]]
  std::unique_ptr<fg::io::StoreChangeSink> sink;
  fg::io::CoverageStore::RestoreReport report;
};

/// Restores the global map before the first cycle: its datum fixes the map frame (and must
/// agree with a configured origin).
int restore_store(const std::string& state_dir, fg::app::Config& config,
                  const fg::core::Clock& clock, Storage& st) {
  if (!config.storage.enabled) return kContinue;
  fg::io::CoverageStore::Config sc = fg::io::store_config_for(
      config.global_map, state_dir.empty() ? config.storage.directory : state_dir);
  sc.fsync_interval_us = config.storage.fsync_interval_us;
  sc.snapshot_interval_us = config.storage.snapshot_interval_us;
  sc.field_archives = config.storage.field_archives;
  sc.require_datum =
      true;  // the global map is GNSS-anchored: cells without a datum are unplaceable
  if (const std::string bad = fg::io::CoverageStore::validate(sc); !bad.empty()) {
    std::fprintf(stderr, "fieldgridd: storage: %s\n", bad.c_str());
    return 2;
  }
  st.store = std::make_unique<fg::io::CoverageStore>(sc, st.files, clock);
  st.report = st.store->restore();
  if (!st.report.datum_present) return kContinue;
  const fg::io::CoverageStore::Datum& d = st.report.datum;
  fg::pose::Geodetic& o = config.pose.origin;
  if (config.pose.has_origin && (std::fabs(o.latitude_deg - d.latitude_deg) > 1e-9 ||
                                 std::fabs(o.longitude_deg - d.longitude_deg) > 1e-9 ||
                                 std::fabs(o.height_m - d.height_m) > 0.01)) {
    std::fprintf(stderr,
                 "fieldgridd: config error: pose.origin_* = %.9f, %.9f, %.2f differs from "
                 "the datum %.9f, %.9f, %.2f of the map stored in %s (its cells are in that "
                 "frame): set the origin to the datum, or move the state directory aside\n",
                 o.latitude_deg, o.longitude_deg, o.height_m, d.latitude_deg, d.longitude_deg,
                 d.height_m, sc.state_dir.c_str());
    return 2;
  }
  o = {d.latitude_deg, d.longitude_deg, d.height_m};
  config.pose.has_origin = true;
  return kContinue;
}

/// One line on what the restore found, and one for each thing it set aside or kept on record.
void print_restore_report(const fg::io::CoverageStore& store,
                          const fg::io::CoverageStore::RestoreReport& rep,
                          const fg::grid::CoverageMap& coverage) {
  const std::string& dir = store.config().state_dir;
  const char* snap = rep.snapshot == fg::io::CoverageStore::SnapshotState::kLoaded ? "loaded"
                     : rep.snapshot == fg::io::CoverageStore::SnapshotState::kRejected
                         ? "REJECTED (set aside)"
                         : "none";
  char damage[160] = "";
  if (rep.journal_corrupt) {
    std::snprintf(damage, sizeof damage,
                  ", journal DAMAGED (%u blocks lost, %llu bytes skipped; set aside)",
                  rep.blocks_lost, static_cast<unsigned long long>(rep.bytes_skipped));
  }
  std::fprintf(
      stderr,
      "fieldgridd: storage %s: snapshot %s, %u journal blocks replayed%s%s%s, "
      "processed %.1f m2 restored\n",
      dir.c_str(), snap, rep.blocks_replayed, rep.torn_tail ? " (torn tail ignored)" : "",
      rep.journal_rejected && !rep.map_without_datum ? ", journal REJECTED (set aside)" : "",
      damage, coverage.processed_area_m2());
  if (rep.map_without_datum) {
    std::fprintf(stderr,
                 "fieldgridd: storage: map datum %s: %.1f m2 of stored coverage cannot be placed "
                 "and is set aside (%s), starting with an empty map; to restore it, stop the "
                 "daemon, rename the files back and run fieldgridd --state-dir %s --set-datum "
                 "LAT,LON,HEIGHT (docs/deployment.md)\n",
                 rep.datum_rejected ? "REJECTED" : "MISSING",
                 static_cast<double>(rep.set_aside_cells) * coverage.cell_area_m2(),
                 rep.set_aside.c_str(), dir.c_str());
  } else if (!rep.set_aside.empty()) {
    std::fprintf(stderr, "fieldgridd: storage: set aside: %s\n", rep.set_aside.c_str());
  }
  if (rep.last_archive != 0) {
    std::fprintf(stderr,
                 "fieldgridd: storage: previous fields archived up to number %u (the next new "
                 "field replaces the oldest of %u)\n",
                 rep.last_archive, store.config().field_archives);
  }
  if (const std::string rec = recorded_text(rep.recorded_faults); !rec.empty()) {
    std::fprintf(stderr, "fieldgridd: storage faults on record (until cleared): %s\n", rec.c_str());
  }
  if (rep.datum_present) {
    std::fprintf(stderr, "fieldgridd: map datum %.9f, %.9f, %.2f m (restored)\n",
                 rep.datum.latitude_deg, rep.datum.longitude_deg, rep.datum.height_m);
  } else if (rep.datum_rejected && !rep.map_without_datum) {
    std::fprintf(stderr,
                 "fieldgridd: map datum REJECTED (set aside); the map was empty, a new "
                 "datum comes with the first GNSS fix\n");
  }
}

/// The restored map into the daemon, then every change to the store's writer thread
/// (lock-free; the cycle never waits for storage).
int attach_store(fg::app::Daemon& daemon, Storage& st) {
  if (!st.store) return kContinue;
  if (!fg::io::load_map(daemon.coverage(), *st.store) || !st.store->start()) {
    std::fprintf(stderr, "fieldgridd: storage: cannot start in %s\n",
                 st.store->config().state_dir.c_str());
    return 1;
  }
  print_restore_report(*st.store, st.report, daemon.coverage());
  st.sink = std::make_unique<fg::io::StoreChangeSink>(*st.store);
  daemon.attach_store(st.store.get(), st.sink.get());
  daemon.load_storage_history(st.report.recorded_faults);
  return kContinue;
}

/// [[global_map.layers]]: the tile store in the state directory, its thread started (it opens
/// the store once the cycle knows the datum).
void attach_tiles(fg::app::Daemon& daemon, const fg::app::Config& config, Storage& st) {
  if (!st.store || config.global_map.layers.empty()) return;
  fg::io::TileStore::Config tc;
  tc.state_dir = st.store->config().state_dir;
  tc.layer_count = static_cast<int>(config.global_map.layers.size());
  for (int k = 0; k < tc.layer_count; ++k) {
    const fg::app::GlobalLayerSettings& g = config.global_map.layers[static_cast<std::size_t>(k)];
    tc.layers[static_cast<std::size_t>(k)] = {g.layer, g.resolution_m, g.tile_encoding,
                                              static_cast<std::uint32_t>(g.max_tiles)};
  }
  tc.buffers =
      fg::io::GlobalMap::buffers_needed(config.grid, tc, config.global_map.tile_margin_m,
                                        fg::io::GlobalMap::Config{}.max_requests_per_cycle);
  st.tiles = std::make_unique<fg::io::TileStore>(tc, st.files);
  daemon.attach_tiles(st.tiles.get());
  st.tiles->start();
  std::fprintf(stderr, "fieldgridd: global layers: %d in %s/tiles, %u tile buffers (%.1f MB)\n",
               tc.layer_count, tc.state_dir.c_str(), tc.buffers,
               static_cast<double>(tc.buffers) * sizeof(fg::io::TileBuffer) / 1e6);
}

/// Writes every changed resident tile and stops the tile store; one line of what it did.
bool finish_tiles(fg::app::Daemon& daemon, Storage& st) {
  fg::io::GlobalMap* g = daemon.global_layers();
  if (g == nullptr || !st.tiles) return true;
  const bool ok = g->finish(5'000'000);
  const auto& c = g->counters();
  const auto& s = st.tiles->counters();
  std::fprintf(stderr,
               "fieldgridd: global layers: tiles loaded %u, written %u, late cells %u (filled %u), "
               "priors adopted %u, re-anchored %u, lost cells %u, unplaced %u, corrupt %u, foreign %u, "
               "stores set aside %u, refused %u, evicted %u, errors %u%s\n",
               c.tiles_loaded.value(), c.tiles_written.value(), c.late_cells.value(),
               c.filled_cells.value(), c.priors_adopted.value(), c.reanchors.value(),
               c.lost_cells.value(),
               c.unplaced_cells.value(), s.corrupt_tiles.value(), s.foreign_tiles.value(),
               s.foreign_stores.value(), c.budget_refusals.value(), c.cache_evictions.value(),
               c.store_errors.value(), ok ? "" : " (NOT all written)");
  const fg::app::DaemonCounters& d = daemon.counters();
  std::fprintf(stderr,
               "fieldgridd: prior tiles over the bus: received %u (run-length %u), stored %u, "
               "refused %u; held for the bus share %u times; reports sent %u, dropped %u\n",
               d.prior_tiles_received.value(), d.prior_tiles_run_length.value(),
               d.prior_tiles_stored.value(), d.prior_tiles_refused.value(),
               d.delivery_holds.value(), d.prior_reports_sent.value(),
               d.prior_reports_dropped.value());
  return ok;
}

/// The cycle loop until SIGTERM / SIGINT, with systemd Type=notify: READY once started,
/// WATCHDOG=1 from the loop, STOPPING=1 at the end; claim changes as event lines.
fg::app::CycleStats run(fg::app::Daemon& daemon, const fg::app::Config& config, const Ports& ports,
                        fg::core::SteadyClock& clock) {
  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);
  char line[256];
  std::snprintf(line, sizeof line, "fieldgridd: started, isobus %s%s%s%s%s, cycle %llu ms\n",
                fg::bus::to_string(ports.isobus_spec).c_str(), ports.sensor ? ", sensor " : "",
                ports.sensor ? fg::bus::to_string(ports.sensor_spec).c_str() : "",
                ports.gnss ? ", gnss " : "",
                ports.gnss ? fg::bus::to_string(ports.gnss->spec()).c_str() : "",
                static_cast<unsigned long long>(config.cycle.period_us / 1000));
  event(line);
  fg::app::ServiceNotifier notifier;
  if (!notifier.configure_from_environment()) {
    std::snprintf(line, sizeof line, "fieldgridd: service notify off: %s\n", notifier.error());
    event(line);
  }
  daemon.start(clock.now_us());
  std::snprintf(line, sizeof line, "cycling every %llu ms, isobus %s",
                static_cast<unsigned long long>(config.cycle.period_us / 1000),
                fg::bus::to_string(ports.isobus_spec).c_str());
  notifier.ready(line);
  auto last_state = fg::j1939::AddressClaimer::State::kIdle;
  std::uint8_t last_address = 0xFF;
  const fg::app::CycleStats stats = fg::app::run_executive(
      daemon, clock, config.cycle.period_us, g_stop,
      [&] {
        const auto& c = daemon.claimer();
        if (c.state() == last_state && c.address() == last_address) return;
        last_state = c.state();
        last_address = c.address();
        char buf[128];
        std::snprintf(buf, sizeof buf, "fieldgridd: address %s 0x%02X (%u)\n",
                      claim_state_name(last_state), last_address, last_address);
        event(buf);
        notifier.status(buf + std::strlen("fieldgridd: "));  // systemctl status shows it
      },
      notifier);
  notifier.stopping("stopping: saving the map");
  return stats;
}

/// Drains the ring, last block, fsync, final snapshot; a resync lap still pending is finished
/// from the live map (the cycle has stopped). False when the map is not on disk whole.
bool save_map(const fg::app::Daemon& daemon, Storage& st) {
  if (!st.store) return true;
  const fg::io::CoverageStore::StopReport save = st.store->stop(daemon.coverage().cells());
  const char* dir = st.store->config().state_dir.c_str();
  if (!save.saved) {
    std::fprintf(stderr,
                 "fieldgridd: storage: final save in %s FAILED (%s: %s): this run's map is not "
                 "on disk whole, the previous snapshot is kept (exit 3)\n",
                 dir, save.operation, save.error != 0 ? std::strerror(save.error) : "incomplete");
  } else if (save.error != 0) {
    std::fprintf(stderr,
                 "fieldgridd: storage: final snapshot in %s failed (%s: %s); the "
                 "journal holds the whole map\n",
                 dir, save.operation, std::strerror(save.error));
  }
  if (save.without_datum) {
    std::fprintf(stderr,
                 "fieldgridd: storage: the map was saved without a datum (no GNSS "
                 "origin): it will be set aside at the next start\n");
  }
  return save.saved;
}

void write_dumps(const Options& o, const fg::app::Daemon& daemon) {
  if (!o.dump_path.empty() && !dump_grid(daemon.local_grid(), o.dump_path)) {
    std::fprintf(stderr, "fieldgridd: cannot write the grid dump %s\n", o.dump_path.c_str());
  }
  if (o.tiles_path.empty()) return;
  std::FILE* f = std::fopen(o.tiles_path.c_str(), "wb");
  const bool ok = f != nullptr && daemon.publisher().write_dump(f);
  if (f != nullptr && std::fclose(f) != 0) {
    std::fprintf(stderr, "fieldgridd: closing %s failed\n", o.tiles_path.c_str());
  }
  if (!ok)
    std::fprintf(stderr, "fieldgridd: cannot write the tile dump %s\n", o.tiles_path.c_str());
}

/// The exit summary: areas and input counters, what was refused, timing per stage.
void print_summary(const fg::app::Daemon& daemon, const fg::app::CycleStats& stats) {
  char line[400];
  const auto& k = daemon.counters();
  std::snprintf(line, sizeof line,
                "fieldgridd: stopped: processed %.1f m2, overlap %.1f m2, malformed %u, "
                "not-available %u, unknown-pgn %u, overruns %u\n",
                daemon.coverage().processed_area_m2(), daemon.coverage().overlap_area_m2(),
                k.rx_malformed.value(), k.rx_not_available.value(), k.rx_unknown_pgn.value(),
                k.deadline_overruns.value());
  event(line);
  // What the filter, the footprint and the source checks refused (docs/reliability.md).
  using ull = unsigned long long;
  const auto& ec = daemon.estimator().counters();
  const auto& fc = daemon.footprint().counters();
  const auto& gate = daemon.anchor_gate();
  std::snprintf(
      line, sizeof line,
      "fieldgridd: refused: gnss gated %llu, anchor resets %llu, sweeps held back %llu, "
      "restarted %llu, jumped %llu; map held %.1f m2, never anchored %.1f m2 (%llu steps)\n",
      ull{ec.gnss_gated.value()}, ull{ec.gnss_resets.value()}, ull{fc.held_back.value()},
      ull{fc.restarted.value()}, ull{fc.jumped.value()}, gate.held_m2(), gate.dropped_m2(),
      ull{gate.counters().dropped.value()});
  event(line);
  const auto& oc = daemon.estimator().odometry().counters();
  const int speed_sensor = daemon.estimator().speed_sensor_in_use();
  std::snprintf(
      line, sizeof line,
      "fieldgridd: inputs: foreign %u, unclaimed %u, implausible %llu, own address %u, "
      "odometry drops %llu, speed scale %+.2f %%\n",
      k.rx_foreign_source.value(), k.rx_unclaimed_source.value(), ull{daemon.rx_implausible()},
      k.rx_address_violations.value(),
      ull{oc.speed_disagreements.value() + oc.pair_disagreements.value() +
          oc.course_disagreements.value()},
      speed_sensor >= 0 ? (daemon.estimator().odometry().scale(speed_sensor) - 1.0) * 100.0 : 0.0);
  event(line);
  if (daemon.gnss_attached()) {
    const auto& n = daemon.nmea_counters();
    std::snprintf(line, sizeof line,
                  "fieldgridd: gnss serial: sentences %u, checksum errors %u, malformed %u, "
                  "unsupported %u, overlong %u, read errors %u, reopens %u, headings "
                  "superseded %u\n",
                  n.sentences_ok.value(), n.checksum_errors.value(), n.malformed.value(),
                  n.unsupported.value(), n.overlong.value(), k.gnss_read_errors.value(),
                  k.gnss_reopens.value(), k.gnss_heading_superseded.value());
    event(line);
  }
  if (const fg::app::CanopenSensors* sensors = daemon.canopen_sensors()) {
    const auto& c = sensors->nodes().counters();
    std::snprintf(line, sizeof line,
                  "fieldgridd: canopen sensors: NMT starts %u, boot-ups %u, heartbeats %u, "
                  "losses %u, PDOs %u used %u, malformed %u, implausible %u, dropped %u\n",
                  c.nmt_starts.value(), c.boot_ups.value(), c.heartbeats.value(),
                  c.heartbeat_losses.value(), c.pdos.value(), k.canopen_pdos_used.value(),
                  k.canopen_pdos_malformed.value(), k.canopen_values_implausible.value(),
                  k.canopen_inputs_dropped.value());
    event(line);
  }
  if (const fg::app::VtDisplay* vt = daemon.vt()) {
    const fg::isobus::VtClient& c = vt->client();
    const auto& v = c.counters();
    std::snprintf(line, sizeof line,
                  "fieldgridd: vt: %s, VT 0x%02X version %u; connects %u (uploads %u, loaded %u, "
                  "stored %u), losses %u, step timeouts %u, commands %u, responses %u, errors "
                  "%u, timeouts %u, soft keys %u, other VT messages answered %u, refusals %u\n",
                  fg::isobus::describe(c.state()), static_cast<unsigned>(c.vt_address()),
                  static_cast<unsigned>(c.vt_version()), v.connects.value(), v.uploads.value(),
                  v.versions_loaded.value(), v.versions_stored.value(), v.vt_losses.value(),
                  v.step_timeouts.value(), v.commands_sent.value(), v.responses.value(),
                  v.command_errors.value(), v.response_timeouts.value(), v.soft_keys.value(),
                  v.vt_initiated.value(), v.refusals.value());
    event(line);
  }
  if (const fg::app::TcDisplay* tc = daemon.tc()) {
    const fg::isobus::TcClient& c = tc->client();
    const auto& v = c.counters();
    std::snprintf(line, sizeof line,
                  "fieldgridd: tc: %s, TC 0x%02X version %u; connects %u (transfers %u, labels "
                  "matched %u), losses %u, step timeouts %u, requests %u, values %u (deferred "
                  "%u), triggers %u (refused %u), pdacks sent %u, received %u (errors %u), "
                  "refusals %u (%s)\n",
                  fg::isobus::describe(c.state()), static_cast<unsigned>(c.tc_address()),
                  static_cast<unsigned>(c.tc_version()), v.connects.value(), v.transfers.value(),
                  v.labels_matched.value(), v.tc_losses.value(), v.step_timeouts.value(),
                  v.requests.value(), v.values_sent.value(), v.values_deferred.value(),
                  v.triggers_set.value(), v.triggers_refused.value(), v.pdacks_sent.value(),
                  v.pdacks_received.value(), v.pdack_errors.value(), v.refusals.value(),
                  fg::isobus::describe(c.refusal()));
    event(line);
  }
  auto mean = [](const fg::app::StageStats& s) {
    return s.runs != 0 ? ull{s.total_us / s.runs} : 0ull;
  };
  std::snprintf(line, sizeof line,
                "fieldgridd: timing: cycle max %llu us mean %llu us, interval max %llu us over "
                "%llu cycles\n",
                ull{stats.cycle.max_us}, mean(stats.cycle), ull{stats.interval.max_us},
                ull{stats.cycle.runs});
  event(line);
  for (std::size_t s = 0; s < static_cast<std::size_t>(fg::app::Stage::kCount); ++s) {
    const auto stage = static_cast<fg::app::Stage>(s);
    const fg::app::StageStats& st = daemon.stage(stage);
    std::snprintf(line, sizeof line, "fieldgridd: stage %-8s max %llu us mean %llu us\n",
                  fg::app::stage_name(stage), ull{st.max_us}, mean(st));
    event(line);
  }
}

/// The VT object pool (vt.enabled): read, checked and matched to the implement. `pool` points
/// into `bytes`; the client copies the pool, so `bytes` only needs to live until attach_vt().
int load_vt_pool(const fg::app::Config& config, std::vector<std::uint8_t>& bytes,
                 fg::isobus::PoolFile& pool) {
  const std::string& path = config.vt.object_pool;
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    std::fprintf(stderr, "fieldgridd: vt.object_pool = \"%s\": cannot open (%s); make one with "
                 "fieldgrid vt pool\n", path.c_str(), std::strerror(errno));
    return 2;
  }
  bytes.resize(fg::isobus::kPoolFileHeaderBytes + fg::isobus::kMaxPoolBytes + 1);
  const std::size_t n = std::fread(bytes.data(), 1, bytes.size(), f);
  std::fclose(f);
  const fg::isobus::PoolFileError e = fg::isobus::parse_pool_file(bytes.data(), n, pool);
  if (e != fg::isobus::PoolFileError::kOk) {
    std::fprintf(stderr, "fieldgridd: vt.object_pool = \"%s\": %s\n", path.c_str(),
                 fg::isobus::describe(e));
    return 2;
  }
  if (pool.sections != config.implement.section_count) {
    std::fprintf(stderr,
                 "fieldgridd: vt.object_pool = \"%s\": made for %u sections, the implement has "
                 "%u (implement.section_widths_m): make it again with fieldgrid vt pool\n",
                 path.c_str(), static_cast<unsigned>(pool.sections),
                 static_cast<unsigned>(config.implement.section_count));
    return 2;
  }
  std::fprintf(stderr, "fieldgridd: vt: pool %.7s, %u bytes, %u sections, picture %u x %u\n",
               pool.label.data(), static_cast<unsigned>(pool.pool_size),
               static_cast<unsigned>(pool.sections), static_cast<unsigned>(pool.picture_side),
               static_cast<unsigned>(pool.picture_side));
  return kContinue;
}

/// The daemon from start-up to the saved map: 0, or the exit code of what failed.
int run_daemon(const Options& o, fg::app::Config& config) {
  fg::core::SteadyClock clock;
  Ports ports;
  Gpio gpio;
  Storage storage;
  // The VT pool first: a wrong one stops the daemon before it opens a bus, as a config error.
  std::vector<std::uint8_t> vt_bytes;
  fg::isobus::PoolFile vt_pool;
  if (config.vt.enabled) {
    if (const int r = load_vt_pool(config, vt_bytes, vt_pool); r != kContinue) return r;
  }
  if (const int r = open_ports(o, clock, ports); r != kContinue) return r;
  if (const int r = open_gnss(o, ports); r != kContinue) return r;
  if (const int r = open_gpio(config, gpio); r != kContinue) return r;
  if (const int r = restore_store(o.state_dir, config, clock, storage); r != kContinue) return r;
  // Before the daemon: its dictionary's writer thread may use the file until it is joined.
  fg::io::PosixFileOps config_files;
  fg::app::ConfigFile config_file(o.config_path, config_files);
  auto daemon = std::make_unique<fg::app::Daemon>(config, *ports.isobus, ports.sensor.get(), clock);
  daemon->attach_gpio(gpio.panel.get());
  daemon->attach_gnss(ports.gnss.get());
  daemon->attach_config_file(&config_file);
  if (const fg::canopen::Node* node = daemon->canopen()) {
    std::fprintf(stderr, "fieldgridd: canopen node %u on the sensor bus, heartbeat %u ms\n",
                 static_cast<unsigned>(node->node_id()),
                 static_cast<unsigned>(node->heartbeat_ms()));
  } else if (config.canopen.enabled) {
    std::fprintf(stderr, "fieldgridd: canopen.enabled without --sensor: no CANopen node\n");
  }
  if (daemon->canopen_sensors() != nullptr) {
    for (const fg::app::CanopenSensorSettings& s : config.canopen.sensors) {
      std::fprintf(
          stderr,
          "fieldgridd: canopen sensor node %d: %s, TPDO 0x%03X, heartbeat timeout %lld "
          "ms\n",
          s.node_id,
          s.kind == fg::app::CanopenSensorKind::kInclinometer ? "inclinometer" : "distance",
          static_cast<unsigned>(s.tpdo_cob_id),
          static_cast<long long>(s.heartbeat_timeout_us / 1000));
    }
  }
  if (config.vt.enabled) daemon->attach_vt(vt_pool);
  if (const int r = attach_store(*daemon, storage); r != kContinue) return r;
  attach_tiles(*daemon, config, storage);
  const fg::app::CycleStats stats = run(*daemon, config, ports, clock);
  const bool tiles_saved = finish_tiles(*daemon, storage);
  const bool saved = save_map(*daemon, storage) && tiles_saved;
  write_dumps(o, *daemon);
  print_summary(*daemon, stats);
  return saved ? 0 : 3;  // 3: the final save failed (docs/deployment.md)
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  if (const int r = parse_args(argc, argv, o); r != kContinue) return r;
  if (o.print_reference) {
    std::fputs(fg::app::config_reference_markdown().c_str(), stdout);
    return 0;
  }
  if (o.print_eds) {
    const fg::app::ConfigObjects objects(fg::app::default_config(), nullptr);
    std::fputs(fg::app::eds_text(objects).c_str(), stdout);
    return 0;
  }
  std::vector<std::string> errors;
  fg::app::Config config = fg::app::default_config();
  if (!o.check_path.empty()) {
    if (!fg::app::load_config(o.check_path, config, errors)) return fail(errors);
    if (config.vt.enabled) {  // the pool it names is part of the configuration
      std::vector<std::uint8_t> bytes;
      fg::isobus::PoolFile pool;
      if (const int r = load_vt_pool(config, bytes, pool); r != kContinue) return r;
    }
    std::printf("%s: valid\n", o.check_path.c_str());
    return 0;
  }
  if (!o.set_datum_text.empty()) {
    std::string dir = o.state_dir;
    if (dir.empty() && !o.config_path.empty()) {
      if (!fg::app::load_config(o.config_path, config, errors)) return fail(errors);
      dir = config.storage.directory;
    }
    if (dir.empty()) {
      std::fprintf(stderr, "fieldgridd: --set-datum needs --state-dir or --config\n%s", kUsage);
      return 2;
    }
    return set_datum_command(dir, o.set_datum_text);
  }
  if (o.config_path.empty() || o.isobus_text.empty()) {
    std::fprintf(stderr, "fieldgridd: --config and --isobus are required\n%s", kUsage);
    return 2;
  }
  if (!fg::app::load_config(o.config_path, config, errors)) return fail(errors);
  return run_daemon(o, config);
}
