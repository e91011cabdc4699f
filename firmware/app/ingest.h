// The receive stage's ISOBUS side: each frame dispatched by its PGN through one route table
// (decode -> judge the sender -> queue an input), network frames (claims, requests, commands,
// transport) handed to the publications, which answer them. Sources are chosen per input
// group (docs/reliability.md, "Sources"). Fixed memory; constant time per frame.
#pragma once

#include <array>
#include <cstdint>

#include "app/config.h"
#include "app/daemon_counters.h"
#include "app/source_selector.h"
#include "bus/can_port.h"
#include "j1939/address_claimer.h"
#include "j1939/id.h"
#include "proto/fast_packet.h"
#include "proto/messages.h"
#include "proto/navigation.h"
#include "proto/nmea0183.h"

namespace fg::app {

/// A decoded input, queued by the receive stage and consumed in arrival order by the pose
/// stage, so that a section switch and a pose step are applied in the order they happened.
struct Input {
  enum class Kind : std::uint8_t {
    kWheel,
    kGround,
    kMachineSpeed,
    kHeading,
    kRateOfTurn,
    kAttitude,
    kPositionRapid,
    kGnssPosition,
    kNmeaGga,  ///< from the serial GNSS receiver (NMEA 0183)
    kSections
  } kind;
  core::TimeUs t_us;  ///< receive time (kernel stamp; a serial sentence: its read), in order
  proto::WheelBasedSpeedDistance wheel;
  proto::GroundBasedSpeedDistance ground;
  proto::MachineSelectedSpeed mss;
  double heading_rad;
  proto::RateOfTurn rate;
  proto::Attitude attitude;
  proto::PositionRapid rapid;
  proto::GnssPosition gnss;
  proto::NmeaGga nmea_gga;
  bool gst_sigma_valid;  ///< kNmeaGga: a fresh GST gave the receiver's own sigma
  double gst_sigma_m;
  std::uint16_t sections;
};

/// Where the receive stage hands the network layer's frames.
class NetworkFrames {
 public:
  virtual void on_address_claim(const bus::CanFrame& frame, core::TimeUs now_us) = 0;
  /// Request (0xEA00), Proprietary A command (0xEF00) or transport frame.
  virtual void on_network_frame(const j1939::Id& id, const bus::CanFrame& frame,
                                core::TimeUs now_us) = 0;

 protected:
  ~NetworkFrames() = default;
};

class Ingest {
 public:
  /// Frames drained from the ISOBUS per cycle; each gives at most one input.
  static constexpr int kMaxFramesPerCycle = 64;
  /// Bytes read from the serial GNSS receiver per cycle (one read): 51 kB/s at 10 ms cycles,
  /// 4.4 times what 115200 baud carries.
  static constexpr std::size_t kMaxSerialBytesPerCycle = 512;
  /// Sentences those bytes can complete: each is at least 10 bytes ('$', the 5-letter address,
  /// "*HH", a line end), plus one begun in the cycle before. Each gives at most one input.
  static constexpr int kMaxSentencesPerCycle = 1 + static_cast<int>(kMaxSerialBytesPerCycle / 10);
  /// Inputs from the sensor bus (a CANopen inclinometer's attitude) per cycle: 8 is an
  /// inclinometer at 800 Hz with 10 ms cycles; more are counted in canopen_inputs_dropped.
  static constexpr int kMaxSensorInputsPerCycle = 8;

  Ingest(const Config& config, j1939::AddressClaimer& claimer, NetworkFrames& network,
         DaemonCounters& counters);

  /// Start of the receive stage: the previous cycle's inputs are consumed.
  void begin_cycle() {
    input_count_ = 0;
    sensor_inputs_ = 0;
  }
  /// One ISOBUS frame received at `now_us`.
  void on_frame(const bus::CanFrame& frame, core::TimeUs now_us);
  /// The serial receiver is the GNSS source: the bus's 129025 / 129029 are foreign from now
  /// on (counted in rx_foreign_source), so two receivers never pull map->odom. Start-up use.
  void use_serial_gnss() { serial_gnss_ = true; }
  /// NMEA 0183 bytes read from the serial receiver at `now_us`, at most
  /// kMaxSerialBytesPerCycle a cycle. Each completed sentence is stamped `now_us` (the
  /// read's time: at most a cycle late) and, where the estimator has an input for it, queued:
  /// GGA as a fix (its quality and HDOP, as 129029), with the sigma of the latest GST when
  /// that is fresh (pose.gnss_quality_timeout_ms) and came after a GGA of the same fix quality
  /// (a GST follows its epoch's GGA, so a fix takes the previous epoch's sigma, never across a
  /// change of quality: RTK lost, the next fix has the method's sigma); HDT / THS as the heading,
  /// only while no 127250 of the navigation source is fresh (pose.heading_timeout_ms; else counted
  /// in gnss_heading_superseded). RMC and VTG are parsed and counted only (docs/pose.md). Constant
  /// time per byte.
  void on_gnss_bytes(const std::uint8_t* data, std::size_t n, core::TimeUs now_us);
  /// A CANopen inclinometer is the attitude source: the bus's 127257 are foreign from now on
  /// (counted in rx_foreign_source), so two attitudes never alternate. Start-up use.
  void use_sensor_attitude() { sensor_attitude_ = true; }
  /// The inclinometer's attitude (NMEA 2000 signs, as a 127257 decodes), from `frame` of the
  /// sensor bus received at `now_us`: queued in order with the ISOBUS inputs.
  void on_sensor_attitude(const proto::Attitude& attitude, const bus::CanFrame& frame,
                          core::TimeUs now_us);
  /// The serial port closed (read error or hang-up): a half-read line is dropped, so the
  /// reopened stream's first bytes are not joined to it.
  void on_gnss_closed() { nmea_.reset(); }
  const proto::Nmea0183Reader::Counters& nmea_counters() const { return nmea_.counters(); }
  /// The stage's inputs, in arrival order.
  const Input* inputs() const { return inputs_.data(); }
  int input_count() const { return input_count_; }
  /// The pose stage has run to `now_us`: later inputs are not stamped before it.
  void advance_to(core::TimeUs now_us) {
    if (now_us > last_input_us_) last_input_us_ = now_us;
  }

