#include "bus/msgpack_frame.h"

#include <cstring>
#include <limits>

namespace fg::bus {
namespace {

static_assert(std::numeric_limits<double>::is_iec559 && sizeof(double) == 8);
static_assert(std::numeric_limits<float>::is_iec559 && sizeof(float) == 4);

// ---- keys ---------------------------------------------------------------------------------

enum Key : std::uint8_t {
  kTimestamp,
  kArbitrationId,
  kIsExtendedId,
  kIsRemoteFrame,
  kIsErrorFrame,
  kChannel,
  kDlc,
  kData,
  kIsFd,
  kBitrateSwitch,
  kErrorStateIndicator,
  kIsRx,
  kKeyCount,
};

struct KeyName {
  const char* text;
  std::uint8_t len;
};

constexpr KeyName kKeys[kKeyCount] = {
    {"timestamp", 9},
    {"arbitration_id", 14},
    {"is_extended_id", 14},
    {"is_remote_frame", 15},
    {"is_error_frame", 14},
    {"channel", 7},
    {"dlc", 3},
    {"data", 4},
    {"is_fd", 5},
    {"bitrate_switch", 14},
    {"error_state_indicator", 21},
    {"is_rx", 5},
};

// ---- writer -------------------------------------------------------------------------------

class Writer {
 public:
  Writer(std::uint8_t* out, std::size_t capacity) : out_(out), cap_(capacity) {}
  bool ok() const { return ok_; }
  std::size_t size() const { return pos_; }

  void byte(std::uint8_t b) {
    if (pos_ >= cap_) {
      ok_ = false;
      return;
    }
    out_[pos_++] = b;
  }
  void be(std::uint64_t v, unsigned bytes) {
    for (unsigned i = bytes; i > 0; --i) byte(static_cast<std::uint8_t>(v >> (8u * (i - 1u))));
  }
  void raw(const std::uint8_t* p, std::size_t n) {
    if (n > cap_ - pos_) {  // pos_ <= cap_ always holds.
      ok_ = false;
      return;
    }
    std::memcpy(out_ + pos_, p, n);
    pos_ += n;
  }
  void key(Key k) {  // All keys are shorter than 32: fixstr.
    byte(static_cast<std::uint8_t>(0xA0u | kKeys[k].len));
    raw(reinterpret_cast<const std::uint8_t*>(kKeys[k].text), kKeys[k].len);
  }
  void boolean(bool b) { byte(b ? 0xC3 : 0xC2); }
  void uint(std::uint64_t v) {  // msgpack-python's choice: smallest unsigned form.
    if (v < 0x80u) {
      byte(static_cast<std::uint8_t>(v));
    } else if (v <= 0xFFu) {
      byte(0xCC);
      be(v, 1);
    } else if (v <= 0xFFFFu) {
      byte(0xCD);
      be(v, 2);
    } else if (v <= 0xFFFFFFFFu) {
      byte(0xCE);
      be(v, 4);
    } else {
      byte(0xCF);
      be(v, 8);
    }
  }
  void float64(double d) {
    std::uint64_t bits = 0;
    std::memcpy(&bits, &d, sizeof bits);
    byte(0xCB);
    be(bits, 8);
  }

 private:
  std::uint8_t* out_;
  std::size_t cap_;
  std::size_t pos_ = 0;
  bool ok_ = true;
};

// ---- reader -------------------------------------------------------------------------------

enum class Kind : std::uint8_t { kNil, kBool, kInt, kFloat, kStr, kBin, kOther };

struct Value {
  Kind kind = Kind::kOther;
  bool b = false;
  bool negative = false;  // kInt: value < 0 (then `s` holds it), else `u` holds it.
  std::uint64_t u = 0;
  std::int64_t s = 0;
  double f = 0.0;
  const std::uint8_t* bytes = nullptr;  // kStr / kBin
  std::size_t len = 0;
};

class Reader {
 public:
  Reader(const std::uint8_t* in, std::size_t size) : in_(in), size_(size) {}
  std::size_t remaining() const { return size_ - pos_; }

