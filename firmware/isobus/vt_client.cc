#include "isobus/vt_client.h"

#include <algorithm>
#include <cstring>

#include "io/crc32.h"
#include "j1939/id.h"

namespace fg::isobus {
namespace {

// ISO 11783-6 function codes (byte 0 of 0xE600 / 0xE700).
constexpr std::uint8_t kSoftKeyActivation = 0x00;
constexpr std::uint8_t kButtonActivation = 0x01;
constexpr std::uint8_t kPointingEvent = 0x02;
constexpr std::uint8_t kVtChangeActiveMask = 0x06;
constexpr std::uint8_t kVtUserLayoutHideShow = 0x09;
constexpr std::uint8_t kObjectPoolTransfer = 0x11;
constexpr std::uint8_t kEndOfObjectPool = 0x12;
constexpr std::uint8_t kChangeNumericValue = 0xA8;
constexpr std::uint8_t kChangeActiveMask = 0xAD;
constexpr std::uint8_t kChangeAttribute = 0xAF;
constexpr std::uint8_t kChangeStringValue = 0xB3;
constexpr std::uint8_t kGetMemory = 0xC0;
constexpr std::uint8_t kGetNumberOfSoftKeys = 0xC2;
constexpr std::uint8_t kGetTextFontData = 0xC3;
constexpr std::uint8_t kGetHardware = 0xC7;
constexpr std::uint8_t kStoreVersion = 0xD0;
constexpr std::uint8_t kLoadVersion = 0xD1;
constexpr std::uint8_t kGetVersions = 0xDF;
constexpr std::uint8_t kGetVersionsResponse = 0xE0;
constexpr std::uint8_t kVtStatus = 0xFE;
constexpr std::uint8_t kWorkingSetMaintenance = 0xFF;
constexpr std::uint8_t kFillAttributesAid = 5;  ///< Output Rectangle's fill attributes
constexpr std::uint32_t kFrameBits = 160;       ///< worst-case 8-byte extended frame

std::uint16_t u16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}
std::uint32_t u32(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}
void put16(std::uint8_t* p, std::uint32_t v) {
  p[0] = static_cast<std::uint8_t>(v & 0xFF);
  p[1] = static_cast<std::uint8_t>((v >> 8) & 0xFF);
}
void put32(std::uint8_t* p, std::uint32_t v) {
  put16(p, v & 0xFFFF);
  put16(p + 2, v >> 16);
}
char shown_char(char c) { return c == 0 ? ' ' : c; }

/// The request a connection step sends (its response has the same function code, except
/// Get Versions: 0xE0).
std::uint8_t step_function(VtClient::State s) {
  switch (s) {
    case VtClient::State::kGetMemory: return kGetMemory;
    case VtClient::State::kGetSoftKeys: return kGetNumberOfSoftKeys;
    case VtClient::State::kGetFonts: return kGetTextFontData;
    case VtClient::State::kGetHardware: return kGetHardware;
    case VtClient::State::kGetVersions: return kGetVersions;
    case VtClient::State::kLoadVersion: return kLoadVersion;
    case VtClient::State::kEndOfPool: return kEndOfObjectPool;
    case VtClient::State::kStoreVersion: return kStoreVersion;
    default: return 0;
  }
}

}  // namespace

PoolFileError parse_pool_file(const std::uint8_t* data, std::size_t len, PoolFile& out) {
  if (len < kPoolFileHeaderBytes) return PoolFileError::kTooShort;
  if (std::memcmp(data, "FGVP", 4) != 0) return PoolFileError::kMagic;
  if (u16(data + 4) != 1) return PoolFileError::kVersion;
  if (u16(data + 6) != kPoolFileHeaderBytes) return PoolFileError::kHeaderSize;
  const std::uint32_t size = u32(data + 20);
  if (size == 0 || size > kMaxPoolBytes || len != kPoolFileHeaderBytes + size)
    return PoolFileError::kPoolSize;
  if (io::crc32(data + kPoolFileHeaderBytes, size) != u32(data + 24)) return PoolFileError::kCrc;
  PoolFile p;
  for (std::size_t k = 0; k < kVersionLabelBytes; ++k) {
    const auto c = static_cast<char>(data[8 + k]);
    if (c < 0x20 || c > 0x7E) return PoolFileError::kFields;
    p.label[k] = c;
  }
  p.vt_version = data[15];
  p.mask_px = u16(data + 16);
  p.sections = data[18];
  p.picture_side = data[19];
  if (p.vt_version < 3 || p.vt_version > 6 || p.mask_px < 60 || p.sections < 1 ||
      p.sections > kMaxVtSections || p.picture_side < kMinPictureSide ||
      p.picture_side > kMaxPictureSide)
    return PoolFileError::kFields;
  p.pool = data + kPoolFileHeaderBytes;
  p.pool_size = size;
  out = p;
  return PoolFileError::kOk;
}

