// VT client (ISO 11783-6): fieldgridd as a working set master on the tractor's Universal
// Terminal (docs/isobus-vt.md).
//
// The object pool is the generator's `.fgvp` file, opaque here except its header; the client
// changes the objects of the contract's fixed IDs. Connection, as a VT expects it:
//   VT Status seen -> Working Set Master (PGN 0xFE0D) + Working Set Maintenance (init bit),
//   then every 1 s -> Get Memory -> Get Number of Soft Keys -> Get Text Font Data ->
//   Get Hardware (data mask size) -> Get Versions: our label stored? Load Version : upload
//   (Object Pool Transfer 0x11 by TP / ETP, End of Object Pool 0x12, Store Version 0xD0)
//   -> connected.
// Each step waits for its response (ConnectionStep, isobus/connection_steps.h: 2 s, 3 tries,
// then the connection starts over); the pool goes by TransportUpload. A VT Status missing for
// vt_status_timeout_us starts over too.
//
// Connected, the ECU keeps what it last sent of every changeable object (the pool's initial
// values after a connect) and sends only what differs, at most max_outstanding commands
// awaiting their responses and within a token bucket of budget_bps that counts each command
// and its response (2 x 160 bits). Order: the active mask (alarms), the numbers, the health
// text, the sections and hints, then the coverage picture in raster order from a cursor.
//
// Fixed memory (the upload image is a member, 16 KiB); on_frame() is constant time, poll()
// is bounded by the picture's G x G cells.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/bus_load.h"
#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "core/clock.h"
#include "core/counter.h"
#include "isobus/connection_steps.h"
#include "j1939/transport.h"

namespace fg::isobus {

inline constexpr std::uint32_t kPgnVtToEcu = 0xE600;
inline constexpr std::uint32_t kPgnEcuToVt = 0xE700;
inline constexpr std::size_t kMaxPoolBytes = 16383;  ///< one ETP message with the function byte
inline constexpr std::size_t kPoolFileHeaderBytes = 32;
inline constexpr int kMaxPictureSide = 24;
inline constexpr int kMinPictureSide = 4;
inline constexpr int kMaxVtSections = 16;
inline constexpr std::size_t kVersionLabelBytes = 7;
inline constexpr std::size_t kHealthChars = 32;

/// The contract's object IDs (docs/isobus-vt.md).
namespace vt_id {
inline constexpr std::uint16_t kWorkingSet = 0;
inline constexpr std::uint16_t kMainMask = 1000;
inline constexpr std::uint16_t kPoseAlarm = 1001;
inline constexpr std::uint16_t kSensorAlarm = 1002;
inline constexpr std::uint16_t kNewFieldKey = 3000;
inline constexpr std::uint16_t kAcknowledgeKey = 3010;
inline constexpr std::uint16_t kFirstNumber = 5000;  ///< 5000 .. 5005, VtView::Number order
inline constexpr std::uint16_t kHealth = 5100;
inline constexpr std::uint16_t kFirstSection = 4100;
inline constexpr std::uint16_t kFirstHint = 4200;
inline constexpr std::uint16_t kFirstPictureCell = 10000;
inline constexpr std::uint16_t kFirstFill = 7000;
}  // namespace vt_id

/// A class of fill (Fill Attributes object 7000 + value).
enum class Fill : std::uint8_t {
  kUnknown = 0,
  kSectionOff = 1,
  kSectionWorking = 2,
  kOverlap = 3,
  kProcessed = 4,
  kObstacle = 5,
  kFree = 6,
  kHintOff = 7,
  kHintOn = 8,
  kHintNotAvailable = 9,
};

/// A `.fgvp` file's header, checked; `pool` points into the parsed bytes.
struct PoolFile {
  std::array<char, kVersionLabelBytes> label{};
  std::uint8_t vt_version = 3;
  std::uint16_t mask_px = 480;
  std::uint8_t sections = 0;
  std::uint8_t picture_side = 0;
  const std::uint8_t* pool = nullptr;
  std::uint32_t pool_size = 0;
};

enum class PoolFileError : std::uint8_t {
  kOk,
  kTooShort,    ///< shorter than its header
  kMagic,       ///< not "FGVP"
  kVersion,     ///< a file version other than 1
  kHeaderSize,  ///< header size other than 32
  kPoolSize,    ///< pool size 0, over kMaxPoolBytes, or not what the file holds
  kCrc,         ///< the pool's CRC-32 differs
  kFields,      ///< VT version, sections or picture side out of range, a label not printable
};
/// Checks a `.fgvp` image of `len` bytes and reads its header. Linear in `len`, no allocation.
PoolFileError parse_pool_file(const std::uint8_t* data, std::size_t len, PoolFile& out);
const char* describe(PoolFileError e);

/// What the ECU shows (the app fills it every cycle).
struct VtView {
  enum Number : std::uint8_t {
    kProcessedM2,
    kOverlapM2,
    kOverlapPermille,
    kSpeedMmS,
    kActiveFaults,
    kSectionsWorking,
    kNumberCount
  };
  std::array<std::uint32_t, kNumberCount> numbers{};
  std::array<Fill, kMaxVtSections> sections{};  ///< Fill::kSectionOff / kSectionWorking
  std::array<Fill, kMaxVtSections> hints{};     ///< Fill::kHintOff / kHintOn / kHintNotAvailable
  std::array<char, kHealthChars> health{};      ///< padded with spaces (NUL counts as a space)
  bool pose_lost = false;
  bool sensor_lost = false;
};

/// The coverage picture: the class of cell (i, j), column i from the left (west), row j from
/// the top (north). Called at most G x G times a poll.
class PictureSource {
 public:
  virtual Fill cell(int i, int j) const = 0;

