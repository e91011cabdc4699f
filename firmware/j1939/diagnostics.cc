#include "j1939/diagnostics.h"

#include "j1939/id.h"

namespace fg::j1939 {

std::size_t FaultTable::register_fault(const Dtc& dtc, std::uint8_t lamps) {
  if (size_ >= kCapacity || dtc.spn > kSpnMax || dtc.fmi > kFmiMax) {
    counters_.refused.inc();
    return kInvalid;
  }
  faults_[size_] = Fault{dtc, lamps, false, 0, 0, 0};
  return size_++;
}

bool FaultTable::set_spn(std::size_t index, std::uint32_t spn) {
  if (index >= size_) {
    counters_.bad_index.inc();
    return false;
  }
  if (spn > kSpnMax) {
    counters_.refused.inc();
    return false;
  }
  Fault& f = faults_[index];
  if (f.dtc.spn == spn) return true;
  f.dtc.spn = spn;
  if (f.active) changed_ = true;
  if (!f.active && f.previous > 0) previous_changed_ = true;
  return true;
}

bool FaultTable::load_previous(std::size_t index, std::uint8_t occurrences) {
  if (index >= size_) {
    counters_.bad_index.inc();
    return false;
  }
  faults_[index].previous = occurrences < kOccurrenceMax ? occurrences : kOccurrenceMax;
  return true;
}

std::size_t FaultTable::clear_previous() {
  std::size_t cleared = 0;
  for (std::size_t i = 0; i < size_; ++i) {
    Fault& f = faults_[i];
    if (!f.active && f.previous > 0) ++cleared;
    if (f.previous > 0) previous_changed_ = true;
    f.previous = 0;
    if (!f.active) f.occurrences = 0;
  }
  return cleared;
}

bool FaultTable::set_active(std::size_t index, bool active, core::TimeUs now_us) {
  if (index >= size_) {
    counters_.bad_index.inc();
    return false;
  }
  Fault& f = faults_[index];
  if (f.active == active) return false;
  f.active = active;
  if (active) {
    ++active_count_;
    if (f.occurrences < kOccurrenceMax) ++f.occurrences;
    f.activated_us = now_us;
    counters_.activations.inc();
  } else {
    --active_count_;
    if (f.previous < kOccurrenceMax) ++f.previous;  // now previously active (J1939-73)
    previous_changed_ = true;
  }
  changed_ = true;
  return true;
}

std::uint8_t FaultTable::lamps() const {
  std::uint8_t lit = 0;
  for (std::size_t i = 0; i < size_; ++i) {
    if (faults_[i].active) lit = static_cast<std::uint8_t>(lit | faults_[i].lamps);
  }
  return lit;
}

template <typename Pick, typename Count>
void FaultTable::encode_list(std::uint8_t lamp_byte, Pick pick, Count count,
                             Dm1Payload& out) const {
  out.data.fill(0xFF);
  out.data[0] = lamp_byte;
  out.data[1] = 0xFF;
  std::size_t n = 0;
  for (std::size_t i = 0; i < size_; ++i) {
    if (!pick(faults_[i])) continue;
    encode_dtc(faults_[i].dtc, count(faults_[i]), &out.data[2 + 4 * n]);
    ++n;
  }
  out.dtc_count = n;
  if (n == 0) {
    // J1939-73: "no active DTC" is SPN 0, FMI 0, count 0 in the DTC field.
    for (std::size_t b = 2; b < 6; ++b) out.data[b] = 0;
    out.len = 8;
  } else {
    out.len = n == 1 ? 8 : 2 + 4 * n;
  }
}

void FaultTable::encode(Dm1Payload& out) const {
  encode_list(
      dm1_lamp_byte(lamps()), [](const Fault& f) { return f.active; },
      [](const Fault& f) { return f.occurrences; }, out);
}

void FaultTable::encode_previous(Dm1Payload& out) const {
  encode_list(
      0x00, [](const Fault& f) { return !f.active && f.previous > 0; },
      [](const Fault& f) { return f.previous; }, out);
}

namespace {
bool make_dm_frame(std::uint32_t pgn, const Dm1Payload& payload, std::uint8_t source,
                   bus::CanFrame& out) {
  if (payload.needs_transport()) return false;
  out = bus::CanFrame{};
  out.id = encode_id({kDm1Priority, pgn, source, kGlobalAddress});
  out.len = bus::kClassicMaxLen;
  out.data.fill(0xFF);
  for (std::size_t i = 0; i < payload.len; ++i) out.data[i] = payload.data[i];
  return true;
}
}  // namespace

bool make_dm1_frame(const Dm1Payload& payload, std::uint8_t source, bus::CanFrame& out) {
  return make_dm_frame(kPgnDm1, payload, source, out);
}

bool make_dm2_frame(const Dm1Payload& payload, std::uint8_t source, bus::CanFrame& out) {
  return make_dm_frame(kPgnDm2, payload, source, out);
}

bool DmScheduler::due(core::TimeUs now_us, bool active_set_changed) {
  if (active_set_changed) change_pending_ = true;
  if (!started_) {
    started_ = true;
    change_pending_ = false;
    last_us_ = now_us;
    next_periodic_us_ = now_us + kPeriodUs;
    return true;
  }
  // Nothing goes out sooner than kMinGapUs after the previous DM1, periodic or not.
  if (now_us < last_us_ + kMinGapUs) return false;
  const bool periodic = now_us >= next_periodic_us_;
  if (!periodic && !change_pending_) return false;
  if (periodic && now_us < next_periodic_us_ + kPeriodUs) {
    next_periodic_us_ += kPeriodUs;  // stay on the grid
  } else {
    next_periodic_us_ = now_us + kPeriodUs;  // change-triggered, or a whole period late
  }
  change_pending_ = false;
  last_us_ = now_us;
  return true;
}

}  // namespace fg::j1939
