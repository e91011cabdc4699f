#include "app/anchor_gate.h"

namespace fg::app {

AnchorGate::AnchorGate(const Config& config)
    : config_(config), epoch_anchored_(config.frame == Frame::kOdom) {}

void AnchorGate::push(const Entry& e) {
  if (size_ == kCapacity) {  // commit() keeps headroom, so only a caller skipping it gets here
    Entry& oldest = at(0);
    if (oldest.resolution == Resolution::kPending) --pending_;
    counters_.dropped.inc();
    dropped_m2_ += oldest.swept_m2;
    head_ = (head_ + 1) % kCapacity;
    --size_;
  }
  entries_[(head_ + size_) % kCapacity] = e;
  ++size_;
}

void AnchorGate::resolve_pending(Resolution r, const pose::Transform2& fixed) {
  for (std::size_t k = size_ - pending_; k < size_; ++k) {
    Entry& e = at(k);
    e.resolution = r;
    e.fixed = fixed;
  }
  pending_ = 0;
  held_m2_ = 0.0;
}

void AnchorGate::on_step(const pose::Pose2& odom, std::uint16_t sections, double swept_m2,
                         core::TimeUs t_us) {
  Entry e;
  e.odom = odom;
  e.swept_m2 = swept_m2;
  e.sections = sections;
  // A step may go on at once only behind nothing held (order) in an anchored epoch.
  if (anchored(t_us) && pending_ == 0) {
    e.resolution = Resolution::kLive;
  } else {
    e.resolution = Resolution::kPending;
    ++pending_;
    held_m2_ += swept_m2;
    counters_.held.inc();
  }
  push(e);
  last_was_break_ = false;
}

void AnchorGate::on_break(const pose::Transform2& live, bool live_valid) {
  if (last_was_break_) return;
  last_was_break_ = true;
  // The held steps of the epoch that ends: placed with its transform if it was anchored, else
  // their frame is unknown for good.
  if (pending_ > 0) {
    const bool placeable = config_.frame == Frame::kOdom || (epoch_anchored_ && live_valid);
    resolve_pending(placeable ? Resolution::kFixed : Resolution::kDrop,
                    config_.frame == Frame::kOdom ? pose::Transform2{} : live);
  }
  Entry e;
  e.is_break = true;
  e.resolution = Resolution::kLive;
  push(e);
  counters_.breaks.inc();
  if (config_.frame == Frame::kMap) {
    epoch_anchored_ = false;
    gated_ = false;
  }
}

void AnchorGate::on_fix_accepted() {
  if (config_.frame == Frame::kOdom) return;
  epoch_anchored_ = true;
  gated_ = false;
  if (pending_ > 0) resolve_pending(Resolution::kLive, pose::Transform2{});
}

void AnchorGate::on_fix_gated(core::TimeUs t_us) {
  if (config_.frame != Frame::kMap) return;
  gated_ = true;
  gated_us_ = t_us;
}

}  // namespace fg::app
