#include "bus/msgpack_frame.h"

#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <string>
#include <vector>

namespace fg::bus {
namespace {

using Bytes = std::vector<std::uint8_t>;

Bytes from_hex(const char* hex) {
  Bytes out;
  const std::size_t n = std::strlen(hex);
  for (std::size_t i = 0; i + 1 < n; i += 2) {
    out.push_back(static_cast<std::uint8_t>(std::stoul(std::string(hex + i, 2), nullptr, 16)));
  }
  return out;
}

// Golden vectors: python-can 4.6.1's pack_message() (can/interfaces/udp_multicast/utils.py,
// msgpack 1.1) for the messages in the comments, generated with /tmp/venvtest/bin/python.

// can.Message(timestamp=1.5, arbitration_id=0x18FEF100, is_extended_id=True, data=1..8)
constexpr const char* kClassicExt =
    "8ba974696d657374616d70cb3ff8000000000000ae6172626974726174696f6e5f6964ce18fef100ae69735f65"
    "7874656e6465645f6964c3af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c2a7"
    "6368616e6e656cc0a3646c6308a464617461c4080102030405060708a569735f6664c2ae626974726174655f73"
    "7769746368c2b56572726f725f73746174655f696e64696361746f72c2";
// can.Message(timestamp=0.0, arbitration_id=0x123, is_extended_id=False, data=b"")
constexpr const char* kClassicStdEmpty =
    "8ba974696d657374616d70cb0000000000000000ae6172626974726174696f6e5f6964cd0123ae69735f657874"
    "656e6465645f6964c2af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c2a76368"
    "616e6e656cc0a3646c6300a464617461c400a569735f6664c2ae626974726174655f737769746368c2b5657272"
    "6f725f73746174655f696e64696361746f72c2";
// can.Message(timestamp=1700000000.25, arbitration_id=0x0CF00400, is_fd=True,
//             bitrate_switch=True, data=bytes(range(64)))
constexpr const char* kFdBrs64 =
    "8ba974696d657374616d70cb41d954fc40100000ae6172626974726174696f6e5f6964ce0cf00400ae69735f65"
    "7874656e6465645f6964c3af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c2a7"
    "6368616e6e656cc0a3646c6340a464617461c440000102030405060708090a0b0c0d0e0f101112131415161718"
    "191a1b1c1d1e1f202122232425262728292a2b2c2d2e2f303132333435363738393a3b3c3d3e3fa569735f6664"
    "c3ae626974726174655f737769746368c3b56572726f725f73746174655f696e64696361746f72c2";
// can.Message(timestamp=2.0, arbitration_id=0x7FF, is_extended_id=False, is_fd=True,
//             data=bytes(range(0xA0, 0xAC)))
constexpr const char* kFd12 =
    "8ba974696d657374616d70cb4000000000000000ae6172626974726174696f6e5f6964cd07ffae69735f657874"
    "656e6465645f6964c2af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c2a76368"
    "616e6e656cc0a3646c630ca464617461c40ca0a1a2a3a4a5a6a7a8a9aaaba569735f6664c3ae62697472617465"
    "5f737769746368c2b56572726f725f73746174655f696e64696361746f72c2";
// can.Message(timestamp=3.25, arbitration_id=0x1ABCDEF0, channel="vcan0", is_fd=True,
//             error_state_indicator=True, data=b"\xde\xad")
constexpr const char* kChannelEsi =
    "8ba974696d657374616d70cb400a000000000000ae6172626974726174696f6e5f6964ce1abcdef0ae69735f65"
    "7874656e6465645f6964c3af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c2a7"
    "6368616e6e656ca57663616e30a3646c6302a464617461c402deada569735f6664c3ae626974726174655f7377"
    "69746368c2b56572726f725f73746174655f696e64696361746f72c3";
// can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=0)
constexpr const char* kRemote =
    "8ba974696d657374616d70cb0000000000000000ae6172626974726174696f6e5f6964cd0100ae69735f657874"
    "656e6465645f6964c2af69735f72656d6f74655f6672616d65c3ae69735f6572726f725f6672616d65c2a76368"
    "616e6e656cc0a3646c6300a464617461c400a569735f6664c2ae626974726174655f737769746368c2b5657272"
    "6f725f73746174655f696e64696361746f72c2";
// can.Message(arbitration_id=0, is_error_frame=True)
constexpr const char* kError =
    "8ba974696d657374616d70cb0000000000000000ae6172626974726174696f6e5f696400ae69735f657874656e"
    "6465645f6964c3af69735f72656d6f74655f6672616d65c2ae69735f6572726f725f6672616d65c3a76368616e"
    "6e656cc0a3646c6300a464617461c400a569735f6664c2ae626974726174655f737769746368c2b56572726f72"
    "5f73746174655f696e64696361746f72c2";
// msgpack.packb({"arbitration_id": 0x42, "is_extended_id": False, "data": b"\x11\x22"},
//               use_bin_type=True): the minimal subset python-can accepts.
constexpr const char* kSubset =
    "83ae6172626974726174696f6e5f696442ae69735f657874656e6465645f6964c2a464617461c4021122";

CanFrame frame(std::uint32_t id, bool extended, bool fd, bool brs, Bytes data) {
  CanFrame f;
  f.id = id;
  f.extended = extended;
  f.fd = fd;
  f.brs = brs;
  f.len = static_cast<std::uint8_t>(data.size());
  if (!data.empty()) std::memcpy(f.data.data(), data.data(), data.size());
  return f;
}

Bytes range(std::uint8_t from, std::uint8_t to) {
  Bytes b;
  for (unsigned v = from; v < to; ++v) b.push_back(static_cast<std::uint8_t>(v));
  return b;
}

void expect_same(const CanFrame& got, const CanFrame& want) {
  EXPECT_EQ(got.id, want.id);
  EXPECT_EQ(got.extended, want.extended);
  EXPECT_EQ(got.fd, want.fd);
  EXPECT_EQ(got.brs, want.brs);
  EXPECT_EQ(got.len, want.len);
  EXPECT_EQ(got.data, want.data);
}

MsgpackError decode(const Bytes& b, CanFrame& out, double* ts = nullptr) {
  return decode_msgpack_frame(b.data(), b.size(), out, ts);
}

struct Golden {
  const char* hex;
  double timestamp_s;
  CanFrame frame;
};

std::vector<Golden> goldens() {
  return {
      {kClassicExt, 1.5, frame(0x18FEF100u, true, false, false, range(1, 9))},
      {kClassicStdEmpty, 0.0, frame(0x123u, false, false, false, {})},
      {kFdBrs64, 1700000000.25, frame(0x0CF00400u, true, true, true, range(0, 64))},
      {kFd12, 2.0, frame(0x7FFu, false, true, false, range(0xA0, 0xAC))},
  };
}

TEST(CanbusMsgpack, DecodesPythonCanGoldenVectors) {
  for (const Golden& g : goldens()) {
    CanFrame out;
    out.timestamp_us = 99;
    double ts = -1;
    ASSERT_EQ(decode(from_hex(g.hex), out, &ts), MsgpackError::kOk) << g.hex;
    expect_same(out, g.frame);
    EXPECT_EQ(out.timestamp_us, 0u);
    EXPECT_EQ(ts, g.timestamp_s);
  }
}

TEST(CanbusMsgpack, EncodesExactlyLikePythonCan) {
  for (const Golden& g : goldens()) {
    std::uint8_t buf[kMsgpackFrameMaxSize];
    const std::size_t n = encode_msgpack_frame(g.frame, g.timestamp_s, buf, sizeof buf);
    ASSERT_GT(n, 0u);
    EXPECT_EQ(Bytes(buf, buf + n), from_hex(g.hex)) << g.hex;
  }
}

TEST(CanbusMsgpack, MaxSizeBoundIsTight) {
  const CanFrame f = frame(0x1FFFFFFFu, true, true, true, range(0, 64));
  std::uint8_t buf[kMsgpackFrameMaxSize];
  const std::size_t n = encode_msgpack_frame(f, 1e9, buf, sizeof buf);
  EXPECT_EQ(n, 220u);
  EXPECT_EQ(encode_msgpack_frame(f, 1e9, buf, n - 1), 0u) << "too small a buffer";
  EXPECT_EQ(encode_msgpack_frame(f, 1e9, buf, 0), 0u);
  EXPECT_EQ(encode_msgpack_frame(f, 1e9, buf, n), n);
}

TEST(CanbusMsgpack, EncoderRejectsInvalidFrames) {
  std::uint8_t buf[kMsgpackFrameMaxSize];
  EXPECT_EQ(encode_msgpack_frame(frame(0x800u, false, false, false, {}), 0, buf, sizeof buf), 0u);
  EXPECT_EQ(encode_msgpack_frame(frame(0x20000000u, true, false, false, {}), 0, buf, sizeof buf),
            0u);
  EXPECT_EQ(encode_msgpack_frame(frame(1, true, false, false, range(0, 9)), 0, buf, sizeof buf),
            0u);
  EXPECT_EQ(encode_msgpack_frame(frame(1, true, false, true, {}), 0, buf, sizeof buf), 0u);
  EXPECT_EQ(encode_msgpack_frame(frame(1, true, true, false, range(0, 13)), 0, buf, sizeof buf),
            0u);
}

TEST(CanbusMsgpack, AcceptsPythonCanExtras) {
  CanFrame out;
  // channel "vcan0" is ignored; error_state_indicator on an FD frame is accepted and dropped.
  ASSERT_EQ(decode(from_hex(kChannelEsi), out), MsgpackError::kOk);
  expect_same(out, frame(0x1ABCDEF0u, true, true, false, {0xDE, 0xAD}));
  ASSERT_EQ(decode(from_hex(kSubset), out), MsgpackError::kOk);
  expect_same(out, frame(0x42u, false, false, false, {0x11, 0x22}));
}

TEST(CanbusMsgpack, DropsRemoteAndErrorFrames) {
  CanFrame out;
  EXPECT_EQ(decode(from_hex(kRemote), out), MsgpackError::kRemoteFrame);
  EXPECT_EQ(decode(from_hex(kError), out), MsgpackError::kErrorFrame);
}

// ---- a tiny msgpack writer for hand-made datagrams ----------------------------------------

struct Pack {
  Bytes b;
  Pack& map(unsigned n) {
    b.push_back(static_cast<std::uint8_t>(0x80u | n));
    return *this;
  }
  Pack& raw(Bytes more) {
    b.insert(b.end(), more.begin(), more.end());
    return *this;
  }
  Pack& str(const std::string& s) {
    b.push_back(static_cast<std::uint8_t>(0xA0u | s.size()));
    b.insert(b.end(), s.begin(), s.end());
    return *this;
  }
  Pack& boolean(bool v) { return raw({static_cast<std::uint8_t>(v ? 0xC3 : 0xC2)}); }
  Pack& bin(const Bytes& d) {
    b.push_back(0xC4);
    b.push_back(static_cast<std::uint8_t>(d.size()));
    return raw(d);
  }
  Pack& fixint(std::uint8_t v) { return raw({v}); }
};

TEST(CanbusMsgpack, AcceptsAnyKeyOrderAndDefaults) {
  Pack p;
  p.map(5)
      .str("data")
      .bin({1, 2, 3})
      .str("is_fd")
      .boolean(false)
      .str("dlc")
      .fixint(3)
      .str("arbitration_id")
      .raw({0xCD, 0x01, 0x23})
      .str("is_extended_id")
      .boolean(false);
  CanFrame out;
  ASSERT_EQ(decode(p.b, out), MsgpackError::kOk);
  expect_same(out, frame(0x123u, false, false, false, {1, 2, 3}));

  // Defaults as can.Message: extended id, id 0, empty data.
  Pack empty;
  empty.map(0);
  ASSERT_EQ(decode(empty.b, out), MsgpackError::kOk);
  expect_same(out, frame(0, true, false, false, {}));

  // map16 / map32 headers, nil data, is_rx (a can.Message keyword) accepted.
  Pack m16;
  m16.raw({0xDE, 0x00, 0x02}).str("data").raw({0xC0}).str("is_rx").boolean(true);
  ASSERT_EQ(decode(m16.b, out), MsgpackError::kOk);
  EXPECT_EQ(out.len, 0);
  Pack m32;
  m32.raw({0xDF, 0x00, 0x00, 0x00, 0x01}).str("channel").fixint(0);
  ASSERT_EQ(decode(m32.b, out), MsgpackError::kOk);

  // str8 key, bin16 data, float32 and int timestamps.
  Pack s8;
  s8.map(3)
      .raw({0xD9, 4})
      .raw({'d', 'a', 't', 'a'})
      .raw({0xC5, 0x00, 0x02, 7, 8})
      .str("timestamp")
      .raw({0xCA, 0x3F, 0xC0, 0x00, 0x00})  // 1.5f
      .str("is_extended_id")
      .boolean(true);
  double ts = 0;
  ASSERT_EQ(decode(s8.b, out, &ts), MsgpackError::kOk);
  EXPECT_EQ(ts, 1.5);
  expect_same(out, frame(0, true, false, false, {7, 8}));
  Pack ti;
  ti.map(1).str("timestamp").raw({0xD0, 0xFF});  // int8 -1
  ASSERT_EQ(decode(ti.b, out, &ts), MsgpackError::kOk);
  EXPECT_EQ(ts, -1.0);
}

TEST(CanbusMsgpack, AcceptsEveryIntWidth) {
  const std::vector<Bytes> ids = {
      {0x05},                             // positive fixint
      {0xCC, 0x05},                       // uint8
      {0xCD, 0x00, 0x05},                 // uint16
      {0xCE, 0x00, 0x00, 0x00, 0x05},     // uint32
      {0xCF, 0, 0, 0, 0, 0, 0, 0, 0x05},  // uint64
      {0xD0, 0x05},                       // int8
      {0xD1, 0x00, 0x05},                 // int16
      {0xD2, 0x00, 0x00, 0x00, 0x05},     // int32
      {0xD3, 0, 0, 0, 0, 0, 0, 0, 0x05},  // int64
  };
  for (const Bytes& id : ids) {
    Pack p;
    p.map(3).str("arbitration_id").raw(id).str("dlc").raw(id).str("data").bin({1, 2, 3, 4, 5});
    CanFrame out;
    ASSERT_EQ(decode(p.b, out), MsgpackError::kOk) << int{id[0]};
    EXPECT_EQ(out.id, 5u);
    EXPECT_EQ(out.len, 5);
  }
  const std::vector<Bytes> negative = {{0xFF},
                                       {0xD0, 0xFB},
                                       {0xD1, 0xFF, 0xFB},
                                       {0xD2, 0xFF, 0xFF, 0xFF, 0xFB},
                                       {0xD3, 0x80, 0, 0, 0, 0, 0, 0, 0}};
  for (const Bytes& id : negative) {
    Pack p;
    p.map(1).str("arbitration_id").raw(id);
    CanFrame out;
    EXPECT_EQ(decode(p.b, out), MsgpackError::kIdOutOfRange) << int{id[0]};
    Pack d;
    d.map(1).str("dlc").raw(id);
    EXPECT_EQ(decode(d.b, out), MsgpackError::kDlcMismatch) << int{id[0]};
  }
  Pack big;
  big.map(1).str("arbitration_id").raw({0xCF, 0xFF, 0, 0, 0, 0, 0, 0, 1});
  CanFrame out;
  EXPECT_EQ(decode(big.b, out), MsgpackError::kIdOutOfRange);
}

TEST(CanbusMsgpack, RejectsBadDatagrams) {
  CanFrame out;
  auto check = [&](Pack p, MsgpackError want, const char* what) {
    EXPECT_EQ(decode(p.b, out), want) << what << ": got " << to_string(decode(p.b, out));
  };
  check(Pack().raw({0x91, 0x00}), MsgpackError::kNotAMap, "array at top level");
  check(Pack().raw({0xC0}), MsgpackError::kNotAMap, "nil at top level");
  check(Pack().raw({}), MsgpackError::kTruncated, "empty");
  check(Pack().map(1).fixint(1).fixint(1), MsgpackError::kBadKey, "int key");
  check(Pack().map(1).raw({0xC4, 4, 'd', 'a', 't', 'a'}).bin({}), MsgpackError::kBadKey, "bin key");
  check(Pack().map(1).str("dat").bin({}), MsgpackError::kUnknownKey, "prefix of a key");
  check(Pack().map(1).str("check").boolean(true), MsgpackError::kUnknownKey, "check");
  check(Pack().map(1).str("is_fd_").boolean(true), MsgpackError::kUnknownKey, "longer key");
  check(Pack().map(2).str("is_fd").boolean(true).str("is_fd").boolean(true),
        MsgpackError::kDuplicateKey, "duplicate");
  check(Pack().map(1).str("arbitration_id").str("1"), MsgpackError::kWrongType, "str id");
  check(Pack().map(1).str("arbitration_id").raw({0xCB, 0, 0, 0, 0, 0, 0, 0, 0}),
        MsgpackError::kWrongType, "float id");
  check(Pack().map(1).str("data").str("ab"), MsgpackError::kWrongType, "str data");
  check(Pack().map(1).str("data").raw({0x92, 1, 2}), MsgpackError::kWrongType, "array data");
  check(Pack().map(1).str("is_fd").fixint(1), MsgpackError::kWrongType, "int bool");
  check(Pack().map(1).str("is_fd").raw({0xC0}), MsgpackError::kWrongType, "nil bool");
  check(Pack().map(1).str("channel").raw({0x80}), MsgpackError::kWrongType, "map channel");
  check(Pack().map(1).str("timestamp").str("now"), MsgpackError::kWrongType, "str timestamp");
  check(Pack().map(1).str("dlc").raw({0xD4, 0, 0}), MsgpackError::kWrongType, "ext dlc");
  check(Pack().map(2).str("dlc").fixint(2).str("data").bin({1}), MsgpackError::kDlcMismatch,
        "dlc 2, one byte");
  check(Pack().map(1).str("dlc").fixint(1), MsgpackError::kDlcMismatch, "dlc without data");
  check(Pack().map(2).str("is_fd").boolean(true).str("data").bin(Bytes(65, 0)),
        MsgpackError::kDataTooLong, "65 bytes");
  check(Pack().map(1).str("data").bin(Bytes(9, 0)), MsgpackError::kBadLength, "classic 9");
  check(Pack().map(2).str("is_fd").boolean(true).str("data").bin(Bytes(9, 0)),
        MsgpackError::kBadLength, "FD 9");
  check(Pack().map(1).str("bitrate_switch").boolean(true), MsgpackError::kFlagWithoutFd, "brs");
  check(Pack().map(1).str("error_state_indicator").boolean(true), MsgpackError::kFlagWithoutFd,
        "esi");
  check(Pack()
            .map(2)
            .str("is_extended_id")
            .boolean(false)
            .str("arbitration_id")
            .raw({0xCD, 0x08, 0x00}),
        MsgpackError::kIdOutOfRange, "standard 0x800");
  check(Pack().map(1).str("arbitration_id").raw({0xCE, 0x20, 0, 0, 0}), MsgpackError::kIdOutOfRange,
        "extended 2^29");
  check(Pack().map(0).fixint(0), MsgpackError::kTrailingBytes, "trailing");
  check(Pack().map(1).str("data").raw({0xC6, 0xFF, 0xFF, 0xFF, 0xFF, 1}), MsgpackError::kTruncated,
        "bin32 length beyond end");
  check(Pack().map(1).raw({0xDB, 0xFF, 0xFF, 0xFF, 0xF0}), MsgpackError::kTruncated,
        "str32 key beyond end");
  check(Pack().raw({0xDF, 0xFF, 0xFF, 0xFF, 0xFF}), MsgpackError::kTruncated, "huge map");
}

TEST(CanbusMsgpack, EveryTruncationIsRejected) {
  for (const char* hex : {kClassicExt, kClassicStdEmpty, kFdBrs64, kFd12, kChannelEsi, kSubset}) {
    const Bytes full = from_hex(hex);
    for (std::size_t n = 0; n < full.size(); ++n) {
      const Bytes cut(full.begin(), full.begin() + static_cast<std::ptrdiff_t>(n));
      CanFrame out;
      EXPECT_EQ(decode(cut, out), MsgpackError::kTruncated) << hex << " cut at " << n;
    }
  }
}

TEST(CanbusMsgpack, RoundTripsRandomFrames) {
  std::mt19937 rng(1234);
  for (int i = 0; i < 2000; ++i) {
    CanFrame f;
    f.extended = (rng() & 1u) != 0;
    f.id = static_cast<std::uint32_t>(rng()) & (f.extended ? 0x1FFFFFFFu : 0x7FFu);
    f.fd = (rng() & 1u) != 0;
    f.brs = f.fd && (rng() & 1u) != 0;
    static constexpr std::uint8_t kFdLens[] = {0, 1,  2,  3,  4,  5,  6,  7,
                                               8, 12, 16, 20, 24, 32, 48, 64};
    f.len = f.fd ? kFdLens[rng() % 16] : static_cast<std::uint8_t>(rng() % 9);
    for (std::uint8_t j = 0; j < f.len; ++j) f.data[j] = static_cast<std::uint8_t>(rng());
    const double ts = static_cast<double>(rng()) / 1000.0;
    std::uint8_t buf[kMsgpackFrameMaxSize];
    const std::size_t n = encode_msgpack_frame(f, ts, buf, sizeof buf);
    ASSERT_GT(n, 0u);
    CanFrame back;
    double ts_back = 0;
    ASSERT_EQ(decode_msgpack_frame(buf, n, back, &ts_back), MsgpackError::kOk);
    expect_same(back, f);
    EXPECT_EQ(ts_back, ts);
  }
}

// Fuzz-style: mutated and truncated valid datagrams never crash or read out of bounds (each
// input sits in its own exactly-sized heap block, so ASan sees any overread), and whatever
// decodes is a valid CanFrame.
TEST(CanbusMsgpack, MutationsNeverCrash) {
  std::vector<Bytes> seeds;
  for (const char* hex :
       {kClassicExt, kClassicStdEmpty, kFdBrs64, kFd12, kChannelEsi, kRemote, kError, kSubset}) {
    seeds.push_back(from_hex(hex));
  }
  std::mt19937 rng(20240611);
  int ok = 0;
  for (int i = 0; i < 200000; ++i) {
    Bytes b = seeds[rng() % seeds.size()];
    const unsigned mutations = 1 + rng() % 4;
    for (unsigned m = 0; m < mutations && !b.empty(); ++m) {
      const std::size_t at = rng() % b.size();
      switch (rng() % 6) {
        case 0: b[at] = static_cast<std::uint8_t>(b[at] ^ (1u << (rng() % 8))); break;
        case 1: b[at] = static_cast<std::uint8_t>(rng()); break;
        case 2: b.resize(at); break;
        case 3:
          b.insert(b.begin() + static_cast<std::ptrdiff_t>(at), static_cast<std::uint8_t>(rng()));
          break;
        case 4: b.erase(b.begin() + static_cast<std::ptrdiff_t>(at)); break;
        case 5: {  // interesting msgpack tags
          static constexpr std::uint8_t kTags[] = {0xC4, 0xC5, 0xC6, 0xCA, 0xCB, 0xCF, 0xD3, 0xD9,
                                                   0xDB, 0xDE, 0xDF, 0xFF, 0x7F, 0x9F, 0xBF, 0x8F};
          b[at] = kTags[rng() % 16];
          break;
        }
      }
    }
    std::unique_ptr<std::uint8_t[]> exact(new std::uint8_t[b.size() + (b.empty() ? 1 : 0)]);
    if (!b.empty()) std::memcpy(exact.get(), b.data(), b.size());
    CanFrame out;
    if (decode_msgpack_frame(exact.get(), b.size(), out) == MsgpackError::kOk) {
      ++ok;
      ASSERT_TRUE(out.fd ? is_valid_fd_len(out.len) : out.len <= kClassicMaxLen);
      ASSERT_LT(out.id, out.extended ? 0x20000000u : 0x800u);
      ASSERT_TRUE(out.fd || !out.brs);
    }
  }
  EXPECT_GT(ok, 0) << "some mutations (e.g. in data bytes) still decode";
}

}  // namespace
}  // namespace fg::bus
