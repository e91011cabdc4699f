// DM1: byte-exact payloads, occurrence counting, lamps, the schedule on a fake clock. This
// binary also counts heap allocations (core/allocation_counter_test_support.h, only here).
#include "j1939/diagnostics.h"

#include <gtest/gtest.h>

#include <array>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "core/clock.h"
#include "j1939/id.h"

namespace fg::j1939 {
namespace {

std::vector<std::uint8_t> bytes(const Dm1Payload& p) {
  return {p.data.begin(), p.data.begin() + static_cast<std::ptrdiff_t>(p.len)};
}

// The fault list of docs/summaries.md, in its order.
FaultTable doc_table() {
  FaultTable t;
  const std::array<Dtc, 9> faults{{{520192, 9},
                                   {520193, 9},
                                   {520194, 9},
                                   {520195, 9},
                                   {520196, 9},
                                   {520197, 9},
                                   {520200, 31},
                                   {520201, 31},
                                   {520202, 12}}};
  for (std::size_t i = 0; i < faults.size(); ++i) EXPECT_EQ(t.register_fault(faults[i]), i);
  return t;
}

TEST(Dm1Encoding, DtcFieldsOfAnSpnOver16Bits) {
  // 520192 = 0x7F000: low 0x00, next 0xF0, top 3 bits 0b111 -> 0xE0 | FMI 9.
  std::array<std::uint8_t, 4> out{};
  encode_dtc({520192, 9}, 1, out.data());
  EXPECT_EQ(out, (std::array<std::uint8_t, 4>{0x00, 0xF0, 0xE9, 0x01}));
  encode_dtc({0x7FFFF, 31}, 200, out.data());  // all SPN/FMI bits set; count clamped to 126
  EXPECT_EQ(out, (std::array<std::uint8_t, 4>{0xFF, 0xFF, 0xFF, 126}));
  encode_dtc({0x12345, 3}, 5, out.data());  // 0x12345: 0x45, 0x23, top 0b001 -> 0x20 | 3
  EXPECT_EQ(out, (std::array<std::uint8_t, 4>{0x45, 0x23, 0x23, 0x05}));
}

TEST(Dm1Encoding, LampByte) {
  EXPECT_EQ(dm1_lamp_byte(0), 0x00);
  EXPECT_EQ(dm1_lamp_byte(lamp::kAmber), 0x04);
  EXPECT_EQ(dm1_lamp_byte(lamp::kProtect), 0x01);
  EXPECT_EQ(dm1_lamp_byte(lamp::kRedStop), 0x10);
  EXPECT_EQ(dm1_lamp_byte(lamp::kMil), 0x40);
  EXPECT_EQ(dm1_lamp_byte(lamp::kMil | lamp::kRedStop | lamp::kAmber | lamp::kProtect), 0x55);
}

TEST(Dm1Encoding, NoActiveFault) {
  FaultTable t = doc_table();
  Dm1Payload p;
  t.encode(p);
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x00, 0xFF, 0, 0, 0, 0, 0xFF, 0xFF}));
  EXPECT_EQ(p.dtc_count, 0u);
  EXPECT_FALSE(p.needs_transport());
}

TEST(Dm1Encoding, OneActiveFaultPaddedTo8) {
  FaultTable t = doc_table();
  ASSERT_TRUE(t.set_active(0, true, 5'000));
  Dm1Payload p;
  t.encode(p);
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x04, 0xFF, 0x00, 0xF0, 0xE9, 0x01, 0xFF, 0xFF}));
  EXPECT_FALSE(p.needs_transport());

  bus::CanFrame f;
  ASSERT_TRUE(make_dm1_frame(p, 0x80, f));
  EXPECT_EQ(f.id, 0x18FECA80u);  // priority 6, PDU2 0xFECA, SA 0x80
  EXPECT_EQ(f.len, 8);
  EXPECT_TRUE(f.extended);
  EXPECT_EQ(std::vector<std::uint8_t>(f.data.begin(), f.data.begin() + 8), bytes(p));
}

