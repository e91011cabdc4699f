// fg_bench_daemon: the maximum configured load (firmware/bench/max_load.toml) through the real
// daemon on fake ports with a fake clock (bench/max_load.h), and the figures of its cycle:
// worst, p99 and mean of the whole cycle and of each stage, overruns of the 10 ms period, the
// same by what the cycle carried, and the worst cycles. Figures only: nothing passes or fails.
// docs/performance.md, "Maximum configured load".
//
//   fg_bench_daemon [--cycles N] [--warm-up N] [--config FILE] [--foreign N] [--spread]
//                   [--worst N] [--csv FILE]
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "app/config.h"
#include "app/daemon.h"
#include "bench/max_load.h"

#ifndef FIELDGRID_MAX_LOAD_TOML
#define FIELDGRID_MAX_LOAD_TOML "firmware/bench/max_load.toml"
#endif

namespace fg::bench {
namespace {

struct Options {
  int cycles = 3000;
  int warm_up = 200;
  std::string config = FIELDGRID_MAX_LOAD_TOML;
  int foreign = -1;  ///< -1: fill the receive budget
  int worst = 10;
  bool spread = false;
  bool paced = false;  ///< each cycle starts on a 10 ms grid of the steady clock, as fieldgridd
  std::string csv;
};

[[noreturn]] void usage(const char* argv0) {
  std::fprintf(stderr,
               "usage: %s [--cycles N (default 3000, measured)] [--warm-up N (default 200)]\n"
               "          [--config FILE (default %s)]\n"
               "          [--foreign N (foreign ISOBUS frames a cycle; default: fill the budget)]\n"
               "          [--spread (each input in a cycle of its own; default: all aligned)]\n"
               "          [--worst N (worst cycles listed, default 10)] [--csv FILE (per cycle)]\n"
               "          [--paced (cycles start every 10 ms of real time, as in fieldgridd)]\n",
               argv0, FIELDGRID_MAX_LOAD_TOML);
  std::exit(2);
}

Options parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(argv[0]);
      return argv[++i];
    };
    if (a == "--cycles") {
      o.cycles = std::atoi(value().c_str());
    } else if (a == "--warm-up") {
      o.warm_up = std::atoi(value().c_str());
    } else if (a == "--config") {
      o.config = value();
    } else if (a == "--foreign") {
      o.foreign = std::atoi(value().c_str());
    } else if (a == "--spread") {
      o.spread = true;
    } else if (a == "--paced") {
      o.paced = true;
    } else if (a == "--worst") {
      o.worst = std::atoi(value().c_str());
    } else if (a == "--csv") {
      o.csv = value();
    } else {
      usage(argv[0]);
    }
  }
  if (o.cycles < 1 || o.warm_up < 0) usage(argv[0]);
  return o;
}

/// worst / p99 / mean of a series in µs (ns in, one decimal out).
struct Figures {
  double worst_us = 0, p99_us = 0, mean_us = 0;
};
Figures figures(std::vector<std::int64_t> ns) {
  Figures f;
  if (ns.empty()) return f;
  double sum = 0;
  for (std::int64_t v : ns) sum += static_cast<double>(v);
  f.mean_us = sum / static_cast<double>(ns.size()) / 1e3;
  f.p99_us = static_cast<double>(percentile(ns, 99.0)) / 1e3;
  f.worst_us = static_cast<double>(ns.back()) / 1e3;  // sorted by percentile()
  return f;
}

/// What arrived in a cycle: "scan + image + list + 16 readings + ISOBUS nodes", ...,
/// "nothing" (what the map stage did with it may be spread over the next cycles).
std::string kind_of(const MaxLoadCycle& c) {
  std::string k;
  auto add = [&k](bool on, const std::string& what) {
    if (on) k += (k.empty() ? "" : " + ") + what;
  };
  add(c.fed_scans > 0, "scan");
  add(c.fed_images > 0, "image");
  add(c.fed_lists > 0, "list");
  add(c.fed_readings > 0, std::to_string(c.fed_readings) + " readings");
  add(c.nodes, "ISOBUS nodes");
  return k.empty() ? "nothing" : k;
}