 protected:
  ~PictureSource() = default;
};

struct VtClientConfig {
  std::uint32_t budget_bps = 12'500;  ///< commands to the VT and their responses
  std::uint32_t upload_bps = 62'500;  ///< the pool's transfer (once per pool version)
  core::TimeUs vt_status_timeout_us = 3'000'000;
  int max_outstanding = 4;  ///< commands awaiting a response (1 .. kMaxOutstanding)
};

class VtClient {
 public:
  enum class State : std::uint8_t {
    kWaitVt,        ///< no VT Status heard (yet, or lost)
    kGetMemory,
    kGetSoftKeys,
    kGetFonts,
    kGetHardware,
    kGetVersions,
    kLoadVersion,
    kUpload,        ///< the pool is on its way by TP / ETP
    kEndOfPool,
    kStoreVersion,
    kConnected,
    kRefused,       ///< the VT cannot take the pool (memory, mask size, pool error): until lost
  };
  /// Why the VT refused us (kRefused).
  enum class Refusal : std::uint8_t { kNone, kMemory, kMaskSize, kPoolError, kVtVersion };

  struct Counters {
    core::Counter connects;          ///< connected (uploaded or loaded)
    core::Counter uploads;           ///< pools sent whole
    core::Counter upload_failures;   ///< transfers aborted (sent again, ConnectionStep::kTries)
    core::Counter versions_loaded;   ///< connected from the VT's stored version
    core::Counter versions_stored;
    core::Counter vt_losses;         ///< VT Status missing for vt_status_timeout_us, or the
                                     ///< VT claimed its address again (it restarted)
    core::Counter step_timeouts;     ///< a connection step without its response
    core::Counter commands_sent;
    core::Counter responses;
    core::Counter command_errors;    ///< responses with an error code
    core::Counter response_timeouts; ///< commands without a response (given up)
    core::Counter malformed;         ///< VT-to-ECU frames too short or of an unknown function
    core::Counter foreign_vt;        ///< VT Status from a second VT (ignored)
    core::Counter soft_keys;         ///< soft key activations answered
    core::Counter vt_initiated;      ///< button, pointing, layout and VT mask changes answered
    core::Counter echoes_dropped;    ///< answers beyond the echo queue (4 a cycle)
    core::Counter refusals;          ///< kRefused entered
  };

  static constexpr int kMaxOutstanding = 8;
  static constexpr core::TimeUs kResponseTimeoutUs = 2'000'000;  ///< a command's response
  static constexpr core::TimeUs kMaintenancePeriodUs = 1'000'000;

  VtClient(const PoolFile& pool, const VtClientConfig& config);

  /// A single frame of PGN 0xE600 (VT to ECU) from `source` to `destination`. Constant time.
  void on_frame(const bus::CanFrame& frame, std::uint8_t source, std::uint8_t destination,
                core::TimeUs now_us);
  /// An Address Claimed from `source`: our VT claiming again has restarted and knows nothing of
  /// us, so the connection starts over (counted as a loss). Constant time.
  void on_address_claim(std::uint8_t source, core::TimeUs now_us);
  /// A reassembled message; true when it was the VT's (PGN 0xE600 from our VT to us).
  bool on_message(const j1939::TransportMessage& m, std::uint8_t our_address, core::TimeUs now_us);
  /// Sends what is due from our address `sa`. Bounded by G x G picture cells.
  void poll(core::TimeUs now_us, std::uint8_t sa, const VtView& view, const PictureSource& picture,
            bus::CanPort& tx, j1939::TransportProtocol& tp);
  /// True once for each release of the "New field" soft key.
  bool take_new_field_press();
  /// Transport frames the pool's transfer may send now (0 unless uploading): the caller adds
  /// them to its transport poll and charges what went beyond its own with take_upload_bits().
  std::size_t upload_frames(core::TimeUs now_us) const;
  void take_upload_bits(std::uint32_t bits, core::TimeUs now_us) { upload_budget_.take(bits, now_us); }

