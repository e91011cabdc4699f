#include "isobus/tc_client.h"

#include <algorithm>
#include <cstring>

#include "j1939/id.h"

namespace fg::isobus {
namespace {

// ISO 11783-10 process data commands (byte 0, low nibble).
constexpr std::uint8_t kTechnical = 0x0;
constexpr std::uint8_t kDeviceDescriptor = 0x1;
constexpr std::uint8_t kRequestValue = 0x2;
constexpr std::uint8_t kValue = 0x3;
constexpr std::uint8_t kTimeInterval = 0x4;
constexpr std::uint8_t kDistanceInterval = 0x5;
constexpr std::uint8_t kMinimumThreshold = 0x6;
constexpr std::uint8_t kMaximumThreshold = 0x7;
constexpr std::uint8_t kChangeThreshold = 0x8;
constexpr std::uint8_t kSetValueAndAcknowledge = 0xA;
constexpr std::uint8_t kAcknowledge = 0xD;
constexpr std::uint8_t kStatus = 0xE;
constexpr std::uint8_t kClientTask = 0xF;
// Technical capabilities (high nibble): Request Version 0, Version 1.
constexpr std::uint8_t kRequestVersion = 0x00;
constexpr std::uint8_t kVersionMessage = 0x10;
// Device descriptor (0x1 | sub << 4).
constexpr std::uint8_t kRequestStructureLabel = 0x01;
constexpr std::uint8_t kStructureLabel = 0x11;
constexpr std::uint8_t kRequestLocalizationLabel = 0x21;
constexpr std::uint8_t kLocalizationLabel = 0x31;
constexpr std::uint8_t kRequestTransfer = 0x41;
constexpr std::uint8_t kRequestTransferResponse = 0x51;
constexpr std::uint8_t kObjectPoolTransfer = 0x61;
constexpr std::uint8_t kObjectPoolTransferResponse = 0x71;
constexpr std::uint8_t kActivate = 0x81;
constexpr std::uint8_t kActivateResponse = 0x91;
// PDACK error bits (ISO 11783-10 B.4, AgIsoStack++'s ProcessDataAcknowledgeErrorCodes).
constexpr std::uint8_t kCommandNotSupported = 0x01;
constexpr std::uint8_t kInvalidElement = 0x02;
constexpr std::uint8_t kDdiNotSupported = 0x04;
constexpr std::uint8_t kTriggerNotSupported = 0x08;
constexpr std::uint8_t kNotSettable = 0x10;
/// Version options byte: bit 0 documentation. Not bit 4 (implement section control): the
/// implement's own ECU switches its sections, and nothing in the pool is settable.
constexpr std::uint8_t kOptionDocumentation = 0x01;
constexpr std::uint32_t kFrameBits = 160;             ///< worst-case 8-byte extended frame

std::uint16_t u16(const std::uint8_t* p) { return static_cast<std::uint16_t>(p[0] | (p[1] << 8)); }
std::int32_t i32(const std::uint8_t* p) {
  return static_cast<std::int32_t>(
      static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
      (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24));
}
void put32(std::uint8_t* p, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) p[k] = static_cast<std::uint8_t>((v >> (8 * k)) & 0xFF);
}
/// A process data frame's first four bytes: command, element (12 bits), DDI.
std::array<std::uint8_t, 8> process_data(std::uint8_t command, std::uint16_t element,
                                         std::uint16_t ddi_) {
  std::array<std::uint8_t, 8> d = blank_frame(0);
  d[0] = static_cast<std::uint8_t>(command | ((element & 0x0F) << 4));
  d[1] = static_cast<std::uint8_t>((element >> 4) & 0xFF);
  d[2] = static_cast<std::uint8_t>(ddi_ & 0xFF);
  d[3] = static_cast<std::uint8_t>(ddi_ >> 8);
  return d;
}

/// The request a connection step sends (if it sends one: Request Version's is 0x00) and the
/// response it waits for (0: none).
struct Step {
  bool sends;
  std::uint8_t request;
  std::uint8_t response;
};
Step step_of(TcClient::State s) {
  switch (s) {
    case TcClient::State::kRequestVersion: return {true, kRequestVersion, kVersionMessage};
    case TcClient::State::kStructureLabel: return {true, kRequestStructureLabel, kStructureLabel};
    case TcClient::State::kLocalizationLabel:
      return {true, kRequestLocalizationLabel, kLocalizationLabel};
    case TcClient::State::kRequestTransfer:
      return {true, kRequestTransfer, kRequestTransferResponse};
    case TcClient::State::kTransferResponse: return {false, 0, kObjectPoolTransferResponse};
    case TcClient::State::kActivate: return {true, kActivate, kActivateResponse};
    default: return {false, 0, 0};
  }
}

}  // namespace

