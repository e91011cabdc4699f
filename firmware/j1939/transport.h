// J1939-21 transport protocol (BAM, RTS/CTS) and ISO 11783-3 extended transport protocol (ETP)
// in fixed memory, transmit and receive. Time is injected per call; frames go out through a
// CanPort that is passed in, never blocking.
//
// Wire format (all control frames 8 bytes, PGN of the carried message in bytes 5..7 LE):
//   TP.CM 0xEC00:  RTS  [0x10, size16, packets, max_per_cts, pgn]
//                  CTS  [0x11, count, next_seq, 0xFF, 0xFF, pgn]   count 0 = hold
//                  EoMA [0x13, size16, packets, 0xFF, pgn]
//                  BAM  [0x20, size16, packets, 0xFF, pgn]          to the global address
//                  Abort[0xFF, reason, 0xFF, 0xFF, 0xFF, pgn]
//   TP.DT 0xEB00:  [seq 1..255, 7 bytes]                             padding 0xFF
//   ETP.CM 0xC800: RTS  [0x14, size32, pgn]     CTS [0x15, count, next_packet24, pgn]
//                  DPO  [0x16, count, offset24, pgn]   EoMA [0x17, size32, pgn]   Abort as TP
//   ETP.DT 0xC700: [seq 1..255 relative to the last DPO offset, 7 bytes]
//
// Limits (compile time, see docs/transport.md): kRxSessions receive sessions, kTxSessions
// transmit sessions, each with a kMaxPayload-byte buffer inside the object; TP up to 1785 bytes,
// ETP from 1786 up to kMaxPayload bytes. No heap: construct it once at start-up.
//
// Timeouts (J1939-21): Tr 200, Th 500, T1 750, T2 = T3 1250, T4 1050 ms; BAM packets
// sent config.bam_interval_us apart (clamped to 50..200 ms).
//   receiver:    T1 between DT packets (RTS/CTS and BAM), T2 from a CTS to its first DT (or
//                DPO), Th: a held connection repeats CTS(0) every Th.
//   transmitter: T3 after the RTS / the last DT of a window until CTS or EoMA, T4 after a
//                CTS(0) hold until the next CTS.
//   Tr: our control answers go out in on_frame() at once (at most one frame per received
//   frame, outside poll()'s budget); one the port refused is retried by poll(), and one that
//   goes out more than Tr late is counted (`late_frames`).
// A timeout of an RTS/CTS or ETP session sends Abort(3); a broadcast (BAM) is never aborted on
// the bus, a stale one is dropped and counted.
//
// Addresses: TP/ETP frames from the null (0xFE) or global (0xFF) source, FD frames and frames
// under 8 bytes are malformed (counted, no session, nothing sent). Without an address of our
// own (0xFE/0xFF) only broadcasts are received and send() refuses. A change of our address ends
// every session bound to the old one (set_address()).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::j1939 {

inline constexpr std::uint32_t kPgnTpCm = 0xEC00;
inline constexpr std::uint32_t kPgnTpDt = 0xEB00;
inline constexpr std::uint32_t kPgnEtpCm = 0xC800;
inline constexpr std::uint32_t kPgnEtpDt = 0xC700;

inline constexpr std::uint8_t kTpRts = 0x10;
inline constexpr std::uint8_t kTpCts = 0x11;
inline constexpr std::uint8_t kTpEoma = 0x13;
inline constexpr std::uint8_t kTpBam = 0x20;
inline constexpr std::uint8_t kEtpRts = 0x14;
inline constexpr std::uint8_t kEtpCts = 0x15;
inline constexpr std::uint8_t kEtpDpo = 0x16;
inline constexpr std::uint8_t kEtpEoma = 0x17;
inline constexpr std::uint8_t kCmAbort = 0xFF;

inline constexpr std::size_t kTpMaxPayload = 1785;  ///< 255 packets x 7 bytes
inline constexpr std::size_t kTpMinPayload = 9;     ///< shorter fits one frame

inline constexpr core::TimeUs kTrUs = 200'000;
inline constexpr core::TimeUs kThUs = 500'000;
inline constexpr core::TimeUs kT1Us = 750'000;
inline constexpr core::TimeUs kT2Us = 1'250'000;
inline constexpr core::TimeUs kT3Us = 1'250'000;
inline constexpr core::TimeUs kT4Us = 1'050'000;
inline constexpr core::TimeUs kBamMinIntervalUs = 50'000;
inline constexpr core::TimeUs kBamMaxIntervalUs = 200'000;

