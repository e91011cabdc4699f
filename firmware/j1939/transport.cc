#include "j1939/transport.h"

#include <algorithm>
#include <cstring>

#include "j1939/id.h"

namespace fg::j1939 {
namespace {

constexpr std::uint8_t kTpPriority = 7;

constexpr std::uint8_t u8(std::uint32_t v) { return static_cast<std::uint8_t>(v & 0xFFu); }
constexpr std::uint32_t packets_for(std::uint32_t size) { return (size + 6u) / 7u; }

bus::CanFrame frame_to(std::uint32_t pgn, std::uint8_t source, std::uint8_t destination) {
  bus::CanFrame f;
  f.id = encode_id({kTpPriority, pgn, source, destination});
  f.len = 8;
  f.data.fill(0xFF);
  return f;
}

void put_pgn(bus::CanFrame& f, std::uint32_t pgn) {
  f.data[5] = u8(pgn);
  f.data[6] = u8(pgn >> 8);
  f.data[7] = u8(pgn >> 16);
}
void put_u24(bus::CanFrame& f, std::size_t at, std::uint32_t v) {
  f.data[at] = u8(v);
  f.data[at + 1] = u8(v >> 8);
  f.data[at + 2] = u8(v >> 16);
}
std::uint32_t get_u24(const bus::CanFrame& f, std::size_t at) {
  return static_cast<std::uint32_t>(f.data[at]) |
         (static_cast<std::uint32_t>(f.data[at + 1]) << 8) |
         (static_cast<std::uint32_t>(f.data[at + 2]) << 16);
}
std::uint32_t get_pgn(const bus::CanFrame& f) { return get_u24(f, 5); }

}  // namespace

TransportProtocol::TransportProtocol(std::uint8_t address, TransportConfig config)
    : address_(address), config_(config) {
  if (config_.window_packets == 0) config_.window_packets = 1;
  if (config_.max_frames_per_poll == 0) config_.max_frames_per_poll = 1;
  config_.bam_interval_us =
      std::clamp(config_.bam_interval_us, kBamMinIntervalUs, kBamMaxIntervalUs);
}

// ---- helpers ---------------------------------------------------------------------------------

bool TransportProtocol::put(const bus::CanFrame& f, bus::CanPort& tx) {
  if (tx.send(f)) return true;
  counters_.port_refused.inc();
  return false;
}

bool TransportProtocol::send_abort(bool etp, std::uint8_t peer, std::uint32_t pgn,
                                   std::uint8_t reason, bus::CanPort& tx) {
  bus::CanFrame f = frame_to(etp ? kPgnEtpCm : kPgnTpCm, address_, peer);
  f.data[0] = kCmAbort;
  f.data[1] = reason;
  put_pgn(f, pgn);
  if (!put(f, tx)) return false;
  counters_.aborts_sent[abort_slot(reason)].inc();
  return true;
}

TransportProtocol::RxSession* TransportProtocol::find_rx(Kind kind, std::uint8_t source,
                                                         std::uint8_t destination) {
  for (RxSession& s : rx_) {
    const bool live = s.state == RxSession::State::kBam ||
                      s.state == RxSession::State::kReceiving ||
                      s.state == RxSession::State::kHolding;
    if (live && s.kind == kind && s.source == source && s.destination == destination) {
      return &s;
    }
  }
  return nullptr;
}

TransportProtocol::RxSession* TransportProtocol::free_rx() {
  for (RxSession& s : rx_) {
    if (s.state == RxSession::State::kFree) return &s;
  }
  return nullptr;
}

TransportProtocol::TxSession* TransportProtocol::find_tx(bool etp, std::uint8_t destination,
                                                         std::uint32_t pgn) {
  const Kind kind = etp ? Kind::kEtp : Kind::kTp;
  for (TxSession& s : tx_) {
    const bool active =
        s.state == TxSession::State::kWaitCts || s.state == TxSession::State::kSending ||
        s.state == TxSession::State::kHold || s.state == TxSession::State::kWaitEoma;
    if (active && s.kind == kind && s.destination == destination && s.pgn == pgn) return &s;
  }
  return nullptr;
}

bool TransportProtocol::rx_abort(RxSession& s, std::uint8_t reason, core::TimeUs now_us,
                                 bool may_send, bus::CanPort& tx) {
  if (may_send && send_abort(s.kind == Kind::kEtp, s.source, s.pgn, reason, tx)) {
    s.state = RxSession::State::kFree;
    return true;
  }
  // Owed: a session that is over but still owes the peer its abort (poll() sends it).
  s.state = RxSession::State::kAborting;
  s.abort_reason = reason;
  s.cts_owed = s.eoma_owed = false;
  s.owed_since_us = now_us;
  return false;
}

void TransportProtocol::rx_complete(RxSession& s, core::TimeUs now_us) {
  s.state = RxSession::State::kComplete;
  s.order = next_order_++;
  s.completed_us = now_us;
  if (s.kind == Kind::kBam) counters_.rx_completed_bam.inc();
  if (s.kind == Kind::kTp) counters_.rx_completed_tp.inc();
  if (s.kind == Kind::kEtp) counters_.rx_completed_etp.inc();
}

bool TransportProtocol::rx_send_owed(RxSession& s, core::TimeUs now_us, bus::CanPort& tx) {
  const bool etp = s.kind == Kind::kEtp;
  if (s.eoma_owed) {
    bus::CanFrame f = frame_to(etp ? kPgnEtpCm : kPgnTpCm, address_, s.source);
    if (etp) {
      f.data[0] = kEtpEoma;
      f.data[1] = u8(s.size);
      f.data[2] = u8(s.size >> 8);
      f.data[3] = u8(s.size >> 16);
      f.data[4] = u8(s.size >> 24);
    } else {
      f.data[0] = kTpEoma;
      f.data[1] = u8(s.size);
      f.data[2] = u8(s.size >> 8);
      f.data[3] = u8(s.total_packets);
    }
    put_pgn(f, s.pgn);
    if (!put(f, tx)) return false;
    if (now_us - s.owed_since_us > kTrUs) counters_.late_frames.inc();
    s.eoma_owed = false;
    return true;
  }
  if (!s.cts_owed) return false;
  std::uint32_t count = 0;
  if (!hold_) {
    count = s.total_packets - s.next_packet + 1;
    count = std::min<std::uint32_t>(count, config_.window_packets);
    count = std::min<std::uint32_t>(count, s.max_per_cts);
  }
  bus::CanFrame f = frame_to(etp ? kPgnEtpCm : kPgnTpCm, address_, s.source);
  f.data[0] = etp ? kEtpCts : kTpCts;
  f.data[1] = u8(count);
  if (etp) {
    put_u24(f, 2, s.next_packet);
  } else {
    f.data[2] = u8(s.next_packet);
  }
  put_pgn(f, s.pgn);
  if (!put(f, tx)) return false;
  if (now_us - s.owed_since_us > kTrUs) counters_.late_frames.inc();
  s.cts_owed = false;
  if (count == 0) {
    s.state = RxSession::State::kHolding;
    s.deadline_us = now_us + kThUs;  // next CTS(0) repeat
    counters_.rx_holds_sent.inc();
  } else {
    s.state = RxSession::State::kReceiving;
    s.window_end = s.next_packet + count - 1;
    s.awaiting_first = true;
    s.dpo_seen = false;
    s.deadline_us = now_us + kT2Us;
  }
  return true;
}

bool TransportProtocol::tx_abort(TxSession& s, std::uint8_t reason, core::TimeUs now_us,
                                 bool may_send, bus::CanPort& tx) {
  s.state = TxSession::State::kAborted;
  s.abort_reason = reason;
  s.next_send_us = now_us;
  s.abort_owed = !(may_send && send_abort(s.kind == Kind::kEtp, s.destination, s.pgn, reason, tx));
  return !s.abort_owed;
}

void TransportProtocol::set_address(std::uint8_t address) {
  if (address == address_) return;
  const std::uint8_t old = address_;
  address_ = address;
  counters_.address_changes.inc();
  using RState = RxSession::State;
  for (RxSession& s : rx_) {
    // Broadcasts are not bound to our address; everything else addressed to the old one is.
    const bool p2p = s.state == RState::kReceiving || s.state == RState::kHolding ||
                     s.state == RState::kAborting;
    const bool unacknowledged = s.state == RState::kComplete && s.eoma_owed;
    if ((p2p || unacknowledged) && s.destination == old) {
      s.state = RState::kFree;
      s.cts_owed = s.eoma_owed = false;
      counters_.dropped_address_change.inc();
    }
  }
  using TState = TxSession::State;
  for (TxSession& s : tx_) {
    const bool active =
        s.state != TState::kFree && s.state != TState::kDone && s.state != TState::kAborted;
    if (active) {
      s.state = TState::kAborted;
      s.abort_reason = abort_reason::kAddressChanged;
      counters_.dropped_address_change.inc();
    } else if (s.state == TState::kAborted && s.abort_owed) {
      counters_.aborts_dropped.inc();  // an abort from the old address: never sent now
    }
    s.abort_owed = false;
    s.cm_owed = false;
  }
}

void TransportProtocol::tx_refused(TxSession& s, core::TimeUs now_us) {
  if (now_us <= s.next_send_us + kT3Us) return;
  counters_.tx_stalled.inc();
  s.state = TxSession::State::kAborted;
  s.abort_reason = abort_reason::kTimeout;
  s.abort_owed = false;
}

void TransportProtocol::tx_finish(TxSession& s) {
  s.state = TxSession::State::kDone;
  if (s.kind == Kind::kBam) counters_.tx_completed_bam.inc();
  if (s.kind == Kind::kTp) counters_.tx_completed_tp.inc();
  if (s.kind == Kind::kEtp) counters_.tx_completed_etp.inc();
}

// ---- receive path ----------------------------------------------------------------------------

bool TransportProtocol::on_frame(const bus::CanFrame& frame, core::TimeUs now_us,
                                 bus::CanPort& tx) {
  if (!frame.extended) return false;
  const Id id = decode_id(frame.id);
  const bool cm = id.pgn == kPgnTpCm || id.pgn == kPgnEtpCm;
  const bool dt = id.pgn == kPgnTpDt || id.pgn == kPgnEtpDt;
  if (!cm && !dt) return false;
  counters_.rx_frames.inc();
  // Null / global are no source a session can be held with (an answer would go to everyone).
  if (frame.fd || frame.len < 8 || id.source >= kNullAddress) {
    counters_.malformed.inc();
    return true;
  }
  // Our own frames (an echoing bus) and connections between other nodes are not ours; without
  // an address (0xFE / 0xFF) nothing peer to peer is.
  if (id.source == address_) return true;
  const bool to_us = address_ < kNullAddress && id.destination == address_;
  if (!to_us && id.destination != kGlobalAddress) return true;
  const bool etp = id.pgn == kPgnEtpCm || id.pgn == kPgnEtpDt;
  if (cm) {
    on_cm(frame, etp, now_us, tx);
  } else {
    on_dt(frame, etp, now_us, tx);
  }
  return true;
}

void TransportProtocol::on_cm(const bus::CanFrame& f, bool etp, core::TimeUs now_us,
                              bus::CanPort& tx) {
  const bool global = decode_id(f.id).destination == kGlobalAddress;
  const std::uint8_t control = f.data[0];
  if (!etp && control == kTpBam && global) {
    on_bam(f, now_us);
    return;
  }
  if (global) {  // every other control frame is peer to peer
    counters_.malformed.inc();
    return;
  }
  if (control == kCmAbort) {
    on_abort(f, etp);
  } else if (control == (etp ? kEtpRts : kTpRts)) {
    on_rts(f, etp, now_us, tx);
  } else if (control == (etp ? kEtpCts : kTpCts)) {
    on_cts(f, etp, now_us, tx);
  } else if (control == (etp ? kEtpEoma : kTpEoma)) {
    on_eoma(f, etp);
  } else if (etp && control == kEtpDpo) {
    on_dpo(f, now_us, tx);
  } else {
    counters_.malformed.inc();
  }
}

void TransportProtocol::on_rts(const bus::CanFrame& f, bool etp, core::TimeUs now_us,
                               bus::CanPort& tx) {
  const Id id = decode_id(f.id);
  const std::uint32_t pgn = get_pgn(f);
  std::uint32_t size = 0;
  std::uint32_t packets = 0;
  std::uint8_t max_per_cts = 0xFF;
  if (etp) {
    size = static_cast<std::uint32_t>(f.data[1]) | (static_cast<std::uint32_t>(f.data[2]) << 8) |
           (static_cast<std::uint32_t>(f.data[3]) << 16) |
           (static_cast<std::uint32_t>(f.data[4]) << 24);
    packets = packets_for(size);
    if (size > kMaxPayload) {
      counters_.rx_refused_too_large.inc();
      send_abort(etp, id.source, pgn, abort_reason::kResources, tx);
      return;
    }
  } else {
    size = static_cast<std::uint32_t>(f.data[1]) | (static_cast<std::uint32_t>(f.data[2]) << 8);
    packets = f.data[3];
    max_per_cts = f.data[4] == 0 ? 0xFF : f.data[4];
    if (size > kTpMaxPayload) {
      counters_.rx_refused_too_large.inc();
      send_abort(etp, id.source, pgn, abort_reason::kTpTooLarge, tx);
      return;
    }
  }
  if (size < kTpMinPayload || packets != packets_for(size)) {
    counters_.rx_refused_malformed.inc();
    send_abort(etp, id.source, pgn, abort_reason::kOther, tx);
    return;
  }
  const Kind kind = etp ? Kind::kEtp : Kind::kTp;
  for (RxSession& old : rx_) {
    // The peer starts over: an abort still owed for its old session would end the new one.
    if (old.state == RxSession::State::kAborting && old.kind == kind && old.source == id.source) {
      old.state = RxSession::State::kFree;
      counters_.aborts_dropped.inc();
    }
  }
  if (find_rx(kind, id.source, address_) != nullptr) {
    counters_.rx_refused_busy.inc();
    send_abort(etp, id.source, pgn, abort_reason::kAlreadyInSession, tx);
    return;
  }
  RxSession* s = free_rx();
  if (s == nullptr) {
    counters_.rx_refused_no_slot.inc();
    send_abort(etp, id.source, pgn, abort_reason::kResources, tx);
    return;
  }
  s->state = RxSession::State::kReceiving;
  s->kind = kind;
  s->source = id.source;
  s->destination = address_;
  s->priority = id.priority;
  s->max_per_cts = max_per_cts;
  s->pgn = pgn;
  s->size = size;
  s->total_packets = packets;
  s->next_packet = 1;
  s->window_end = 0;
  s->dpo_offset = 0;
  s->dpo_seen = false;
  s->awaiting_first = true;
  s->eoma_owed = false;
  s->cts_owed = true;
  s->owed_since_us = now_us;
  s->deadline_us = now_us + kT2Us;  // give up an unsendable CTS after T2
  rx_send_owed(*s, now_us, tx);
}

void TransportProtocol::on_bam(const bus::CanFrame& f, core::TimeUs now_us) {
  const Id id = decode_id(f.id);
  const std::uint32_t size =
      static_cast<std::uint32_t>(f.data[1]) | (static_cast<std::uint32_t>(f.data[2]) << 8);
  const std::uint32_t packets = f.data[3];
  if (size > kTpMaxPayload) {
    counters_.rx_refused_too_large.inc();
    return;
  }
  if (size < kTpMinPayload || packets != packets_for(size)) {
    counters_.rx_refused_malformed.inc();
    return;
  }
  RxSession* s = find_rx(Kind::kBam, id.source, kGlobalAddress);
  if (s != nullptr) {
    counters_.rx_bam_restarted.inc();
  } else {
    s = free_rx();
    if (s == nullptr) {
      counters_.rx_refused_no_slot.inc();
      return;
    }
  }
  s->state = RxSession::State::kBam;
  s->kind = Kind::kBam;
  s->source = id.source;
  s->destination = kGlobalAddress;
  s->priority = id.priority;
  s->pgn = get_pgn(f);
  s->size = size;
  s->total_packets = packets;
  s->next_packet = 1;
  s->cts_owed = s->eoma_owed = false;
  s->deadline_us = now_us + kT1Us;
}

void TransportProtocol::on_dt(const bus::CanFrame& f, bool etp, core::TimeUs now_us,
                              bus::CanPort& tx) {
  const Id id = decode_id(f.id);
  const std::uint32_t seq = f.data[0];
  const bool global = id.destination == kGlobalAddress;
  if (global && etp) {
    counters_.malformed.inc();
    return;
  }
  RxSession* s = find_rx(global ? Kind::kBam : (etp ? Kind::kEtp : Kind::kTp), id.source,
                         global ? kGlobalAddress : address_);
  if (s == nullptr) {
    counters_.rx_orphan_dt.inc();
    return;
  }
  if (global) {
    if (seq != s->next_packet) {
      if (seq >= 1 && seq < s->next_packet) {
        counters_.rx_bam_duplicate.inc();  // discarded, the session goes on
      } else {
        counters_.rx_bam_bad_sequence.inc();
        s->state = RxSession::State::kFree;
      }
      return;
    }
  } else {
    if (s->state != RxSession::State::kReceiving || s->cts_owed || (etp && !s->dpo_seen)) {
      counters_.rx_unexpected_dt.inc();
      rx_abort(*s, abort_reason::kUnexpectedDt, now_us, true, tx);
      return;
    }
    const std::uint32_t expected = s->next_packet - s->dpo_offset;  // dpo_offset 0 for TP
    if (seq != expected) {
      if (seq >= 1 && seq < expected) {
        counters_.rx_duplicate_sequence.inc();
        rx_abort(*s, abort_reason::kDuplicateSequence, now_us, true, tx);
      } else {
        counters_.rx_bad_sequence.inc();
        rx_abort(*s, abort_reason::kBadSequence, now_us, true, tx);
      }
      return;
    }
  }
  const std::uint32_t offset = (s->next_packet - 1) * 7u;
  const std::uint32_t n = std::min<std::uint32_t>(7u, s->size - offset);
  std::memcpy(s->data.data() + offset, f.data.data() + 1, n);
  ++s->next_packet;
  s->awaiting_first = false;
  if (s->next_packet > s->total_packets) {
    rx_complete(*s, now_us);
    if (!global) {
      s->eoma_owed = true;
      s->owed_since_us = now_us;
      rx_send_owed(*s, now_us, tx);
    }
  } else if (!global && s->next_packet > s->window_end) {
    s->cts_owed = true;
    s->owed_since_us = now_us;
    s->deadline_us = now_us + kT2Us;
    rx_send_owed(*s, now_us, tx);
  } else {
    s->deadline_us = now_us + kT1Us;
  }
}

void TransportProtocol::on_dpo(const bus::CanFrame& f, core::TimeUs now_us, bus::CanPort& tx) {
  const Id id = decode_id(f.id);
  RxSession* s = find_rx(Kind::kEtp, id.source, address_);
  if (s == nullptr) {
    counters_.rx_orphan_dt.inc();
    return;
  }
  if (s->state != RxSession::State::kReceiving || s->cts_owed || s->dpo_seen) {
    counters_.rx_bad_dpo.inc();
    rx_abort(*s, abort_reason::kEtpUnexpectedDpo, now_us, true, tx);
    return;
  }
  if (get_pgn(f) != s->pgn) {
    counters_.rx_bad_dpo.inc();
    rx_abort(*s, abort_reason::kEtpDpoPgnMismatch, now_us, true, tx);
    return;
  }
  const std::uint32_t count = f.data[1];
  const std::uint32_t offset = get_u24(f, 2);
  if (offset != s->next_packet - 1) {
    counters_.rx_bad_dpo.inc();
    rx_abort(*s, abort_reason::kEtpBadDpoOffset, now_us, true, tx);
    return;
  }
  if (count == 0 || count > s->window_end - s->next_packet + 1) {
    counters_.rx_bad_dpo.inc();
    rx_abort(*s, abort_reason::kEtpDpoPacketsOverCts, now_us, true, tx);
    return;
  }
  s->dpo_offset = offset;
  s->dpo_seen = true;
  s->window_end = offset + count;
  s->awaiting_first = false;
  s->deadline_us = now_us + kT1Us;
}

void TransportProtocol::on_abort(const bus::CanFrame& f, bool etp) {
  const Id id = decode_id(f.id);
  const std::uint32_t pgn = get_pgn(f);
  const std::uint8_t reason = f.data[1];
  counters_.aborts_received[abort_slot(reason)].inc();
  RxSession* r = find_rx(etp ? Kind::kEtp : Kind::kTp, id.source, address_);
  if (r != nullptr && r->pgn == pgn) {
    r->state = RxSession::State::kFree;
    counters_.rx_aborted_by_peer.inc();
  }
  TxSession* t = find_tx(etp, id.source, pgn);
  if (t != nullptr) {
    t->state = TxSession::State::kAborted;
    t->abort_reason = reason;
    t->abort_owed = false;
    counters_.tx_aborted_by_peer.inc();
  }
}

// ---- transmit path ---------------------------------------------------------------------------

void TransportProtocol::on_cts(const bus::CanFrame& f, bool etp, core::TimeUs now_us,
                               bus::CanPort& tx) {
  const Id id = decode_id(f.id);
  TxSession* s = find_tx(etp, id.source, get_pgn(f));
  if (s == nullptr || (s->state == TxSession::State::kWaitCts && s->cm_owed)) {
    counters_.tx_unexpected_cm.inc();
    return;
  }
  if (s->state == TxSession::State::kSending) {
    counters_.tx_cts_while_sending.inc();
    tx_abort(*s, abort_reason::kCtsWhileSending, now_us, true, tx);
    return;
  }
  const std::uint32_t count = f.data[1];
  const std::uint32_t next = etp ? get_u24(f, 2) : f.data[2];
  if (count == 0) {
    s->state = TxSession::State::kHold;
    s->deadline_us = now_us + kT4Us;
    return;
  }
  if (next < 1 || next + count - 1 > s->total_packets) {
    counters_.tx_bad_cts.inc();
    tx_abort(*s, etp ? abort_reason::kEtpCtsBeyondMessage : abort_reason::kOther, now_us, true, tx);
    return;
  }
  if (next < s->next_packet) counters_.tx_retransmits.inc();
  s->next_packet = next;
  s->window_end = next + count - 1;
  s->state = TxSession::State::kSending;
  s->next_send_us = now_us;
  if (etp) {
    s->cm_owed = true;  // the DPO
    s->dpo_offset = next - 1;
  }
}

void TransportProtocol::on_eoma(const bus::CanFrame& f, bool etp) {
  const Id id = decode_id(f.id);
  TxSession* s = find_tx(etp, id.source, get_pgn(f));
  if (s == nullptr || s->state != TxSession::State::kWaitEoma) {
    counters_.tx_unexpected_cm.inc();
    return;
  }
  tx_finish(*s);
}

TxHandle TransportProtocol::send(std::uint32_t pgn, std::uint8_t destination,
                                 const std::uint8_t* data, std::size_t len, core::TimeUs now_us) {
  // Every refusal returns a default (invalid) handle: nothing is filled in before acceptance.
  const bool global = destination == kGlobalAddress;
  if (data == nullptr || len < kTpMinPayload || len > kMaxPayload ||
      (global && len > kTpMaxPayload)) {
    counters_.tx_refused_length.inc();
    return TxHandle{};
  }
  if (address_ >= kNullAddress || destination == kNullAddress || destination == address_) {
    counters_.tx_refused_address.inc();
    return TxHandle{};
  }
  TxSession* slot = nullptr;
  std::size_t slot_index = 0;
  for (std::size_t i = 0; i < tx_.size(); ++i) {
    TxSession& s = tx_[i];
    const bool reusable = s.state == TxSession::State::kFree ||
                          s.state == TxSession::State::kDone ||
                          (s.state == TxSession::State::kAborted && !s.abort_owed);
    if (!reusable && s.destination == destination) {
      counters_.tx_refused_busy.inc();
      return TxHandle{};
    }
    if (reusable && slot == nullptr) {
      slot = &s;
      slot_index = i;
    }
  }
  if (slot == nullptr) {
    counters_.tx_refused_no_slot.inc();
    return TxHandle{};
  }
  TxHandle h;
  h.slot = static_cast<std::uint8_t>(slot_index);
  TxSession& s = *slot;
  s.kind = global ? Kind::kBam : (len > kTpMaxPayload ? Kind::kEtp : Kind::kTp);
  s.state = global ? TxSession::State::kBam : TxSession::State::kWaitCts;
  s.destination = destination;
  s.abort_reason = 0;
  s.cm_owed = true;
  s.abort_owed = false;
  s.generation = next_generation_;
  next_generation_ =
      static_cast<std::uint16_t>(next_generation_ == 0xFFFF ? 1 : next_generation_ + 1);
  s.pgn = pgn & 0x3FFFFu;
  s.size = static_cast<std::uint32_t>(len);
  s.total_packets = packets_for(s.size);
  s.next_packet = 1;
  s.window_end = 0;
  s.dpo_offset = 0;
  s.deadline_us = 0;
  s.next_send_us = now_us;
  std::memcpy(s.data.data(), data, len);
  if (s.kind == Kind::kBam) counters_.tx_started_bam.inc();
  if (s.kind == Kind::kTp) counters_.tx_started_tp.inc();
  if (s.kind == Kind::kEtp) counters_.tx_started_etp.inc();
  h.generation = s.generation;
  return h;
}

TxOutcome TransportProtocol::outcome(TxHandle handle) const {
  if (!handle.valid() || handle.slot >= tx_.size()) return TxOutcome::kUnknown;
  const TxSession& s = tx_[handle.slot];
  if (s.generation != handle.generation || s.state == TxSession::State::kFree) {
    return TxOutcome::kUnknown;
  }
  if (s.state == TxSession::State::kDone) return TxOutcome::kDone;
  if (s.state == TxSession::State::kAborted) return TxOutcome::kAborted;
  return TxOutcome::kInProgress;
}

std::uint8_t TransportProtocol::abort_reason_of(TxHandle handle) const {
  return outcome(handle) == TxOutcome::kAborted ? tx_[handle.slot].abort_reason : 0;
}

std::size_t TransportProtocol::tx_step(TxSession& s, core::TimeUs now_us, std::size_t budget,
                                       bus::CanPort& tx) {
  // Every frame sent here counts against `budget`; with 0 only the timers run.
  using State = TxSession::State;
  const bool etp = s.kind == Kind::kEtp;
  const std::uint32_t cm_pgn = etp ? kPgnEtpCm : kPgnTpCm;
  const std::uint32_t dt_pgn = etp ? kPgnEtpDt : kPgnTpDt;
  auto dt_frame = [&](std::uint32_t packet, std::uint32_t seq) {
    bus::CanFrame f = frame_to(dt_pgn, address_, s.destination);
    f.data[0] = u8(seq);
    const std::uint32_t offset = (packet - 1) * 7u;
    std::memcpy(f.data.data() + 1, s.data.data() + offset,
                std::min<std::uint32_t>(7u, s.size - offset));
    return f;
  };
  switch (s.state) {
    case State::kBam: {
      if (budget == 0) return 0;
      if (s.cm_owed) {
        bus::CanFrame f = frame_to(kPgnTpCm, address_, kGlobalAddress);
        f.data[0] = kTpBam;
        f.data[1] = u8(s.size);
        f.data[2] = u8(s.size >> 8);
        f.data[3] = u8(s.total_packets);
        put_pgn(f, s.pgn);
        if (!put(f, tx)) {
          tx_refused(s, now_us);
          return 0;
        }
        s.cm_owed = false;
        s.next_send_us = now_us + config_.bam_interval_us;
        return 1;
      }
      if (now_us < s.next_send_us) return 0;
      if (!put(dt_frame(s.next_packet, s.next_packet), tx)) {
        tx_refused(s, now_us);
        return 0;
      }
      // Previous frame went out at next_send_us - interval.
      if (now_us + config_.bam_interval_us - s.next_send_us > kBamMaxIntervalUs) {
        counters_.late_frames.inc();
      }
      s.next_send_us = now_us + config_.bam_interval_us;
      if (++s.next_packet > s.total_packets) tx_finish(s);
      return 1;
    }
    case State::kWaitCts:
      if (s.cm_owed) {  // the RTS; T3 starts only once it went out
        if (budget == 0) return 0;
        bus::CanFrame f = frame_to(cm_pgn, address_, s.destination);
        if (etp) {
          f.data[0] = kEtpRts;
          f.data[1] = u8(s.size);
          f.data[2] = u8(s.size >> 8);
          f.data[3] = u8(s.size >> 16);
          f.data[4] = u8(s.size >> 24);
        } else {
          f.data[0] = kTpRts;
          f.data[1] = u8(s.size);
          f.data[2] = u8(s.size >> 8);
          f.data[3] = u8(s.total_packets);
          f.data[4] = 0xFF;  // no limit on packets per CTS
        }
        put_pgn(f, s.pgn);
        if (!put(f, tx)) {
          tx_refused(s, now_us);
          return 0;
        }
        s.cm_owed = false;
        s.deadline_us = now_us + kT3Us;
        return 1;
      }
      [[fallthrough]];
    case State::kWaitEoma:
      if (now_us > s.deadline_us) {
        counters_.tx_timeout_t3.inc();
        return tx_abort(s, abort_reason::kTimeout, now_us, budget > 0, tx) ? 1 : 0;
      }
      return 0;
    case State::kHold:
      if (now_us > s.deadline_us) {
        counters_.tx_timeout_t4.inc();
        return tx_abort(s, abort_reason::kTimeout, now_us, budget > 0, tx) ? 1 : 0;
      }
      return 0;
    case State::kSending: {
      if (budget == 0) return 0;
      std::size_t sent = 0;
      if (s.cm_owed) {  // ETP: the DPO of this window
        bus::CanFrame f = frame_to(kPgnEtpCm, address_, s.destination);
        f.data[0] = kEtpDpo;
        f.data[1] = u8(s.window_end - s.next_packet + 1);
        put_u24(f, 2, s.dpo_offset);
        put_pgn(f, s.pgn);
        if (!put(f, tx)) {
          tx_refused(s, now_us);
          return 0;
        }
        s.cm_owed = false;
        ++sent;
      }
      while (sent < budget && s.next_packet <= s.window_end) {
        if (!put(dt_frame(s.next_packet, s.next_packet - s.dpo_offset), tx)) {
          if (sent == 0) tx_refused(s, now_us);
          if (s.state == State::kAborted) return 0;
          break;
        }
        ++s.next_packet;
        ++sent;
      }
      if (sent > 0) s.next_send_us = now_us;
      if (s.next_packet > s.window_end) {
        s.state = s.window_end == s.total_packets ? State::kWaitEoma : State::kWaitCts;
        s.deadline_us = now_us + kT3Us;
      }
      return sent;
    }
    case State::kAborted:
      if (s.abort_owed) {
        if (budget > 0) s.abort_owed = !send_abort(etp, s.destination, s.pgn, s.abort_reason, tx);
        if (!s.abort_owed) return 1;
        if (now_us > s.next_send_us + kT3Us) {
          counters_.aborts_dropped.inc();
          s.abort_owed = false;  // give the slot back; the peer times out by itself
        }
      }
      return 0;
    case State::kFree:
    case State::kDone: return 0;
  }
  return 0;
}

void TransportProtocol::poll(core::TimeUs now_us, bus::CanPort& tx, std::size_t max_frames) {
  // Every frame sent below counts against `budget` (owed control frames included); with a
  // budget of 0 only the timeouts run.
  std::size_t budget =
      max_frames < config_.max_frames_per_poll ? max_frames : config_.max_frames_per_poll;
  using RState = RxSession::State;
  for (RxSession& s : rx_) {
    switch (s.state) {
      case RState::kBam:
        if (now_us > s.deadline_us) {
          counters_.rx_bam_timeout.inc();
          s.state = RState::kFree;
        }
        break;
      case RState::kReceiving:
        if (s.cts_owed) {
          if (budget > 0 && rx_send_owed(s, now_us, tx)) {
            --budget;
          } else if (now_us > s.deadline_us) {
            counters_.rx_timeout_t2.inc();
            s.state = RState::kFree;  // the CTS never went out: the sender times out too
          }
        } else if (now_us > s.deadline_us) {
          (s.awaiting_first ? counters_.rx_timeout_t2 : counters_.rx_timeout_t1).inc();
          if (rx_abort(s, abort_reason::kTimeout, now_us, budget > 0, tx)) --budget;
        }
        break;
      case RState::kHolding:
        if (!s.cts_owed && (!hold_ || now_us >= s.deadline_us)) {
          s.cts_owed = true;
          s.owed_since_us = now_us;
        }
        if (s.cts_owed && budget > 0 && rx_send_owed(s, now_us, tx)) {
          --budget;
        } else if (s.cts_owed && now_us > s.owed_since_us + kT2Us) {
          counters_.rx_timeout_t2.inc();
          s.state = RState::kFree;  // the CTS never went out: the sender times out too
        }
        break;
      case RState::kComplete:
        if (s.eoma_owed && budget > 0 && rx_send_owed(s, now_us, tx)) --budget;
        break;
      case RState::kAborting:
        if (budget > 0 && send_abort(s.kind == Kind::kEtp, s.source, s.pgn, s.abort_reason, tx)) {
          --budget;
          s.state = RState::kFree;
        } else if (now_us > s.owed_since_us + kT3Us) {
          counters_.aborts_dropped.inc();  // the peer has timed out by itself by now
          s.state = RState::kFree;
        }
        break;
      case RState::kFree: break;
    }
  }
  // Every transmit session runs its timers, budget or not; the first one served rotates.
  for (std::size_t k = 0; k < tx_.size(); ++k) {
    TxSession& s = tx_[(tx_rotate_ + k) % tx_.size()];
    const std::size_t sent = tx_step(s, now_us, budget, tx);
    budget = sent >= budget ? 0 : budget - sent;
  }
  tx_rotate_ = (tx_rotate_ + 1) % tx_.size();
}

// ---- completed messages ----------------------------------------------------------------------

const TransportMessage* TransportProtocol::front_message() {
  const RxSession* best = nullptr;
  for (const RxSession& s : rx_) {
    if (s.state == RxSession::State::kComplete && (best == nullptr || s.order < best->order)) {
      best = &s;
    }
  }
  if (best == nullptr) return nullptr;
  front_.pgn = best->pgn;
  front_.source = best->source;
  front_.destination = best->destination;
  front_.priority = best->priority;
  front_.len = best->size;
  front_.data = best->data.data();
  front_.completed_us = best->completed_us;
  return &front_;
}

void TransportProtocol::pop_message() {
  RxSession* best = nullptr;
  for (RxSession& s : rx_) {
    if (s.state == RxSession::State::kComplete && (best == nullptr || s.order < best->order)) {
      best = &s;
    }
  }
  if (best != nullptr) {
    best->state = RxSession::State::kFree;
    best->eoma_owed = false;
  }
}

std::size_t TransportProtocol::active_rx_sessions() const {
  std::size_t n = 0;
  for (const RxSession& s : rx_) {
    if (s.state == RxSession::State::kBam || s.state == RxSession::State::kReceiving ||
        s.state == RxSession::State::kHolding) {
      ++n;
    }
  }
  return n;
}

std::size_t TransportProtocol::active_tx_sessions() const {
  std::size_t n = 0;
  for (const TxSession& s : tx_) {
    if (s.state != TxSession::State::kFree && s.state != TxSession::State::kDone &&
        s.state != TxSession::State::kAborted) {
      ++n;
    }
  }
  return n;
}

}  // namespace fg::j1939