TEST(Dm1Encoding, ThreeActiveFaultsNeedTransport) {
  FaultTable t = doc_table();
  // Activated out of order: the payload lists them in registration order.
  t.set_active(8, true, 1);  // 520202 = 0x7F00A, FMI 12
  t.set_active(6, true, 2);  // 520200 = 0x7F008, FMI 31
  t.set_active(1, true, 3);  // 520193 = 0x7F001, FMI 9
  t.set_active(6, false, 4);
  t.set_active(6, true, 5);  // second occurrence
  Dm1Payload p;
  t.encode(p);
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x04, 0xFF, 0x01, 0xF0, 0xE9, 0x01, 0x08, 0xF0,
                                                 0xFF, 0x02, 0x0A, 0xF0, 0xEC, 0x01}));
  EXPECT_EQ(p.len, 14u);
  EXPECT_EQ(p.dtc_count, 3u);
  EXPECT_TRUE(p.needs_transport());
  bus::CanFrame f;
  f.id = 0x1234;
  EXPECT_FALSE(make_dm1_frame(p, 0x80, f));
  EXPECT_EQ(f.id, 0x1234u);  // untouched
}

TEST(Dm1Encoding, TwoFaultsAre10BytesAndAFullTableIs98) {
  FaultTable t;
  for (std::uint32_t i = 0; i < FaultTable::kCapacity; ++i) {
    ASSERT_EQ(t.register_fault({1000 + i, 2}), i);
  }
  t.set_active(3, true, 1);
  t.set_active(7, true, 1);
  Dm1Payload p;
  t.encode(p);
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x04, 0xFF, 0xEB, 0x03, 0x02, 0x01, 0xEF, 0x03,
                                                 0x02, 0x01}));
  for (std::size_t i = 0; i < FaultTable::kCapacity; ++i) t.set_active(i, true, 2);
  t.encode(p);
  EXPECT_EQ(p.len, Dm1Payload::kMaxBytes);
  EXPECT_EQ(p.len, 98u);        // 2 + 4 x 24
  EXPECT_EQ(p.data[94], 0xFF);  // last DTC: SPN 1023 = 0x3FF
  EXPECT_EQ(p.data[95], 0x03);
}