const char* describe(TcClient::State s) {
  switch (s) {
    case TcClient::State::kWaitTc: return "waiting for a TC";
    case TcClient::State::kRequestVersion: return "request version";
    case TcClient::State::kStructureLabel: return "structure label";
    case TcClient::State::kLocalizationLabel: return "localization label";
    case TcClient::State::kRequestTransfer: return "request pool transfer";
    case TcClient::State::kTransfer: return "transferring the pool";
    case TcClient::State::kTransferResponse: return "pool transfer response";
    case TcClient::State::kActivate: return "activate pool";
    case TcClient::State::kConnected: return "connected";
    case TcClient::State::kRefused: return "refused";
  }
  return "?";
}

const char* describe(TcClient::Refusal r) {
  switch (r) {
    case TcClient::Refusal::kNone: return "none";
    case TcClient::Refusal::kMemory: return "the TC has no room for the pool";
    case TcClient::Refusal::kTransfer: return "the TC could not store the pool";
    case TcClient::Refusal::kActivation: return "the TC could not activate the pool";
  }
  return "?";
}

TcClient::TcClient(const Ddop& ddop, const TcClientConfig& config)
    : ddop_(ddop), config_(config), budget_(config.budget_bps) {
  upload_[0] = kObjectPoolTransfer;
  std::memcpy(upload_.data() + 1, ddop.data(), ddop.size());
}

std::size_t TcClient::triggers() const {
  std::size_t n = 0;
  for (const Trigger& t : triggers_) n += t.used ? 1 : 0;
  return n;
}

void TcClient::restart(core::TimeUs now_us) {
  enter(State::kWaitTc, now_us);
  tc_address_ = 0xFE;
  tc_status_ = 0;
  master_sent_ = false;
  version_owed_ = false;
  refusal_ = Refusal::kNone;
  refusal_code_ = 0;
  transfer_.forget();  // a transfer of the lost connection is the transport's to end
  answer_count_ = 0;
  for (Trigger& t : triggers_) t.used = false;  // a new TC sets its own
}

void TcClient::enter(State s, core::TimeUs now_us) {
  state_ = s;
  step_.begin(step_of(s).sends, now_us);
  if (s == State::kConnected) counters_.connects.inc();
}

void TcClient::refuse(Refusal r, std::uint8_t code, core::TimeUs now_us) {
  refusal_ = r;
  refusal_code_ = code;
  counters_.refusals.inc();
  enter(State::kRefused, now_us);
}

void TcClient::on_frame(const bus::CanFrame& frame, std::uint8_t source, std::uint8_t destination,
                        core::TimeUs now_us) {
  if (frame.len < 8) {
    counters_.malformed.inc();
    return;
  }
  const std::uint8_t* d = frame.data.data();
  if ((d[0] & 0x0F) == kStatus) {
    if (destination != j1939::kGlobalAddress) {  // a TC Status goes to all
      counters_.malformed.inc();
      return;
    }
    if (tc_address_ == 0xFE) {
      tc_address_ = source;
      enter(State::kRequestVersion, now_us);
    } else if (source != tc_address_) {
      counters_.foreign_tc.inc();
      return;
    }
    last_status_us_ = now_us;
    tc_status_ = d[4];
    return;
  }
  if (source != tc_address_ || destination == j1939::kGlobalAddress) return;
  on_data(d, 8, now_us);
}

bool TcClient::on_message(const j1939::TransportMessage& m, std::uint8_t our_address,
                          core::TimeUs now_us) {
  if (m.pgn != kPgnProcessData || m.source != tc_address_ || m.destination != our_address)
    return false;
  if (m.len < 8) {
    counters_.malformed.inc();
    return true;
  }
  on_data(m.data, m.len, now_us);
  return true;
}

