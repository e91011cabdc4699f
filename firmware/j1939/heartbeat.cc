#include "j1939/heartbeat.h"

#include "j1939/id.h"

namespace fg::j1939 {

bool Heartbeat::due(core::TimeUs now_us, std::uint8_t source, bus::CanFrame& out) {
  if (next_us_ != 0 && now_us < next_us_) return false;
  // Keep the 100 ms grid unless we fell more than a whole period behind (then re-anchor).
  next_us_ = (next_us_ == 0 || now_us >= next_us_ + kHeartbeatPeriodUs)
                 ? now_us + kHeartbeatPeriodUs
                 : next_us_ + kHeartbeatPeriodUs;
  out = bus::CanFrame{};
  out.id = encode_id({3, kPgnHeartbeat, source, kGlobalAddress});
  out.len = 8;
  out.data.fill(0xFF);
  out.data[0] = sequence_;
  sequence_ = sequence_ >= 250 ? 0 : static_cast<std::uint8_t>(sequence_ + 1);
  return true;
}

}  // namespace fg::j1939
