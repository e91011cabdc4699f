// The SDO server (CiA 301 §7.2.4): expedited and segmented upload and download with toggle
// checks, the abort protocol and a timeout, over an ObjectAccess the application implements.
// Block transfer is refused (0x05040001): the dictionary's values are at most kMaxValueBytes,
// mostly 1-8 bytes, so a block's saving (one confirmation per block instead of per segment)
// does not pay for its state machine (docs/canopen.md).
//
// Fixed memory (one value buffer), no allocation. Cost per frame: constant, except that the
// initiate of an upload copies the value (<= kMaxValueBytes) and a download's last frame hands
// it to ObjectAccess::write (whose cost is the application's). A write the application
// finishes later (kWritePending) is answered from poll() once write_result() has its code;
// meanwhile every request is refused with 0x08000022, the transfer kept.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "canopen/canopen.h"
#include "core/clock.h"
#include "core/counter.h"

namespace fg::canopen {

/// What the server reads and writes; every call returns 0 or a CiA 301 abort code.
class ObjectAccess {
 public:
  /// write() took the value and finishes later: write_result() tells when (no abort code has
  /// this value).
  static constexpr std::uint32_t kWritePending = 0xFFFFFFFF;

  virtual ~ObjectAccess() = default;
  /// The value of (index, sub) into out[0 .. capacity), its length in `len`.
  virtual std::uint32_t read(std::uint16_t index, std::uint8_t sub, std::uint8_t* out,
                             std::size_t capacity, std::size_t& len) = 0;
  /// May (index, sub) be written with `size` bytes (0: the client did not say)? Asked at the
  /// initiate, so a segmented download of a read-only object is refused before its data.
  virtual std::uint32_t check_write(std::uint16_t index, std::uint8_t sub, std::size_t size) = 0;
  /// The length of (index, sub)'s value when its type fixes one, else (a string, no such
  /// object) 0: an expedited download that does not say its size carries that many bytes
  /// (CiA 301: the data set size is then the object's).
  virtual std::size_t fixed_size(std::uint16_t /*index*/, std::uint8_t /*sub*/) { return 0; }
  /// The whole downloaded value; nothing may change when it returns an abort code. May return
  /// kWritePending: the data were copied, the outcome comes from write_result().
  virtual std::uint32_t write(std::uint16_t index, std::uint8_t sub, const std::uint8_t* data,
                              std::size_t len) = 0;
  /// The outcome of the pending write: kWritePending while it runs, then 0 or its abort code.
  /// Constant time.
  virtual std::uint32_t write_result() { return 0; }
};

class SdoServer {
 public:
  static constexpr std::size_t kMaxValueBytes = 1024;
  static constexpr core::TimeUs kDefaultTimeoutUs = 1'000'000;

  struct Counters {
    core::Counter requests;      ///< frames on the server's request COB-id
    core::Counter aborts_sent;   ///< transfers the server aborted (timeouts included)
    core::Counter aborts_taken;  ///< transfers the client aborted
    core::Counter timeouts;      ///< segmented transfers silent longer than the timeout
    core::Counter tx_failed;     ///< responses the port refused
  };

  SdoServer(ObjectAccess& objects, bus::CanPort& port, core::TimeUs timeout_us = kDefaultTimeoutUs)
      : objects_(objects), port_(port), timeout_us_(timeout_us) {}

  void set_node_id(std::uint8_t node_id) { node_id_ = node_id; }
  /// One frame on 0x600 + node id. Constant time (see the header comment).
  void on_request(const bus::CanFrame& frame, core::TimeUs now_us);
  /// Aborts (0x05040000) a segmented transfer the client left silent for the timeout; answers a
  /// pending write once it finished. Constant time.
  void poll(core::TimeUs now_us);
  /// Forgets a transfer in progress without a word (NMT reset or stop).
  void reset() { state_ = State::kIdle; }
  bool busy() const { return state_ != State::kIdle; }
  const Counters& counters() const { return counters_; }

 private:
  enum class State : std::uint8_t { kIdle, kDownloading, kUploading, kWriting };

  void initiate_download(const bus::CanFrame& f);
  void download_segment(const bus::CanFrame& f);
  void initiate_upload(const bus::CanFrame& f);
  void upload_segment(const bus::CanFrame& f);
  /// The value is complete: write it; answer with `response` now, or once the write finished.
  void finish_download(const std::uint8_t* data, std::size_t len, std::uint8_t response);
  /// Sends the abort for the current (index, sub) and ends the transfer.
  void abort(std::uint32_t code);
  void respond(std::uint8_t command, const std::uint8_t* data, std::size_t len);

  ObjectAccess& objects_;
  bus::CanPort& port_;
  core::TimeUs timeout_us_;
  std::uint8_t node_id_ = 1;
  State state_ = State::kIdle;
  std::uint16_t index_ = 0;
  std::uint8_t sub_ = 0;
  std::uint8_t toggle_ = 0;    ///< the toggle bit the next segment must carry (0x00 / 0x10)
  std::uint8_t response_ = 0;  ///< kWriting: the answer owed once the write succeeded
  bool client_gone_ = false;   ///< kWriting: the client aborted; the outcome gets no answer
  std::size_t size_ = 0;       ///< download: the indicated size (0: none); upload: the value's
  std::size_t offset_ = 0;     ///< bytes received / sent so far
  core::TimeUs last_us_ = 0;   ///< the transfer's last request
  std::array<std::uint8_t, kMaxValueBytes> buffer_{};
  Counters counters_;
};

}  // namespace fg::canopen
