#include "app/new_field.h"

#include "proto/messages.h"

namespace fg::app {

NewField::NewField(const StorageSettings& settings, core::TimeUs speed_timeout_us,
                   grid::CoverageMap& coverage, grid::SemanticGrid& local, summary::TileView& view,
                   const PoseStage& pose)
    : max_speed_mps_(settings.new_field_max_speed_mps),
      speed_timeout_us_(speed_timeout_us),
      coverage_(coverage),
      local_(local),
      view_(view),
      pose_(pose) {}

void NewField::attach_store(io::CoverageStore* store) {
  store_ = store;
  if (store != nullptr && !zeros_) {
    const std::size_t n = coverage_.cell_count();
    zeros_.reset(static_cast<std::uint8_t*>(std::calloc(n, 1)));
    // Reading each page once maps it to the zero page now, not in the cycle of a new field
    // (4096 page faults for the largest map: ~80 ms here).
    const volatile std::uint8_t* page = zeros_.get();
    for (std::size_t k = 0; page != nullptr && k < n; k += 4096) static_cast<void>(page[k]);
  }
}

void NewField::owe(j1939::AckControl control, std::uint8_t commander, std::uint16_t value) {
  if (owed_) {
    counters_.answers_lost.inc();
    return;
  }
  answer_ = {control, commander, value};
  owed_ = true;
}

void NewField::on_command(std::uint8_t commander, core::TimeUs now_us) {
  auto refuse = [&](Refusal r) {
    counters_.refused.inc();
    owe(j1939::AckControl::kNack, commander, static_cast<std::uint16_t>(r));
  };
  if (store_ == nullptr || !zeros_) return refuse(Refusal::kNoStorage);
  // During a resync lap the writer's copy lacks the changes an overflow dropped: the archive
  // would too.
  if (waiting_ || store_->new_field_pending() || store_->resync_pending()) {
    return refuse(Refusal::kBusy);
  }
  // A speed older than the filter's timeout is no speed: the machine is not known to move.
  const bool fresh = now_us - pose_.last_speed_us() <= speed_timeout_us_;
  if (fresh && pose_.last_speed_mps() > max_speed_mps_) return refuse(Refusal::kMoving);
  if (store_->faults().storage) return refuse(Refusal::kStorageFailing);
  if (!store_->request_new_field()) return refuse(Refusal::kBusy);  // the ring is full
  // Everything recorded so far went to the store ahead of the marker: the old field's.
  coverage_.load_passes(zeros_.get(), coverage_.cell_count());
  local_.reinitialize();  // its processed layer would fold the old field back into the map
  view_.mark_coverage_dirty();
  counters_.accepted.inc();
  waiting_ = true;
  waiting_for_ = commander;
  failures_at_accept_ = store_->counters().archive_failures;
}

bool NewField::take_answer(Answer& out) {
  if (waiting_ && store_ != nullptr) {
    if (!store_->new_field_pending()) {
      waiting_ = false;
      owe(j1939::AckControl::kAck, waiting_for_,
          static_cast<std::uint16_t>(store_->last_archive_number()));
    } else if (store_->counters().archive_failures != failures_at_accept_) {
      waiting_ = false;  // the store retries on its own; later commands are busy until then
      owe(j1939::AckControl::kNack, waiting_for_,
          static_cast<std::uint16_t>(Refusal::kArchiveFailed));
    }
  }
  if (!owed_) return false;
  out = answer_;
  owed_ = false;
  return true;
}

void NewField::make_frame(const Answer& a, std::uint8_t source, bus::CanFrame& out) {
  j1939::make_ack(a.control, proto::kPgnFieldCommand, a.commander, source, out);
  out.data[1] = proto::kFieldCommandNewField;
  out.data[2] = static_cast<std::uint8_t>(a.value & 0xFFu);
  out.data[3] = static_cast<std::uint8_t>(a.value >> 8);
}

}  // namespace fg::app
