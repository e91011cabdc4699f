// TC client (ISO 11783-10): fieldgridd as a working set on the tractor's task controller,
// documenting what the implement did (docs/isobus-tc.md, "The TC client (firmware)").
//
// Process data is PGN 0xCB00 both ways: byte 0 low nibble the command, its high nibble and
// byte 1 the element number (12 bits), bytes 2-3 the DDI, 4-7 the value (int32), all
// little-endian. Connection, in the order AgIsoStack++'s TaskControllerServer expects it:
//   TC Status (0xFE, to global, every 2 s) seen -> Working Set Master (PGN 0xFE0D; the server
//   knows no client before it and NACKs it) -> Client Task (0xFF) every 2 s -> Request Version
//   (0x00) -> the TC's Version (0x10) -> Request Structure Label (0x01 + our label) -> the TC's
//   Structure Label (0x11: ours, or 0xFF x 7) -> ours: Request Localization Label (0x21 + ours)
//   -> 0x31: ours -> activate; anything else -> Request Object-pool Transfer (0x41, size) ->
//   0x51 (0: room) -> Object-pool Transfer (0x61 + the pool by TP / ETP) -> 0x71 (0: stored)
//   -> Object-pool Activate (0x81 0xFF) -> 0x91 (0: activated) -> connected.
// The TC's Request Version (0x00, it sends one on our Working Set Master and one after its
// Version) is answered with ours (0x10: version 4, boot time 0xFF, options: documentation, no
// booms or sections for section control) whenever it comes. Each step waits for its response
// (ConnectionStep, isobus/connection_steps.h: 2 s, 3 tries, then the connection starts over;
// a lost transfer response starts over at once); the pool goes by TransportUpload. A TC Status
// missing for tc_status_timeout_us (6 s, as AgIsoStack++'s client) starts over too.
//
// Connected: Request Value (0x2) of a DPD or DPT is answered with Value (0x3); the measurement
// commands (0x4 time ms, 0x5 distance mm, 0x6 minimum, 0x7 maximum, 0x8 change threshold)
// set up triggers in a fixed table with one slot per (DPD, kind), so it cannot fill: a second
// command of a kind replaces the first; values go within a token bucket of budget_bps (160
// bits a frame), at most kMaxValuesPerPoll a poll. What the client cannot do is acknowledged
// with its reason (PDACK 0xD): set values (nothing is settable yet), an unknown element or
// DDI, a trigger the DPD does not offer.
//
// Fixed memory (the upload image is a member, 2 KiB); on_frame() is constant time, poll() is
// bounded by kMaxTriggers.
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
#include "isobus/ddop.h"
#include "j1939/transport.h"

namespace fg::isobus {

inline constexpr std::uint32_t kPgnProcessData = 0xCB00;

/// What the ECU reports (the app fills it every cycle).
struct TcView {
  std::uint32_t total_area_m2 = 0;           ///< DDI 116, device element
  std::uint32_t effective_total_time_s = 0;  ///< DDI 119, device element
  std::uint32_t working_width_mm = 0;        ///< DDI 67, boom: the width of the sections on
  std::uint8_t work_state = 0;               ///< DDI 141, boom: 0 off, 1 on
  std::uint8_t section_control_state = 0;    ///< DDI 160, boom: 0 manual, 1 auto
  /// DDI 161, boom: each section 0 off, 1 on, 2 error, 3 not installed (sections beyond the
  /// pool's are sent as 3).
  std::array<std::uint8_t, kMaxTcSections> sections{};
  std::uint64_t distance_mm = 0;  ///< travelled since start, for distance triggers
};

struct TcClientConfig {
  std::uint32_t budget_bps = 8'000;  ///< values, answers and acknowledgements: 50 frames/s
  core::TimeUs tc_status_timeout_us = 6'000'000;
};

class TcClient {
 public:
  enum class State : std::uint8_t {
    kWaitTc,  ///< no TC Status heard (yet, or lost)
    kRequestVersion,
    kStructureLabel,
    kLocalizationLabel,
    kRequestTransfer,
    kTransfer,  ///< the pool is on its way by TP / ETP
    kTransferResponse,
    kActivate,
    kConnected,
    kRefused,  ///< the TC refused the pool (see refusal()): until lost
  };
  enum class Refusal : std::uint8_t {
    kNone,
    kMemory,      ///< Request Object-pool Transfer Response: not enough memory
    kTransfer,    ///< Object-pool Transfer Response error bits (refusal_code())
    kActivation,  ///< Activate response error bits (refusal_code(), pool_error(), objects)
  };

