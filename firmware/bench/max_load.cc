#include "bench/max_load.h"

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <time.h>

#include "bench/workloads.h"
#include "ism/camera/camera_model.h"
#include "j1939/address_claimer.h"
#include "j1939/id.h"
#include "j1939/request.h"
#include "proto/camera_frames.h"
#include "proto/lidar_frames.h"
#include "proto/messages.h"
#include "proto/navigation.h"
#include "sensor/camera_frame.h"
#include "sensor/lidar_scan.h"
#include "summary/publisher.h"

namespace fg::bench {
namespace {

// ---- the scene the camera sees (base_link: x forward, y left, z up) --------------------------
// The LiDAR drive's field (workloads.cc): crop rows along the drive, centres 0.375 m + k 0.75 m
// either side, 0.3 m wide; a person standing in the gap ahead and a post to the right. Beyond
// 20 m a 160 x 120 segmentation cannot resolve the rows: crop.
constexpr std::uint8_t kGroundClass = 1;
constexpr std::uint8_t kCropClass = 2;
constexpr std::uint8_t kPersonClass = 4;
constexpr std::uint8_t kPostClass = 5;
constexpr double kRowPitchM = 0.75;
constexpr double kRowOffsetM = 0.375;
constexpr double kRowHalfWidthM = 0.15;
constexpr double kResolvedRowsM = 20.0;
/// The images differ by the person's distance ahead (m): one image after the other.
constexpr std::array<double, 5> kPersonAheadM = {11.0, 10.0, 9.0, 8.0, 7.0};

struct Upright {  ///< a box standing on the ground: front face at x, centred at y
  double x_m, y_m, width_m, height_m;
  std::uint8_t label;
};

bool in_crop_row(double y_m) {
  const double d = y_m - kRowOffsetM;
  return std::fabs(d - kRowPitchM * std::round(d / kRowPitchM)) < kRowHalfWidthM;
}

std::uint8_t label_of(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                      const std::array<Upright, 2>& objects) {
  double t_best =  // the ground
      d.z() < -1e-9 ? -o.z() / d.z() : std::numeric_limits<double>::infinity();
  std::uint8_t label = sensor::kLabelBackground;  // the sky
  if (std::isfinite(t_best)) {
    const Eigen::Vector3d g = o + t_best * d;
    label =
        std::hypot(g.x(), g.y()) > kResolvedRowsM || in_crop_row(g.y()) ? kCropClass : kGroundClass;
  }
  for (const Upright& u : objects) {
    if (!(d.x() > 1e-9)) continue;
    const double t = (u.x_m - o.x()) / d.x();
    if (t <= 0.0 || t >= t_best) continue;
    const Eigen::Vector3d p = o + t * d;
    if (std::fabs(p.y() - u.y_m) <= 0.5 * u.width_m && p.z() >= 0.0 && p.z() <= u.height_m) {
      t_best = t;
      label = u.label;
    }
  }
  return label;
}

std::array<Upright, 2> objects_of(std::size_t image) {
  return {{{kPersonAheadM[image], 0.0, 0.5, 1.8, kPersonClass}, {6.0, -2.1, 0.2, 1.2, kPostClass}}};
}

std::unique_ptr<sensor::LabelImage> render(const ism::CameraModel& camera, std::size_t image) {
  auto img = std::make_unique<sensor::LabelImage>();
  const ism::PinholeIntrinsics& k = camera.geometry().intrinsics;
  img->width = k.width;
  img->height = k.height;
  const std::array<Upright, 2> objects = objects_of(image);
  const Eigen::Vector3d o = camera.position_base();
  for (int v = 0; v < k.height; ++v) {
    img->row_received[static_cast<std::size_t>(v)] = true;
    for (int u = 0; u < k.width; ++u) {
      img->labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth +
                  static_cast<std::size_t>(u)] =
          label_of(o, camera.ray_base(Eigen::Vector2d(u, v)), objects);
    }
  }
  return img;
}

/// The detector's list: the person and the post, and 30 small objects (classes 4 and 5) on the
/// ground 4 .. 12.8 m ahead across the view, all inside the image and the camera's range; boxes
/// are the projections of their corners, distances the camera's range to their centres.
sensor::DetectionList detection_list(const ism::CameraModel& camera) {
  std::vector<Upright> things = {{8.0, 0.0, 0.5, 1.8, kPersonClass},
                                 {6.0, -2.1, 0.2, 1.2, kPostClass}};
  for (int row = 0; row < 5; ++row) {
    for (int col = 0; col < 6; ++col) {
      const double x = 4.0 + 2.2 * row;
      const double y = (-2.5 + col) * (0.2 * x);  // spread with the view's width (+-30 deg)
      things.push_back({x, y, 0.3, 0.25, (row + col) % 2 ? kPostClass : kPersonClass});
    }
  }
  sensor::DetectionList list;
  const ism::PinholeIntrinsics& k = camera.geometry().intrinsics;
  for (const Upright& t : things) {
    if (list.count == MaxLoad::kDetections) break;
    double u0 = 1e9, v0 = 1e9, u1 = -1e9, v1 = -1e9;
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3d p(t.x_m + (c & 1 ? t.width_m : 0.0),
                              t.y_m + (c & 2 ? 0.5 : -0.5) * t.width_m, c & 4 ? t.height_m : 0.0);
      Eigen::Vector2d uv;
      if (!camera.project(p, uv)) continue;
      u0 = std::min(u0, uv.x());
      v0 = std::min(v0, uv.y());
      u1 = std::max(u1, uv.x());
      v1 = std::max(v1, uv.y());
    }
    sensor::Detection& d = list.detections[static_cast<std::size_t>(list.count++)];
    d.class_id = t.label;
    d.confidence = 0.5 + 0.014 * list.count;
    d.u_min = std::clamp(u0, 0.0, k.width - 1.0);
    d.v_min = std::clamp(v0, 0.0, k.height - 1.0);
    d.u_max = std::clamp(u1, d.u_min, k.width - 1.0);
    d.v_max = std::clamp(v1, d.v_min, k.height - 1.0);
    d.has_distance = true;
    d.distance_m =
        (Eigen::Vector3d(t.x_m, t.y_m, 0.5 * t.height_m) - camera.position_base()).norm();
  }
  return list;
}

