// What the daemon counts (every refusal of an input, every drop) and how long each stage of
// its cycle takes. Constant time to update; read by the publications and the tests.
#pragma once

#include <cstdint>

#include "core/clock.h"
#include "core/counter.h"

namespace fg::app {

enum class Stage : std::uint8_t { kReceive, kPose, kMap, kPublish, kCount };
const char* stage_name(Stage s);

/// Elapsed time of one stage (PX4 perf-counter style). Constant time to update.
struct StageStats {
  core::TimeUs last_us = 0;
  core::TimeUs max_us = 0;
  core::TimeUs total_us = 0;
  std::uint64_t runs = 0;
  void record(core::TimeUs elapsed_us) {
    last_us = elapsed_us;
    max_us = elapsed_us > max_us ? elapsed_us : max_us;
    total_us += elapsed_us;
    ++runs;
  }
};

struct DaemonCounters {
  core::Counter rx_malformed;            ///< known PGN, wrong length or out-of-range value
  core::Counter rx_not_available;        ///< known PGN, used value flagged error / not available
  core::Counter rx_unknown_pgn;          ///< PGNs (and 11-bit frames) the daemon does not use
  core::Counter rx_foreign_source;       ///< a used PGN from a node other than its group's source
  core::Counter rx_unclaimed_source;     ///< ... from an address no node has claimed (learning)
  core::Counter rx_address_violations;   ///< frames from our own source address (another node)
  core::Counter rx_budget_hits;          ///< drains that stopped at the per-cycle frame limit
  core::Counter sensor_rx_frames;        ///< frames on the sensor bus
  core::Counter deadline_overruns;       ///< cycles that ended after the next one was due
  core::Counter tx_dropped;              ///< publications the port refused
  core::Counter steps_coalesced;         ///< sweeps merged because a cycle had too many
  core::Counter sensor_rx_malformed;     ///< sensor frames that are not valid scan frames
  core::Counter lidar_scans_mapped;      ///< scans fused into the grid
  core::Counter lidar_scans_dropped;     ///< scans replaced before mapping or taken without a pose
  core::Counter range_readings_mapped;   ///< ultrasonic / IR readings fused into the grid
  core::Counter range_readings_dropped;  ///< over the per-cycle limit or without a pose
  core::Counter camera_images_mapped;    ///< label images through the IPM (and contradicting IPM)
  core::Counter camera_lists_mapped;     ///< detection lists through the blob ISM
  core::Counter camera_dropped;  ///< images / lists replaced before mapping or without a pose
  core::Counter map_deferred;    ///< cycles whose map budget left sensor steps to the next
  core::Counter map_late_steps;  ///< sensor steps that ended after the map budget (estimate short)
  core::Counter tp_messages_ignored;    ///< transport messages to us that we do not consume
  core::Counter prior_tiles_received;   ///< FG_PriorTile messages (0xEF00, "FGTL"/"FGTR") to us
  core::Counter prior_tiles_run_length;  ///< of them in the run-length form ("FGTR")
  core::Counter delivery_holds;  ///< times transfers to us were held (their bus share spent)
  core::Counter prior_tiles_stored;     ///< of them acknowledged stored
  core::Counter prior_tiles_refused;    ///< of them refused (any other FG_PriorAck result)
  core::Counter prior_reports_sent;     ///< prior list reports handed to the transport
  core::Counter prior_reports_dropped;  ///< requests given up (transport busy for 2 s)
  // The serial GNSS receiver (--gnss; its sentences are counted by Ingest::nmea_counters()).
  core::Counter gnss_read_errors;  ///< failed reads or hang-ups: the port closed, to be reopened
  core::Counter gnss_reopens;      ///< reopened after an error (tried once a second)
  core::Counter gnss_heading_superseded;  ///< HDT / THS while a 127250 heading was fresh
  // The CANopen sensors ([[canopen.sensors]]; their nodes' NMT by canopen::RemoteNodes).
  core::Counter canopen_pdos_used;           ///< TPDOs that became an attitude or a reading
  core::Counter canopen_pdos_malformed;      ///< shorter than their mapping: dropped
  core::Counter canopen_values_implausible;  ///< a slope beyond 90 deg, a distance <= 0: dropped
  core::Counter canopen_inputs_dropped;      ///< attitudes over Ingest::kMaxSensorInputsPerCycle
};

}  // namespace fg::app