const char* describe(PoolFileError e) {
  switch (e) {
    case PoolFileError::kOk: return "ok";
    case PoolFileError::kTooShort: return "shorter than its 32-byte header";
    case PoolFileError::kMagic: return "not a fieldgrid VT pool (magic FGVP)";
    case PoolFileError::kVersion: return "a file version other than 1";
    case PoolFileError::kHeaderSize: return "a header size other than 32";
    case PoolFileError::kPoolSize: return "pool size 0, over 16383 bytes, or not the file's";
    case PoolFileError::kCrc: return "the pool's CRC-32 does not match (damaged)";
    case PoolFileError::kFields:
      return "VT version (3..6), sections (1..16), picture side (4..24) or label out of range";
  }
  return "?";
}

const char* describe(VtClient::State s) {
  switch (s) {
    case VtClient::State::kWaitVt: return "waiting for a VT";
    case VtClient::State::kGetMemory: return "get memory";
    case VtClient::State::kGetSoftKeys: return "get soft keys";
    case VtClient::State::kGetFonts: return "get fonts";
    case VtClient::State::kGetHardware: return "get hardware";
    case VtClient::State::kGetVersions: return "get versions";
    case VtClient::State::kLoadVersion: return "load version";
    case VtClient::State::kUpload: return "uploading";
    case VtClient::State::kEndOfPool: return "end of pool";
    case VtClient::State::kStoreVersion: return "store version";
    case VtClient::State::kConnected: return "connected";
    case VtClient::State::kRefused: return "refused";
  }
  return "?";
}

VtClient::VtClient(const PoolFile& pool, const VtClientConfig& config)
    : pool_(pool), config_(config), budget_(config.budget_bps), upload_budget_(config.upload_bps) {
  config_.max_outstanding = std::clamp(config_.max_outstanding, 1, kMaxOutstanding);
  upload_[0] = kObjectPoolTransfer;
  std::memcpy(upload_.data() + 1, pool.pool, pool.pool_size);
  reset_shadows();
}

void VtClient::reset_shadows() {
  mask_shown_ = vt_id::kMainMask;
  alarm_acknowledged_ = 0;
  numbers_shown_.fill(0);
  health_shown_.fill(' ');
  sections_shown_.fill(Fill::kSectionOff);
  hints_shown_.fill(Fill::kHintNotAvailable);
  picture_shown_.fill(Fill::kUnknown);
  for (Outstanding& o : outstanding_) o.used = false;
  picture_cursor_ = 0;
}

void VtClient::restart(core::TimeUs now_us) {
  enter(State::kWaitVt, now_us);
  vt_address_ = 0xFE;
  master_sent_ = false;
  maintenance_init_ = true;
  refusal_ = Refusal::kNone;
  echo_count_ = 0;
  transfer_.forget();  // a transfer of the lost connection is the transport's to end
  reset_shadows();
}

void VtClient::enter(State s, core::TimeUs now_us) {
  state_ = s;
  step_.begin(step_function(s) != 0, now_us);
  if (s == State::kConnected) {
    counters_.connects.inc();
    reset_shadows();
  }
  if (s == State::kRefused) counters_.refusals.inc();
}

