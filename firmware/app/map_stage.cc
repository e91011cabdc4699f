#include "app/map_stage.h"

#include "io/coverage_link.h"

namespace fg::app {

MapStage::MapStage(const Config& config, const PoseStage& pose, AnchorGate& gate,
                   const core::Clock& clock, core::TimeUs budget_us, DaemonCounters& counters)
    : pose_(pose),
      gate_(gate),
      clock_(clock),
      budget_us_(budget_us),
      counters_(counters),
      local_(config.grid),
      writer_(local_),
      coverage_(config.global_map),
      processed_layer_(local_.layer_index(config.implement.layer)),
      processed_prior_(coverage_, local_.lattice(),
                       grid::to_log_odds(config.implement.processed_probability)),
      footprint_(config.implement, processed_layer_),
      global_settings_(config.global_map) {
  local_.set_prior(processed_layer_, &processed_prior_);
  local_.reinitialize();
}

void MapStage::attach_tiles(io::TileStore* store) {
  if (store == nullptr) return;
  io::GlobalMap::Config c;
  c.layer_count = store->config().layer_count;
  for (int k = 0; k < c.layer_count; ++k) {
    const GlobalLayerSettings& g = global_settings_.layers[static_cast<std::size_t>(k)];
    c.layers[static_cast<std::size_t>(k)] = {local_.layer_index(g.layer), g.write, g.cache};
  }
  c.margin_m = global_settings_.tile_margin_m;
  c.flush_interval_us = global_settings_.tile_flush_us;
  global_layers_ = std::make_unique<io::GlobalMap>(c, *store, local_);
}

void MapStage::run(SensorChannels& channels, core::TimeUs now_us) {
  // After a ring overflow the store re-reads the live map, a bounded number of cells a cycle.
  if (store_ != nullptr) store_->resync_step(io::cell_reader(coverage_));
  sweep_local();
  commit_global(now_us);
  mapping_active_ = pose_.pose_valid() && pose_.sections_on(now_us) != 0;
  map_sensors(channels, now_us);
}

void MapStage::map_sensors(SensorChannels& channels, core::TimeUs now_us) {
  const core::TimeUs deadline_us = clock_.now_us() + budget_us_;
  // The first step always runs (the schedule check keeps every step within the budget), so
  // the work moves on even when an estimate is short.
  for (bool first = true;; first = false) {
    // The oldest measurement first; `slot` is its channel's place in step_stats_.
    SensorChannel* next = nullptr;
    std::size_t slot = 0, k = 0;
    for (SensorChannel* c : channels) {
      if (c->ready() && (next == nullptr || c->ready_stamp_us() < next->ready_stamp_us())) {
        next = c;
        slot = k;
      }
      ++k;
    }
    if (next == nullptr) return;
    const core::TimeUs estimate_us = next->next_step_cost_us();
    const core::TimeUs start_us = clock_.now_us();
    if (!first && start_us + estimate_us > deadline_us) {
      counters_.map_deferred.inc();
      return;
    }
    const core::TimeUs stamp_us = next->ready_stamp_us();
    const bool done = next->step(writer_);
    const core::TimeUs end_us = clock_.now_us();
    if (end_us > deadline_us) counters_.map_late_steps.inc();
    StepStats& s = step_stats_[slot];
    s.time.record(end_us - start_us);
    if (estimate_us > s.estimate_max_us) s.estimate_max_us = estimate_us;
    const double ratio = static_cast<double>(end_us - start_us) /
                         static_cast<double>(estimate_us > 0 ? estimate_us : 1);
    if (ratio > s.worst_ratio) s.worst_ratio = ratio;
    if (done && now_us > stamp_us) {
      const core::TimeUs latency_us = now_us - stamp_us;
      if (latency_us > latency_max_us_) latency_max_us_ = latency_us;
      if (latency_us > latency_worst_us_) latency_worst_us_ = latency_us;
    }
  }
}

void MapStage::sweep_local() {
  for (int k = 0; k < pose_.step_count(); ++k) {
    const PoseStage::Step& s = pose_.steps()[static_cast<std::size_t>(k)];
    if (!s.valid) {
      footprint_.reset_local();  // never bridge a gap in the pose with a sweep
      continue;
    }
    local_.recenter(s.local.x_m, s.local.y_m);
    footprint_.sweep_local(s.local, s.sections, local_, s.spread);
    if (s.sections != 0) writer_.count(processed_layer_);
  }
}

void MapStage::commit_global(core::TimeUs now_us) {
  // The global map gets what the anchor gate hands on: in an anchored frame, never across a gap.
  bool frame_valid = false;
  const pose::Transform2 t = pose_.map_from_odom(frame_valid);
  // The anchor's epoch: it changes when map->odom is (re-)initialised, a jump never swept.
  const auto epoch = static_cast<std::uint32_t>(pose_.ekf().counters().gnss_resets.value());
  gate_.commit(
      now_us, t, frame_valid, kMaxCommitsPerCycle,
      [this, epoch](const pose::Pose2& odom, const pose::Transform2& map_from_odom,
                    std::uint16_t sections) {
        footprint_.sweep_global(odom, map_from_odom, epoch, sections, coverage_);
      },
      [this] { footprint_.reset_global(); });
  const bool anchored = gate_.anchored(now_us) && frame_valid;
  processed_prior_.set_map_from_local(t.x_m, t.y_m, t.yaw_rad, anchored);
  if (anchored) {
    // The first anchoring and a re-anchor (grid::WindowPlacement) place the window on the
    // coverage map anew: the processed layer's cells take what the map holds under their new
    // place, once the gate has handed every released step to the map (at most
    // kMaxCommitsPerCycle a cycle). O(window), once.
    const grid::Lattice& g = local_.lattice();
    const double half = local_.side() / 2.0;
    const double cx =
        g.origin_x_m + (static_cast<double>(local_.window_i0()) + half) * g.resolution_m;
    const double cy =
        g.origin_y_m + (static_cast<double>(local_.window_j0()) + half) * g.resolution_m;
    processed_frame_.set(t.x_m, t.y_m, t.yaw_rad, true);  // trigonometry only on a new yaw
    if (!processed_placement_.placed() ||
        processed_placement_.reanchor(processed_frame_, epoch, cx, cy))
      processed_reenter_ = true;
    processed_placement_.place(processed_frame_, epoch);
    if (processed_reenter_ && gate_.queued() == 0) {
      local_.reenter_layer(processed_layer_);
      processed_reenter_ = false;
    }
  }
  if (global_layers_) {
    // The tiles are in the map frame at the EKF's origin: known from the config, the restored
    // datum or the first good fix.
    if (!tiles_datum_set_ && pose_.ekf().has_origin()) {
      const pose::Geodetic& o = pose_.ekf().origin();
      global_layers_->set_datum({o.latitude_deg, o.longitude_deg, o.height_m});
      tiles_datum_set_ = true;
    }
    global_layers_->set_map_from_local(t.x_m, t.y_m, t.yaw_rad, anchored, epoch);
    global_layers_->step(now_us);
  }
  have_global_ = anchored && pose_.last_step_valid();
  if (have_global_) last_global_ = t.apply(pose_.last_step_pose());
}

}  // namespace fg::app