std::vector<bus::CanFrame> scan_frames_of(const sensor::LidarScan& scan, std::uint8_t source) {
  std::vector<bus::CanFrame> out;
  for (unsigned first = 0; first < scan.beam_count; first += proto::kLidarBeamsPerFrame) {
    proto::LidarFrame f;
    f.first_beam = static_cast<std::uint16_t>(first);
    f.count =
        static_cast<std::uint8_t>(std::min(proto::kLidarBeamsPerFrame, scan.beam_count - first));
    for (unsigned b = 0; b < f.count; ++b) {
      const sensor::LidarBeam& beam = scan.beams[first + b];
      f.range_mm[b] =
          beam.status == sensor::BeamStatus::kValid ? beam.range_mm : proto::kRangeNoReturn;
      f.class_id[b] = beam.class_id;
    }
    f.last = first + f.count >= scan.beam_count;
    out.push_back(proto::encode_lidar_frame(f, source));
  }
  return out;
}

bus::CanFrame eight_bytes(std::uint8_t priority, std::uint32_t pgn, std::uint8_t source,
                          std::uint8_t destination, std::uint8_t fill) {
  bus::CanFrame f;
  f.id = j1939::encode_id({priority, pgn, source, destination});
  f.extended = true;
  f.len = 8;
  f.data.fill(fill);
  return f;
}

// Foreign nodes: the engine ECU, a radar speed sensor, a second navigation receiver, a second
// implement ECU and a virtual terminal.
constexpr std::uint8_t kEngine = 0x00;
constexpr std::uint8_t kRadar = 0x25;
constexpr std::uint8_t kSecondNavigation = 0x1D;
constexpr std::uint8_t kSecondImplement = 0x87;
constexpr std::uint8_t kTerminal = 0x27;
constexpr std::uint8_t kTaskController = 0xF7;
constexpr std::array<std::uint8_t, 5> kForeignNodes = {kEngine, kRadar, kSecondNavigation,
                                                       kSecondImplement, kTerminal};

std::int64_t thread_cpu_ns() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<std::int64_t>(t.tv_sec) * 1'000'000'000 + t.tv_nsec;
}

}  // namespace

std::int64_t percentile(std::vector<std::int64_t>& values, double p) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const auto n = static_cast<double>(values.size());
  auto rank = static_cast<std::size_t>(std::ceil(p / 100.0 * n));
  rank = std::clamp<std::size_t>(rank, 1, values.size());
  return values[rank - 1];
}

