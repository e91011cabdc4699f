#include "ism/camera/camera_contradicting.h"

#include <cmath>

#include "sensor/camera_frame.h"

namespace fg::ism {

static_assert(FootprintPlan::kMaxRows >= grid::kMaxWindowSide,
              "a footprint plan holds every row of a grid window");

namespace {

bool validate_list(const ClassList& l, const char* name, std::string& error) {
  if (l.count < 1 || l.count > kMaxCameraClasses) {
    error = std::string("contradicting.") + name + ": between 1 and " +
            std::to_string(kMaxCameraClasses) + " class ids";
    return false;
  }
  return true;
}

/// floor(n / d) for n < 2^53, d < 2^32, given inv = 1.0 / d: the double quotient (two
/// roundings, relative error < 2^-52) is within one of the true one, one multiply corrects it.
std::uint64_t floor_div(std::uint64_t n, std::uint64_t d, double inv) {
  auto q = static_cast<std::uint64_t>(static_cast<double>(n) * inv);
  if (q * d > n) {
    --q;
  } else if ((q + 1) * d <= n) {
    ++q;
  }
  return q;
}

/// grid::combine(a, b), the same result without its two 64-bit divisions (~40 cycles each on
/// this host): without a clash the denominator is 65535^2, so floor(num / 65535) (a multiply);
/// with one (the planes contradict), one double reciprocal and floor_div.
grid::Mass combine_planes(const grid::Mass& a, const grid::Mass& b, std::uint16_t& conflict) {
  const std::uint64_t ao = a.o, af = a.f, at = a.theta();
  const std::uint64_t bo = b.o, bf = b.f, bt = b.theta();
  const std::uint64_t clash = ao * bf + af * bo;
  const std::uint64_t num_o = ao * bo + ao * bt + at * bo;
  const std::uint64_t num_f = af * bf + af * bt + at * bf;
  constexpr std::uint64_t kOne = grid::kMassOne;
  if (clash == 0) {
    conflict = 0;
    return {static_cast<std::uint16_t>(num_o / kOne), static_cast<std::uint16_t>(num_f / kOne)};
  }
  conflict = static_cast<std::uint16_t>((clash + kOne / 2) / kOne);
  const std::uint64_t denom = kOne * kOne - clash;  // = num_o + num_f + at bt
  if (denom == 0) {
    conflict = static_cast<std::uint16_t>(kOne);
    return a;
  }
  const double inv = 1.0 / static_cast<double>(denom);
  return {static_cast<std::uint16_t>(floor_div(num_o * kOne, denom, inv)),
          static_cast<std::uint16_t>(floor_div(num_f * kOne, denom, inv))};
}

}  // namespace

bool ContradictingIpmIsm::validate(const ContradictingConfig& c, std::string& error) {
  if (!CameraModel::validate(c.camera, error)) return false;
  if (!validate_footprint("contradicting", c.max_range_m, c.min_depth_m, c.max_cells, error))
    return false;
  if (!validate_list(c.crop_classes, "crop_classes", error) ||
      !validate_list(c.ground_classes, "ground_classes", error)) {
    return false;
  }
  for (int a = 0; a < c.crop_classes.count; ++a) {
    for (int b = 0; b < c.ground_classes.count; ++b) {
      if (c.crop_classes.ids[static_cast<std::size_t>(a)] ==
          c.ground_classes.ids[static_cast<std::size_t>(b)]) {
        error = "contradicting.crop_classes and ground_classes share class id " +
                std::to_string(c.crop_classes.ids[static_cast<std::size_t>(a)]);
        return false;
      }
    }
  }
  const CameraModel camera(c.camera);
  const double top = camera.centre_fp(0.0, 0.0).z() - 0.1;
  const struct {
    const char* name;
    double v, lo, hi;
    bool open_lo;
  } checks[] = {
      {"contradicting.crop_height_m", c.crop_height_m, 0.0, top, true},
      {"contradicting.sigma_ground_m", c.sigma_ground_m, 0.0, 5.0, false},
      {"contradicting.sigma_crop_m", c.sigma_crop_m, 0.0, 5.0, false},
      {"contradicting.tolerance_m", c.tolerance_m, 0.01, 100.0, false},
      {"contradicting.crop_mass", c.crop_mass, 0.0, 1.0, true},
      {"contradicting.ground_mass", c.ground_mass, 0.0, 1.0, true},
      {"contradicting.p_conflict", c.p_conflict, 0.5, 0.999, true},
  };
  for (const auto& k : checks) {
    if (!(std::isfinite(k.v) && (k.open_lo ? k.v > k.lo : k.v >= k.lo) && k.v <= k.hi)) {
      error = std::string(k.name) + " must be in " + (k.open_lo ? "(" : "[") +
              std::to_string(k.lo) + ", " + std::to_string(k.hi) + "]";
      return false;
    }
  }
  if (c.evidence_layer < 0 || c.evidence_layer >= grid::kMaxLayers) {
    error =
        "contradicting.evidence_layer must be in [0, " + std::to_string(grid::kMaxLayers - 1) + "]";
    return false;
  }
  if (c.conflict_layer < -1 || c.conflict_layer >= grid::kMaxLayers ||
      c.conflict_layer == c.evidence_layer) {
    error = "contradicting.conflict_layer must be -1 or in [0, " +
            std::to_string(grid::kMaxLayers - 1) + "] and differ from evidence_layer";
    return false;
  }
  if (c.plane == PlaneMode::kStatic) {
    if (!(c.lut_resolution_m >= 0.005 && c.lut_resolution_m <= 1.0)) {
      error = "contradicting.lut_resolution_m must be in [0.005, 1] m";
      return false;
    }
    for (double z : {0.0, c.crop_height_m}) {
      const std::uint32_t n =
          StaticPixelLut::cells_needed(camera, z, c.max_range_m, c.min_depth_m, c.lut_resolution_m);
      if (n == 0 || n > StaticPixelLut::kMaxCells) {
        error = "contradicting.lut_resolution_m / max_range_m: a static table needs " +
                std::to_string(n) + " cells, allowed 1 .. " +
                std::to_string(StaticPixelLut::kMaxCells);
        return false;
      }
    }
  }
  return true;
}

ContradictingIpmIsm::ContradictingIpmIsm(const ContradictingConfig& config)
    : config_(config), camera_(config.camera) {
  if (config_.plane == PlaneMode::kStatic) {
    luts_[0] = std::make_unique<StaticPixelLut>(camera_, 0.0, config_.max_range_m,
                                                config_.min_depth_m, config_.lut_resolution_m);
    luts_[1] = std::make_unique<StaticPixelLut>(camera_, config_.crop_height_m, config_.max_range_m,
                                                config_.min_depth_m, config_.lut_resolution_m);
  }
  for (int k = 0; k < config_.crop_classes.count; ++k)
    seen_[config_.crop_classes.ids[static_cast<std::size_t>(k)]] = Seen::kCrop;
  for (int k = 0; k < config_.ground_classes.count; ++k)
    seen_[config_.ground_classes.ids[static_cast<std::size_t>(k)]] = Seen::kGround;
  seen_[sensor::kLabelMissing] = Seen::kNothing;
}

std::array<PlaneView, 2> ContradictingIpmIsm::views(const pose::Pose3& pose) const {
  return {
      make_plane_view(camera_, 0.0, pose, config_.plane, config_.max_range_m, config_.min_depth_m),
      make_plane_view(camera_, config_.crop_height_m, pose, config_.plane, config_.max_range_m,
                      config_.min_depth_m)};
}

PackedPixel ContradictingIpmIsm::pixel(int plane, const PlaneView& v, double x, double y) const {
  const StaticPixelLut* lut = luts_[static_cast<std::size_t>(plane)].get();
  if (lut == nullptr) return view_pixel(v, x, y);
  return lut->at(v.fp_from_odom_x.x() * x + v.fp_from_odom_x.y() * y + v.fp_from_odom_x.z(),
                 v.fp_from_odom_y.x() * x + v.fp_from_odom_y.y() * y + v.fp_from_odom_y.z());
}

double ContradictingIpmIsm::reliability(double d_m, double h_m, double sigma_h_m) const {
  const double s = eq8_depth_sigma(d_m, h_m, sigma_h_m);
  const double l2 = config_.tolerance_m * config_.tolerance_m;
  return l2 / (l2 + s * s);
}

std::uint32_t ContradictingIpmIsm::insert(const sensor::LabelImage& image,
                                          const pose::PoseEstimate& pose,
                                          const grid::SemanticGrid& grid, const PatchSet& patches,
                                          Band band) {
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
  grid::IsmPatch* ev = patches[static_cast<std::size_t>(config_.evidence_layer)];
  grid::IsmPatch* cf = config_.conflict_layer >= 0
                           ? patches[static_cast<std::size_t>(config_.conflict_layer)]
                           : nullptr;
  if (ev == nullptr && cf == nullptr) return 0;
  auto is_log_odds = [&grid](int layer) {
    return layer >= grid.spec().layer_count ||
           grid.spec().layers[static_cast<std::size_t>(layer)].kind == grid::LayerKind::kLogOdds;
  };
  const bool ev_log = is_log_odds(config_.evidence_layer);
  const bool cf_log = config_.conflict_layer >= 0 && is_log_odds(config_.conflict_layer);

  const std::array<PlaneView, 2> v = views(pose.pose);
  // alpha = 1 / (1 + kappa d^2), kappa = (sigma_h / (h L))^2 per plane (header).
  std::array<double, 2> kappa{};
  const std::array<double, 2> sigma{config_.sigma_ground_m, config_.sigma_crop_m};
  for (std::size_t p = 0; p < 2; ++p) {
    const double s = sigma[p] / (v[p].camera_height_m * config_.tolerance_m);
    kappa[p] = s * s;
  }
  const double crop_q = config_.crop_mass * grid::kMassOne;
  const double ground_q = config_.ground_mass * grid::kMassOne;
  const double nx = v[0].nadir_odom.x(), ny = v[0].nadir_odom.y();
  const double gain = (config_.p_conflict - 0.5) / grid::kMassOne;
  const bool lut = luts_[0] != nullptr;
  const grid::Lattice& lat = grid.lattice();

  // The bands of one image come in order 0 .. n-1 and plan over the window as it was at band 0,
  // so a scroll between them changes nothing (the fuse drops what has left the window since).
  if (band.k == 0) window_ = {grid.window_i0(), grid.window_j0()};
  const std::int64_t i0 = window_[0], j0 = window_[1];
  plan_.build(std::array<const PlaneView*, 2>{&v[0], &v[1]}, lat, i0, i0 + grid.side(), j0,
              j0 + grid.side(), config_.max_cells);
  if (plan_.capped() && band.k == band.n - 1) counters_.cells_capped.inc();
  std::uint32_t begin = 0, end = 0;
  plan_.band_ranks(band, begin, end);

  std::uint32_t mapped = 0, vacuous = 0, written = 0, full = 0;
  std::array<std::array<PackedPixel, kChunk>, 2> px;
  std::array<std::array<double, kChunk>, 2> alpha;
  std::array<double, kChunk> d2;
  std::array<std::int32_t, kChunk> ev_i, cf_i;
  std::array<grid::Mass, kChunk> ev_m, cf_m;
  plan_.for_each_run(
      begin, end, [&](const FootprintPlan::Row& row, std::int64_t ib, std::int64_t ie) {
        const double y = row.y;
        for (std::int64_t c0 = ib; c0 < ie; c0 += kChunk) {
          const int n = static_cast<int>(std::min<std::int64_t>(kChunk, ie - c0));
          // 1. Per plane, over the cells it sees: pixel and alpha (vectorised divisions); the
          // other cells get kNoPixel.
          const auto i32 = static_cast<std::int32_t>(c0);  // int32: a packed conversion
          for (int c = 0; c < n; ++c) {
            const double x =
                lat.origin_x_m + (static_cast<double>(i32 + c) + 0.5) * lat.resolution_m;
            d2[static_cast<std::size_t>(c)] = (x - nx) * (x - nx) + (y - ny) * (y - ny);
          }
          for (std::size_t p = 0; p < 2; ++p) {
            const auto lo = static_cast<int>(std::clamp<std::int64_t>(row.a[p] - c0, 0, n));
            const auto hi = static_cast<int>(std::clamp<std::int64_t>(row.b[p] + 1 - c0, lo, n));
            PackedPixel* out = px[p].data();
            std::fill(out, out + lo, kNoPixel);
            std::fill(out + hi, out + n, kNoPixel);
            if (lut) {
              const PlaneView& w = v[p];
              for (int c = lo; c < hi; ++c) {
                const double x =
                    lat.origin_x_m + (static_cast<double>(c0 + c) + 0.5) * lat.resolution_m;
                out[c] = luts_[p]->at(
                    w.fp_from_odom_x.x() * x + w.fp_from_odom_x.y() * y + w.fp_from_odom_x.z(),
                    w.fp_from_odom_y.x() * x + w.fp_from_odom_y.y() * y + w.fp_from_odom_y.z());
              }
            } else {
              view_pixels(v[p], lat, y, c0 + lo, hi - lo, out + lo);
            }
            for (int c = lo; c < hi; ++c) {
              const auto u = static_cast<std::size_t>(c);
              alpha[p][u] = 1.0 / (1.0 + kappa[p] * d2[u]);
            }
          }
          // 2. Per cell: the planes' masses and their combination.
          int mapped_n = 0, cf_n = 0;
          for (int c = 0; c < n; ++c) {
            const auto u = static_cast<std::size_t>(c);
            std::array<grid::Mass, 2> m{};
            for (std::size_t p = 0; p < 2; ++p) {
              const PackedPixel q = px[p][u];
              if (q == kNoPixel) continue;
              const unsigned pu = q & 0xFFu, pv = q >> 8;
              if (!image.row_received[pv]) continue;
              const Seen s = seen_[image.labels[pv * sensor::kMaxLabelWidth + pu]];
              if (s == Seen::kNothing) continue;
              const auto mq = static_cast<std::uint16_t>(
                  (s == Seen::kCrop ? crop_q : ground_q) * alpha[p][u] + 0.5);
              if (s == Seen::kCrop) {
                m[p].o = mq;
              } else {
                m[p].f = mq;
              }
            }
            const std::uint32_t c0m = m[0].o + m[0].f, c1m = m[1].o + m[1].f;
            if (c0m == 0 && c1m == 0) {
              ++vacuous;
              continue;
            }
            std::uint16_t conflict = 0;
            const grid::Mass fused = combine_planes(m[0], m[1], conflict);
            const std::uint32_t both = (c0m * c1m + grid::kMassOne / 2) / grid::kMassOne;  // c
            const std::uint32_t kq = std::min<std::uint32_t>(conflict, both);
            const auto e = static_cast<std::size_t>(mapped_n);
            ev_i[e] = static_cast<std::int32_t>(c0 + c);
            ev_m[e] = fused;
            cf_i[static_cast<std::size_t>(cf_n)] = ev_i[e];
            cf_m[static_cast<std::size_t>(cf_n)] =
                grid::Mass{static_cast<std::uint16_t>(kq), static_cast<std::uint16_t>(both - kq)};
            cf_n += both > 0;
            ++mapped_n;
          }
          // 3. The entries, a patch at a time (a patch's add() is a chain through its size).
          mapped += static_cast<std::uint32_t>(mapped_n);
          if (ev != nullptr) {
            for (int q = 0; q < mapped_n; ++q) {
              const auto u = static_cast<std::size_t>(q);
              const bool ok =
                  ev_log ? ev->add(ev_i[u], row.j, prob_u8_fast(grid::pignistic_occupied(ev_m[u])))
                         : ev->add(ev_i[u], row.j, ev_m[u]);
              written += ok;
              full += !ok;
            }
          }
          if (cf != nullptr) {
            for (int q = 0; q < cf_n; ++q) {
              const auto u = static_cast<std::size_t>(q);
              const grid::Mass& k2 = cf_m[u];  // m(O) = K, m(F) = c - K
              const bool ok =
                  cf_log ? cf->add(cf_i[u], row.j,
                                   prob_u8_fast(0.5 + gain * (2.0 * k2.o -
                                                              static_cast<double>(k2.o + k2.f))))
                         : cf->add(cf_i[u], row.j, k2);
              written += ok;
              full += !ok;
            }
          }
        }
      });
  counters_.cells_mapped.inc(mapped);
  counters_.cells_vacuous.inc(vacuous);
  counters_.patch_full.inc(full);
  return written;
}

}  // namespace fg::ism