  State state() const { return state_; }
  Refusal refusal() const { return refusal_; }
  std::uint8_t vt_address() const { return vt_address_; }
  std::uint8_t vt_version() const { return vt_version_; }
  std::uint16_t data_mask_px() const { return mask_px_; }
  /// The object the VT named in a failed End of Object Pool response (0xFFFF: none).
  std::uint16_t faulty_object() const { return faulty_object_; }
  /// Connected, and the last poll left nothing to send: the VT shows what the view held.
  bool up_to_date() const { return pending_ == 0 && state_ == State::kConnected; }
  const Counters& counters() const { return counters_; }

 private:
  struct Outstanding {
    bool used = false;
    std::uint8_t function = 0;
    std::uint16_t object = 0;
    core::TimeUs sent_us = 0;
  };

  void restart(core::TimeUs now_us);
  void enter(State s, core::TimeUs now_us);
  bool send(bus::CanPort& tx, std::uint8_t sa, std::uint32_t pgn, std::uint8_t destination,
            const std::array<std::uint8_t, 8>& data, core::TimeUs now_us);
  void on_step_response(const std::uint8_t* d, std::size_t len, core::TimeUs now_us);
  void poll_step(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx,
                 j1939::TransportProtocol& tp);
  void poll_connected(core::TimeUs now_us, std::uint8_t sa, const VtView& view,
                      const PictureSource& picture, bus::CanPort& tx, j1939::TransportProtocol& tp);
  bool may_command(core::TimeUs now_us) const;
  bool command(bus::CanPort& tx, std::uint8_t sa, const std::array<std::uint8_t, 8>& data,
               std::uint16_t object, core::TimeUs now_us);
  bool change_fill(bus::CanPort& tx, std::uint8_t sa, std::uint16_t object, Fill fill,
                   core::TimeUs now_us);
  void on_response(const std::uint8_t* d, core::TimeUs now_us);
  void on_soft_key(const std::uint8_t* d);
  /// Queues an 8-byte answer to a VT-initiated message (sent before anything else).
  void queue_echo(const std::uint8_t* d);
  void reset_shadows();

  PoolFile pool_;
  VtClientConfig config_;
  std::array<std::uint8_t, kMaxPoolBytes + 1> upload_{};  ///< 0x11 and the pool
  State state_ = State::kWaitVt;
  Refusal refusal_ = Refusal::kNone;
  std::uint8_t vt_address_ = 0xFE;
  std::uint8_t vt_version_ = 0;
  std::uint16_t mask_px_ = 0;
  std::uint16_t faulty_object_ = 0xFFFF;
  core::TimeUs last_status_us_ = 0;
  ConnectionStep step_;
  bool stored_ = false;  ///< Get Versions listed our label
  TransportUpload transfer_;  ///< the pool's (kUpload)
  core::TimeUs next_maintenance_us_ = 0;
  bool maintenance_init_ = true;
  bool master_sent_ = false;
  bus::TokenBucket budget_;
  bus::TokenBucket upload_budget_;
  std::array<Outstanding, kMaxOutstanding> outstanding_{};
  int pending_ = 0;  ///< what the last poll found still to send
  // What the VT shows, as far as we know (the pool's initial values after a connect).
  std::uint16_t mask_shown_ = vt_id::kMainMask;
  std::uint16_t alarm_acknowledged_ = 0;  ///< the alarm mask the operator acknowledged
  std::array<std::uint32_t, VtView::kNumberCount> numbers_shown_{};
  std::array<char, kHealthChars> health_shown_{};
  std::array<Fill, kMaxVtSections> sections_shown_{};
  std::array<Fill, kMaxVtSections> hints_shown_{};
  std::array<Fill, kMaxPictureSide * kMaxPictureSide> picture_shown_{};
  int picture_cursor_ = 0;
  bool new_field_press_ = false;
  /// Soft key activations to echo (a press and its release may come in one cycle).
  std::array<std::array<std::uint8_t, 8>, 4> echoes_{};
  std::size_t echo_head_ = 0, echo_count_ = 0;
  Counters counters_;
};

const char* describe(VtClient::State s);

}  // namespace fg::isobus
