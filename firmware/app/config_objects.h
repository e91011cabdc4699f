// The ECU's CANopen object dictionary (docs/canopen.md): every configuration key at its place
// of od_index.h (2000h + section, subindex per key; rw), the communication objects 1000h,
// 1001h, 1003h (the active DM1 faults), 1017h, 1018h (identity), the live figures at 2100h
// (processed area, overlap, cycle statistics; ro) and the write lock at 2F00h. The same
// dictionary writes the EDS (app/eds.h), so the file and the firmware cannot disagree.
//
// Reads are constant time and allocate nothing: configuration values are encoded at
// construction and after each accepted write. A configuration write is refused (0x08000022)
// while locked or moving and range-checked against its schema row in the cycle, without
// allocation; then its bytes go to the writer thread, which converts them, has the ConfigFile
// validate the whole configuration and persist it (allocation and file I/O, off the cycle),
// and encodes the new values; write_result() takes them over by swaps in the cycle. One write
// at a time. Every write takes effect at the next start (2F00h sub 3: restart required).
#pragma once

#include <array>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "app/config.h"
#include "app/config/schema.h"
#include "app/config_file.h"
#include "app/daemon_counters.h"
#include "app/faults.h"
#include "app/pose_stage.h"
#include "canopen/canopen.h"
#include "canopen/sdo_server.h"
#include "core/clock.h"
#include "grid/coverage_map.h"
#include "j1939/diagnostics.h"

namespace fg::app {

class ConfigObjects final : public canopen::ObjectAccess {
 public:
  /// 2F00h sub 1: the value that unlocks configuration writes, "open" in ASCII (bytes 6F 70 65
  /// 6E), as CiA 301 signs 1010h with "save".
  static constexpr std::uint32_t kUnlockKey = 0x6E65706F;
  static constexpr std::uint32_t kProductCode = 0x46470001;  ///< "FG", product 1
  static constexpr std::uint32_t kVendorId = 0;  ///< no CiA vendor id assigned (docs/canopen.md)
  static constexpr std::uint16_t kLiveIndex = 0x2100;
  static constexpr std::uint16_t kAccessIndex = 0x2F00;
  static constexpr std::size_t kErrorFieldLength = static_cast<std::size_t>(Fault::kCount);

  /// What the live objects read; all outlive the dictionary.
  struct Live {
    const grid::CoverageMap& coverage;
    const j1939::FaultTable& faults;
    const DaemonCounters& counters;
    const PoseStage& pose;
    const StageStats& cycle;
  };

  enum class Access : std::uint8_t { kRo, kRw, kWo };
  enum class Source : std::uint8_t {
    kConfig,
    kConst,
    kErrorRegister,
    kErrorCount,
    kErrorField,
    kProcessedArea,
    kOverlapArea,
    kCycleLast,
    kCycleMax,
    kCycleMean,
    kCycles,
    kOverruns,
    kRoll,
    kPitch,
    kUnlockKey,
    kUnlockRemaining,
    kRestartRequired,
    kWritesAccepted,
    kWritesRefused,
  };

  /// One subindex.
  struct Object {
    std::uint8_t sub = 0;
    canopen::DataType type = canopen::DataType::kUnsigned8;
    Access access = Access::kRo;
    Source source = Source::kConst;
    std::string name;                          ///< the EDS ParameterName
    std::string unit;                          ///< the EDS Unit (the key's unit)
    std::string description;                   ///< the EDS Description
    const schema::Row<Config>* row = nullptr;  ///< kConfig: its key
    std::string value;                         ///< kConfig, kConst: the encoded value
    bool limits = false;                       ///< numbers of a key: LowLimit / HighLimit
    double low = 0, high = 0;
  };
  /// One index: a VAR (7, its sub 0), an ARRAY (8) or a RECORD (9, sub 0 = highest sub).
  struct Entry {
    std::uint16_t index = 0;
    std::uint8_t object_type = 7;
    std::string name;
    std::vector<Object> subs;  ///< by subindex
  };

  /// `config`: the configuration the file holds (and the daemon runs). `live` null: no live
  /// figures (the EDS generator; they read 0).
  ConfigObjects(const Config& config, const Live* live);
  /// Waits for a write in progress, stops the writer thread.
  ~ConfigObjects() override;
  ConfigObjects(const ConfigObjects&) = delete;
  ConfigObjects& operator=(const ConfigObjects&) = delete;