  struct Counters {
    core::Counter connects;
    core::Counter transfers;          ///< pools sent whole
    core::Counter transfer_failures;  ///< transfers aborted (sent again, ConnectionStep::kTries)
    core::Counter labels_matched;     ///< connected from the TC's stored pool
    core::Counter tc_losses;          ///< TC Status missing for tc_status_timeout_us
    core::Counter step_timeouts;
    core::Counter version_requests;    ///< the TC's Request Version answered
    core::Counter values_sent;         ///< Value (0x3) answers and triggered values
    core::Counter requests;            ///< Request Value received
    core::Counter triggers_set;        ///< measurement commands taken (or ended, value 0)
    core::Counter triggers_refused;    ///< not offered by the DPD, or not a DPD of the pool
    core::Counter set_values_refused;  ///< Value / Set Value and Acknowledge: not settable
    core::Counter unknown_variables;   ///< (element, DDI) not in the pool
    core::Counter pdacks_sent;
    core::Counter pdacks_received;  ///< the TC's acknowledgements (errors in pdack_errors)
    core::Counter pdack_errors;
    core::Counter answers_dropped;  ///< answers beyond the queue (kAnswerQueue)
    core::Counter values_deferred;  ///< due values left to a later poll (budget, bound)
    core::Counter malformed;        ///< frames too short, unsupported commands
    core::Counter foreign_tc;       ///< TC Status from a second TC (ignored)
    core::Counter refusals;
  };

  static constexpr std::size_t kKinds = 5;  ///< time, distance, minimum, maximum, change
  static constexpr std::size_t kMaxTriggers = Ddop::kVariables * kKinds;
  static constexpr std::size_t kAnswerQueue = 16;
  static constexpr int kMaxValuesPerPoll = 8;
  static constexpr core::TimeUs kClientTaskPeriodUs = 2'000'000;
  static constexpr std::uint8_t kVersion = 4;  ///< ISO 11783-10 second edition

  TcClient(const Ddop& ddop, const TcClientConfig& config);

  /// A single frame of PGN 0xCB00 from `source` to `destination`. Constant time.
  void on_frame(const bus::CanFrame& frame, std::uint8_t source, std::uint8_t destination,
                core::TimeUs now_us);
  /// A reassembled message; true when it was the TC's (PGN 0xCB00 from our TC to us).
  bool on_message(const j1939::TransportMessage& m, std::uint8_t our_address, core::TimeUs now_us);
  /// Sends what is due from our address `sa`. Bounded by kMaxTriggers.
  void poll(core::TimeUs now_us, std::uint8_t sa, const TcView& view, bus::CanPort& tx,
            j1939::TransportProtocol& tp);

  State state() const { return state_; }
  Refusal refusal() const { return refusal_; }
  /// The error bits of the refusing response (transfer: byte 2; activation: byte 2).
  std::uint8_t refusal_code() const { return refusal_code_; }
  /// Activation: the object pool error bits (byte 7) and the faulty object / its parent.
  std::uint8_t pool_error() const { return pool_error_; }
  std::uint16_t faulty_object() const { return faulty_object_; }
  std::uint16_t faulty_parent() const { return faulty_parent_; }
  std::uint8_t tc_address() const { return tc_address_; }
  std::uint8_t tc_version() const { return tc_version_; }
  std::uint8_t tc_options() const { return tc_options_; }
  std::uint8_t tc_sections() const { return tc_sections_; }
  /// The TC's status says a task is running (its totals count what the ECU sends).
  bool task_active() const { return (tc_status_ & 0x01) != 0; }
  std::size_t triggers() const;
  const Counters& counters() const { return counters_; }