void VtClient::on_frame(const bus::CanFrame& frame, std::uint8_t source, std::uint8_t destination,
                        core::TimeUs now_us) {
  if (frame.len < 8) {
    counters_.malformed.inc();
    return;
  }
  const std::uint8_t* d = frame.data.data();
  if (d[0] == kVtStatus) {
    if (destination != j1939::kGlobalAddress) {  // a VT Status goes to all
      counters_.malformed.inc();
      return;
    }
    if (vt_address_ == 0xFE) {
      vt_address_ = source;
      enter(State::kGetMemory, now_us);
    } else if (source != vt_address_) {
      counters_.foreign_vt.inc();
      return;
    }
    last_status_us_ = now_us;
    return;
  }
  if (source != vt_address_ || destination == j1939::kGlobalAddress) return;
  switch (d[0]) {  // what the VT initiates: answered in any state (ISO 11783-6 annex F)
    case kSoftKeyActivation: on_soft_key(d); return;
    case kButtonActivation:
    case kPointingEvent:
    case kVtUserLayoutHideShow:
      // The response is the message itself (for VT 6, its transaction number too). The pool has
      // no buttons and no input objects; a VT may still send them, and is answered.
      counters_.vt_initiated.inc();
      queue_echo(d);
      return;
    case kVtChangeActiveMask: {
      // The VT changed the mask itself (an error in ours, bits in byte 3): acknowledged, and the
      // next poll sends the mask the ECU wants again, within the budget.
      counters_.vt_initiated.inc();
      std::array<std::uint8_t, 8> r = blank_frame(kVtChangeActiveMask);
      r[1] = d[1];
      r[2] = d[2];
      queue_echo(r.data());
      mask_shown_ = u16(d + 1);
      return;
    }
    default: break;
  }
  if (state_ == State::kConnected) {
    on_response(d, now_us);
  } else {
    on_step_response(d, 8, now_us);
  }
}

void VtClient::on_address_claim(std::uint8_t source, core::TimeUs now_us) {
  if (source != vt_address_ || state_ == State::kWaitVt) return;
  counters_.vt_losses.inc();
  restart(now_us);
}

bool VtClient::on_message(const j1939::TransportMessage& m, std::uint8_t our_address,
                          core::TimeUs now_us) {
  if (m.pgn != kPgnVtToEcu || m.source != vt_address_ || m.destination != our_address) return false;
  if (m.len < 2) {
    counters_.malformed.inc();
    return true;
  }
  if (state_ != State::kConnected) on_step_response(m.data, m.len, now_us);
  return true;
}

void VtClient::on_step_response(const std::uint8_t* d, std::size_t len, core::TimeUs now_us) {
  const std::uint8_t expected =
      state_ == State::kGetVersions ? kGetVersionsResponse : step_function(state_);
  if (expected == 0 || d[0] != expected || !step_.awaiting()) return;  // not the answer awaited
  switch (state_) {
    case State::kGetMemory:
      vt_version_ = d[1];
      if (d[2] != 0) {
        refusal_ = Refusal::kMemory;
        enter(State::kRefused, now_us);
      } else if (vt_version_ < pool_.vt_version && vt_version_ != 0xFF) {
        refusal_ = Refusal::kVtVersion;
        enter(State::kRefused, now_us);
      } else {
        enter(State::kGetSoftKeys, now_us);
      }
      return;
    case State::kGetSoftKeys: enter(State::kGetFonts, now_us); return;
    case State::kGetFonts: enter(State::kGetHardware, now_us); return;
    case State::kGetHardware:
      mask_px_ = std::min(u16(d + 4), u16(d + 6));
      if (mask_px_ < pool_.mask_px) {
        refusal_ = Refusal::kMaskSize;
        enter(State::kRefused, now_us);
      } else {
        enter(State::kGetVersions, now_us);
      }
      return;
    case State::kGetVersions: {
      stored_ = false;
      const std::size_t count = d[1];
      for (std::size_t k = 0; k < count && 2 + (k + 1) * kVersionLabelBytes <= len; ++k) {
        if (std::memcmp(d + 2 + k * kVersionLabelBytes, pool_.label.data(), kVersionLabelBytes) ==
            0)
          stored_ = true;
      }
      enter(stored_ ? State::kLoadVersion : State::kUpload, now_us);
      return;
    }
    case State::kLoadVersion:
      if (d[5] == 0) {
        counters_.versions_loaded.inc();
        enter(State::kConnected, now_us);
      } else {
        enter(State::kUpload, now_us);  // not there after all (deleted, other error): upload
      }
      return;
    case State::kEndOfPool:
      // AgIsoStack++ 's VT answers a failed parse with byte 1 = 0 and the faulty object set,
      // so both count.
      faulty_object_ = u16(d + 4);
      if (d[1] != 0 || faulty_object_ != 0xFFFF) {
        refusal_ = Refusal::kPoolError;
        enter(State::kRefused, now_us);
      } else {
        counters_.uploads.inc();
        enter(State::kStoreVersion, now_us);
      }
      return;
    case State::kStoreVersion:
      if (d[5] == 0) counters_.versions_stored.inc();
      enter(State::kConnected, now_us);  // shown either way; the next start uploads again
      return;
    default: return;
  }
}

