#include "ism/camera/camera_ipm.h"

#include <cmath>

#include "sensor/camera_frame.h"

namespace fg::ism {

static_assert(FootprintPlan::kMaxRows >= grid::kMaxWindowSide,
              "a footprint plan holds every row of a grid window");

grid::Mass mass_of_probability(double p) {
  return grid::to_mass(std::max(0.0, 2.0 * p - 1.0), std::max(0.0, 1.0 - 2.0 * p));
}

CameraTargets camera_targets(const std::array<int, grid::kMaxLayers>& layers, int count,
                             const grid::SemanticGrid& grid, const PatchSet& patches) {
  CameraTargets t;
  for (int k = 0; k < count; ++k) {
    const int layer = layers[static_cast<std::size_t>(k)];
    grid::IsmPatch* p = patches[static_cast<std::size_t>(layer)];
    if (p == nullptr) continue;
    const auto n = static_cast<std::size_t>(t.count++);
    t.patch[n] = p;
    t.log_odds[n] =
        layer >= grid.spec().layer_count ||
        grid.spec().layers[static_cast<std::size_t>(layer)].kind == grid::LayerKind::kLogOdds;
    t.slot[n] = k;
  }
  return t;
}

bool IpmIsm::validate(const IpmConfig& c, std::string& error) {
  if (!CameraModel::validate(c.camera, error)) return false;
  if (!validate_footprint("ipm", c.max_range_m, c.min_depth_m, c.max_cells, error)) return false;
  if (!(c.p_free > 0.0 && c.p_free < 0.5)) {
    error = "ipm.p_free must be in (0, 0.5)";
    return false;
  }
  if (c.cut_off_spread_px < 0 || c.cut_off_spread_px > 16) {
    error = "ipm.cut_off_spread_px must be in 0 .. 16";
    return false;
  }
  if (c.classes.count < 1 || c.classes.count > kMaxCameraClasses) {
    error = "ipm.classes: between 1 and " + std::to_string(kMaxCameraClasses) + " classes";
    return false;
  }
  bool mapped = false;
  for (int k = 0; k < c.classes.count; ++k) {
    const CameraClass& e = c.classes.entries[static_cast<std::size_t>(k)];
    const std::string name = "ipm.classes[" + std::to_string(k) + "]";
    if (e.class_id == sensor::kLabelMissing) {
      error = name + ".class_id must not be " + std::to_string(sensor::kLabelMissing) +
              " (missing row)";
      return false;
    }
    for (int q = 0; q < k; ++q) {
      if (c.classes.entries[static_cast<std::size_t>(q)].class_id == e.class_id) {
        error = name + ".class_id " + std::to_string(e.class_id) + " appears twice";
        return false;
      }
    }
    if (e.layer < -1 || e.layer >= grid::kMaxLayers) {
      error = name + ".layer must be in [-1, " + std::to_string(grid::kMaxLayers - 1) + "]";
      return false;
    }
    if (e.layer >= 0 && !(e.p_class > 0.5 && e.p_class < 1.0)) {
      error = name + ".p_class must be in (0.5, 1)";
      return false;
    }
    mapped = mapped || e.layer >= 0;
  }
  if (!mapped) {
    error = "ipm.classes: no class is mapped to a layer";
    return false;
  }
  if (c.plane == PlaneMode::kStatic) {
    if (!(c.lut_resolution_m >= 0.005 && c.lut_resolution_m <= 1.0)) {
      error = "ipm.lut_resolution_m must be in [0.005, 1] m";
      return false;
    }
    const CameraModel camera(c.camera);
    const std::uint32_t n =
        StaticPixelLut::cells_needed(camera, 0.0, c.max_range_m, c.min_depth_m, c.lut_resolution_m);
    if (n == 0 || n > StaticPixelLut::kMaxCells) {
      error = "ipm.lut_resolution_m / ipm.max_range_m: the static table needs " +
              std::to_string(n) + " cells, allowed 1 .. " +
              std::to_string(StaticPixelLut::kMaxCells) +
              " (coarser table, shorter range, or a camera that sees the ground)";
      return false;
    }
  }
  return true;
}

IpmIsm::IpmIsm(const IpmConfig& config) : config_(config), camera_(config.camera) {
  if (config_.plane == PlaneMode::kStatic) {
    lut_ = std::make_unique<StaticPixelLut>(camera_, 0.0, config_.max_range_m, config_.min_depth_m,
                                            config_.lut_resolution_m);
  }
  int elevated = 0;
  for (int k = 0; k < config_.classes.count; ++k) {
    const CameraClass& e = config_.classes.entries[static_cast<std::size_t>(k)];
    if (e.elevated) {
      if (!any_elevated_) elevated_ids_.fill(e.class_id);  // padding: repeats of the first
      elevated_ids_[static_cast<std::size_t>(elevated++)] = e.class_id;
      any_elevated_ = true;
    }
    if (e.layer < 0) continue;
    int slot = 0;
    while (slot < layer_count_ && layers_[static_cast<std::size_t>(slot)] != e.layer) ++slot;
    if (slot == layer_count_) {
      layers_[static_cast<std::size_t>(layer_count_++)] = e.layer;
      prob_[static_cast<std::size_t>(slot)].fill(grid::to_prob_u8(config_.p_free));
      mass_[static_cast<std::size_t>(slot)].fill(mass_of_probability(config_.p_free));
    }
    prob_[static_cast<std::size_t>(slot)][e.class_id] = grid::to_prob_u8(e.p_class);
    mass_[static_cast<std::size_t>(slot)][e.class_id] = mass_of_probability(e.p_class);
  }
}

PlaneView IpmIsm::view(const pose::Pose3& pose) const {
  return make_plane_view(camera_, 0.0, pose, config_.plane, config_.max_range_m,
                         config_.min_depth_m);
}

PackedPixel IpmIsm::pixel(const PlaneView& v, double x, double y) const {
  if (!lut_) return view_pixel(v, x, y);
  return lut_->at(v.fp_from_odom_x.x() * x + v.fp_from_odom_x.y() * y + v.fp_from_odom_x.z(),
                  v.fp_from_odom_y.x() * x + v.fp_from_odom_y.y() * y + v.fp_from_odom_y.z());
}

template <bool kLut>
std::uint32_t IpmIsm::map_cells(const sensor::LabelImage& image, const PlaneView& v,
                                const grid::Lattice& lat, const CameraTargets& t,
                                std::uint32_t begin, std::uint32_t end) {
  std::uint32_t mapped = 0, cut = 0, missing = 0, no_lut = 0, full = 0;
  std::array<PackedPixel, kChunk> px;
  std::array<std::int32_t, kChunk> cell_i;
  std::array<std::uint8_t, kChunk> cell_label;
  std::array<grid::ProbU8, kChunk> cell_p;
  std::array<int, kChunk + 1> starts;
  plan_.for_each_run(
      begin, end, [&](const FootprintPlan::Row& row, std::int64_t ib, std::int64_t ie) {
        for (std::int64_t c0 = ib; c0 < ie; c0 += kChunk) {
          const int n = static_cast<int>(std::min<std::int64_t>(kChunk, ie - c0));
          // 1. Pixels (vectorised division, or the table).
          if constexpr (kLut) {
            for (int k = 0; k < n; ++k) {
              const double x =
                  lat.origin_x_m + (static_cast<double>(c0 + k) + 0.5) * lat.resolution_m;
              px[static_cast<std::size_t>(k)] = lut_->at(
                  v.fp_from_odom_x.x() * x + v.fp_from_odom_x.y() * row.y + v.fp_from_odom_x.z(),
                  v.fp_from_odom_y.x() * x + v.fp_from_odom_y.y() * row.y + v.fp_from_odom_y.z());
            }
          } else {
            view_pixels(v, lat, row.y, c0, n, px.data());
          }
          // 2. The cells that get a value, with their label.
          int m = 0;
          for (int k = 0; k < n; ++k) {
            const PackedPixel p = px[static_cast<std::size_t>(k)];
            if (kLut && p == kNoPixel) {
              ++no_lut;
              continue;
            }
            const unsigned pu = p & 0xFFu, pv = p >> 8;
            const std::uint8_t label = image.labels[pv * sensor::kMaxLabelWidth + pu];
            if (!image.row_received[pv] || label == sensor::kLabelMissing) {
              ++missing;
              continue;
            }
            if (static_cast<int>(pv) < foot_[pu]) {
              ++cut;
              continue;
            }
            cell_i[static_cast<std::size_t>(m)] = static_cast<std::int32_t>(c0 + k);
            cell_label[static_cast<std::size_t>(m++)] = label;
          }
          mapped += static_cast<std::uint32_t>(m);
          // The runs of adjacent cells, once for every layer: run r is [starts[r], starts[r + 1]).
          int runs = 0;
          for (int q = 0; q < m; ++q) {
            const auto w = static_cast<std::size_t>(q);
            if (q == 0 || cell_i[w] != cell_i[w - 1] + 1)
              starts[static_cast<std::size_t>(runs++)] = q;
          }
          starts[static_cast<std::size_t>(runs)] = m;
          // 3. Each target layer, a layer at a time (a patch's add() is a chain through its
          // size: one patch per loop keeps it short; interleaved layers ran 2x slower). A
          // log-odds layer takes runs of adjacent cells as rows (fused 8 cells a vector
          // operation); a short run, or one the row table has no room for, as entries.
          for (int l = 0; l < t.count; ++l) {
            const auto u = static_cast<std::size_t>(l);
            grid::IsmPatch& patch = *t.patch[u];
            const auto s = static_cast<std::size_t>(t.slot[u]);
            if (t.log_odds[u]) {
              const std::array<grid::ProbU8, 256>& prob = prob_[s];
              for (int q = 0; q < m; ++q) {
                cell_p[static_cast<std::size_t>(q)] = prob[cell_label[static_cast<std::size_t>(q)]];
              }
              for (int r = 0; r < runs; ++r) {
                const int a = starts[static_cast<std::size_t>(r)];
                const auto run =
                    static_cast<std::uint32_t>(starts[static_cast<std::size_t>(r) + 1] - a);
                const auto w = static_cast<std::size_t>(a);
                if (run >= kMinRowCells && patch.row_fits(run)) {
                  patch.add_row(cell_i[w], row.j, run, &cell_p[w]);
                  continue;
                }
                for (std::size_t e = w; e < w + run; ++e) {
                  full += !patch.add(cell_i[e], row.j, cell_p[e]);
                }
              }
            } else {
              const std::array<grid::Mass, 256>& mass = mass_[s];
              for (int q = 0; q < m; ++q) {
                const auto w = static_cast<std::size_t>(q);
                full += !patch.add(cell_i[w], row.j, mass[cell_label[w]]);
              }
            }
          }
        }
      });
  counters_.cells_mapped.inc(mapped);
  counters_.cells_cut_off.inc(cut);
  counters_.cells_missing.inc(missing);
  counters_.cells_no_lut.inc(no_lut);
  counters_.patch_full.inc(full);
  return mapped * static_cast<std::uint32_t>(t.count) - full;
}

std::uint32_t IpmIsm::insert(const sensor::LabelImage& image, const pose::PoseEstimate& pose,
                             const grid::SemanticGrid& grid, const PatchSet& patches, Band band) {
  if (!band.valid()) return 0;
  const bool first = band.k == 0;  // the image's counters once, in band 0
  if (!pose.valid) {
    if (first) counters_.pose_invalid.inc();
    return 0;
  }
  const PinholeIntrinsics& k = config_.camera.intrinsics;
  if (image.width != k.width || image.height != k.height) {
    if (first) counters_.image_rejected.inc();
    return 0;
  }
  if (first) counters_.images.inc();
  const CameraTargets t = camera_targets(layers_, layer_count_, grid, patches);
  if (t.count == 0) return 0;
  // Fig. 6: the foot row of each column, scanning rows from the bottom (near) upwards.
  foot_.fill(-1);
  if (config_.cut_off && any_elevated_) {
    column_foot_.fill(-1);
    for (int v = k.height - 1; v >= 0; --v) {
      if (!image.row_received[static_cast<std::size_t>(v)]) continue;
      const std::uint8_t* row = &image.labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth];
      // Compares with every elevated id instead of a table lookup: branch-free, vectorised.
      const auto foot_v = static_cast<std::int16_t>(v);
      for (std::size_t u = 0; u < k.width; ++u) {
        int e = 0;
        for (const std::uint8_t id : elevated_ids_) e |= row[u] == id;
        column_foot_[u] = (column_foot_[u] < 0) & (e != 0) ? foot_v : column_foot_[u];
      }
    }
    const int n = config_.cut_off_spread_px;
    for (int u = 0; u < k.width; ++u) {  // the nearest (largest v) foot within +-n columns
      for (int w = std::max(0, u - n); w <= std::min(k.width - 1, u + n); ++w) {
        const auto cf = column_foot_[static_cast<std::size_t>(w)];
        if (cf > foot_[static_cast<std::size_t>(u)]) foot_[static_cast<std::size_t>(u)] = cf;
      }
    }
  }
  const PlaneView v = view(pose.pose);
  // The bands of one image come in order 0 .. n-1 and plan over the window as it was at band 0,
  // so a scroll between them changes nothing (the fuse drops what has left the window since).
  if (band.k == 0) window_ = {grid.window_i0(), grid.window_j0()};
  const std::int64_t i0 = window_[0], j0 = window_[1];
  plan_.build(std::array<const PlaneView*, 1>{&v}, grid.lattice(), i0, i0 + grid.side(), j0,
              j0 + grid.side(), config_.max_cells);
  if (plan_.capped() && band.k == band.n - 1) counters_.cells_capped.inc();
  std::uint32_t begin = 0, end = 0;
  plan_.band_ranks(band, begin, end);
  return lut_ ? map_cells<true>(image, v, grid.lattice(), t, begin, end)
              : map_cells<false>(image, v, grid.lattice(), t, begin, end);
}

}  // namespace fg::ism