TEST(FaultTable, OccurrencesCountActivationsAndSaturateAt126) {
  FaultTable t = doc_table();
  core::FakeClock clock;
  for (int i = 0; i < 130; ++i) {
    EXPECT_TRUE(t.set_active(2, true, clock.now_us()));
    EXPECT_FALSE(t.set_active(2, true, clock.now_us()));  // staying active is no occurrence
    clock.advance_us(10'000);
    EXPECT_TRUE(t.set_active(2, false, clock.now_us()));
    if (i == 0) {
      EXPECT_EQ(t.occurrences(2), 1);
    }
    if (i == 125) {
      EXPECT_EQ(t.occurrences(2), 126);
    }
  }
  EXPECT_EQ(t.occurrences(2), 126);
  EXPECT_EQ(t.counters().activations.value(), 130u);
  EXPECT_EQ(t.occurrences(3), 0);
  t.set_active(2, true, clock.now_us());
  EXPECT_EQ(t.activated_us(2), clock.now_us());
  Dm1Payload p;
  t.encode(p);
  EXPECT_EQ(p.data[5], 126);  // never 127 ("not available")
}

TEST(FaultTable, ChangedFlagAndActiveCount) {
  FaultTable t = doc_table();
  EXPECT_FALSE(t.take_changed());
  t.set_active(0, true, 1);
  t.set_active(4, true, 1);
  EXPECT_EQ(t.active_count(), 2u);
  EXPECT_TRUE(t.changed());
  EXPECT_TRUE(t.take_changed());
  EXPECT_FALSE(t.take_changed());
  t.set_active(0, true, 2);  // no transition
  EXPECT_FALSE(t.take_changed());
  t.set_active(0, false, 3);
  EXPECT_EQ(t.active_count(), 1u);
  EXPECT_TRUE(t.take_changed());
  EXPECT_FALSE(t.set_active(99, true, 4));
  EXPECT_EQ(t.counters().bad_index.value(), 1u);
  EXPECT_FALSE(t.take_changed());
}

TEST(FaultTable, RegistrationLimits) {
  FaultTable t;
  EXPECT_EQ(t.register_fault({0x80000, 1}), FaultTable::kInvalid);  // SPN over 19 bits
  EXPECT_EQ(t.register_fault({1, 32}), FaultTable::kInvalid);       // FMI over 5 bits
  for (std::size_t i = 0; i < FaultTable::kCapacity; ++i) {
    ASSERT_EQ(t.register_fault({static_cast<std::uint32_t>(i), 0}), i);
  }
  EXPECT_EQ(t.register_fault({99, 0}), FaultTable::kInvalid);
  EXPECT_EQ(t.counters().refused.value(), 3u);
  EXPECT_EQ(t.size(), FaultTable::kCapacity);
}

TEST(FaultTable, LampsPerFault) {
  FaultTable t;
  const std::size_t amber = t.register_fault({520192, 9});
  const std::size_t red = t.register_fault({520200, 31}, lamp::kRedStop | lamp::kAmber);
  const std::size_t silent = t.register_fault({520201, 31}, 0);
  Dm1Payload p;
  t.set_active(silent, true, 1);
  t.encode(p);
  EXPECT_EQ(p.data[0], 0x00);  // active, but lights nothing
  t.set_active(amber, true, 1);
  t.encode(p);
  EXPECT_EQ(p.data[0], 0x04);
  t.set_active(red, true, 1);
  t.encode(p);
  EXPECT_EQ(p.data[0], 0x14);
  t.set_active(amber, false, 2);
  t.set_active(red, false, 2);
  t.encode(p);
  EXPECT_EQ(p.data[0], 0x00);
}

// Runs the scheduler at 10 ms ticks; returns the times a DM1 went out. `changes` are the
// times at which the active set changes (seen at the first tick at or after them).
std::vector<core::TimeUs> schedule(DmScheduler& s, core::TimeUs start, core::TimeUs end,
                                   const std::vector<core::TimeUs>& changes) {
  std::vector<core::TimeUs> sent;
  std::size_t next_change = 0;
  for (core::TimeUs t = start; t <= end; t += 10'000) {
    bool changed = false;
    while (next_change < changes.size() && changes[next_change] <= t) {
      changed = true;
      ++next_change;
    }
    if (s.due(t, changed)) sent.push_back(t);
  }
  return sent;
}

TEST(DmScheduler, PeriodicEverySecond) {
  DmScheduler s;
  const auto sent = schedule(s, 1'000'000, 4'500'000, {});
  EXPECT_EQ(sent, (std::vector<core::TimeUs>{1'000'000, 2'000'000, 3'000'000, 4'000'000}));
}

TEST(DmScheduler, ChangeSendsAtOnceAndReanchorsThePeriod) {
  DmScheduler s;
  const auto sent = schedule(s, 0, 3'000'000, {1'350'000});
  EXPECT_EQ(sent, (std::vector<core::TimeUs>{0, 1'000'000, 1'350'000, 2'350'000}));
}

TEST(DmScheduler, ChangesRateLimitedTo100Ms) {
  DmScheduler s;
  // A flapping fault: changes every 20 ms from 1.50 s to 1.90 s.
  std::vector<core::TimeUs> changes;
  for (core::TimeUs t = 1'500'000; t <= 1'900'000; t += 20'000) changes.push_back(t);
  const auto sent = schedule(s, 1'000'000, 3'000'000, changes);
  EXPECT_EQ(sent, (std::vector<core::TimeUs>{1'000'000, 1'500'000, 1'600'000, 1'700'000, 1'800'000,
                                             1'900'000, 2'900'000}));
  for (std::size_t i = 1; i < sent.size(); ++i) {
    EXPECT_GE(sent[i] - sent[i - 1], DmScheduler::kMinGapUs);
    EXPECT_LE(sent[i] - sent[i - 1], DmScheduler::kPeriodUs);
  }
}

TEST(DmScheduler, ChangeJustAfterADm1WaitsForTheGap) {
  DmScheduler s;
  EXPECT_TRUE(s.due(0, false));
  EXPECT_FALSE(s.due(30'000, true));  // latched
  EXPECT_TRUE(s.change_pending());
  EXPECT_FALSE(s.due(99'999, false));
  EXPECT_TRUE(s.due(100'000, false));
  EXPECT_FALSE(s.change_pending());
  EXPECT_FALSE(s.due(1'099'999, false));
  EXPECT_TRUE(s.due(1'100'000, false));
}

TEST(DmScheduler, FixedGridAndReanchorAfterAGap) {
  DmScheduler s;
  EXPECT_TRUE(s.due(0, false));
  EXPECT_TRUE(s.due(1'030'000, false));  // 30 ms late: the grid stays at 2.0 s
  EXPECT_FALSE(s.due(1'999'999, false));
  EXPECT_TRUE(s.due(2'000'000, false));
  EXPECT_TRUE(s.due(5'500'000, false));  // stalled for seconds: one DM1, grid from here
  EXPECT_FALSE(s.due(6'000'000, false));
  EXPECT_TRUE(s.due(6'500'000, false));
}

// ---- DM2 / DM3 -----------------------------------------------------------------------------

TEST(Dm2, FaultThatGoesInactiveBecomesPreviouslyActive) {
  FaultTable t = doc_table();
  Dm1Payload p;
  t.encode_previous(p);
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x00, 0xFF, 0, 0, 0, 0, 0xFF, 0xFF}));
  EXPECT_EQ(p.dtc_count, 0u);
  ASSERT_TRUE(t.set_active(0, true, 1'000));
  t.encode_previous(p);
  EXPECT_EQ(p.dtc_count, 0u) << "active: in DM1, not DM2";
  EXPECT_FALSE(t.take_previous_changed());
  ASSERT_TRUE(t.set_active(0, false, 2'000));
  EXPECT_TRUE(t.take_previous_changed());
  EXPECT_FALSE(t.previous_changed());
  EXPECT_EQ(t.previous(0), 1);
  t.encode_previous(p);
  // Lamps off, SPN 520192 FMI 9, previous count 1.
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x00, 0xFF, 0x00, 0xF0, 0xE9, 0x01, 0xFF, 0xFF}));
  t.encode(p);
  EXPECT_EQ(p.dtc_count, 0u) << "no longer in DM1";
  bus::CanFrame f;
  t.encode_previous(p);
  ASSERT_TRUE(make_dm2_frame(p, 0x80, f));
  EXPECT_EQ(f.id, 0x18FECB80u);  // priority 6, PDU2 0xFECB, SA 0x80
  EXPECT_EQ(std::vector<std::uint8_t>(f.data.begin(), f.data.begin() + 8), bytes(p));
  // Active again: out of DM2 until it ends again, then with count 2.
  t.set_active(0, true, 3'000);
  t.encode_previous(p);
  EXPECT_EQ(p.dtc_count, 0u);
  t.set_active(0, false, 4'000);
  t.encode_previous(p);
  EXPECT_EQ(p.data[5], 2);
}

TEST(Dm2, LoadedCountsAndSeveralDtcsByTransport) {
  FaultTable t = doc_table();
  EXPECT_TRUE(t.load_previous(1, 7));
  EXPECT_TRUE(t.load_previous(8, 200));  // clamped
  EXPECT_FALSE(t.load_previous(9, 1));
  EXPECT_EQ(t.counters().bad_index.value(), 1u);
  EXPECT_FALSE(t.previous_changed()) << "loaded state is already persisted";
  EXPECT_EQ(t.previous(8), kOccurrenceMax);
  t.set_active(1, true, 0);
  t.set_active(1, false, 1);
  t.set_active(4, true, 0);  // active: not listed
  Dm1Payload p;
  t.encode_previous(p);
  ASSERT_EQ(p.dtc_count, 2u);
  EXPECT_TRUE(p.needs_transport());
  EXPECT_EQ(bytes(p),
            (std::vector<std::uint8_t>{0x00, 0xFF, 0x01, 0xF0, 0xE9, 8,  // 520193 / 9, 7 + 1
                                       0x0A, 0xF0, 0xEC, 126}));         // 520202 / 12
  bus::CanFrame f;
  EXPECT_FALSE(make_dm2_frame(p, 0x80, f));
}

TEST(Dm3, ClearForgetsPreviouslyActiveButNotActiveFaults) {
  FaultTable t = doc_table();
  t.load_previous(2, 4);
  t.set_active(0, true, 0);
  t.set_active(0, false, 1);
  t.set_active(3, true, 2);  // stays active through the clear
  t.take_previous_changed();
  EXPECT_EQ(t.clear_previous(), 2u);
  EXPECT_TRUE(t.take_previous_changed());
  Dm1Payload p;
  t.encode_previous(p);
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x00, 0xFF, 0, 0, 0, 0, 0xFF, 0xFF}));
  EXPECT_EQ(t.previous(2), 0);
  EXPECT_EQ(t.occurrences(0), 0) << "its history is gone";
  EXPECT_TRUE(t.active(3));
  EXPECT_EQ(t.occurrences(3), 1) << "an active fault keeps its count";
  t.set_active(0, true, 3);
  EXPECT_EQ(t.occurrences(0), 1);
  EXPECT_EQ(t.clear_previous(), 0u);
  EXPECT_FALSE(t.take_previous_changed()) << "nothing to clear";
}

TEST(FaultTable, SpnSetAtRunTime) {
  FaultTable t;
  const std::size_t v = t.register_fault({2000 + 0x80, 31});
  ASSERT_EQ(v, 0u);
  EXPECT_EQ(t.spn(v), 2128u);
  t.set_active(v, true, 0);
  t.take_changed();
  ASSERT_TRUE(t.set_spn(v, 2000 + 0x81));  // our address moved to 0x81
  EXPECT_TRUE(t.take_changed()) << "the DM1 content changed";
  Dm1Payload p;
  t.encode(p);
  // 2129 = 0x851: 0x51, 0x08, FMI 31 (top SPN bits 0).
  EXPECT_EQ(bytes(p), (std::vector<std::uint8_t>{0x04, 0xFF, 0x51, 0x08, 0x1F, 0x01, 0xFF, 0xFF}));
  EXPECT_TRUE(t.set_spn(v, 2129));
  EXPECT_FALSE(t.take_changed()) << "the same SPN: nothing changed";
  EXPECT_FALSE(t.set_spn(v, kSpnMax + 1));
  EXPECT_EQ(t.counters().refused.value(), 1u);
  EXPECT_FALSE(t.set_spn(1, 5));
  EXPECT_EQ(t.counters().bad_index.value(), 1u);
  EXPECT_EQ(t.spn(v), 2129u);
  t.set_active(v, false, 1);
  t.take_previous_changed();
  ASSERT_TRUE(t.set_spn(v, 2000 + 0x82));
  EXPECT_TRUE(t.take_previous_changed()) << "the DM2 content changed";
  t.encode_previous(p);
  EXPECT_EQ(p.data[2], 0x52);  // 2130 = 0x852
  EXPECT_EQ(p.data[3], 0x08);
}

TEST(Dm1NoHeap, SetEncodeScheduleAllocateNothing) {
  FaultTable t = doc_table();
  DmScheduler s;
  Dm1Payload p;
  bus::CanFrame f;
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (core::TimeUs now = 0; now < 3'000'000; now += 10'000) {
    t.set_active((now / 10'000) % t.size(), ((now / 70'000) % 2) == 0, now);
    if (s.due(now, t.take_changed())) {
      t.encode(p);
      make_dm1_frame(p, 0x80, f);
    }
    if (t.take_previous_changed()) {
      t.encode_previous(p);
      make_dm2_frame(p, 0x80, f);
      t.set_spn(0, static_cast<std::uint32_t>(2000 + now % 200));
    }
    if (now % 1'000'000 == 0) t.clear_previous();
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
}

}  // namespace
}  // namespace fg::j1939
