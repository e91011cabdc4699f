// What the ISOBUS working-set clients share (VtClient, ISO 11783-6; TcClient, ISO 11783-10):
// their 8-byte frames and the Working Set Master message; the connection steps: a step sends
// its request when owed, waits kResponseTimeoutUs for the
// response, asks again, and after kTries tries the connection starts over; a step that uploads
// a pool drives one TP / ETP transfer to its outcome. What a step sends and which response
// advances it stay in the client (docs/isobus-vt.md, docs/isobus-tc.md).
//
// Fixed memory, no allocation; constant time, but for the transport's send() copying the pool.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_port.h"
#include "core/clock.h"
#include "core/counter.h"
#include "j1939/transport.h"

namespace fg::isobus {

/// Working Set Master (ISO 11783-7): the working set's members, sent to all before anything
/// else (a VT or TC knows no client before it).
inline constexpr std::uint32_t kPgnWorkingSetMaster = 0xFE0D;

using Frame8 = std::array<std::uint8_t, 8>;
/// 8 bytes of 0xFF (not used, ISO 11783) with byte 0 `first`: the function or command.
Frame8 blank_frame(std::uint8_t first);
/// The Working Set Master message: one member, ourselves.
Frame8 working_set_master_frame();
/// Sends `data` as PGN `pgn` from `sa` to `destination`, priority 6 for the Working Set
/// Master and 5 for the rest (ISO 11783-6 / -10); false when the port is full.
bool send_frame(bus::CanPort& tx, std::uint8_t sa, std::uint32_t pgn, std::uint8_t destination,
                const Frame8& data);

/// One connection step's request / response bookkeeping (owed, sent, tries, timeout).
class ConnectionStep {
 public:
  static constexpr core::TimeUs kResponseTimeoutUs = 2'000'000;
  static constexpr int kTries = 3;

  /// What the step's poll owes.
  enum class Next : std::uint8_t {
    kWait,       ///< the response is awaited (or the step has no request)
    kSend,       ///< the request is owed: send it, then sent()
    kSendAgain,  ///< the response did not come: the request is owed again (kSend otherwise)
    kStartOver,  ///< kTries tries without the response: the connection starts over
  };

  /// A new step: its request owed now when it `sends` one, the response awaited otherwise.
  void begin(bool sends, core::TimeUs now_us);
  /// The request to send or the response to keep waiting for; a response missing
  /// kResponseTimeoutUs after the request (or begin()) is counted in `timeouts`.
  Next poll(core::TimeUs now_us, core::Counter& timeouts);
  /// The request went out at `now_us`: its response is awaited from then.
  void sent(core::TimeUs now_us);
  /// A try that failed otherwise (an aborted upload), counted in `failures`: true when it was
  /// the last of kTries and the connection starts over.
  bool failed(core::Counter& failures);
  /// The request has gone (or there is none): a response now is the one awaited.
  bool awaiting() const { return !owed_; }

 private:
  core::TimeUs sent_us_ = 0;
  bool owed_ = false;
  int tries_ = 0;
};

/// One pool upload by the J1939 transport (TP up to 1785 bytes, ETP beyond), from its send()
/// to its outcome.
class TransportUpload {
 public:
  enum class Outcome : std::uint8_t {
    kUnderWay,  ///< sending, or the transport refused to start (busy): poll again
    kDone,
    kFailed,  ///< aborted, or the transport no longer knows it: poll again to send it anew
  };

  /// Starts the transfer of `len` bytes to `destination` when none is under way (nothing more
  /// this poll), or reports the one under way. `data` is copied by the transport.
  Outcome poll(j1939::TransportProtocol& tp, std::uint32_t pgn, std::uint8_t destination,
               const std::uint8_t* data, std::size_t len, core::TimeUs now_us);
  /// A transfer was started and has not yet reported its outcome here.
  bool started() const { return handle_.valid(); }
  /// Lets go of the transfer (its receiver answered already, or the connection was lost): the
  /// transport ends it on its own.
  void forget() { handle_ = {}; }

 private:
  j1939::TxHandle handle_{};
};

}  // namespace fg::isobus