/// Connection abort reasons (J1939-21 table "Connection Abort Reason"; 9..15 ETP-specific as in
/// ISO 11783-3, except TP's 9 "message larger than 1785 bytes").
namespace abort_reason {
inline constexpr std::uint8_t kAlreadyInSession = 1;  ///< same peer already has a session
inline constexpr std::uint8_t kResources = 2;         ///< no free session / too large for us
inline constexpr std::uint8_t kTimeout = 3;
inline constexpr std::uint8_t kCtsWhileSending = 4;  ///< CTS while a window is being sent
inline constexpr std::uint8_t kRetransmitLimit = 5;  ///< (never sent by us)
inline constexpr std::uint8_t kUnexpectedDt = 6;     ///< DT while holding / before a DPO
inline constexpr std::uint8_t kBadSequence = 7;
inline constexpr std::uint8_t kDuplicateSequence = 8;
inline constexpr std::uint8_t kTpTooLarge = 9;        ///< TP RTS announcing > 1785 bytes
inline constexpr std::uint8_t kEtpUnexpectedDpo = 9;  ///< ETP: DPO not expected now
inline constexpr std::uint8_t kEtpDpoPgnMismatch = 10;
inline constexpr std::uint8_t kEtpDpoPacketsOverCts = 11;
inline constexpr std::uint8_t kEtpBadDpoOffset = 12;
inline constexpr std::uint8_t kEtpCtsBeyondMessage = 15;
inline constexpr std::uint8_t kOther = 250;  ///< malformed RTS / CTS, any other error
/// Local only, never sent: what abort_reason_of() reports for a transmit session that
/// set_address() ended (the peer times out by itself; J1939-21 has no reason for it).
inline constexpr std::uint8_t kAddressChanged = 254;
}  // namespace abort_reason

/// Counters per abort reason: index = reason for 0..15, kAbortSlotOther for everything else.
inline constexpr std::size_t kAbortSlots = 17;
inline constexpr std::size_t kAbortSlotOther = 16;
constexpr std::size_t abort_slot(std::uint8_t reason) {
  return reason < 16 ? reason : kAbortSlotOther;
}

struct TransportConfig {
  std::uint8_t window_packets = 16;                  ///< packets we allow per CTS (1..255)
  core::TimeUs bam_interval_us = kBamMinIntervalUs;  ///< clamped to 50..200 ms
  std::uint8_t max_frames_per_poll = 16;             ///< frames one poll() may send (>= 1)
};

/// A reassembled message, valid until pop_message(). `destination` is kGlobalAddress for BAM.
struct TransportMessage {
  std::uint32_t pgn = 0;
  std::uint8_t source = 0;
  std::uint8_t destination = 0;
  std::uint8_t priority = 7;  ///< priority of the connection-management frame
  std::size_t len = 0;
  const std::uint8_t* data = nullptr;
  core::TimeUs completed_us = 0;
};

/// What happened to a send(). A refused send() (invalid handle) and the handle of a slot that
/// was reused report kUnknown.
enum class TxOutcome : std::uint8_t { kUnknown, kInProgress, kDone, kAborted };

struct TxHandle {
  std::uint8_t slot = 0xFF;      ///< 0xFF = refused
  std::uint16_t generation = 0;  ///< 0 = refused (accepted sends count from 1)
  bool valid() const { return slot != 0xFF && generation != 0; }
};

class TransportProtocol {
 public:
  static constexpr std::size_t kRxSessions = 4;
  static constexpr std::size_t kTxSessions = 2;
  static constexpr std::size_t kMaxPayload = 16 * 1024;  ///< ETP cap per session (bytes)