  bool be(unsigned bytes, std::uint64_t& v) {
    if (remaining() < bytes) return false;
    v = 0;
    for (unsigned i = 0; i < bytes; ++i) v = (v << 8u) | in_[pos_++];
    return true;
  }
  bool span(std::size_t n, const std::uint8_t*& p) {
    if (remaining() < n) return false;
    p = in_ + pos_;
    pos_ += n;
    return true;
  }

  /// Reads a map header. Returns kOk, kTruncated or kNotAMap.
  MsgpackError map_header(std::uint32_t& count) {
    std::uint64_t tag = 0;
    if (!be(1, tag)) return MsgpackError::kTruncated;
    std::uint64_t n = 0;
    if (tag >= 0x80u && tag <= 0x8Fu) {
      n = tag & 0x0Fu;
    } else if (tag == 0xDEu) {
      if (!be(2, n)) return MsgpackError::kTruncated;
    } else if (tag == 0xDFu) {
      if (!be(4, n)) return MsgpackError::kTruncated;
    } else {
      return MsgpackError::kNotAMap;
    }
    count = static_cast<std::uint32_t>(n);
    return MsgpackError::kOk;
  }

  /// Reads one scalar value. Containers and ext types come back as Kind::kOther (the caller
  /// rejects them as a wrong type, so they never need skipping). Returns false if truncated.
  bool value(Value& v) {
    std::uint64_t tag = 0;
    if (!be(1, tag)) return false;
    v = Value{};
    std::uint64_t x = 0;
    if (tag <= 0x7Fu) {
      v.kind = Kind::kInt;
      v.u = tag;
      return true;
    }
    if (tag >= 0xE0u) {
      v.kind = Kind::kInt;
      v.negative = true;
      v.s = static_cast<std::int64_t>(tag) - 256;
      return true;
    }
    if (tag >= 0xA0u && tag <= 0xBFu) return str_or_bin(Kind::kStr, tag & 0x1Fu, v);
    switch (tag) {
      case 0xC0: v.kind = Kind::kNil; return true;
      case 0xC2:
        v.kind = Kind::kBool;
        v.b = false;
        return true;
      case 0xC3:
        v.kind = Kind::kBool;
        v.b = true;
        return true;
      case 0xC4: return be(1, x) && str_or_bin(Kind::kBin, x, v);
      case 0xC5: return be(2, x) && str_or_bin(Kind::kBin, x, v);
      case 0xC6: return be(4, x) && str_or_bin(Kind::kBin, x, v);
      case 0xD9: return be(1, x) && str_or_bin(Kind::kStr, x, v);
      case 0xDA: return be(2, x) && str_or_bin(Kind::kStr, x, v);
      case 0xDB: return be(4, x) && str_or_bin(Kind::kStr, x, v);
      case 0xCA: {
        if (!be(4, x)) return false;
        const auto bits = static_cast<std::uint32_t>(x);
        float fl = 0.0f;
        std::memcpy(&fl, &bits, sizeof fl);
        v.kind = Kind::kFloat;
        v.f = static_cast<double>(fl);
        return true;
      }
      case 0xCB: {
        if (!be(8, x)) return false;
        v.kind = Kind::kFloat;
        std::memcpy(&v.f, &x, sizeof v.f);
        return true;
      }
      case 0xCC:
      case 0xCD:
      case 0xCE:
      case 0xCF: {
        if (!be(1u << (tag - 0xCCu), x)) return false;
        v.kind = Kind::kInt;
        v.u = x;
        return true;
      }
      case 0xD0:
      case 0xD1:
      case 0xD2:
      case 0xD3: {
        const unsigned bytes = 1u << (tag - 0xD0u);
        if (!be(bytes, x)) return false;
        // Sign-extend from `bytes` wide two's complement without implementation-defined casts.
        const unsigned bits = 8u * bytes;
        const std::uint64_t sign = std::uint64_t{1} << (bits - 1u);
        v.kind = Kind::kInt;
        if ((x & sign) == 0u) {
          v.u = x;
        } else {
          v.negative = true;
          const std::uint64_t magnitude =
              bits == 64 ? (~x + 1u) : ((std::uint64_t{1} << bits) - x);  // 1 .. 2^(bits-1)
          v.s = magnitude == sign && bits == 64 ? std::numeric_limits<std::int64_t>::min()
                                                : -static_cast<std::int64_t>(magnitude);
        }
        return true;
      }
      default:
        // fixarray/fixmap (0x80..0x9F), 0xC1, ext (0xC7..0xC9, 0xD4..0xD8), array/map 16/32.
        v.kind = Kind::kOther;
        return true;
    }
  }