bool VtClient::send(bus::CanPort& tx, std::uint8_t sa, std::uint32_t pgn,
                    std::uint8_t destination, const std::array<std::uint8_t, 8>& data,
                    core::TimeUs now_us) {
  if (!send_frame(tx, sa, pgn, destination, data)) return false;
  budget_.take(kFrameBits, now_us);
  return true;
}

void VtClient::poll(core::TimeUs now_us, std::uint8_t sa, const VtView& view,
                    const PictureSource& picture, bus::CanPort& tx, j1939::TransportProtocol& tp) {
  if (state_ == State::kWaitVt) return;
  if (now_us - last_status_us_ > config_.vt_status_timeout_us) {
    counters_.vt_losses.inc();
    restart(now_us);
    return;
  }
  if (!master_sent_) {
    const Frame8 m = working_set_master_frame();
    master_sent_ = send(tx, sa, kPgnWorkingSetMaster, j1939::kGlobalAddress, m, now_us);
    next_maintenance_us_ = now_us;
  }
  if (now_us >= next_maintenance_us_) {
    std::array<std::uint8_t, 8> m = blank_frame(kWorkingSetMaintenance);
    m[1] = maintenance_init_ ? 0x01 : 0x00;
    m[2] = pool_.vt_version;
    if (send(tx, sa, kPgnEcuToVt, vt_address_, m, now_us)) {
      maintenance_init_ = false;
      next_maintenance_us_ = now_us + kMaintenancePeriodUs;
    }
  }
  while (echo_count_ > 0 && send(tx, sa, kPgnEcuToVt, vt_address_, echoes_[echo_head_], now_us)) {
    echo_head_ = (echo_head_ + 1) % echoes_.size();
    --echo_count_;
  }
  if (maintenance_init_) return;  // the VT learns of us from the first maintenance message
  if (state_ == State::kConnected) {
    poll_connected(now_us, sa, view, picture, tx, tp);
  } else if (state_ != State::kRefused) {
    poll_step(now_us, sa, tx, tp);
  }
}

void VtClient::poll_step(core::TimeUs now_us, std::uint8_t sa, bus::CanPort& tx,
                         j1939::TransportProtocol& tp) {
  if (state_ == State::kUpload) {
    const TransportUpload::Outcome o =
        transfer_.poll(tp, kPgnEcuToVt, vt_address_, upload_.data(), pool_.pool_size + 1, now_us);
    if (o == TransportUpload::Outcome::kDone) enter(State::kEndOfPool, now_us);
    if (o == TransportUpload::Outcome::kFailed && step_.failed(counters_.upload_failures))
      restart(now_us);
    return;
  }
  const ConnectionStep::Next next = step_.poll(now_us, counters_.step_timeouts);
  if (next == ConnectionStep::Next::kStartOver) {
    restart(now_us);
    return;
  }
  if (next == ConnectionStep::Next::kWait) return;
  std::array<std::uint8_t, 8> m = blank_frame(step_function(state_));
  if (state_ == State::kGetMemory) put32(m.data() + 2, pool_.pool_size);
  if (state_ == State::kLoadVersion || state_ == State::kStoreVersion)
    std::memcpy(m.data() + 1, pool_.label.data(), kVersionLabelBytes);
  if (send(tx, sa, kPgnEcuToVt, vt_address_, m, now_us)) step_.sent(now_us);
}

bool VtClient::may_command(core::TimeUs now_us) const {
  int used = 0;
  for (const Outstanding& o : outstanding_) used += o.used ? 1 : 0;
  return used < config_.max_outstanding && budget_.may_send(now_us);
}