  /// The file accepted writes go to (null: every configuration write is refused 0x08000020);
  /// starts the writer thread. Start-up use, never while a write is pending.
  void attach_file(ConfigFile* file);
  /// The time reads and writes see (the cycle's), before the frame is handed over.
  void set_now(core::TimeUs now_us) { now_us_ = now_us; }

  std::uint32_t read(std::uint16_t index, std::uint8_t sub, std::uint8_t* out, std::size_t capacity,
                     std::size_t& len) override;
  std::size_t fixed_size(std::uint16_t index, std::uint8_t sub) override;
  std::uint32_t check_write(std::uint16_t index, std::uint8_t sub, std::size_t size) override;
  /// A configuration write answers kWritePending: the writer thread has it.
  std::uint32_t write(std::uint16_t index, std::uint8_t sub, const std::uint8_t* data,
                      std::size_t len) override;
  /// Takes over a finished write (swaps, no allocation) and returns its outcome: 0 accepted,
  /// an abort code, kWritePending while the writer works. The daemon calls it every cycle, so
  /// a write whose transfer an NMT reset dropped still lands. Constant time.
  std::uint32_t write_result() override;

  /// In index order. Start-up use (the EDS).
  const std::vector<Entry>& entries() const { return entries_; }
  /// The configuration in the file (the daemon's until the first accepted write).
  const Config& stored() const { return stored_; }
  bool restart_required() const { return restart_required_; }
  bool unlocked() const { return unlocked_until_us_ > now_us_; }
  std::uint32_t writes_accepted() const { return writes_accepted_; }
  std::uint32_t writes_refused() const { return writes_refused_; }

 private:
  const Object* find(std::uint16_t index, std::uint8_t sub, std::uint32_t& code) const;
  /// Every configuration object's value in `c`, in the dictionary's order (allocates).
  std::vector<std::string> encode(const Config& c) const;
  /// `values` (encode's order) into the objects, by swaps.
  void take_values(std::vector<std::string>& values);
  std::uint32_t write_config(const Object& o, const std::uint8_t* data, std::size_t len);
  /// A number's range from its row (NaN invalid); 0 for the other types. No allocation.
  std::uint32_t check_number(const Object& o, const std::uint8_t* data) const;
  /// The writer thread: the value converted, validated whole and persisted into job_stored_ /
  /// job_values_; 0 or the abort code.
  std::uint32_t store(const Object& o, const std::uint8_t* data, std::size_t len);
  void run_writer();
  std::uint32_t refuse(std::uint32_t code) {
    ++writes_refused_;
    return code;
  }
  bool moving() const;

  Config stored_;
  const Live* live_;
  std::uint8_t node_id_;  ///< the running node's, for the write log
  // The running configuration's limits (a written one runs only after the restart).
  core::TimeUs unlock_timeout_us_;
  core::TimeUs speed_timeout_us_;
  double write_max_speed_mps_;
  ConfigFile* file_ = nullptr;
  std::vector<Entry> entries_;
  core::TimeUs now_us_ = 0;
  core::TimeUs unlocked_until_us_ = 0;
  bool restart_required_ = false;
  std::uint32_t writes_accepted_ = 0;
  std::uint32_t writes_refused_ = 0;

  // The one write in flight. kRequested: the writer owns the job_ members; kDone: the cycle
  // does (write_result). job_ changes under mutex_, which neither side holds for long.
  enum class Job : std::uint8_t { kIdle, kRequested, kDone };
  Job job_ = Job::kIdle;
  const Object* job_object_ = nullptr;
  std::array<std::uint8_t, canopen::SdoServer::kMaxValueBytes> job_bytes_{};
  std::size_t job_len_ = 0;
  std::uint32_t job_code_ = 0;
  Config job_stored_;
  std::vector<std::string> job_values_;
  std::uint32_t outcome_ = 0;  ///< the last write's, until the next one starts
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;
  std::thread writer_;  ///< last: started after every member it uses
};

/// The product version ("0.1.0", the project's).
const char* product_version();
/// 1018h sub 3 from the product version: major << 16 | minor << 8 | patch.
std::uint32_t revision_number();

}  // namespace fg::app