  struct Counters {
    // receive
    core::Counter rx_frames;  ///< TP/ETP frames offered to on_frame()
    core::Counter rx_completed_bam;
    core::Counter rx_completed_tp;
    core::Counter rx_completed_etp;
    core::Counter rx_refused_too_large;   ///< RTS over 1785 (TP) or kMaxPayload (ETP)
    core::Counter rx_refused_busy;        ///< RTS from a peer that already has a session
    core::Counter rx_refused_no_slot;     ///< RTS/BAM with every session slot taken
    core::Counter rx_refused_malformed;   ///< RTS/BAM with a bad size or packet count
    core::Counter rx_timeout_t1;          ///< RTS/CTS or ETP: no DT for T1 (aborted)
    core::Counter rx_timeout_t2;          ///< no DT/DPO for T2 after a CTS (aborted)
    core::Counter rx_bam_timeout;         ///< BAM: no DT for T1 (dropped)
    core::Counter rx_bad_sequence;        ///< RTS/CTS or ETP DT out of order (aborted)
    core::Counter rx_duplicate_sequence;  ///< RTS/CTS or ETP DT received twice (aborted)
    core::Counter rx_bam_bad_sequence;    ///< BAM DT out of order (dropped)
    core::Counter rx_bam_duplicate;       ///< BAM DT received twice (discarded, session kept)
    core::Counter rx_bam_restarted;       ///< BAM from a source whose BAM was still running
    core::Counter rx_unexpected_dt;       ///< DT while holding / ETP DT before a DPO (aborted)
    core::Counter rx_orphan_dt;           ///< DT or DPO without a session (ignored)
    core::Counter rx_bad_dpo;             ///< DPO with a wrong offset or count (aborted)
    core::Counter rx_aborted_by_peer;
    core::Counter rx_holds_sent;  ///< CTS(0) frames sent (first and Th repeats)
    core::Counter malformed;      ///< TP/ETP frames under 8 bytes, FD, of unknown control byte, or
                                  ///< from source 0xFE / 0xFF (ignored: no session, no answer)
    // transmit
    core::Counter tx_started_bam;
    core::Counter tx_started_tp;
    core::Counter tx_started_etp;
    core::Counter tx_completed_bam;
    core::Counter tx_completed_tp;
    core::Counter tx_completed_etp;
    core::Counter tx_refused_length;  ///< send() under 9, over 1785 to global, over kMaxPayload
    core::Counter tx_refused_busy;    ///< send() to a destination that already has a session
    core::Counter tx_refused_no_slot;
    core::Counter tx_refused_address;  ///< send() to 0xFE or to ourselves, or while we have none
    core::Counter tx_timeout_t3;
    core::Counter tx_timeout_t4;
    core::Counter tx_aborted_by_peer;
    core::Counter tx_cts_while_sending;  ///< aborted with reason 4
    core::Counter tx_bad_cts;            ///< CTS outside the message (aborted)
    core::Counter tx_retransmits;        ///< CTS asking for packets already sent
    core::Counter tx_unexpected_cm;      ///< CTS/EoMA that matched no transmit state (ignored)
    core::Counter tx_stalled;  ///< the port refused our frames for more than T3: dropped locally
    // both
    core::Counter port_refused;     ///< frames the port refused (retried by a later poll)
    core::Counter late_frames;      ///< control answers or BAM packets sent more than Tr late
    core::Counter aborts_dropped;   ///< owed aborts given up after T3 unsent (no budget, port
                                    ///< refused) or superseded by the peer's new RTS
    core::Counter address_changes;  ///< set_address() with a different address
    core::Counter dropped_address_change;  ///< sessions (and unacknowledged messages) it ended
    std::array<core::Counter, kAbortSlots> aborts_sent;      ///< by abort_slot(reason)
    std::array<core::Counter, kAbortSlots> aborts_received;  ///< by abort_slot(reason)
  };

  /// `address` is our source address: RTS/CTS sessions to it are received, send() uses it.
  explicit TransportProtocol(std::uint8_t address, TransportConfig config = {});

  /// Follows a change of our source address (the same address again is a no-op, so it may be
  /// called every cycle). A session bound to the old address is over, silently: receive
  /// sessions addressed to it (and a completed message whose EoMA is still owed) are dropped,
  /// transmit sessions sent from it (BAM included) end kAborted with reason kAddressChanged,
  /// and owed aborts are forgotten; nothing of them is sent from either address again
  /// (`dropped_address_change`). Broadcasts being received are kept. kNullAddress (cannot
  /// claim / not claimed yet) leaves only broadcast reception. Constant time (6 slots).
  void set_address(std::uint8_t address);
  std::uint8_t address() const { return address_; }