void TcClient::on_data(const std::uint8_t* d, std::size_t len, core::TimeUs now_us) {
  if (state_ == State::kWaitTc) return;
  if (d[0] == kRequestVersion) {
    version_owed_ = true;
    counters_.version_requests.inc();
    return;
  }
  if (state_ == State::kConnected) {
    on_process_data(d, now_us);
  } else {
    on_step_response(d, len, now_us);
  }
}

void TcClient::on_step_response(const std::uint8_t* d, std::size_t len, core::TimeUs now_us) {
  if (state_ == State::kTransfer && d[0] == kObjectPoolTransferResponse && transfer_.started()) {
    // The TC answers once it holds the last packet, which may be before our transport has
    // its End of Message Acknowledgment: the answer counts for the transfer.
    transfer_.forget();
    enter(State::kTransferResponse, now_us);
  }
  const Step step = step_of(state_);
  if (step.response == 0 || d[0] != step.response || !step_.awaiting()) return;  // not awaited
  switch (state_) {
    case State::kRequestVersion:
      tc_version_ = d[1];
      tc_options_ = d[3];
      tc_sections_ = d[6];
      enter(State::kStructureLabel, now_us);
      return;
    case State::kStructureLabel: {
      // Ours when the TC holds our pool, 0xFF x 7 when not. A longer answer carries an
      // extended structure label we did not ask for: not ours.
      const bool ours =
          len == 8 && std::memcmp(d + 1, ddop_.structure_label().data(), kTcLabelBytes) == 0;
      enter(ours ? State::kLocalizationLabel : State::kRequestTransfer, now_us);
      return;
    }
    case State::kLocalizationLabel: {
      const bool ours = std::memcmp(d + 1, ddop_.localization_label().data(), kTcLabelBytes) == 0;
      if (ours) counters_.labels_matched.inc();
      enter(ours ? State::kActivate : State::kRequestTransfer, now_us);
      return;
    }
    case State::kRequestTransfer:
      if (d[1] != 0) {
        refuse(Refusal::kMemory, d[1], now_us);
      } else {
        enter(State::kTransfer, now_us);
      }
      return;
    case State::kTransferResponse:
      if (d[1] != 0) {
        refuse(Refusal::kTransfer, d[1], now_us);
      } else {
        counters_.transfers.inc();
        enter(State::kActivate, now_us);
      }
      return;
    case State::kActivate:
      faulty_parent_ = u16(d + 2);
      faulty_object_ = u16(d + 4);
      pool_error_ = d[6];
      if (d[1] != 0) {
        refuse(Refusal::kActivation, d[1], now_us);
      } else {
        enter(State::kConnected, now_us);
      }
      return;
    default: return;
  }
}

bool TcClient::known(std::uint16_t element, std::uint16_t ddi_, std::uint8_t& error) const {
  std::int32_t unused = 0;
  if (ddop_.find(element, ddi_) != nullptr || ddop_.property(element, ddi_, unused)) return true;
  error = element >= ddop_.elements() ? kInvalidElement : kDdiNotSupported;
  return false;
}