MaxLoad::MaxLoad(const app::Config& config, int foreign_per_cycle, Phases phases,
                 const core::Clock* stage_clock)
    : config_(config), foreign_per_cycle_(foreign_per_cycle), phases_(phases) {
  if (!config_.lidar.enabled || !config_.camera.enabled || !config_.ultrasonic.enabled) {
    throw std::invalid_argument(
        "MaxLoad: the configuration must enable lidar, camera and ultrasonic");
  }
  daemon_ = std::make_unique<app::Daemon>(config_, isobus_, &sensor_,
                                          stage_clock != nullptr ? *stage_clock : stage_clock_);
  gateway_ = std::make_unique<j1939::TransportProtocol>(kGateway);

  // LiDAR: the Fig. 3 drive's scans, in turn.
  for (const sensor::LidarScan& s : lidar_drive().scans) {
    scan_frames_.push_back(scan_frames_of(s, kLidarAddress));
  }
  // Camera: images and a detection list of the configured camera.
  const ism::CameraModel camera(config_.resolved.camera_ipm.camera);
  for (std::size_t i = 0; i < kPersonAheadM.size(); ++i) {
    const std::unique_ptr<sensor::LabelImage> img = render(camera, i);
    std::vector<bus::CanFrame> frames;
    proto::LabelImageEncoder enc(*img, 0, kCameraAddress);
    for (bus::CanFrame f; enc.next(f);) frames.push_back(f);
    image_frame_counts_.push_back(static_cast<int>(frames.size()));
    image_frames_.push_back(std::move(frames));
  }
  const sensor::DetectionList list = detection_list(camera);
  std::array<bus::CanFrame, proto::kMaxDetectionFrames> lf{};
  const std::size_t nl = proto::encode_detection_list(list, 0, kCameraAddress, lf);
  list_frames_.assign(lf.begin(), lf.begin() + static_cast<std::ptrdiff_t>(nl));

  // Foreign traffic, round robin: PGNs fieldgridd does not use, the used ones from nodes that
  // are not the configured sources, another node's proprietary traffic.
  foreign_.push_back(eight_bytes(3, 0xF004, kEngine, 0xFF, 0x7D));  // EEC1
  foreign_.push_back(eight_bytes(6, 0xFEF1, kEngine, 0xFF, 0x00));  // CCVS
  foreign_.push_back(eight_bytes(3, 0xFE43, 0xF0, 0xFF, 0x20));     // rear hitch, the tractor
  proto::WheelBasedSpeedDistance w;
  w.speed_valid = w.distance_valid = true;
  w.speed_mps = 4.0;
  w.distance_m = 10.0;
  w.direction = proto::Direction::kForward;
  foreign_.push_back(proto::encode_wbsd(w, kRadar));
  proto::VehicleHeading h;
  h.heading_valid = true;
  h.reference = proto::HeadingReference::kTrue;
  foreign_.push_back(proto::encode_vehicle_heading(h, kSecondNavigation));
  proto::PositionRapid p;
  p.valid = true;
  p.latitude_deg = 52.0;
  p.longitude_deg = 10.0;
  foreign_.push_back(proto::encode_position_rapid(p, kSecondNavigation));
  proto::ProcessData pd;
  pd.element_number = 1;
  pd.ddi = proto::kDdiActualCondensedWorkState1To16;
  pd.value = static_cast<std::int32_t>(0x5555u);
  foreign_.push_back(proto::encode_process_data(pd, kSecondImplement, kTaskController));
  foreign_.push_back(eight_bytes(6, summary::kPgnProprietaryA, kSecondImplement, kTerminal, 0x11));

  staging_.reserve(256);
}

MaxLoad::~MaxLoad() = default;

void MaxLoad::start() {
  daemon_->start(clock_.now_us());
  started_ = true;
}

