#include "isobus/connection_steps.h"

#include <cstring>

#include "j1939/id.h"

namespace fg::isobus {

Frame8 blank_frame(std::uint8_t first) {
  Frame8 d;
  d.fill(0xFF);
  d[0] = first;
  return d;
}

Frame8 working_set_master_frame() { return blank_frame(1); }

bool send_frame(bus::CanPort& tx, std::uint8_t sa, std::uint32_t pgn, std::uint8_t destination,
                const Frame8& data) {
  j1939::Id id;
  id.priority = pgn == kPgnWorkingSetMaster ? 6 : 5;
  id.pgn = pgn;
  id.source = sa;
  id.destination = destination;
  bus::CanFrame f;
  f.id = j1939::encode_id(id);
  f.extended = true;
  f.len = 8;
  std::memcpy(f.data.data(), data.data(), 8);
  return tx.send(f);
}

void ConnectionStep::begin(bool sends, core::TimeUs now_us) {
  owed_ = sends;
  tries_ = 0;
  sent_us_ = now_us;
}

ConnectionStep::Next ConnectionStep::poll(core::TimeUs now_us, core::Counter& timeouts) {
  if (owed_) return Next::kSend;  // not sent yet (the port was full): no timeout runs
  if (now_us - sent_us_ <= kResponseTimeoutUs) return Next::kWait;
  timeouts.inc();
  if (++tries_ >= kTries) return Next::kStartOver;
  owed_ = true;
  return Next::kSendAgain;
}

void ConnectionStep::sent(core::TimeUs now_us) {
  owed_ = false;
  sent_us_ = now_us;
}

bool ConnectionStep::failed(core::Counter& failures) {
  failures.inc();
  return ++tries_ >= kTries;
}

TransportUpload::Outcome TransportUpload::poll(j1939::TransportProtocol& tp, std::uint32_t pgn,
                                               std::uint8_t destination, const std::uint8_t* data,
                                               std::size_t len, core::TimeUs now_us) {
  if (!handle_.valid()) {
    handle_ = tp.send(pgn, destination, data, len, now_us);
    return Outcome::kUnderWay;
  }
  switch (tp.outcome(handle_)) {
    case j1939::TxOutcome::kInProgress: return Outcome::kUnderWay;
    case j1939::TxOutcome::kDone: handle_ = {}; return Outcome::kDone;
    case j1939::TxOutcome::kAborted:
    case j1939::TxOutcome::kUnknown: break;
  }
  handle_ = {};
  return Outcome::kFailed;
}

}  // namespace fg::isobus