void TcClient::on_process_data(const std::uint8_t* d, core::TimeUs) {
  const std::uint8_t command = d[0] & 0x0F;
  const auto element = static_cast<std::uint16_t>((d[0] >> 4) | (d[1] << 4));
  const std::uint16_t ddi_ = u16(d + 2);
  const std::int32_t value = i32(d + 4);
  std::uint8_t error = 0;
  switch (command) {
    case kRequestValue:
      counters_.requests.inc();
      if (known(element, ddi_, error)) {
        queue_answer(process_data(kValue, element, ddi_));
      } else {
        counters_.unknown_variables.inc();
        queue_pdack(element, ddi_, error, command);
      }
      return;
    case kValue:
    case kSetValueAndAcknowledge:
      // Nothing is settable yet (no section control from the TC): say so, with or without the
      // acknowledgement asked for, so the TC does not wait for an effect.
      counters_.set_values_refused.inc();
      if (!known(element, ddi_, error)) {
        counters_.unknown_variables.inc();
      } else {
        error = kNotSettable;
      }
      queue_pdack(element, ddi_, error, command);
      return;
    case kTimeInterval: on_measurement(Kind::kTime, element, ddi_, value, command); return;
    case kDistanceInterval: on_measurement(Kind::kDistance, element, ddi_, value, command); return;
    case kMinimumThreshold: on_measurement(Kind::kMinimum, element, ddi_, value, command); return;
    case kMaximumThreshold: on_measurement(Kind::kMaximum, element, ddi_, value, command); return;
    case kChangeThreshold: on_measurement(Kind::kChange, element, ddi_, value, command); return;
    case kAcknowledge:
      counters_.pdacks_received.inc();
      if (d[4] != 0) counters_.pdack_errors.inc();
      return;
    case kDeviceDescriptor:
    case kTechnical:
    case kClientTask: return;  // late answers of the connection, our own kind of message
    default:
      counters_.malformed.inc();
      queue_pdack(element, ddi_, kCommandNotSupported, command);
      return;
  }
}

void TcClient::on_measurement(Kind kind, std::uint16_t element, std::uint16_t ddi_,
                              std::int32_t value, std::uint8_t command) {
  const DdopVariable* v = ddop_.find(element, ddi_);
  std::uint8_t error = 0;
  std::uint8_t needed = trigger::kThresholdLimits;
  if (kind == Kind::kTime) needed = trigger::kTimeInterval;
  if (kind == Kind::kDistance) needed = trigger::kDistanceInterval;
  if (kind == Kind::kChange) needed = trigger::kOnChange;
  if (v == nullptr) {
    std::int32_t unused = 0;
    // A property (DPT) has no triggers; a variable not in the pool is unknown.
    error = ddop_.property(element, ddi_, unused) ? kTriggerNotSupported
            : element >= ddop_.elements()         ? kInvalidElement
                                                  : kDdiNotSupported;
  } else if ((v->triggers & needed) == 0) {
    error = kTriggerNotSupported;
  }
  if (error != 0) {
    counters_.triggers_refused.inc();
    queue_pdack(element, ddi_, error, command);
    return;
  }
  const auto variable = static_cast<std::size_t>(v - ddop_.variables().data());
  Trigger* slot = &triggers_[variable * kKinds + static_cast<std::size_t>(kind)];
  counters_.triggers_set.inc();
  // A time or distance interval of 0 (or less) asks for none: it ends that trigger.
  if ((kind == Kind::kTime || kind == Kind::kDistance) && value <= 0) {
    slot->used = false;
    return;
  }
  Trigger t;
  t.used = true;
  t.kind = kind;
  t.element = element;
  t.ddi = ddi_;
  t.parameter = value;
  *slot = t;
}

void TcClient::queue_answer(const Frame& f) {
  if (answer_count_ >= answers_.size()) {
    counters_.answers_dropped.inc();
    return;
  }
  answers_[(answer_head_ + answer_count_) % answers_.size()] = f;
  ++answer_count_;
}

void TcClient::queue_pdack(std::uint16_t element, std::uint16_t ddi_, std::uint8_t error,
                           std::uint8_t command) {
  Frame f = process_data(kAcknowledge, element, ddi_);
  f[4] = error;
  f[5] = static_cast<std::uint8_t>(0xF0 | command);
  queue_answer(f);
}

std::int32_t TcClient::value_of(std::uint16_t element, std::uint16_t ddi_,
                                const TcView& view) const {
  std::int32_t property = 0;
  if (ddop_.property(element, ddi_, property)) return property;
  switch (ddi_) {
    case ddi::kTotalArea: return static_cast<std::int32_t>(view.total_area_m2);
    case ddi::kEffectiveTotalTime: return static_cast<std::int32_t>(view.effective_total_time_s);
    case ddi::kActualWorkState: return view.work_state;
    case ddi::kActualWorkingWidth: return static_cast<std::int32_t>(view.working_width_mm);
    case ddi::kSectionControlState: return view.section_control_state;
    case ddi::kActualCondensedWorkState1To16: {
      // Section 1 in bits 0-1; sections the pool does not have are "not installed" (3).
      std::uint32_t packed = 0;
      for (int k = 0; k < kMaxTcSections; ++k) {
        const std::uint32_t s =
            k < ddop_.sections() ? view.sections[static_cast<std::size_t>(k)] & 3u : 3u;
        packed |= s << (2 * k);
      }
      return static_cast<std::int32_t>(packed);
    }
    default: return 0;
  }
}