MaxLoadCycle MaxLoad::cycle() {
  if (!started_) start();
  clock_.advance_us(kCycleUs);
  const int k = k_++;
  MaxLoadCycle out;
  out.index = k;
  out.nodes = due(k, kNodePeriodCycles, phases_.nodes);
  const Fed before = fed_;
  feed_isobus(k);
  feed_sensors(k);
  out.foreign_frames = static_cast<int>(fed_.foreign_frames - before.foreign_frames);
  out.fed_scans = static_cast<int>(fed_.scans - before.scans);
  out.fed_images = static_cast<int>(fed_.images - before.images);
  out.fed_lists = static_cast<int>(fed_.lists - before.lists);
  out.fed_readings = static_cast<int>(fed_.readings - before.readings);
  out.isobus_frames = static_cast<int>(isobus_.pending());
  out.sensor_frames = static_cast<int>(sensor_.pending());

  const app::DaemonCounters& c = daemon_->counters();
  const std::uint64_t scans = c.lidar_scans_mapped.value(), images = c.camera_images_mapped.value(),
                      lists = c.camera_lists_mapped.value(),
                      readings = c.range_readings_mapped.value(), deferred = c.map_deferred.value(),
                      late = c.map_late_steps.value();
  const std::int64_t c0 = thread_cpu_ns();
  const auto t0 = std::chrono::steady_clock::now();
  daemon_->cycle(clock_.now_us());
  const auto t1 = std::chrono::steady_clock::now();
  out.cpu_ns = thread_cpu_ns() - c0;
  out.cycle_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(t1 - t0).count();
  for (std::size_t s = 0; s < out.stage_us.size(); ++s) {
    out.stage_us[s] = daemon_->stage(static_cast<app::Stage>(s)).last_us;
  }
  out.scans = static_cast<int>(c.lidar_scans_mapped.value() - scans);
  out.images = static_cast<int>(c.camera_images_mapped.value() - images);
  out.lists = static_cast<int>(c.camera_lists_mapped.value() - lists);
  out.readings = static_cast<int>(c.range_readings_mapped.value() - readings);
  out.deferred = c.map_deferred.value() != deferred;
  out.late_steps = static_cast<int>(c.map_late_steps.value() - late);
  out.sensor_backlog = sensor_.pending() > 0;

  exchange_with_gateway();
  sensor_.clear_sent();
  return out;
}

void MaxLoad::feed_isobus(int k) {
  const core::TimeUs now = clock_.now_us();
  const std::size_t before = isobus_.pending();
  if (k == 0) {  // the other nodes of the bus claim their addresses
    for (std::uint8_t a : kForeignNodes) isobus_.inject(app::testing::claim_of(a));
    isobus_.inject(app::testing::claim_of(kGateway));
  }
  if (due(k, kNodePeriodCycles, phases_.nodes)) {
    nav_.tick(isobus_, tractor_, now);
    tractor_.tick(isobus_, kNodePeriodCycles * kCycleUs, now);
  }
  // The gateway subscribes by a Request for the summaries' PGN once the ECU has an address,
  // then renews every few seconds (without a refresh).
  const j1939::AddressClaimer& claimer = daemon_->claimer();
  if (claimer.claimed()) {
    if (!subscribed_) {
      isobus_.inject(j1939::AddressClaimer::request_frame(summary::kPgnProprietaryA, kGateway,
                                                          claimer.address()));
      subscribed_ = true;
      subscribed_at_ = k;
      ++fed_.requests;
      ++fed_.gateway_frames;
    } else if ((k - subscribed_at_) % kRenewPeriodCycles == 0) {
      bus::CanFrame f =
          eight_bytes(6, summary::kPgnProprietaryA, kGateway, claimer.address(), 0xFF);
      f.data[0] = summary::kCmdSubscribe;
      f.data[1] = 0x00;  // no refresh
      f.data[2] = 0xF9;  // 1785 bytes: TP
      f.data[3] = 0x06;
      isobus_.inject(f);
      ++fed_.renewals;
      ++fed_.gateway_frames;
    }
  }
  // Foreign frames up to the receive budget.
  int room = app::Daemon::kMaxRxFramesPerCycle - static_cast<int>(isobus_.pending());
  if (foreign_per_cycle_ >= 0) room = std::min(room, foreign_per_cycle_);
  for (int i = 0; i < room; ++i) {
    isobus_.inject(foreign_[next_foreign_]);
    next_foreign_ = (next_foreign_ + 1) % foreign_.size();
    ++fed_.foreign_frames;
  }
  fed_.isobus_frames += isobus_.pending() - before;
}