 private:
  enum class Kind : std::uint8_t { kTime, kDistance, kMinimum, kMaximum, kChange };
  /// Slot variable x kKinds + kind.
  struct Trigger {
    bool used = false;
    Kind kind = Kind::kTime;
    bool primed = false;  ///< a value sent since it was set (change: the reference)
    bool inside = false;  ///< minimum / maximum: the value was past the threshold
    std::uint16_t element = 0;
    std::uint16_t ddi = 0;
    std::int32_t parameter = 0;
    std::int32_t last_value = 0;
    core::TimeUs last_us = 0;
    std::uint64_t last_distance_mm = 0;
  };
  using Frame = std::array<std::uint8_t, 8>;

  void restart(core::TimeUs now_us);
  void enter(State s, core::TimeUs now_us);
  void refuse(Refusal r, std::uint8_t code, core::TimeUs now_us);
  bool send(bus::CanPort& tx, std::uint8_t sa, std::uint32_t pgn, std::uint8_t destination,
            const Frame& data, core::TimeUs now_us);
  void on_data(const std::uint8_t* d, std::size_t len, core::TimeUs now_us);
  void on_step_response(const std::uint8_t* d, std::size_t len, core::TimeUs now_us);
  void on_process_data(const std::uint8_t* d, core::TimeUs now_us);
  void on_measurement(Kind kind, std::uint16_t element, std::uint16_t ddi, std::int32_t value,
                      std::uint8_t command);
  void queue_answer(const Frame& f);
  void queue_pdack(std::uint16_t element, std::uint16_t ddi, std::uint8_t error,
                   std::uint8_t command);
  bool known(std::uint16_t element, std::uint16_t ddi, std::uint8_t& error) const;
  std::int32_t value_of(std::uint16_t element, std::uint16_t ddi, const TcView& view) const;
  void poll_step(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx,
                 j1939::TransportProtocol& tp);
  void poll_connected(core::TimeUs now_us, std::uint8_t sa, const TcView& view, bus::CanPort& tx);
  bool due(Trigger& t, std::int32_t value, core::TimeUs now_us, const TcView& view) const;

  const Ddop& ddop_;
  TcClientConfig config_;
  std::array<std::uint8_t, kMaxDdopBytes + 1> upload_{};  ///< 0x61 and the pool
  State state_ = State::kWaitTc;
  Refusal refusal_ = Refusal::kNone;
  std::uint8_t refusal_code_ = 0;
  std::uint8_t pool_error_ = 0;
  std::uint16_t faulty_object_ = 0xFFFF;
  std::uint16_t faulty_parent_ = 0xFFFF;
  std::uint8_t tc_address_ = 0xFE;
  std::uint8_t tc_version_ = 0;
  std::uint8_t tc_options_ = 0;
  std::uint8_t tc_sections_ = 0;
  std::uint8_t tc_status_ = 0;  ///< byte 5 of its last TC Status
  core::TimeUs last_status_us_ = 0;
  ConnectionStep step_;
  TransportUpload transfer_;  ///< the pool's (kTransfer)
  bool master_sent_ = false;
  bool version_owed_ = false;  ///< the TC asked for our version
  core::TimeUs next_task_us_ = 0;
  bus::TokenBucket budget_;
  std::array<Trigger, kMaxTriggers> triggers_{};
  std::size_t trigger_cursor_ = 0;
  /// Answers to send: PDACKs, and Values for Request Value (the value is the view's when it
  /// goes out).
  std::array<Frame, kAnswerQueue> answers_{};
  std::size_t answer_head_ = 0, answer_count_ = 0;
  Counters counters_;
};

const char* describe(TcClient::State s);
const char* describe(TcClient::Refusal r);

}  // namespace fg::isobus