  const SourceSelector& speed_sources() const { return speed_sources_; }
  const SourceSelector& navigation_sources() const { return navigation_sources_; }
  const SourceSelector& gnss_sources() const { return gnss_sources_; }
  const SourceSelector& implement_sources() const { return implement_sources_; }
  /// Input frames whose value their sender cannot have measured, of every group.
  std::uint64_t rx_implausible() const;
  /// Onsets of a source conflict, of every group.
  std::uint64_t source_conflicts() const;
  bool conflict(core::TimeUs now_us) const;
  bool erratic(core::TimeUs now_us) const;
  const proto::FastPacketAssembler::Counters& fast_packet_counters() const {
    return fast_packets_.counters();
  }

 private:
  enum class Group : std::uint8_t { kSpeed, kNavigation, kGnss, kImplement };
  /// What a route's decoder made of a frame: a value whose plausibility the group judges
  /// (`sample` set), a frame to use with nothing to judge, or nothing to use (counted).
  enum class Decoded : std::uint8_t { kJudged, kUnjudged, kDrop };
  using Plausible = bool (*)(const SourceSelector::Sample&, const SourceSelector::Sample&, double);
  using Decoder = Decoded (Ingest::*)(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                                      SourceSelector::Sample&);
  struct Route {
    std::uint32_t pgn;
    Decoder decode;
    Group group;
    std::size_t slot;  ///< the message's slot in its group
    bool key;          ///< the group's key message (it alone qualifies a new source)
    Plausible plausible;
    bool drop_implausible;  ///< speed keeps them (a dropped one would leave a stale speed)
    Input::Kind kind;
  };
  static const std::array<Route, 9> kRoutes;

  Decoded decode_wbsd(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                      SourceSelector::Sample&);
  Decoded decode_gbsd(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                      SourceSelector::Sample&);
  Decoded decode_mss(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                     SourceSelector::Sample&);
  Decoded decode_heading(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                         SourceSelector::Sample&);
  Decoded decode_rate(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                      SourceSelector::Sample&);
  Decoded decode_attitude(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                          SourceSelector::Sample&);
  Decoded decode_rapid(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                       SourceSelector::Sample&);
  Decoded decode_gnss(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                      SourceSelector::Sample&);
  Decoded decode_sections(const bus::CanFrame&, const j1939::Id&, core::TimeUs, Input&,
                          SourceSelector::Sample&);

  /// Counts a decode that was malformed or not available; true when it was malformed.
  bool malformed(proto::Decode d);
  SourceSelector& group(Group g);
  /// Whether a frame of `route` from `id.source` is used (SourceSelector::offer with the NAME
  /// the address claim table holds for it); counts what is not. Constant time.
  bool from_source(const Route& route, const j1939::Id& id, const SourceSelector::Sample* sample,
                   core::TimeUs now_us);
  /// Receive time of `frame` for the pose stage: its kernel stamp, not after `now_us` and not
  /// before the previous input (inputs stay in order).
  core::TimeUs input_time(const bus::CanFrame& frame, core::TimeUs now_us);
  /// The queue's time for an input received at `t_us`: not before the previous input.
  core::TimeUs ordered(core::TimeUs t_us);
  void on_sentence(const proto::NmeaSentence& s, core::TimeUs now_us);

  const Config& config_;
  j1939::AddressClaimer& claimer_;
  NetworkFrames& network_;
  DaemonCounters& counters_;
  SourceSelector speed_sources_;             ///< WBSD (key), GBSD, MSS
  SourceSelector navigation_sources_;        ///< heading (key), rate of turn, attitude
  SourceSelector gnss_sources_;              ///< 129025, 129029
  SourceSelector implement_sources_;         ///< process data work states
  proto::FastPacketAssembler fast_packets_;  ///< 129029 reassembly
  proto::FastPacketMessage fast_packet_;
  proto::Nmea0183Reader nmea_;
  proto::NmeaSentence sentence_;
  bool serial_gnss_ = false;
  bool sensor_attitude_ = false;
  int sensor_inputs_ = 0;  ///< this cycle's, at most kMaxSensorInputsPerCycle
  bool have_gst_ = false;
  core::TimeUs gst_us_ = 0;   ///< the latest GST with both sigmas
  double gst_sigma_m_ = 0.0;  ///< its horizontal 1-sigma per axis (RMS of latitude, longitude)
  proto::GgaQuality gst_quality_ = proto::GgaQuality::kInvalid;  ///< of the GGA before it
  proto::GgaQuality gga_quality_ = proto::GgaQuality::kInvalid;  ///< of the latest GGA
  bool have_bus_heading_ = false;
  core::TimeUs bus_heading_us_ = 0;  ///< the latest 127250 queued from the navigation source
  std::array<Input, kMaxFramesPerCycle + kMaxSentencesPerCycle + kMaxSensorInputsPerCycle>
      inputs_{};
  int input_count_ = 0;
  core::TimeUs last_input_us_ = 0;
};

}  // namespace fg::app
