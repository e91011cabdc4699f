#include "canopen/remote_nodes.h"

namespace fg::canopen {

bool PdoMapping::set(const std::uint32_t* entries, int count) {
  if (count < 0 || count > kMaxEntries) return false;
  int bits = 0;
  for (int k = 0; k < count; ++k) {
    const std::uint32_t length = entries[k] & 0xFF;
    if (length != 8 && length != 16 && length != 32) return false;
    bits += static_cast<int>(length);
  }
  if (bits > 64) return false;
  for (int k = 0; k < count; ++k) entries_[static_cast<std::size_t>(k)] = entries[k];
  count_ = count;
  bytes_ = bits / 8;
  return true;
}

int PdoMapping::offset_of(std::uint16_t index, std::uint8_t sub, int& bits) const {
  int offset = 0;
  for (int k = 0; k < count_; ++k) {
    const std::uint32_t e = entries_[static_cast<std::size_t>(k)];
    const int length = static_cast<int>(e & 0xFF);
    if ((e >> 16) == index && ((e >> 8) & 0xFF) == sub) {
      bits = length;
      return offset;
    }
    offset += length / 8;
  }
  return -1;
}

std::int64_t read_signed(const bus::CanFrame& f, int offset, int bits) {
  std::uint64_t v = 0;
  const int n = bits / 8;
  for (int k = n - 1; k >= 0; --k) v = (v << 8) | f.data[static_cast<std::size_t>(offset + k)];
  const std::uint64_t sign = std::uint64_t{1} << (bits - 1);
  return static_cast<std::int64_t>(v ^ sign) - static_cast<std::int64_t>(sign);
}

bool RemoteNodes::add(const NodeConfig& node) {
  if (count_ == kMaxNodes || node.node_id < 1 || node.node_id > 127) return false;
  for (int k = 0; k < count_; ++k) {
    const NodeConfig& c = at(k).config;
    if (c.node_id == node.node_id || c.tpdo_cob_id == node.tpdo_cob_id) return false;
  }
  nodes_[static_cast<std::size_t>(count_++)] = Watched{node};
  return true;
}

void RemoteNodes::start(core::TimeUs now_us) {
  for (int k = 0; k < count_; ++k) {
    Watched& w = nodes_[static_cast<std::size_t>(k)];
    w.heard_us = now_us;
    send_start(w, now_us);
  }
}

RemoteNodes::Frame RemoteNodes::on_frame(const bus::CanFrame& frame, core::TimeUs now_us,
                                         int& node) {
  if (frame.extended) return Frame::kNone;
  for (int k = 0; k < count_; ++k) {
    Watched& w = nodes_[static_cast<std::size_t>(k)];
    if (frame.id == w.config.tpdo_cob_id) {
      node = k;
      counters_.pdos.inc();
      return Frame::kPdo;
    }
    if (frame.id != kHeartbeatBase + w.config.node_id) continue;
    node = k;
    if (frame.len != 1) return Frame::kHeartbeat;  // not a heartbeat: consumed, not believed
    w.heard_us = now_us;
    w.lost = false;
    w.state = static_cast<NmtState>(frame.data[0] & 0x7F);  // bit 7: the toggle of node guarding
    if (w.state == NmtState::kBootUp) {
      counters_.boot_ups.inc();
      send_start(w, now_us);  // booted (again): it waits pre-operational for its master
    } else {
      counters_.heartbeats.inc();
      if (w.state == NmtState::kPreOperational && now_us - w.start_sent_us >= kStartRetryUs) {
        send_start(w, now_us);  // our start was lost, or it was reset: start it again
      }
    }
    return Frame::kHeartbeat;
  }
  return Frame::kNone;
}

void RemoteNodes::poll(core::TimeUs now_us) {
  for (int k = 0; k < count_; ++k) {
    Watched& w = nodes_[static_cast<std::size_t>(k)];
    const core::TimeUs timeout = w.config.heartbeat_timeout_us;
    if (timeout == 0 || w.lost || now_us - w.heard_us <= timeout) continue;
    w.lost = true;
    counters_.heartbeat_losses.inc();
  }
}

bool RemoteNodes::any_lost() const {
  for (int k = 0; k < count_; ++k) {
    if (at(k).lost) return true;
  }
  return false;
}

void RemoteNodes::send_start(Watched& w, core::TimeUs now_us) {
  bus::CanFrame f = make_frame(kNmtCobId, 2);
  f.data[0] = static_cast<std::uint8_t>(NmtCommand::kStart);
  f.data[1] = w.config.node_id;  // never 0 (all): only the nodes we are configured to master
  w.start_sent_us = now_us;
  counters_.nmt_starts.inc();
  if (!port_.send(f)) counters_.tx_failed.inc();
}

}  // namespace fg::canopen