  /// While held, new windows are answered with CTS(0), repeated every Th, instead of data
  /// requests (flow control for a busy consumer). Releasing sends the pending CTS at the next
  /// poll. Constant time.
  void set_receive_hold(bool hold) { hold_ = hold; }

  /// Starts a transfer of `len` bytes (copied) to `destination`: BAM when it is kGlobalAddress
  /// (9..1785 bytes), RTS/CTS for 9..1785 bytes, ETP for 1786..kMaxPayload bytes. Nothing is
  /// sent here; poll() sends. Refused (invalid handle, outcome kUnknown, counted) for a bad
  /// length, a destination (or, for BAM, a broadcast) that already has a transmit session, no
  /// free slot, a destination of 0xFE or our own address, or while our address is 0xFE/0xFF.
  /// Linear in `len` (one copy), no allocation.
  TxHandle send(std::uint32_t pgn, std::uint8_t destination, const std::uint8_t* data,
                std::size_t len, core::TimeUs now_us);
  TxOutcome outcome(TxHandle handle) const;
  /// Reason of an aborted transfer (sent or received), 0 otherwise.
  std::uint8_t abort_reason_of(TxHandle handle) const;

  /// Feeds one received frame (any PGN; TP.CM/DT and ETP.CM/DT matter). Answers (CTS, EoMA,
  /// Abort) are sent through `tx` at once; a refused one is retried by poll().
  /// Returns true when the frame was a transport frame. Constant time: at most
  /// kRxSessions + kTxSessions slots are looked at, at most one frame is sent.
  bool on_frame(const bus::CanFrame& frame, core::TimeUs now_us, bus::CanPort& tx);

  /// Expires timeouts and sends what is due: owed control frames (CTS, EoMA, aborts), hold
  /// repeats, BAM announcements and packets on their spacing, RTS, ETP DPO, RTS/CTS and ETP
  /// windows. Sends at most config.max_frames_per_poll frames, every one of them counted
  /// (a full window goes out over several polls when it is larger). Never blocks; linear in the
  /// frames sent plus the session slots.
  void poll(core::TimeUs now_us, bus::CanPort& tx) {
    poll(now_us, tx, config_.max_frames_per_poll);
  }
  /// As poll(), sending at most min(max_frames, config.max_frames_per_poll) frames: the
  /// caller's bus-load budget. 0 sends nothing and only expires timeouts; an abort a timeout
  /// owes then waits for a poll with budget (for at most T3, then `aborts_dropped`).
  void poll(core::TimeUs now_us, bus::CanPort& tx, std::size_t max_frames);

  /// The oldest reassembled message, or nullptr. Its slot stays taken until pop_message().
  /// Constant time (kRxSessions slots).
  const TransportMessage* front_message();
  void pop_message();

  std::size_t active_rx_sessions() const;  ///< receiving (not completed) sessions
  std::size_t active_tx_sessions() const;
  const Counters& counters() const { return counters_; }
  const TransportConfig& config() const { return config_; }

 private:
  enum class Kind : std::uint8_t { kBam, kTp, kEtp };

  struct RxSession {
    /// kAborting: over, its abort not sent yet (no budget, port refused); holds the slot until
    /// the abort goes out or T3 passed.
    enum class State : std::uint8_t { kFree, kBam, kReceiving, kHolding, kComplete, kAborting };
    State state = State::kFree;
    Kind kind = Kind::kTp;
    std::uint8_t abort_reason = 0;  ///< kAborting: the reason owed
    std::uint8_t source = 0;
    std::uint8_t destination = 0;
    std::uint8_t priority = 7;
    std::uint8_t max_per_cts = 0xFF;  ///< from the TP RTS
    bool awaiting_first = false;      ///< CTS sent, no DT/DPO yet (T2 rather than T1)
    bool cts_owed = false;            ///< CTS (or hold) to send
    bool eoma_owed = false;
    bool dpo_seen = false;  ///< ETP: DPO of the current window received
    std::uint32_t pgn = 0;
    std::uint32_t size = 0;
    std::uint32_t total_packets = 0;
    std::uint32_t next_packet = 1;  ///< absolute, 1-based
    std::uint32_t window_end = 0;   ///< last packet of the current CTS window
    std::uint32_t dpo_offset = 0;
    std::uint32_t order = 0;  ///< completion order for front_message()
    core::TimeUs deadline_us = 0;
    core::TimeUs owed_since_us = 0;
    core::TimeUs completed_us = 0;
    std::array<std::uint8_t, kMaxPayload> data{};
  };