 private:
  bool str_or_bin(Kind kind, std::uint64_t n, Value& v) {
    if (n > remaining()) return false;
    v.kind = kind;
    v.len = static_cast<std::size_t>(n);
    return span(v.len, v.bytes);
  }

  const std::uint8_t* in_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

int find_key(const Value& v) {
  for (int k = 0; k < kKeyCount; ++k) {
    if (v.len == kKeys[k].len && std::memcmp(v.bytes, kKeys[k].text, v.len) == 0) return k;
  }
  return -1;
}

}  // namespace

const char* to_string(MsgpackError e) {
  switch (e) {
    case MsgpackError::kOk: return "ok";
    case MsgpackError::kTruncated: return "truncated";
    case MsgpackError::kTrailingBytes: return "trailing bytes";
    case MsgpackError::kNotAMap: return "not a map";
    case MsgpackError::kBadKey: return "key is not a string";
    case MsgpackError::kUnknownKey: return "unknown key";
    case MsgpackError::kDuplicateKey: return "duplicate key";
    case MsgpackError::kWrongType: return "wrong value type";
    case MsgpackError::kIdOutOfRange: return "arbitration_id out of range";
    case MsgpackError::kDlcMismatch: return "dlc does not match data";
    case MsgpackError::kDataTooLong: return "data longer than 64 bytes";
    case MsgpackError::kBadLength: return "invalid length for frame type";
    case MsgpackError::kFlagWithoutFd: return "FD flag on a classic frame";
    case MsgpackError::kRemoteFrame: return "remote frame";
    case MsgpackError::kErrorFrame: return "error frame";
  }
  return "?";
}

std::size_t encode_msgpack_frame(const CanFrame& frame, double timestamp_s, std::uint8_t* out,
                                 std::size_t capacity) {
  if (frame.extended ? frame.id >= 0x20000000u : frame.id >= 0x800u) return 0;
  if (frame.fd ? !is_valid_fd_len(frame.len) : (frame.len > kClassicMaxLen || frame.brs)) {
    return 0;
  }
  Writer w(out, capacity);
  w.byte(0x8B);  // fixmap, 11 entries, in python-can's order.
  w.key(kTimestamp);
  w.float64(timestamp_s);
  w.key(kArbitrationId);
  w.uint(frame.id);
  w.key(kIsExtendedId);
  w.boolean(frame.extended);
  w.key(kIsRemoteFrame);
  w.boolean(false);
  w.key(kIsErrorFrame);
  w.boolean(false);
  w.key(kChannel);
  w.byte(0xC0);
  w.key(kDlc);
  w.uint(frame.len);
  w.key(kData);
  w.byte(0xC4);
  w.byte(frame.len);
  w.raw(frame.data.data(), frame.len);
  w.key(kIsFd);
  w.boolean(frame.fd);
  w.key(kBitrateSwitch);
  w.boolean(frame.fd && frame.brs);
  w.key(kErrorStateIndicator);
  w.boolean(false);
  return w.ok() ? w.size() : 0;
}

MsgpackError decode_msgpack_frame(const std::uint8_t* in, std::size_t size, CanFrame& out,
                                  double* sender_timestamp_s) {
  Reader r(in, size);
  std::uint32_t count = 0;
  if (const MsgpackError e = r.map_header(count); e != MsgpackError::kOk) return e;

  std::uint32_t seen = 0;
  double timestamp = 0.0;
  std::uint64_t id = 0;
  bool extended = true;
  bool remote = false;
  bool error = false;
  bool have_dlc = false;
  std::uint64_t dlc = 0;
  const std::uint8_t* data = nullptr;
  std::size_t data_len = 0;
  bool fd = false;
  bool brs = false;
  bool esi = false;

  for (std::uint32_t i = 0; i < count; ++i) {
    Value k;
    if (!r.value(k)) return MsgpackError::kTruncated;
    if (k.kind != Kind::kStr) return MsgpackError::kBadKey;
    const int key = find_key(k);
    if (key < 0) return MsgpackError::kUnknownKey;
    const std::uint32_t bit = 1u << static_cast<unsigned>(key);
    if ((seen & bit) != 0u) return MsgpackError::kDuplicateKey;
    seen |= bit;
    Value v;
    if (!r.value(v)) return MsgpackError::kTruncated;
    switch (static_cast<Key>(key)) {
      case kTimestamp:
        if (v.kind == Kind::kFloat) {
          timestamp = v.f;
        } else if (v.kind == Kind::kInt) {
          timestamp = v.negative ? static_cast<double>(v.s) : static_cast<double>(v.u);
        } else {
          return MsgpackError::kWrongType;
        }
        break;
      case kArbitrationId:
        if (v.kind != Kind::kInt) return MsgpackError::kWrongType;
        if (v.negative) return MsgpackError::kIdOutOfRange;
        id = v.u;
        break;
      case kDlc:
        if (v.kind != Kind::kInt) return MsgpackError::kWrongType;
        if (v.negative) return MsgpackError::kDlcMismatch;
        have_dlc = true;
        dlc = v.u;
        break;
      case kData:
        if (v.kind == Kind::kNil) {
          data_len = 0;
        } else if (v.kind == Kind::kBin) {
          if (v.len > kFdMaxLen) return MsgpackError::kDataTooLong;
          data = v.bytes;
          data_len = v.len;
        } else {
          return MsgpackError::kWrongType;
        }
        break;
      case kChannel:
        if (v.kind != Kind::kNil && v.kind != Kind::kStr && v.kind != Kind::kInt) {
          return MsgpackError::kWrongType;
        }
        break;
      case kIsExtendedId:
      case kIsRemoteFrame:
      case kIsErrorFrame:
      case kIsFd:
      case kBitrateSwitch:
      case kErrorStateIndicator:
      case kIsRx:
        if (v.kind != Kind::kBool) return MsgpackError::kWrongType;
        if (key == kIsExtendedId) extended = v.b;
        if (key == kIsRemoteFrame) remote = v.b;
        if (key == kIsErrorFrame) error = v.b;
        if (key == kIsFd) fd = v.b;
        if (key == kBitrateSwitch) brs = v.b;
        if (key == kErrorStateIndicator) esi = v.b;
        break;
      case kKeyCount: return MsgpackError::kUnknownKey;
    }
  }
  if (r.remaining() != 0) return MsgpackError::kTrailingBytes;

  if (remote) return MsgpackError::kRemoteFrame;
  if (error) return MsgpackError::kErrorFrame;
  if (extended ? id >= 0x20000000u : id >= 0x800u) return MsgpackError::kIdOutOfRange;
  if (have_dlc && dlc != data_len) return MsgpackError::kDlcMismatch;
  const auto len = static_cast<std::uint8_t>(data_len);  // <= 64, checked above.
  if (fd ? !is_valid_fd_len(len) : len > kClassicMaxLen) return MsgpackError::kBadLength;
  if (!fd && (brs || esi)) return MsgpackError::kFlagWithoutFd;

  out.id = static_cast<std::uint32_t>(id);
  out.len = len;
  out.extended = extended;
  out.fd = fd;
  out.brs = brs;
  out.timestamp_us = 0;
  out.data.fill(0);
  if (len > 0) std::memcpy(out.data.data(), data, len);
  if (sender_timestamp_s != nullptr) *sender_timestamp_s = timestamp;
  return MsgpackError::kOk;
}

}  // namespace fg::bus