/// One sensor's map steps: measured against the cost model's estimate (its calibration).
void print_steps(const char* name, const fg::app::MapStage::StepStats* s) {
  if (s == nullptr || s->time.runs == 0) return;
  std::printf("| %s | %llu | %.1f µs | %llu µs | %llu µs | %.2f |\n", name,
              static_cast<unsigned long long>(s->time.runs),
              static_cast<double>(s->time.total_us) / static_cast<double>(s->time.runs),
              static_cast<unsigned long long>(s->time.max_us),
              static_cast<unsigned long long>(s->estimate_max_us), s->worst_ratio);
}

}  // namespace
}  // namespace fg::bench

int main(int argc, char** argv) {
  using fg::bench::MaxLoad;
  using fg::bench::MaxLoadCycle;
  const fg::bench::Options o = fg::bench::parse(argc, argv);
  fg::app::Config config;
  std::vector<std::string> errors;
  if (!fg::app::load_config(o.config, config, errors)) {
    for (const std::string& e : errors) std::fprintf(stderr, "%s\n", e.c_str());
    return 1;
  }
  double load_before[3] = {0, 0, 0};
  getloadavg(load_before, 3);

  MaxLoad load(config, o.foreign, o.spread ? MaxLoad::kSpread : MaxLoad::Phases{});
  load.start();
  for (int k = 0; k < o.warm_up; ++k) load.cycle();
  const fg::app::DaemonCounters& c = load.daemon().counters();
  const std::uint64_t budget_hits_before = c.rx_budget_hits.value();
  std::vector<MaxLoadCycle> run;
  run.reserve(static_cast<std::size_t>(o.cycles));
  // Paced: the executive's absolute sleep between cycles (run_executive), so the machine
  // sees the daemon's real duty cycle; unpaced, cycles run back to back.
  const fg::core::SteadyClock steady;
  fg::core::TimeUs next_us = steady.now_us();
  for (int k = 0; k < o.cycles; ++k) {
    if (o.paced) {
      next_us += MaxLoad::kCycleUs;
      while (!steady.sleep_until_us(next_us)) {
      }
    }
    run.push_back(load.cycle());
  }
  double load_after[3] = {0, 0, 0};
  getloadavg(load_after, 3);

  constexpr std::int64_t kPeriodNs = MaxLoad::kCycleUs * 1000;
  constexpr int kStages = static_cast<int>(fg::app::Stage::kCount);
  std::vector<std::int64_t> cycle_ns, cpu_ns;
  std::vector<std::vector<std::int64_t>> stage_ns(kStages);
  int overruns = 0;
  for (const MaxLoadCycle& r : run) {
    cycle_ns.push_back(r.cycle_ns);
    cpu_ns.push_back(r.cpu_ns);
    overruns += r.cycle_ns > kPeriodNs;
    for (int s = 0; s < kStages; ++s) {
      stage_ns[static_cast<std::size_t>(s)].push_back(
          static_cast<std::int64_t>(r.stage_us[static_cast<std::size_t>(s)]) * 1000);
    }
  }

  std::printf("fg_bench_daemon: the maximum configured load through the real daemon\n");
  std::printf("config %s; %d cycles of 10 ms measured after %d of warm-up\n", o.config.c_str(),
              o.cycles, o.warm_up);
  std::printf("load average before %.2f, after %.2f (1 min)\n\n", load_before[0], load_after[0]);
  const std::vector<int>& img = load.image_frame_counts();
  std::printf(
      "sensor bus: scan %d frames at 50 Hz, label image %d .. %d frames at 5 Hz (spread over "
      "its 200 ms), detection list of %d in %d frames at 10 Hz, %zu readings at 10 Hz\n",
      load.scan_frames(), *std::min_element(img.begin(), img.end()),
      *std::max_element(img.begin(), img.end()), MaxLoad::kDetections, load.list_frames(),
      config.ultrasonic.sensors.size());
  std::printf(
      "ISOBUS: tractor + implement + navigation every 100 ms, gateway 0x%02X subscribed, "
      "foreign frames %s\n",
      MaxLoad::kGateway,
      o.foreign < 0 ? "filling the receive budget (64 a cycle)"
                    : (std::to_string(o.foreign) + " a cycle at most").c_str());
  std::printf("phases: %s; %s\n\n",
              o.spread ? "spread (each input in a cycle of its own)"
                       : "aligned (every 20th cycle gets everything)",
              o.paced ? "paced (a cycle every 10 ms of real time)" : "cycles back to back");

  std::printf("| %d cycles | worst | p99 | mean |\n|---|---:|---:|---:|\n", o.cycles);
  const fg::bench::Figures cf = fg::bench::figures(cycle_ns);
  std::printf("| cycle (steady clock around Daemon::cycle) | %.1f µs | %.1f µs | %.1f µs |\n",
              cf.worst_us, cf.p99_us, cf.mean_us);
  const fg::bench::Figures pf = fg::bench::figures(cpu_ns);
  std::printf("| cycle, CPU time of the thread (no preemption) | %.1f µs | %.1f µs | %.1f µs |\n",
              pf.worst_us, pf.p99_us, pf.mean_us);
  double map_mean_us = 0.0;
  for (int s = 0; s < kStages; ++s) {
    const fg::bench::Figures sf = fg::bench::figures(stage_ns[static_cast<std::size_t>(s)]);
    if (static_cast<fg::app::Stage>(s) == fg::app::Stage::kMap) map_mean_us = sf.mean_us;
    std::printf("| stage %s (the daemon's own timing) | %.0f µs | %.0f µs | %.1f µs |\n",
                fg::app::stage_name(static_cast<fg::app::Stage>(s)), sf.worst_us, sf.p99_us,
                sf.mean_us);
  }
  int cpu_overruns = 0;
  for (const MaxLoadCycle& r : run) cpu_overruns += r.cpu_ns > kPeriodNs;
  std::printf(
      "\noverruns (cycles > 10 ms): %d of %d (%.2f %%; by CPU time %d); the worst cycle is "
      "%.1f %% of the 10 ms period (by CPU time %.1f %%)\n\n",
      overruns, o.cycles, 100.0 * overruns / o.cycles, cpu_overruns, cf.worst_us / 100.0,
      pf.worst_us / 100.0);

  // By what the cycle carried, the most expensive first.
  std::map<std::string, std::vector<const MaxLoadCycle*>> kinds;
  for (const MaxLoadCycle& r : run) kinds[fg::bench::kind_of(r)].push_back(&r);
  struct Row {
    std::string kind;
    std::size_t count;
    fg::bench::Figures cycle, cpu, map;
    int overruns;
  };
  std::vector<Row> rows;
  for (const auto& [kind, cycles] : kinds) {
    std::vector<std::int64_t> ns, cpu, map_ns;
    int over = 0;
    for (const MaxLoadCycle* r : cycles) {
      ns.push_back(r->cycle_ns);
      cpu.push_back(r->cpu_ns);
      map_ns.push_back(
          static_cast<std::int64_t>(r->stage_us[static_cast<std::size_t>(fg::app::Stage::kMap)]) *
          1000);
      over += r->cycle_ns > kPeriodNs;
    }
    rows.push_back({kind, cycles.size(), fg::bench::figures(ns), fg::bench::figures(cpu),
                    fg::bench::figures(map_ns), over});
  }
  std::sort(rows.begin(), rows.end(),
            [](const Row& a, const Row& b) { return a.cycle.mean_us > b.cycle.mean_us; });
  std::printf(
      "| cycles carrying | count | worst | p99 | mean | CPU worst | CPU mean | map worst "
      "| map mean | overruns |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
  for (const Row& r : rows) {
    std::printf(
        "| %s | %zu | %.1f µs | %.1f µs | %.1f µs | %.1f µs | %.1f µs | %.0f µs | %.1f µs "
        "| %d |\n",
        r.kind.c_str(), r.count, r.cycle.worst_us, r.cycle.p99_us, r.cycle.mean_us, r.cpu.worst_us,
        r.cpu.mean_us, r.map.worst_us, r.map.mean_us, r.overruns);
  }

  // The worst cycles.
  std::vector<const MaxLoadCycle*> order;
  for (const MaxLoadCycle& r : run) order.push_back(&r);
  std::sort(order.begin(), order.end(),
            [](const MaxLoadCycle* a, const MaxLoadCycle* b) { return a->cycle_ns > b->cycle_ns; });
  std::printf(
      "\n| worst cycles: index (k %% 20) | cycle | CPU | receive | pose | map | publish | "
      "carried |\n|---|---:|---:|---:|---:|---:|---:|---|\n");
  for (int i = 0; i < o.worst && i < static_cast<int>(order.size()); ++i) {
    const MaxLoadCycle& r = *order[static_cast<std::size_t>(i)];
    std::printf("| %d (%d) | %.1f µs | %.1f µs | %llu | %llu | %llu | %llu | %s |\n", r.index,
                r.index % MaxLoad::kAlignedPeriodCycles, static_cast<double>(r.cycle_ns) / 1e3,
                static_cast<double>(r.cpu_ns) / 1e3, static_cast<unsigned long long>(r.stage_us[0]),
                static_cast<unsigned long long>(r.stage_us[1]),
                static_cast<unsigned long long>(r.stage_us[2]),
                static_cast<unsigned long long>(r.stage_us[3]), fg::bench::kind_of(r).c_str());
  }

  // What the daemon did with it (the whole run, warm-up included).
  const MaxLoad::Fed& fed = load.fed();
  const fg::app::Daemon& d = load.daemon();
  int deferred = 0, late = 0;
  for (const MaxLoadCycle& r : run) {
    deferred += r.deferred;
    late += r.late_steps;
  }
  std::printf(
      "\nmap budget %llu µs a cycle: %d of %d cycles left steps to the next (%.1f %%), %d steps "
      "ended after the budget; the longest time from a measurement to its last step %.1f ms\n",
      static_cast<unsigned long long>(d.costs().budget_us()), deferred, o.cycles,
      100.0 * deferred / o.cycles, late, static_cast<double>(d.map_latency_worst_us()) / 1e3);
  // The schedule check's plan beside what the run spent in the map stage.
  const double budget_ms_per_s = static_cast<double>(d.costs().budget_us()) * 1e3 /
                                 static_cast<double>(config.cycle.period_us);
  std::printf(
      "planned (the schedule check): %.1f of %.1f ms a second (%.0f %% of the budget); the map "
      "stage's mean: %.0f %% of the budget\n",
      d.costs().sustained_us_per_s() / 1e3, budget_ms_per_s,
      100.0 * d.costs().sustained_us_per_s() / 1e3 / budget_ms_per_s,
      map_mean_us * 100.0 / static_cast<double>(d.costs().budget_us()));
  std::printf(
      "\n| map steps (whole run) | steps | mean | worst | estimate | worst / estimate |\n"
      "|---|---:|---:|---:|---:|---:|\n");
  using Sensor = fg::app::Daemon::Sensor;
  fg::bench::print_steps("LiDAR", d.map_steps(Sensor::kLidar));
  fg::bench::print_steps("ultrasonic", d.map_steps(Sensor::kUltrasonic));
  fg::bench::print_steps("camera", d.map_steps(Sensor::kCamera));
  std::printf("\nfed / mapped over the whole run (warm-up included):\n");
  std::printf(
      "  LiDAR scans %llu / %llu (dropped %llu), images %llu / %llu, lists %llu / %llu "
      "(camera dropped %llu), readings %llu / %llu (dropped %llu)\n",
      static_cast<unsigned long long>(fed.scans),
      static_cast<unsigned long long>(c.lidar_scans_mapped.value()),
      static_cast<unsigned long long>(c.lidar_scans_dropped.value()),
      static_cast<unsigned long long>(fed.images),
      static_cast<unsigned long long>(c.camera_images_mapped.value()),
      static_cast<unsigned long long>(fed.lists),
      static_cast<unsigned long long>(c.camera_lists_mapped.value()),
      static_cast<unsigned long long>(c.camera_dropped.value()),
      static_cast<unsigned long long>(fed.readings),
      static_cast<unsigned long long>(c.range_readings_mapped.value()),
      static_cast<unsigned long long>(c.range_readings_dropped.value()));
  std::printf(
      "  sensor frames %llu (malformed %llu); ISOBUS frames %llu, of them foreign %llu "
      "(counted: unknown PGN %llu + foreign source %llu); receive budget hits %llu in "
      "the measured %d cycles\n",
      static_cast<unsigned long long>(fed.sensor_frames),
      static_cast<unsigned long long>(c.sensor_rx_malformed.value()),
      static_cast<unsigned long long>(fed.isobus_frames),
      static_cast<unsigned long long>(fed.foreign_frames),
      static_cast<unsigned long long>(c.rx_unknown_pgn.value()),
      static_cast<unsigned long long>(c.rx_foreign_source.value()),
      static_cast<unsigned long long>(c.rx_budget_hits.value() - budget_hits_before), o.cycles);
  std::printf(
      "  ISOBUS load measured by the daemon %.1f %% of %d bit/s, tiles throttled: %s; "
      "tile messages sent %llu (%llu transport frames to the gateway), the gateway "
      "reassembled %llu messages (the first in cycle %d)\n",
      d.bus_load().load_permille(load.now_us()) / 10.0, config.summaries.bitrate,
      d.throttled() ? "yes" : "no",
      static_cast<unsigned long long>(d.publisher().counters().messages_sent.value()),
      static_cast<unsigned long long>(fed.to_gateway_frames),
      static_cast<unsigned long long>(fed.gateway_messages), fed.first_gateway_message);
  if (const auto* l = d.lidar()) {
    std::printf(
        "  LiDAR: beams used %llu, splats shrunk %llu, capped %llu, cells outside %llu, "
        "patch full %llu\n",
        static_cast<unsigned long long>(l->counters().beams_used.value()),
        static_cast<unsigned long long>(l->counters().splats_shrunk.value()),
        static_cast<unsigned long long>(l->counters().splats_capped.value()),
        static_cast<unsigned long long>(l->counters().cells_outside.value()),
        static_cast<unsigned long long>(l->counters().patch_full.value()));
  }
  if (const auto* i = d.camera_ipm()) {
    std::printf(
        "  IPM: cells mapped %llu (%.0f an image), images capped at max_cells %llu, "
        "cut off %llu, patch full %llu\n",
        static_cast<unsigned long long>(i->counters().cells_mapped.value()),
        static_cast<double>(i->counters().cells_mapped.value()) /
            std::max<double>(1.0, static_cast<double>(i->counters().images.value())),
        static_cast<unsigned long long>(i->counters().cells_capped.value()),
        static_cast<unsigned long long>(i->counters().cells_cut_off.value()),
        static_cast<unsigned long long>(i->counters().patch_full.value()));
  }
  if (const auto* x = d.camera_contradicting()) {
    std::printf("  contradicting IPM: cells mapped %llu, images capped %llu, patch full %llu\n",
                static_cast<unsigned long long>(x->counters().cells_mapped.value()),
                static_cast<unsigned long long>(x->counters().cells_capped.value()),
                static_cast<unsigned long long>(x->counters().patch_full.value()));
  }
  if (const auto* b = d.camera_bbox()) {
    std::printf(
        "  detections: mapped %llu, invalid %llu, blobs shrunk %llu, capped %llu, "
        "patch full %llu\n",
        static_cast<unsigned long long>(b->counters().detections_mapped.value()),
        static_cast<unsigned long long>(b->counters().detections_invalid.value()),
        static_cast<unsigned long long>(b->counters().blobs_shrunk.value()),
        static_cast<unsigned long long>(b->counters().blobs_capped.value()),
        static_cast<unsigned long long>(b->counters().patch_full.value()));
  }
  if (const auto* u = d.ultrasonic()) {
    std::printf(
        "  ultrasonic (%s): echoes %llu, no echo %llu, particles outside %llu, recycled %llu, "
        "patch full %llu\n",
        u->config().model == fg::ism::RangeModel::kFilter ? "filter" : "cone",
        static_cast<unsigned long long>(u->counters().readings.value()),
        static_cast<unsigned long long>(u->counters().no_echo.value()),
        static_cast<unsigned long long>(u->counters().particles_outside.value()),
        static_cast<unsigned long long>(u->counters().recycled.value()),
        static_cast<unsigned long long>(u->counters().patch_full.value()));
  }

  if (!o.csv.empty()) {
    std::ofstream f(o.csv);
    f << "index,cycle_ns,cpu_ns,receive_us,pose_us,map_us,publish_us,fed_scans,fed_images,"
         "fed_lists,fed_readings,scans,images,lists,readings,deferred,late_steps,nodes,"
         "isobus_frames,foreign_frames,sensor_frames\n";
    for (const MaxLoadCycle& r : run) {
      f << r.index << ',' << r.cycle_ns << ',' << r.cpu_ns << ',' << r.stage_us[0] << ','
        << r.stage_us[1] << ',' << r.stage_us[2] << ',' << r.stage_us[3] << ',' << r.fed_scans
        << ',' << r.fed_images << ',' << r.fed_lists << ',' << r.fed_readings << ',' << r.scans
        << ',' << r.images << ',' << r.lists << ',' << r.readings << ',' << r.deferred << ','
        << r.late_steps << ',' << r.nodes << ',' << r.isobus_frames << ',' << r.foreign_frames
        << ',' << r.sensor_frames << '\n';
    }
  }
  return 0;
}
