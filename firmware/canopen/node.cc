#include "canopen/node.h"

namespace fg::canopen {

Node::Node(ObjectAccess& objects, bus::CanPort& port, std::uint8_t node_id,
           std::uint16_t heartbeat_ms, core::TimeUs sdo_timeout_us)
    : port_(port),
      sdo_(objects, port, sdo_timeout_us),
      node_id_(node_id),
      heartbeat_ms_(heartbeat_ms) {
  sdo_.set_node_id(node_id);
}

void Node::start(core::TimeUs now_us) {
  sdo_.reset();
  send_state(NmtState::kBootUp);
  state_ = NmtState::kPreOperational;
  next_heartbeat_us_ = now_us + core::TimeUs{heartbeat_ms_} * 1000;
}

bool Node::on_frame(const bus::CanFrame& frame, core::TimeUs now_us) {
  if (frame.extended) return false;
  if (frame.id == kNmtCobId) {
    on_nmt(frame, now_us);
    return true;
  }
  if (frame.id != kSdoRxBase + node_id_) return false;
  // CiA 301: no SDO in stopped; the request is dropped unanswered.
  if (state_ != NmtState::kStopped) sdo_.on_request(frame, now_us);
  return true;
}

void Node::poll(core::TimeUs now_us) {
  sdo_.poll(now_us);
  if (heartbeat_ms_ == 0 || now_us < next_heartbeat_us_) return;
  send_state(state_);
  counters_.heartbeats.inc();
  const core::TimeUs period_us = core::TimeUs{heartbeat_ms_} * 1000;
  next_heartbeat_us_ += period_us;
  if (next_heartbeat_us_ <= now_us) next_heartbeat_us_ = now_us + period_us;  // late: re-anchor
}

void Node::on_nmt(const bus::CanFrame& frame, core::TimeUs now_us) {
  if (frame.len != 2 || (frame.data[1] != 0 && frame.data[1] != node_id_)) return;
  counters_.nmt_commands.inc();
  switch (static_cast<NmtCommand>(frame.data[0])) {
    case NmtCommand::kStart: state_ = NmtState::kOperational; break;
    case NmtCommand::kStop:
      sdo_.reset();
      state_ = NmtState::kStopped;
      break;
    case NmtCommand::kEnterPreOperational: state_ = NmtState::kPreOperational; break;
    case NmtCommand::kResetNode:
    case NmtCommand::kResetCommunication:
      counters_.resets.inc();
      start(now_us);
      break;
    default: break;  // not a command: ignored, as CiA 301 asks
  }
}

void Node::send_state(NmtState state) {
  bus::CanFrame f = make_frame(kHeartbeatBase + node_id_, 1);
  f.data[0] = static_cast<std::uint8_t>(state);
  if (!port_.send(f)) counters_.tx_failed.inc();
}

}  // namespace fg::canopen