bool TcClient::send(bus::CanPort& tx, std::uint8_t sa, std::uint32_t pgn, std::uint8_t destination,
                    const Frame& data, core::TimeUs now_us) {
  if (!send_frame(tx, sa, pgn, destination, data)) return false;
  budget_.take(kFrameBits, now_us);
  return true;
}

void TcClient::poll(core::TimeUs now_us, std::uint8_t sa, const TcView& view, bus::CanPort& tx,
                    j1939::TransportProtocol& tp) {
  if (state_ == State::kWaitTc) return;
  if (now_us - last_status_us_ > config_.tc_status_timeout_us) {
    counters_.tc_losses.inc();
    restart(now_us);
    return;
  }
  if (!master_sent_) {
    const Frame8 m = working_set_master_frame();
    master_sent_ = send(tx, sa, kPgnWorkingSetMaster, j1939::kGlobalAddress, m, now_us);
    next_task_us_ = now_us;
    if (!master_sent_) return;  // the TC would NACK anything before it
  }
  if (now_us >= next_task_us_) {
    // Client Task: element and DDI not applicable, then the TC's task state as we know it
    // (bit 0 of its status: a task is running), as AgIsoStack++'s client sends it; reserved 0.
    Frame m = blank_frame(static_cast<std::uint8_t>(0xF0 | kClientTask));
    m[4] = static_cast<std::uint8_t>(tc_status_ & 0x01);
    m[5] = m[6] = m[7] = 0;
    if (send(tx, sa, kPgnProcessData, tc_address_, m, now_us))
      next_task_us_ = now_us + kClientTaskPeriodUs;
  }
  if (version_owed_) {
    Frame m = blank_frame(kVersionMessage);
    m[1] = kVersion;
    m[2] = 0xFF;  // boot time: a client sends 0xFF
    m[3] = kOptionDocumentation;
    m[4] = 0;
    m[5] = 0;  // booms for section control
    m[6] = 0;  // sections for section control
    m[7] = 0;  // position-based control channels
    if (send(tx, sa, kPgnProcessData, tc_address_, m, now_us)) version_owed_ = false;
  }
  if (state_ == State::kConnected) {
    poll_connected(now_us, sa, view, tx);
  } else if (state_ != State::kRefused) {
    poll_step(now_us, sa, tx, tp);
  }
}

void TcClient::poll_step(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx,
                         j1939::TransportProtocol& tp) {
  if (state_ == State::kTransfer) {
    const TransportUpload::Outcome o =
        transfer_.poll(tp, kPgnProcessData, tc_address_, upload_.data(), ddop_.size() + 1, now_us);
    if (o == TransportUpload::Outcome::kDone) enter(State::kTransferResponse, now_us);
    if (o == TransportUpload::Outcome::kFailed && step_.failed(counters_.transfer_failures))
      restart(now_us);
    return;
  }
  const ConnectionStep::Next next = step_.poll(now_us, counters_.step_timeouts);
  // A lost transfer response has no request of its own to send again: start over.
  if (next == ConnectionStep::Next::kStartOver ||
      (next == ConnectionStep::Next::kSendAgain && state_ == State::kTransferResponse)) {
    restart(now_us);
    return;
  }
  if (next == ConnectionStep::Next::kWait) return;
  Frame m = blank_frame(step_of(state_).request);
  if (state_ == State::kStructureLabel)
    std::memcpy(m.data() + 1, ddop_.structure_label().data(), kTcLabelBytes);
  if (state_ == State::kLocalizationLabel)
    std::memcpy(m.data() + 1, ddop_.localization_label().data(), kTcLabelBytes);
  if (state_ == State::kRequestTransfer)
    put32(m.data() + 1, static_cast<std::uint32_t>(ddop_.size()));
  if (state_ == State::kActivate) m[1] = 0xFF;  // activate (0x00 would deactivate)
  if (send(tx, sa, kPgnProcessData, tc_address_, m, now_us)) step_.sent(now_us);
}

