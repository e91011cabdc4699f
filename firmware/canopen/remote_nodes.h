// The ECU as NMT master of the sensor nodes it is configured to use (CiA 301 NMT master and
// heartbeat consumer, the part a sensor bus needs): each node is sent NMT start at start-up
// (it may have booted before us), on its boot-up and on a heartbeat that says it is
// pre-operational (at most once per kStartRetryUs); its heartbeat is consumed, a silence longer
// than its timeout is a loss until the next heartbeat; its TPDO is recognised by COB-id and
// handed back for the caller to decode through the node's PdoMapping. No SDO client and no
// PDO configuration of the sensor: the mapping is the configuration's, copied from the
// sensor's EDS (docs/canopen.md, "CANopen sensors").
//
// Fixed memory (kMaxNodes), constant time per frame (a scan of at most kMaxNodes nodes).
#pragma once

#include <array>
#include <cstdint>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "canopen/canopen.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::canopen {

inline constexpr std::uint32_t kTpdo1Base = 0x180;  ///< TPDO1 COB-id = 180h + node id

/// One TPDO's mapping as the sensor's EDS lists it (1A00h.. sub 1..n): each entry index << 16
/// | subindex << 8 | length in bits, the objects packed in order from byte 0, little-endian.
class PdoMapping {
 public:
  static constexpr int kMaxEntries = 8;  ///< 64 bits: at most 8 byte-sized objects

  /// False (and the mapping unchanged) when there are more than kMaxEntries entries, an entry's
  /// length is not 8, 16 or 32 bits, or they add up to more than 64 bits.
  bool set(const std::uint32_t* entries, int count);
  /// Byte offset of object index:sub in the PDO and its length in bits; -1 when not mapped.
  int offset_of(std::uint16_t index, std::uint8_t sub, int& bits) const;
  /// Bytes the PDO carries: a shorter one lacks a mapped object.
  int bytes() const { return bytes_; }
  int count() const { return count_; }

 private:
  std::array<std::uint32_t, kMaxEntries> entries_{};
  int count_ = 0;
  int bytes_ = 0;
};

/// A mapped value `bits` long (8, 16, 32) at byte `offset`, little-endian, sign-extended.
std::int64_t read_signed(const bus::CanFrame& f, int offset, int bits);

class RemoteNodes {
 public:
  static constexpr int kMaxNodes = 8;
  /// NMT start sent again to a node still pre-operational at most this often.
  static constexpr core::TimeUs kStartRetryUs = 1'000'000;

  struct NodeConfig {
    std::uint8_t node_id = 0;               ///< 1..127
    std::uint32_t tpdo_cob_id = 0;          ///< the 11-bit COB-id of the TPDO the ECU takes
    core::TimeUs heartbeat_timeout_us = 0;  ///< 0: the heartbeat is not watched
  };
  struct Counters {
    core::Counter nmt_starts;        ///< NMT start commands sent
    core::Counter boot_ups;          ///< boot-up messages of watched nodes
    core::Counter heartbeats;        ///< heartbeats of watched nodes
    core::Counter pdos;              ///< TPDOs of watched nodes handed back
    core::Counter heartbeat_losses;  ///< a watched node fell silent past its timeout
    core::Counter tx_failed;         ///< NMT commands the port refused
  };
  enum class Frame : std::uint8_t {
    kNone,       ///< not a watched node's
    kHeartbeat,  ///< its heartbeat or boot-up, consumed here
    kPdo,        ///< its TPDO: the caller decodes it
  };

  explicit RemoteNodes(bus::CanPort& port) : port_(port) {}

  /// Start-up: false when kMaxNodes are watched, the id is not 1..127 or is watched already,
  /// or the COB-id is another node's.
  bool add(const NodeConfig& node);
  /// NMT start to every node; the heartbeat timeouts run from `now_us`.
  void start(core::TimeUs now_us);
  /// What the frame is to the watched nodes; `node` the index (add() order) for kHeartbeat and
  /// kPdo. 29-bit frames are never theirs. Constant time.
  Frame on_frame(const bus::CanFrame& frame, core::TimeUs now_us, int& node);
  /// Heartbeat timeouts.
  void poll(core::TimeUs now_us);

  int count() const { return count_; }
  const NodeConfig& config(int node) const { return at(node).config; }
  /// The node's state from its latest heartbeat (kBootUp until one arrived).
  NmtState state(int node) const { return at(node).state; }
  /// Silent past its heartbeat timeout (since start or its latest heartbeat).
  bool lost(int node) const { return at(node).lost; }
  bool any_lost() const;
  const Counters& counters() const { return counters_; }

 private:
  struct Watched {
    NodeConfig config;
    NmtState state = NmtState::kBootUp;
    bool lost = false;
    core::TimeUs heard_us = 0;  ///< latest heartbeat, or start
    core::TimeUs start_sent_us = 0;
  };
  const Watched& at(int node) const { return nodes_[static_cast<std::size_t>(node)]; }
  void send_start(Watched& w, core::TimeUs now_us);

  bus::CanPort& port_;
  std::array<Watched, kMaxNodes> nodes_{};
  int count_ = 0;
  Counters counters_;
};

}  // namespace fg::canopen