void MaxLoad::feed_sensors(int k) {
  staging_.clear();
  // In the order CAN arbitration sends them: priority 5 (readings, detections), then 6 (scan,
  // image; the lower PGN first).
  if (due(k, kRangePeriodCycles, phases_.range)) {
    const int n = k / kRangePeriodCycles;
    for (std::size_t s = 0; s < config_.ultrasonic.sensors.size(); ++s) {
      proto::UltrasonicFrame u;
      u.sensor = static_cast<std::uint8_t>(s);
      u.sequence = range_seq_;
      if (s % 4 == 3) {  // nothing within range: the cone is cleared up to its 4 m
        u.status = proto::UltrasonicStatus::kNoEcho;
        u.range_mm = proto::kUltrasonicNoRange;
      } else {
        u.status = proto::UltrasonicStatus::kEcho;
        u.range_mm = static_cast<std::uint16_t>(800 + 200 * s + 100 * (n % 4));
      }
      staging_.push_back(proto::encode_ultrasonic_frame(u, kUltrasonicAddress));
    }
    ++range_seq_;
    fed_.readings += config_.ultrasonic.sensors.size();
  }
  if (due(k, kListPeriodCycles, phases_.list)) {
    for (bus::CanFrame f : list_frames_) {
      f.data[1] = list_seq_;
      staging_.push_back(f);
    }
    ++list_seq_;
    ++fed_.lists;
  }
  if (due(k, kScanPeriodCycles, phases_.scan)) {
    const std::size_t scan = static_cast<std::size_t>(k / kScanPeriodCycles) % scan_frames_.size();
    for (bus::CanFrame f : scan_frames_[scan]) {
      f.data[1] = scan_seq_;
      staging_.push_back(f);
    }
    ++scan_seq_;
    ++fed_.scans;
  }
  // An image completes every 20th cycle; its frames are spread over the 20 cycles before.
  const int chunk = ((k - phases_.image - 1) % kImagePeriodCycles + kImagePeriodCycles) %
                    kImagePeriodCycles;  // 0 .. 19, 19 completes
  if (chunk == 0) {
    if (image_started_) image_ = (image_ + 1) % image_frames_.size();
    image_started_ = true;
    ++image_seq_;
  }
  if (image_started_) {
    const std::vector<bus::CanFrame>& frames = image_frames_[image_];
    const std::size_t n = frames.size();
    const auto c = static_cast<std::size_t>(chunk);
    for (std::size_t i = c * n / kImagePeriodCycles; i < (c + 1) * n / kImagePeriodCycles; ++i) {
      bus::CanFrame f = frames[i];
      f.data[1] = image_seq_;
      staging_.push_back(f);
    }
    if (chunk == kImagePeriodCycles - 1) ++fed_.images;
  }
  // Received spread over the 10 ms before the cycle.
  const core::TimeUs now = clock_.now_us();
  const auto m = static_cast<core::TimeUs>(staging_.size());
  for (std::size_t j = 0; j < staging_.size(); ++j) {
    bus::CanFrame f = staging_[j];
    f.timestamp_us = now - kCycleUs + static_cast<core::TimeUs>(j + 1) * kCycleUs / m;
    sensor_.inject(f);
  }
  fed_.sensor_frames += staging_.size();
}

void MaxLoad::exchange_with_gateway() {
  const core::TimeUs now = clock_.now_us();
  gateway_->poll(now, gateway_port_);
  for (std::size_t i = 0; i < isobus_.sent_count(); ++i) {
    const bus::CanFrame& f = isobus_.sent(i);
    const j1939::Id id = j1939::decode_id(f.id);
    const bool transport = id.pgn == j1939::kPgnTpCm || id.pgn == j1939::kPgnTpDt ||
                           id.pgn == j1939::kPgnEtpCm || id.pgn == j1939::kPgnEtpDt;
    fed_.to_gateway_frames += transport && id.destination == kGateway;
    gateway_->on_frame(f, now, gateway_port_);
  }
  for (std::size_t i = 0; i < gateway_port_.sent_count(); ++i) {
    isobus_.inject(gateway_port_.sent(i));
    ++fed_.gateway_frames;
    ++fed_.isobus_frames;
  }
  gateway_port_.clear_sent();
  while (gateway_->front_message() != nullptr) {
    if (fed_.gateway_messages++ == 0) fed_.first_gateway_message = k_ - 1;
    gateway_->pop_message();
  }
  isobus_.clear_sent();
}

}  // namespace fg::bench
