// Worst-case frame lengths, the 1 s load meter and the token bucket, on fake time. This binary
// also counts heap allocations (core/allocation_counter_test_support.h, only here).
#include "bus/bus_load.h"

#include <gtest/gtest.h>

#include <cstdint>

#include "core/allocation_counter_test_support.h"
namespace fg::bus {
namespace {

// Reference: run a CAN bit stuffer (a complement after 5 equal transmitted bits) over the
// stuffed fields, with each data bit chosen equal to the last bit on the wire (the longest
// runs), and add the unstuffed tail; independent of the closed formula.
std::uint32_t reference_bits(bool extended, std::uint32_t n) {
  const std::uint32_t stuffed_fields =
      extended ? 1 + 11 + 1 + 1 + 18 + 1 + 1 + 1 + 4 + 15 : 1 + 11 + 1 + 1 + 1 + 4 + 15;
  const std::uint32_t data_bits = stuffed_fields + 8 * n;
  std::uint32_t on_wire = 0;
  int run = 0;
  for (std::uint32_t i = 0; i < data_bits; ++i) {
    ++on_wire;  // the data bit, equal to the previous bit on the wire
    if (++run == 5) {
      ++on_wire;  // stuff bit, the complement: it starts the next run
      run = 1;
    }
  }
  const std::uint32_t crc_delimiter = 1, ack_slot = 1, ack_delimiter = 1, eof = 7, ifs = 3;
  return on_wire + crc_delimiter + ack_slot + ack_delimiter + eof + ifs;
}

TEST(FrameBits, KnownValues) {
  EXPECT_EQ(classic_frame_bits(true, 8), 160u);
  EXPECT_EQ(classic_frame_bits(true, 0), 80u);
  EXPECT_EQ(classic_frame_bits(true, 3), 110u);  // a request: 67 + 24 + floor(77 / 4)
  EXPECT_EQ(classic_frame_bits(false, 8), 135u);
  EXPECT_EQ(classic_frame_bits(false, 0), 55u);
  EXPECT_EQ(classic_frame_bits(true, 12), 160u);  // classic dlc over 8 counts as 8
}

TEST(FrameBits, MatchesFieldByFieldCountForEveryLength) {
  for (std::uint8_t n = 0; n <= 8; ++n) {
    EXPECT_EQ(classic_frame_bits(true, n), reference_bits(true, n)) << int(n);
    EXPECT_EQ(classic_frame_bits(false, n), reference_bits(false, n)) << int(n);
    EXPECT_EQ(classic_frame_bits(true, n), 67u + 8u * n + (53u + 8u * n) / 4u);
    EXPECT_EQ(classic_frame_bits(false, n), 47u + 8u * n + (33u + 8u * n) / 4u);
  }
}

TEST(FrameBits, FromFrame) {
  CanFrame f;
  f.len = 8;
  EXPECT_EQ(frame_bits(f), 160u);
  f.extended = false;
  f.len = 2;
  EXPECT_EQ(frame_bits(f), 47u + 16u + 49u / 4u);
  f.fd = true;
  f.len = 64;
  EXPECT_EQ(frame_bits(f), 0u);  // CAN FD is not accounted
}

constexpr core::TimeUs kSecondUs = 1'000'000;

TEST(BusLoadMeter, ThousandFullExtendedFramesInOneSecond) {
  BusLoadMeter m;
  const core::TimeUs t0 = 5 * kSecondUs;
  for (int i = 0; i < 1000; ++i) m.add_heard(classic_frame_bits(true, 8), t0 + i * 1000);
  EXPECT_EQ(m.total_bits(t0 + kSecondUs), 160'000u);
  EXPECT_EQ(m.load_permille(t0 + kSecondUs), 640u);  // 160 000 / 250 000
  EXPECT_EQ(m.own_load_permille(t0 + kSecondUs), 0u);
}

TEST(BusLoadMeter, HeardAndOwnSeparately) {
  BusLoadMeter m;
  const core::TimeUs t0 = 2 * kSecondUs;
  // In one second: 500 heard 8-byte frames, 100 own 8-byte frames, 50 own 3-byte requests.
  for (int i = 0; i < 500; ++i) m.add_heard(160, t0 + i * 2000);
  for (int i = 0; i < 100; ++i) m.add_sent(160, t0 + i * 10'000);
  for (int i = 0; i < 50; ++i) m.add_sent(110, t0 + i * 20'000 + 1);
  const core::TimeUs t = t0 + kSecondUs;
  EXPECT_EQ(m.own_bits(t), 16'000u + 5'500u);
  EXPECT_EQ(m.total_bits(t), 80'000u + 21'500u);
  EXPECT_EQ(m.own_load_permille(t), 86u);  // 21 500 / 250 = 86
  EXPECT_EQ(m.load_permille(t), 406u);     // 101 500 / 250 = 406
}

TEST(BusLoadMeter, WindowSlidesByBuckets) {
  BusLoadMeter m;
  const core::TimeUs t0 = 10 * kSecondUs;
  // 1000 bits in the middle of each 100 ms bucket for 2 s; queries interleaved in time order.
  int fed = 0;
  auto feed_until = [&m, &fed, t0](int buckets) {
    for (; fed < buckets; ++fed) m.add_heard(1000, t0 + fed * 100'000 + 50'000);
  };
  feed_until(5);
  EXPECT_EQ(m.total_bits(t0 + 499'999), 4'000u);  // bucket 4 still running: not counted
  EXPECT_EQ(m.total_bits(t0 + 500'000), 5'000u);  // buckets 0..4 completed
  feed_until(10);
  EXPECT_EQ(m.total_bits(t0 + 1'000'000), 10'000u);
  feed_until(20);
  EXPECT_EQ(m.total_bits(t0 + 1'999'999), 10'000u);
  EXPECT_EQ(m.total_bits(t0 + 2'000'000), 10'000u);
  // No traffic after 2 s: the window empties a bucket at a time.
  EXPECT_EQ(m.total_bits(t0 + 2'100'000), 9'000u);
  EXPECT_EQ(m.total_bits(t0 + 2'500'000), 5'000u);
  EXPECT_EQ(m.total_bits(t0 + 2'999'999), 1'000u);
  EXPECT_EQ(m.total_bits(t0 + 3'000'000), 0u);
  EXPECT_EQ(m.total_bits(t0 + 60 * kSecondUs), 0u);  // long silence: stale slots not counted
  // New traffic after the silence replaces the stale slots.
  m.add_sent(2000, t0 + 60 * kSecondUs + 1);
  EXPECT_EQ(m.total_bits(t0 + 60 * kSecondUs + 100'000), 2000u);
  EXPECT_EQ(m.own_bits(t0 + 60 * kSecondUs + 100'000), 2000u);
  EXPECT_EQ(m.counters().stale.value(), 0u);
}

TEST(BusLoadMeter, LateStampInsideWindowCountsOutsideIsDropped) {
  BusLoadMeter m;
  const core::TimeUs t0 = 3 * kSecondUs;
  for (int b = 0; b < 10; ++b) m.add_heard(100, t0 + b * 100'000);
  m.add_heard(7, t0 + 250'000);  // a receive stamp from an earlier, still current bucket
  m.add_heard(5, t0 - 50'000);   // bucket 29: still reportable until bucket 40 is current
  m.add_heard(9, t0 - 150'000);  // bucket 28: over 10 buckets behind the newest (39)
  EXPECT_EQ(m.counters().stale.value(), 1u);
  EXPECT_EQ(m.total_bits(t0 + 999'999), 900u + 7u + 5u);  // buckets 29..38
  EXPECT_EQ(m.total_bits(t0 + kSecondUs), 1007u);         // buckets 30..39
}

TEST(BusLoadMeter, OtherBitrateAndZero) {
  BusLoadMeter m500(500'000);
  for (int i = 0; i < 1000; ++i) m500.add_heard(160, i * 1000);
  EXPECT_EQ(m500.load_permille(kSecondUs), 320u);
  BusLoadMeter m0(0);
  m0.add_heard(160, 0);
  EXPECT_EQ(m0.load_permille(kSecondUs), 0u);
  // udp_multicast has no bit rate limit: more than 100 % is reported, not clamped.
  BusLoadMeter over;
  for (int i = 0; i < 2000; ++i) over.add_heard(160, i * 500);
  EXPECT_EQ(over.load_permille(kSecondUs), 1280u);
}

TEST(TokenBucket, StartsFullAndCaps) {
  TokenBucket b(12'500);  // 5 % of 250 kbit/s
  EXPECT_EQ(b.available(7), 12'500);
  b.take(2'500, 7);
  EXPECT_EQ(b.available(7), 10'000);
  EXPECT_EQ(b.available(7 + 100'000), 11'250);         // 0.1 s x 12 500
  EXPECT_EQ(b.available(7 + 10 * kSecondUs), 12'500);  // capped at one second of rate
  EXPECT_EQ(b.capacity_bits(), 12'500);
}

TEST(TokenBucket, GoesNegativeForMandatoryFramesAndRecovers) {
  TokenBucket b(12'500);
  const core::TimeUs t0 = 1'000;
  b.take(12'500, t0);
  EXPECT_EQ(b.available(t0), 0);
  EXPECT_FALSE(b.may_send(t0));
  b.take(160, t0);  // a heartbeat must go anyway
  EXPECT_EQ(b.available(t0), -160);
  EXPECT_FALSE(b.may_send(t0));
  // 160 bits at 12 500 bit/s = 12.8 ms; one more bit after 12.88 ms.
  EXPECT_EQ(b.available(t0 + 12'800), 0);
  EXPECT_FALSE(b.may_send(t0 + 12'800));
  EXPECT_EQ(b.available(t0 + 12'879), 0);
  EXPECT_EQ(b.available(t0 + 12'880), 1);
  EXPECT_TRUE(b.may_send(t0 + 12'880));
  // A fraction of a bit of debt is still debt: rounded toward minus infinity.
  EXPECT_EQ(b.available(t0 + 12'799), -1);
}

TEST(TokenBucket, DebtLimitedToOneSecond) {
  TokenBucket b(10'000);
  b.take(10'000, 0);
  b.take(25'000, 0);  // 2.5 s worth of mandatory traffic at once
  EXPECT_EQ(b.available(0), -10'000);
  EXPECT_EQ(b.counters().debt_clamped.value(), 1u);
  EXPECT_FALSE(b.may_send(kSecondUs));
  EXPECT_EQ(b.available(kSecondUs), 0);
  EXPECT_TRUE(b.may_send(kSecondUs + 100));
}

TEST(TokenBucket, SetRateKeepsWhatAccrued) {
  TokenBucket b(10'000);
  b.take(10'000, 0);            // empty at t = 0
  b.set_rate(20'000, 500'000);  // 5 000 bits accrued at the old rate
  EXPECT_EQ(b.available(500'000), 5'000);
  EXPECT_EQ(b.available(750'000), 10'000);  // + 0.25 s x 20 000
  EXPECT_EQ(b.available(5 * kSecondUs), 20'000);
  b.set_rate(1'250, 5 * kSecondUs);  // a busy bus: a tenth; level clamped to the new cap
  EXPECT_EQ(b.available(5 * kSecondUs), 1'250);
  EXPECT_EQ(b.rate_bps(), 1'250u);
}

TEST(TokenBucket, NoDriftOverTenHours) {
  // Odd rate and irregular steps so that rate x step is never a whole number of bits per call:
  // any per-call rounding would drift by many bits over 10 h.
  const std::uint32_t rate = 12'347;
  TokenBucket b(rate);
  const core::TimeUs t0 = 123;
  core::TimeUs t = t0;
  std::uint64_t taken = 0;
  std::uint32_t lcg = 12345;
  b.take(rate, t);  // start empty, so every bit that accrues is accounted below
  const core::TimeUs end = t0 + 10ull * 3600ull * kSecondUs;
  while (t < end) {
    lcg = lcg * 1'103'515'245u + 12'345u;
    t += 1'000 + (lcg >> 16) % 7'919;  // 1.0 .. 8.9 ms
    // Greedy: send 160-bit frames while there is room, so the bucket never sits at its cap.
    while (b.may_send(t)) {
      b.take(160, t);
      taken += 160;
    }
  }
  const std::uint64_t elapsed_us = t - t0;
  // Exact bookkeeping: rate x elapsed = taken + final level; with the level rounded down to
  // whole bits, floor(rate x elapsed) = taken + available() holds exactly.
  const std::int64_t accrued_bits_floor = static_cast<std::int64_t>(rate * elapsed_us / 1'000'000);
  const std::int64_t level = b.available(t);
  EXPECT_LE(level, 0);
  EXPECT_GT(level, -160);
  const std::int64_t balance = accrued_bits_floor - static_cast<std::int64_t>(taken) - level;
  EXPECT_EQ(balance, 0);
  EXPECT_GT(taken, 444'000'000u);  // ~ 12 347 x 36 000
}

TEST(BusyScaledRate, LinearToATenth) {
  EXPECT_EQ(busy_scaled_rate(12'500, 0, 700), 12'500u);
  EXPECT_EQ(busy_scaled_rate(12'500, 700, 700), 12'500u);
  EXPECT_EQ(busy_scaled_rate(12'500, 850, 700), 6'875u);  // halfway: 55 %
  EXPECT_EQ(busy_scaled_rate(12'500, 1000, 700), 1'250u);
  EXPECT_EQ(busy_scaled_rate(12'500, 1280, 700), 1'250u);
  EXPECT_EQ(busy_scaled_rate(12'500, 1001, 1000), 1'250u);
  std::uint32_t previous = 12'500;
  for (std::uint32_t load = 700; load <= 1000; ++load) {
    const std::uint32_t r = busy_scaled_rate(12'500, load, 700);
    EXPECT_LE(r, previous) << load;
    previous = r;
  }
}

TEST(BusLoadNoHeap, MeterAndBucketAllocateNothing) {
  BusLoadMeter m;
  TokenBucket b(12'500);
  CanFrame f;
  f.len = 8;
  std::uint64_t sink = 0;
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (core::TimeUs now = 0; now < 3 * kSecondUs; now += 700) {
    m.add_heard(frame_bits(f), now);
    if (b.may_send(now)) {
      b.take(frame_bits(f), now);
      m.add_sent(frame_bits(f), now);
    }
    sink += m.load_permille(now) + m.own_load_permille(now);
    b.set_rate(busy_scaled_rate(12'500, m.load_permille(now), 700), now);
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  EXPECT_GT(sink, 0u);
}

}  // namespace
}  // namespace fg::bus