bool TcClient::due(Trigger& t, std::int32_t value, core::TimeUs now_us, const TcView& view) const {
  switch (t.kind) {
    case Kind::kTime:
      if (!t.primed) {  // the first interval counts from the command's first poll
        t.primed = true;
        t.last_us = now_us;
        return false;
      }
      return now_us - t.last_us >= static_cast<core::TimeUs>(t.parameter) * 1000;
    case Kind::kDistance:
      if (!t.primed) {
        t.primed = true;
        t.last_distance_mm = view.distance_mm;
        return false;
      }
      return view.distance_mm - t.last_distance_mm >= static_cast<std::uint64_t>(t.parameter);
    case Kind::kMinimum:
    case Kind::kMaximum: {
      // Minimum within threshold: report on going above it; maximum: on going below it
      // (ISO 11783-10; AgIsoStack++'s client has the two the other way round). Once a
      // crossing, again after the value came back.
      const bool past = t.kind == Kind::kMinimum ? value > t.parameter : value < t.parameter;
      if (!past) t.inside = false;
      return past && !t.inside;
    }
    case Kind::kChange: {
      // The first value is sent as the reference; then each change of at least the threshold
      // (0 and 1: every change).
      if (!t.primed) return true;
      const std::int64_t change = static_cast<std::int64_t>(value) - t.last_value;
      const std::int64_t step = std::max<std::int64_t>(t.parameter, 1);
      return change >= step || -change >= step;
    }
  }
  return false;
}

void TcClient::poll_connected(core::TimeUs now_us, std::uint8_t sa, const TcView& view,
                              bus::CanPort& tx) {
  int sent = 0;
  while (answer_count_ > 0 && sent < kMaxValuesPerPoll && budget_.may_send(now_us)) {
    Frame f = answers_[answer_head_];
    if ((f[0] & 0x0F) == kValue) {
      const auto element = static_cast<std::uint16_t>((f[0] >> 4) | (f[1] << 4));
      put32(f.data() + 4, static_cast<std::uint32_t>(value_of(element, u16(f.data() + 2), view)));
    }
    if (!send(tx, sa, kPgnProcessData, tc_address_, f, now_us)) return;
    if ((f[0] & 0x0F) == kValue) {
      counters_.values_sent.inc();
    } else {
      counters_.pdacks_sent.inc();
    }
    answer_head_ = (answer_head_ + 1) % answers_.size();
    --answer_count_;
    ++sent;
  }
  // The triggers, from the cursor on, so that a tight budget serves each in turn.
  const std::size_t start = trigger_cursor_;
  for (std::size_t n = 0; n < kMaxTriggers; ++n) {
    const std::size_t i = (start + n) % kMaxTriggers;
    Trigger& t = triggers_[i];
    if (!t.used) continue;
    const std::int32_t value = value_of(t.element, t.ddi, view);
    if (!due(t, value, now_us, view)) continue;
    if (sent >= kMaxValuesPerPoll || !budget_.may_send(now_us)) {
      counters_.values_deferred.inc();
      continue;
    }
    Frame f = process_data(kValue, t.element, t.ddi);
    put32(f.data() + 4, static_cast<std::uint32_t>(value));
    if (!send(tx, sa, kPgnProcessData, tc_address_, f, now_us)) {
      counters_.values_deferred.inc();
      continue;
    }
    counters_.values_sent.inc();
    ++sent;
    trigger_cursor_ = (i + 1) % kMaxTriggers;
    t.primed = true;
    t.last_value = value;
    t.inside = true;
    // Time: on the interval's grid unless a whole interval behind (a budget stall).
    const core::TimeUs interval = static_cast<core::TimeUs>(t.parameter) * 1000;
    if (t.kind == Kind::kTime)
      t.last_us = now_us - t.last_us >= 2 * interval ? now_us : t.last_us + interval;
    if (t.kind == Kind::kDistance) t.last_distance_mm = view.distance_mm;
  }
}

}  // namespace fg::isobus