bool VtClient::command(bus::CanPort& tx, std::uint8_t sa, const std::array<std::uint8_t, 8>& data,
                       std::uint16_t object, core::TimeUs now_us) {
  Outstanding* slot = nullptr;
  for (Outstanding& o : outstanding_)
    if (!o.used && slot == nullptr) slot = &o;
  if (slot == nullptr || !send(tx, sa, kPgnEcuToVt, vt_address_, data, now_us)) return false;
  budget_.take(kFrameBits, now_us);  // its response
  *slot = {true, data[0], object, now_us};
  counters_.commands_sent.inc();
  return true;
}

bool VtClient::change_fill(bus::CanPort& tx, std::uint8_t sa, std::uint16_t object, Fill fill,
                           core::TimeUs now_us) {
  std::array<std::uint8_t, 8> m = blank_frame(kChangeAttribute);
  put16(m.data() + 1, object);
  m[3] = kFillAttributesAid;
  put32(m.data() + 4, vt_id::kFirstFill + static_cast<std::uint32_t>(fill));
  return command(tx, sa, m, object, now_us);
}

void VtClient::poll_connected(core::TimeUs now_us, std::uint8_t sa, const VtView& view,
                              const PictureSource& picture, bus::CanPort& tx,
                              j1939::TransportProtocol& tp) {
  for (Outstanding& o : outstanding_) {
    if (o.used && now_us - o.sent_us > kResponseTimeoutUs) {
      o.used = false;
      counters_.response_timeouts.inc();
    }
  }
  int pending = 0;
  // The active mask: an alarm until the operator acknowledges it; the main mask otherwise.
  std::uint16_t mask = view.pose_lost     ? vt_id::kPoseAlarm
                       : view.sensor_lost ? vt_id::kSensorAlarm
                                          : vt_id::kMainMask;
  if (mask == vt_id::kMainMask) alarm_acknowledged_ = 0;
  if (mask == alarm_acknowledged_) mask = vt_id::kMainMask;
  if (mask != mask_shown_) {
    std::array<std::uint8_t, 8> m = blank_frame(kChangeActiveMask);
    put16(m.data() + 1, vt_id::kWorkingSet);
    put16(m.data() + 3, mask);
    if (may_command(now_us) && command(tx, sa, m, mask, now_us))
      mask_shown_ = mask;
    else
      ++pending;
  }
  for (std::size_t k = 0; k < VtView::kNumberCount; ++k) {
    if (view.numbers[k] == numbers_shown_[k]) continue;
    std::array<std::uint8_t, 8> m = blank_frame(kChangeNumericValue);
    const auto id = static_cast<std::uint16_t>(vt_id::kFirstNumber + k);
    put16(m.data() + 1, id);
    put32(m.data() + 4, view.numbers[k]);
    if (may_command(now_us) && command(tx, sa, m, id, now_us))
      numbers_shown_[k] = view.numbers[k];
    else
      ++pending;
  }
  bool health_same = true;
  for (std::size_t k = 0; k < kHealthChars; ++k)
    health_same = health_same && shown_char(view.health[k]) == health_shown_[k];
  if (!health_same) {
    // Change String Value: 5 bytes and the text, 37 bytes by TP (one transfer to the VT at a
    // time; the pool upload is over by now).
    std::array<std::uint8_t, 5 + kHealthChars> m{};
    m[0] = kChangeStringValue;
    put16(m.data() + 1, vt_id::kHealth);
    put16(m.data() + 3, kHealthChars);
    for (std::size_t k = 0; k < kHealthChars; ++k)
      m[5 + k] = static_cast<std::uint8_t>(shown_char(view.health[k]));
    Outstanding* slot = nullptr;
    for (Outstanding& o : outstanding_)
      if (!o.used && slot == nullptr) slot = &o;
    if (slot != nullptr && may_command(now_us) &&
        tp.send(kPgnEcuToVt, vt_address_, m.data(), m.size(), now_us).valid()) {
      // RTS, CTS, 6 packets, EoMA and the response.
      budget_.take(10 * kFrameBits, now_us);
      *slot = {true, kChangeStringValue, vt_id::kHealth, now_us};
      counters_.commands_sent.inc();
      for (std::size_t k = 0; k < kHealthChars; ++k) health_shown_[k] = shown_char(view.health[k]);
    } else {
      ++pending;
    }
  }
  const int sections = pool_.sections;
  for (int k = 0; k < sections; ++k) {
    const auto ks = static_cast<std::size_t>(k);
    if (view.sections[ks] != sections_shown_[ks]) {
      if (may_command(now_us) &&
          change_fill(tx, sa, static_cast<std::uint16_t>(vt_id::kFirstSection + k),
                      view.sections[ks], now_us))
        sections_shown_[ks] = view.sections[ks];
      else
        ++pending;
    }
    if (view.hints[ks] != hints_shown_[ks]) {
      if (may_command(now_us) &&
          change_fill(tx, sa, static_cast<std::uint16_t>(vt_id::kFirstHint + k), view.hints[ks],
                      now_us))
        hints_shown_[ks] = view.hints[ks];
      else
        ++pending;
    }
  }
  // The picture, from the cursor on: every cell looked at once a poll.
  const int side = pool_.picture_side;
  const int cells = side * side;
  const int start = picture_cursor_;
  for (int n = 0; n < cells; ++n) {
    const int c = (start + n) % cells;
    const Fill want = picture.cell(c % side, c / side);
    Fill& shown = picture_shown_[static_cast<std::size_t>(c)];
    if (want == shown) continue;
    if (may_command(now_us) &&
        change_fill(tx, sa, static_cast<std::uint16_t>(vt_id::kFirstPictureCell + c), want,
                    now_us)) {
      shown = want;
      picture_cursor_ = (c + 1) % cells;  // the next poll goes on from here
    } else {
      ++pending;
    }
  }
  pending_ = pending;
}