  struct TxSession {
    enum class State : std::uint8_t {
      kFree,
      kBam,
      kWaitCts,
      kSending,
      kHold,
      kWaitEoma,
      kDone,
      kAborted
    };
    State state = State::kFree;
    Kind kind = Kind::kTp;
    std::uint8_t destination = 0;
    std::uint8_t abort_reason = 0;
    bool cm_owed = false;  ///< RTS / BAM announcement (or DPO) not sent yet
    bool abort_owed = false;
    std::uint16_t generation = 0;
    std::uint32_t pgn = 0;
    std::uint32_t size = 0;
    std::uint32_t total_packets = 0;
    std::uint32_t next_packet = 1;
    std::uint32_t window_end = 0;
    std::uint32_t dpo_offset = 0;
    core::TimeUs deadline_us = 0;
    core::TimeUs next_send_us = 0;  ///< BAM: next DT due; otherwise last progress (stall guard)
    std::array<std::uint8_t, kMaxPayload> data{};
  };

  void on_cm(const bus::CanFrame& f, bool etp, core::TimeUs now_us, bus::CanPort& tx);
  void on_dt(const bus::CanFrame& f, bool etp, core::TimeUs now_us, bus::CanPort& tx);
  void on_rts(const bus::CanFrame& f, bool etp, core::TimeUs now_us, bus::CanPort& tx);
  void on_bam(const bus::CanFrame& f, core::TimeUs now_us);
  void on_cts(const bus::CanFrame& f, bool etp, core::TimeUs now_us, bus::CanPort& tx);
  void on_eoma(const bus::CanFrame& f, bool etp);
  void on_dpo(const bus::CanFrame& f, core::TimeUs now_us, bus::CanPort& tx);
  void on_abort(const bus::CanFrame& f, bool etp);

  RxSession* find_rx(Kind kind, std::uint8_t source, std::uint8_t destination);
  RxSession* free_rx();
  TxSession* find_tx(bool etp, std::uint8_t destination, std::uint32_t pgn);

  /// Sends an abort for a connection we do not (or no longer) hold. Counted.
  bool send_abort(bool etp, std::uint8_t peer, std::uint32_t pgn, std::uint8_t reason,
                  bus::CanPort& tx);
  /// Ends `s` with an abort: sent now when `may_send` and the port takes it (true), otherwise
  /// owed (kAborting) to a later poll.
  bool rx_abort(RxSession& s, std::uint8_t reason, core::TimeUs now_us, bool may_send,
                bus::CanPort& tx);
  void rx_complete(RxSession& s, core::TimeUs now_us);
  /// Sends one owed CTS / hold / EoMA of `s`. True when it sent a frame.
  bool rx_send_owed(RxSession& s, core::TimeUs now_us, bus::CanPort& tx);
  /// Ends `s` kAborted; its abort is sent now when `may_send` (true when it went out),
  /// otherwise owed to a later poll.
  bool tx_abort(TxSession& s, std::uint8_t reason, core::TimeUs now_us, bool may_send,
                bus::CanPort& tx);
  void tx_finish(TxSession& s);
  /// The port refused a frame of `s`: after T3 without progress the session is dropped without
  /// an abort on the bus (`tx_stalled`), so a dead port cannot pin a slot.
  void tx_refused(TxSession& s, core::TimeUs now_us);
  /// Sends up to `budget` due frames of `s`; returns the number sent.
  std::size_t tx_step(TxSession& s, core::TimeUs now_us, std::size_t budget, bus::CanPort& tx);
  bool put(const bus::CanFrame& f, bus::CanPort& tx);

  std::uint8_t address_;
  TransportConfig config_;
  bool hold_ = false;
  std::uint32_t next_order_ = 1;
  std::uint16_t next_generation_ = 1;
  std::size_t tx_rotate_ = 0;
  TransportMessage front_{};
  std::array<RxSession, kRxSessions> rx_{};
  std::array<TxSession, kTxSessions> tx_{};
  Counters counters_;
};

}  // namespace fg::j1939
