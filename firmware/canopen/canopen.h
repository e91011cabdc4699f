// CiA 301 numbers the node speaks: COB-ids, NMT states and commands, SDO abort codes, the data
// types of the object dictionary. Header-only, constants.
#pragma once

#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"

namespace fg::canopen {

inline constexpr std::uint32_t kNmtCobId = 0x000;
inline constexpr std::uint32_t kSdoRxBase = 0x600;  ///< client -> server, + node id
inline constexpr std::uint32_t kSdoTxBase = 0x580;  ///< server -> client, + node id
inline constexpr std::uint32_t kHeartbeatBase = 0x700;

/// The NMT state as the heartbeat and the boot-up message carry it.
enum class NmtState : std::uint8_t {
  kBootUp = 0x00,
  kStopped = 0x04,
  kOperational = 0x05,
  kPreOperational = 0x7F,
};

/// NMT command specifiers (frame 0x000: command, node id or 0 = all).
enum class NmtCommand : std::uint8_t {
  kStart = 0x01,
  kStop = 0x02,
  kEnterPreOperational = 0x80,
  kResetNode = 0x81,
  kResetCommunication = 0x82,
};

/// CiA 301 data type indices (the EDS's DataType).
enum class DataType : std::uint16_t {
  kBoolean = 0x0001,
  kUnsigned8 = 0x0005,
  kUnsigned16 = 0x0006,
  kUnsigned32 = 0x0007,
  kInteger32 = 0x0004,
  kReal32 = 0x0008,
  kVisibleString = 0x0009,
  kReal64 = 0x0011,
};

/// Bytes of a fixed-size type; 0 for a string (its length is its value's).
constexpr std::uint8_t type_size(DataType t) {
  switch (t) {
    case DataType::kBoolean:
    case DataType::kUnsigned8: return 1;
    case DataType::kUnsigned16: return 2;
    case DataType::kUnsigned32:
    case DataType::kInteger32:
    case DataType::kReal32: return 4;
    case DataType::kReal64: return 8;
    case DataType::kVisibleString: return 0;
  }
  return 0;
}

/// SDO abort codes (CiA 301 table 22) the server sends.
namespace abort_code {
inline constexpr std::uint32_t kToggleBit = 0x05030000;
inline constexpr std::uint32_t kTimeout = 0x05040000;
inline constexpr std::uint32_t kInvalidCommand = 0x05040001;
inline constexpr std::uint32_t kWriteOnly = 0x06010001;  ///< read of a write-only object
inline constexpr std::uint32_t kReadOnly = 0x06010002;   ///< write to a read-only object
inline constexpr std::uint32_t kNoObject = 0x06020000;
inline constexpr std::uint32_t kLengthMismatch = 0x06070010;
inline constexpr std::uint32_t kLengthTooHigh = 0x06070012;
inline constexpr std::uint32_t kNoSubindex = 0x06090011;
inline constexpr std::uint32_t kInvalidValue = 0x06090030;
inline constexpr std::uint32_t kValueTooHigh = 0x06090031;
inline constexpr std::uint32_t kValueTooLow = 0x06090032;
inline constexpr std::uint32_t kGeneral = 0x08000000;
inline constexpr std::uint32_t kCannotStore = 0x08000020;
inline constexpr std::uint32_t kDeviceState = 0x08000022;
}  // namespace abort_code

/// An 8-byte classic 11-bit frame with id `cob_id`, zero-filled (CiA 301 pads SDOs to 8).
inline bus::CanFrame make_frame(std::uint32_t cob_id, std::uint8_t len) {
  bus::CanFrame f;
  f.id = cob_id;
  f.len = len;
  f.extended = false;
  return f;
}

}  // namespace fg::canopen
