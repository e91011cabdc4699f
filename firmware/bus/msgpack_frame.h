// python-can 4.6.1 udp_multicast datagram codec, in fixed memory (no heap, no recursion).
//
// The datagram is one msgpack map with string keys (can/interfaces/udp_multicast/utils.py
// pack_message): timestamp (float64), arbitration_id (int), is_extended_id, is_remote_frame,
// is_error_frame (bool), channel (str|nil), dlc (int = payload bytes), data (bin), is_fd,
// bitrate_switch, error_state_indicator (bool).
//
// Encoding writes exactly python-can's eleven keys in python-can's order with msgpack-python's
// smallest-width choices (fixmap, fixstr keys, float64 timestamp, smallest unsigned int, bin8
// data, nil channel), so for the same message the bytes equal python-can's pack_message().
//
// Decoding follows what python-can's receiver (`Message(check=True, **map)`) accepts, made
// stricter where the firmware needs it:
// - keys in any order, any subset; defaults as can.Message: arbitration_id 0, is_extended_id
//   true, flags false, dlc = len(data), data empty;
// - any msgpack int width (fixint, uint8..64, int8..64) for ints; timestamp may be any float
//   or int (the receiver replaces it anyway); channel may be nil, str or int (ignored);
//   data may be bin8/16/32 or nil (empty); the extra can.Message keyword `is_rx` (bool) is
//   accepted and ignored, as python-can does;
// - rejected: truncated input, trailing bytes, non-map top level, non-str keys, unknown or
//   duplicate keys, wrong value types, id out of 11/29-bit range, negative or mismatching dlc,
//   data longer than 64, classic frames over 8 bytes, FD lengths that are not valid FD lengths
//   (python-can would accept e.g. 9 bytes; a CanFrame cannot), bitrate_switch or
//   error_state_indicator without is_fd, remote frames and error frames (CanFrame carries
//   neither). error_state_indicator on an FD frame is accepted and dropped.
#pragma once

#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"

namespace fg::bus {

/// Upper bound of an encoded datagram (python-can's format with 64 data bytes is 220 bytes).
inline constexpr std::size_t kMsgpackFrameMaxSize = 224;

enum class MsgpackError : std::uint8_t {
  kOk = 0,
  kTruncated,      ///< Input ends inside an element.
  kTrailingBytes,  ///< Bytes after the map.
  kNotAMap,        ///< Top level is not a map.
  kBadKey,         ///< A key is not a string.
  kUnknownKey,     ///< A string key can.Message does not take.
  kDuplicateKey,
  kWrongType,      ///< A value of a type the key does not allow.
  kIdOutOfRange,   ///< Negative, or >= 2^29 (extended) / 2^11 (standard).
  kDlcMismatch,    ///< dlc negative or != len(data).
  kDataTooLong,    ///< data longer than 64 bytes.
  kBadLength,      ///< Classic frame over 8 bytes, or not a valid FD length.
  kFlagWithoutFd,  ///< bitrate_switch / error_state_indicator on a classic frame.
  kRemoteFrame,    ///< is_remote_frame true: dropped.
  kErrorFrame,     ///< is_error_frame true: dropped.
};

/// Static name of `e` for logs and test output. Constant time, no allocation.
const char* to_string(MsgpackError e);

/// Encodes `frame` (its timestamp_us is not used; `timestamp_s` is sent as the timestamp) into
/// `out[0..capacity)`. Returns the datagram size, or 0 if `capacity` is too small or the frame
/// is not valid (id out of range, classic len > 8, invalid FD length, brs on a classic frame).
/// Linear in frame.len, no allocation.
std::size_t encode_msgpack_frame(const CanFrame& frame, double timestamp_s, std::uint8_t* out,
                                 std::size_t capacity);

/// Decodes one datagram `in[0..size)` into `out` (timestamp_us set to 0; `sender_timestamp_s`,
/// if not null, receives the sender's timestamp, 0 if absent). Never reads outside `in`.
/// On an error `out` is unspecified. Linear in `size`, no allocation.
MsgpackError decode_msgpack_frame(const std::uint8_t* in, std::size_t size, CanFrame& out,
                                  double* sender_timestamp_s = nullptr);

}  // namespace fg::bus
