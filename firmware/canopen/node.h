// A CANopen slave node (CiA 301) on one CanPort: the NMT state machine (boot-up, start, stop,
// pre-operational, reset node / communication), the heartbeat producer (1017h) and the SDO
// server over the application's ObjectAccess. The application keeps no volatile communication
// parameters, so both resets restart communication: boot-up again, pre-operational.
//
// Fixed memory, no allocation; every call constant time (the SDO server's, sdo_server.h).
#pragma once

#include <cstdint>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "canopen/canopen.h"
#include "canopen/sdo_server.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::canopen {

class Node {
 public:
  struct Counters {
    core::Counter nmt_commands;  ///< NMT commands for this node (or all)
    core::Counter resets;        ///< reset node / reset communication
    core::Counter heartbeats;    ///< heartbeats sent
    core::Counter tx_failed;     ///< boot-up or heartbeat the port refused
  };

  /// `node_id` 1..127; `heartbeat_ms` 0 = no heartbeat.
  Node(ObjectAccess& objects, bus::CanPort& port, std::uint8_t node_id, std::uint16_t heartbeat_ms,
       core::TimeUs sdo_timeout_us = SdoServer::kDefaultTimeoutUs);

  /// Sends the boot-up message and enters pre-operational; the heartbeat starts from `now_us`.
  void start(core::TimeUs now_us);
  /// Takes a frame that is the node's (NMT, its SDO requests): true when it was. 29-bit frames
  /// are never the node's. Constant time.
  bool on_frame(const bus::CanFrame& frame, core::TimeUs now_us);
  /// Heartbeat when due (a fixed grid; a late poll sends one and re-anchors), SDO timeout.
  void poll(core::TimeUs now_us);

  NmtState state() const { return state_; }
  std::uint8_t node_id() const { return node_id_; }
  std::uint16_t heartbeat_ms() const { return heartbeat_ms_; }
  const Counters& counters() const { return counters_; }
  const SdoServer& sdo() const { return sdo_; }

 private:
  void on_nmt(const bus::CanFrame& frame, core::TimeUs now_us);
  void send_state(NmtState state);

  bus::CanPort& port_;
  SdoServer sdo_;
  std::uint8_t node_id_;
  std::uint16_t heartbeat_ms_;
  NmtState state_ = NmtState::kBootUp;
  core::TimeUs next_heartbeat_us_ = 0;
  Counters counters_;
};

}  // namespace fg::canopen