void VtClient::on_response(const std::uint8_t* d, core::TimeUs) {
  std::uint16_t object = 0;
  std::uint8_t error = 0;
  switch (d[0]) {
    case kChangeNumericValue: object = u16(d + 1); error = d[3]; break;
    case kChangeAttribute: object = u16(d + 1); error = d[4]; break;
    case kChangeActiveMask: object = u16(d + 1); error = d[3]; break;
    case kChangeStringValue: object = u16(d + 3); error = d[5]; break;
    case kWorkingSetMaintenance:
    case kGetMemory:
    case kGetNumberOfSoftKeys:
    case kGetTextFontData:
    case kGetHardware:
    case kStoreVersion:
    case kLoadVersion:
    case kEndOfObjectPool: return;  // late answers of the connection
    default: counters_.malformed.inc(); return;
  }
  for (Outstanding& o : outstanding_) {
    if (o.used && o.function == d[0] && o.object == object) {
      o.used = false;
      counters_.responses.inc();
      if (error != 0) counters_.command_errors.inc();
      return;
    }
  }
}

void VtClient::queue_echo(const std::uint8_t* d) {
  if (echo_count_ < echoes_.size()) {
    std::memcpy(echoes_[(echo_head_ + echo_count_) % echoes_.size()].data(), d, 8);
    ++echo_count_;
  } else {
    counters_.echoes_dropped.inc();
  }
}

void VtClient::on_soft_key(const std::uint8_t* d) {
  // ISO 11783-6: the working set echoes each soft key activation.
  queue_echo(d);
  counters_.soft_keys.inc();
  const std::uint8_t code = d[1];  // 0 released, 1 pressed, 2 held, 3 aborted
  const std::uint16_t key = u16(d + 2);
  if (code != 0) return;
  if (key == vt_id::kNewFieldKey) new_field_press_ = true;
  if (key == vt_id::kAcknowledgeKey && mask_shown_ != vt_id::kMainMask)
    alarm_acknowledged_ = mask_shown_;
}

std::size_t VtClient::upload_frames(core::TimeUs now_us) const {
  if (state_ != State::kUpload) return 0;
  const std::int64_t bits = upload_budget_.available(now_us);
  return bits > 0 ? static_cast<std::size_t>((bits + kFrameBits - 1) / kFrameBits) : 0;
}

bool VtClient::take_new_field_press() {
  const bool pressed = new_field_press_;
  new_field_press_ = false;
  return pressed;
}

}  // namespace fg::isobus
