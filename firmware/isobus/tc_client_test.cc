// The TC client against a scripted TC (as AgIsoStack++'s server answers; its own transport
// receives the pool): the connection order, the pool byte for byte and parsed back, the
// labels skipping the transfer on a second start, request value, the time / distance /
// change / threshold triggers, the budget, TC loss and reconnection, refusals, malformed
// frames, and no allocation while connected.
#include "isobus/tc_client.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "isobus/scripted_bus_test_support.h"
#include "isobus/tc_test_support.h"
#include "j1939/id.h"

namespace fg::isobus {
namespace {

using testing::FakeTc;
using testing::kTc;
using testing::kTcEcu;
using testing::parse_ddop;
using testing::ParsedDdop;
using testing::TcPort;
constexpr std::uint8_t kTime = 0x4, kDistance = 0x5, kMinimum = 0x6, kMaximum = 0x7, kChange = 0x8,
                       kRequestValue = 0x2;

DdopConfig implement(int sections) {
  DdopConfig c;
  c.name = {0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0xA0};
  c.software_version = "1.4.0";
  c.serial_number = "FG-0042";
  c.sections = sections;
  c.boom_offset_x_mm = -2500;
  for (int k = 0; k < sections; ++k) {
    const auto ks = static_cast<std::size_t>(k);
    c.section_width_mm[ks] = 3000;
    c.section_offset_y_mm[ks] = (2 * k - sections + 1) * 1500;
    c.section_offset_x_mm[ks] = -2500;
  }
  return c;
}

std::vector<std::uint8_t> bytes(const Ddop& d) { return {d.data(), d.data() + d.size()}; }

struct Rig : testing::ScriptedBus<Rig, TcPort> {
  static constexpr int kMaxCycles = 2000;
  Ddop ddop;
  TcClientConfig config;
  std::unique_ptr<TcClient> client;
  FakeTc tc;
  TcView view;
  bool tc_on = true;

  explicit Rig(int sections = 8, std::uint32_t budget_bps = 8'000)
      : ScriptedBus(kTcEcu), ddop(implement(sections)) {
    config.budget_bps = budget_bps;
    client = std::make_unique<TcClient>(ddop, config);
    tc.ecu_in = &in;
  }
  /// One 10 ms cycle with a TC announcing itself every 2 s.
  void cycle() {
    step(tc, tc_on, 2'000'000, kPgnProcessData,
         [this] { client->poll(now, kTcEcu, view, out, tp); });
  }
};

TEST(Ddop, ParsesBackAsAgIsoStackReadsItWithEveryElementAndDdi) {
  for (int sections : {1, 8, 16}) {
    const Ddop d(implement(sections));
    std::printf("DDOP with %d sections: %zu bytes, structure label %.7s\n", sections, d.size(),
                reinterpret_cast<const char*>(d.structure_label().data()));
    ASSERT_LE(d.size(), kMaxDdopBytes);
    ParsedDdop p;
    std::size_t at = 0;
    ASSERT_TRUE(parse_ddop(bytes(d), p, &at)) << "fails at byte " << at;
    std::uint16_t faulty = 0;
    EXPECT_TRUE(testing::check_ddop(p, &faulty)) << "object " << faulty;
    EXPECT_EQ(p.devices, 1);
    EXPECT_EQ(p.device.designator, "fieldgrid");
    EXPECT_EQ(p.device.software_version, "1.4.0");
    EXPECT_EQ(p.device.serial, "FG-0042");
    EXPECT_EQ(p.device.name, 0xA007060504030201ull) << "NAME byte 0 first";
    EXPECT_EQ(p.device.structure_label,
              std::string(d.structure_label().begin(), d.structure_label().end()));
    EXPECT_EQ(p.device.localization, d.localization_label());
    EXPECT_EQ(p.device.localization[0], 'e');
    EXPECT_EQ(p.device.localization[1], 'n');
    EXPECT_EQ(p.device.extended_label_bytes, 0u);
    ASSERT_EQ(p.elements.size(), static_cast<std::size_t>(2 + sections));
    const ParsedDdop::Element* device = p.element(0);
    ASSERT_NE(device, nullptr);
    EXPECT_EQ(device->type, 1);
    EXPECT_EQ(device->parent, 0) << "the DVC";
    EXPECT_EQ(p.ddis(0, true), (std::vector<std::uint16_t>{0x0074, 0x0077}));
    const ParsedDdop::Element* boom = p.element(1);
    ASSERT_NE(boom, nullptr);
    EXPECT_EQ(boom->type, 2);
    EXPECT_EQ(boom->parent, device->id);
    EXPECT_EQ(p.ddis(1, true), (std::vector<std::uint16_t>{0x008D, 0x0043, 0x00A0, 0x00A1}));
    EXPECT_EQ(p.ddis(1, false), (std::vector<std::uint16_t>{0x0086, 0x0087}));
    for (int k = 0; k < sections; ++k) {
      const ParsedDdop::Element* s = p.element(static_cast<std::uint16_t>(2 + k));
      ASSERT_NE(s, nullptr) << k;
      EXPECT_EQ(s->type, 4);
      EXPECT_EQ(s->parent, boom->id);
      EXPECT_EQ(s->designator, "section " + std::to_string(k + 1));
      EXPECT_EQ(p.ddis(s->number, false), (std::vector<std::uint16_t>{0x0086, 0x0087, 0x0043}));
      EXPECT_EQ(p.dpts.at(s->children[2]).value, 3000);
      EXPECT_EQ(p.dpts.at(s->children[1]).value, (2 * k - sections + 1) * 1500);
    }
    // Every child and presentation named exists; no ID twice.
    std::vector<std::uint16_t> ids = p.ids;
    std::sort(ids.begin(), ids.end());
    EXPECT_EQ(std::adjacent_find(ids.begin(), ids.end()), ids.end());
    EXPECT_EQ(p.ids.front(), 0) << "the DVC, ID 0 as AgIsoStack++ has it";
    for (const auto& e : p.elements) {
      for (std::uint16_t c : e.second.children) {
        EXPECT_TRUE(p.dpds.count(c) || p.dpts.count(c) || p.elements.count(c)) << c;
      }
    }
    for (const auto& x : p.dpds) {
      if (x.second.presentation != 0xFFFF) {
        EXPECT_TRUE(p.dvps.count(x.second.presentation));
      }
      EXPECT_NE(x.second.triggers & trigger::kOnChange, 0) << x.second.ddi;
    }
    EXPECT_EQ(p.dpds.at(100).triggers & trigger::kTotal, trigger::kTotal) << "total area";
    EXPECT_EQ(p.dpds.at(101).triggers & trigger::kTotal, trigger::kTotal) << "time";
    EXPECT_EQ(p.dpds.at(110).triggers & trigger::kTotal, 0) << "work state is no total";
    EXPECT_FLOAT_EQ(p.dvps.at(901).scale, 0.0001f) << "m^2 as ha";
    EXPECT_EQ(p.dvps.at(901).unit, "ha");
  }
}

TEST(Ddop, SixteenSectionsAndTheLongestStringsFitItsBuffer) {
  DdopConfig c = implement(16);
  const std::string longer(40, 'v');  // cut at 32 bytes
  c.software_version = longer.c_str();
  c.serial_number = longer.c_str();
  const Ddop d(c);
  std::printf("DDOP at its largest: %zu bytes\n", d.size());
  EXPECT_LE(d.size(), kMaxDdopBytes);
  ParsedDdop p;
  ASSERT_TRUE(parse_ddop(bytes(d), p));
  EXPECT_TRUE(testing::check_ddop(p));
  EXPECT_EQ(p.device.software_version, std::string(32, 'v'));
  EXPECT_EQ(p.elements.size(), 18u);
}

TEST(Ddop, IsTheSameOnEveryStartAndItsLabelFollowsTheImplement) {
  const Ddop a(implement(8)), b(implement(8));
  EXPECT_EQ(bytes(a), bytes(b));
  DdopConfig wider = implement(8);
  wider.section_width_mm[3] = 3100;
  const Ddop c(wider), d(implement(9));
  EXPECT_NE(c.structure_label(), a.structure_label());
  EXPECT_NE(d.structure_label(), a.structure_label());
  EXPECT_NE(d.structure_label(), c.structure_label());
  for (std::uint8_t ch : a.structure_label()) EXPECT_TRUE(std::isxdigit(ch)) << ch;
}

TEST(TcClient, ConnectsInTheServersOrderAndTheTransferredPoolArrivesByteForByte) {
  Rig r(16);  // over 1785 bytes would be ETP; 16 sections go by TP
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  EXPECT_EQ(r.tc.masters, 1);
  EXPECT_EQ(r.tc.nacks, 0) << "the Working Set Master came first";
  EXPECT_EQ(r.tc.pools_received, 1);
  EXPECT_EQ(r.tc.pool, bytes(r.ddop));
  EXPECT_EQ(r.tc.client_version, 4);
  // Documentation only: no section control is offered, since nothing in the pool is settable.
  EXPECT_EQ(r.tc.client_options, 0x01);
  EXPECT_EQ(r.tc.client_section_control, (std::array<std::uint8_t, 2>{0, 0}));
  EXPECT_GE(r.tc.version_answers, 1);
  EXPECT_EQ(r.client->tc_version(), 4);
  EXPECT_EQ(r.client->tc_sections(), 16);
  // The connection's messages, each once (Client Task and version answers aside).
  std::vector<std::uint8_t> got;
  for (std::uint8_t c : r.tc.commands)
    if (c != 0xFF && c != 0x10) got.push_back(c);
  EXPECT_EQ(got, (std::vector<std::uint8_t>{0x00, 0x01, 0x41, 0x61, 0x81}));
  EXPECT_EQ(r.tc.commands.front(), 0xFF) << "the Client Task first";
  EXPECT_EQ(r.client->counters().transfers.value(), 1u);
  // Client Task every 2 s.
  const int before = r.tc.client_tasks;
  r.run(600);
  EXPECT_GE(r.tc.client_tasks - before, 2);
  EXPECT_LE(r.tc.client_tasks - before, 4);
  EXPECT_EQ(r.client->state(), TcClient::State::kConnected);
  EXPECT_FALSE(r.client->task_active());
  EXPECT_EQ(r.tc.last_client_task_status, 0);
  r.tc.task_active = true;  // the operator starts a task: the Client Task says so
  r.run(450);
  EXPECT_TRUE(r.client->task_active());
  EXPECT_EQ(r.tc.last_client_task_status, 1);

  // A second start of the ECU: the TC holds our labels, the pool is not transferred again.
  Rig second(16);
  second.tc.stored = true;
  second.tc.stored_structure = r.tc.stored_structure;
  second.tc.stored_localization = r.tc.stored_localization;
  ASSERT_TRUE(second.run_until(TcClient::State::kConnected));
  EXPECT_EQ(second.tc.pools_received, 0);
  EXPECT_EQ(second.client->counters().labels_matched.value(), 1u);
  got.clear();
  for (std::uint8_t c : second.tc.commands)
    if (c != 0xFF && c != 0x10) got.push_back(c);
  EXPECT_EQ(got, (std::vector<std::uint8_t>{0x00, 0x01, 0x21, 0x81}));
  // A changed implement: its new label is not the TC's, the pool goes again.
  Rig third(15);
  third.tc.stored = true;
  third.tc.stored_structure = r.tc.stored_structure;
  third.tc.stored_localization = r.tc.stored_localization;
  ASSERT_TRUE(third.run_until(TcClient::State::kConnected));
  EXPECT_EQ(third.tc.pools_received, 1);
}

TEST(TcClient, RequestValueIsAnsweredWithTheViewsValueAndUnknownOnesRefused) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  r.view.total_area_m2 = 12'345;
  r.view.sections = {1, 1, 0, 1, 2, 0, 0, 1};
  r.tc.command(kRequestValue, 0, 0x0074, 0);
  r.tc.command(kRequestValue, 1, 0x00A1, 0);
  r.tc.command(kRequestValue, 5, 0x0043, 0);   // section 4's width (a DPT)
  r.tc.command(kRequestValue, 1, 0x0197, 0);   // not in the pool
  r.tc.command(kRequestValue, 40, 0x0074, 0);  // no such element
  r.run(3);
  ASSERT_EQ(r.tc.values.size(), 3u);
  EXPECT_EQ(r.tc.values[0].value, 12'345);
  // Sections 1..8: 1,1,0,1,2,0,0,1; 9..16 not installed (3).
  EXPECT_EQ(static_cast<std::uint32_t>(r.tc.values[1].value), 0xFFFF4245u);
  EXPECT_EQ(r.tc.values[2].value, 3000);
  ASSERT_EQ(r.tc.pdacks.size(), 2u);
  EXPECT_EQ(r.tc.pdacks[0].error, 0x04) << "DDI not supported by the element";
  EXPECT_EQ(r.tc.pdacks[0].command, kRequestValue);
  EXPECT_EQ(r.tc.pdacks[1].error, 0x02) << "invalid element";
  // Set values: nothing is settable; acknowledged with the reason.
  r.tc.command(0xA, 1, 0x00A0, 1);
  r.run(2);
  ASSERT_EQ(r.tc.pdacks.size(), 3u);
  EXPECT_EQ(r.tc.pdacks[2].error, 0x10);
  EXPECT_EQ(r.client->counters().set_values_refused.value(), 1u);
}

TEST(TcClient, ATimeTriggerSendsTheViewsValueOnceAnInterval) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  r.tc.command(kTime, 0, 0x0074, 1000);
  for (int k = 0; k < 520; ++k) {  // 5.2 s, the area growing 1 m^2 a cycle
    r.view.total_area_m2 = static_cast<std::uint32_t>(k);
    r.cycle();
  }
  const std::vector<FakeTc::Value> v = r.tc.values_of(0, 0x0074);
  ASSERT_EQ(v.size(), 5u);
  for (std::size_t k = 1; k < v.size(); ++k) {
    EXPECT_EQ(v[k].at - v[k - 1].at, 1'000'000) << k;
    // The value the view held in the cycle it went (sent in the poll, heard the same cycle).
    EXPECT_EQ(v[k].value - v[k - 1].value, 100) << k;
  }
  r.tc.command(kTime, 0, 0x0074, 0);  // ends it
  r.run(300);
  EXPECT_EQ(r.tc.values_of(0, 0x0074).size(), 5u);
  EXPECT_EQ(r.client->triggers(), 0u);
}

TEST(TcClient, ADistanceTriggerSendsOnceEachIntervalTravelled) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  r.tc.command(kDistance, 0, 0x0074, 10'000);  // every 10 m
  r.run(2);
  for (int k = 0; k < 500; ++k) {  // 5 s at 10 m/s: 50 m
    r.view.distance_mm += 100;
    r.view.total_area_m2 = static_cast<std::uint32_t>(r.view.distance_mm / 1000 * 12);
    r.cycle();
  }
  const std::vector<FakeTc::Value> v = r.tc.values_of(0, 0x0074);
  ASSERT_EQ(v.size(), 5u);
  for (std::size_t k = 1; k < v.size(); ++k) EXPECT_EQ(v[k].value - v[k - 1].value, 120) << k;
  r.run(100);  // standing still: nothing more
  EXPECT_EQ(r.tc.values_of(0, 0x0074).size(), 5u);
}

TEST(TcClient, OnChangeAndThresholdTriggersSendWhenTheValueDoes) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  r.tc.command(kChange, 1, 0x008D, 0);     // work state: every change
  r.tc.command(kChange, 1, 0x0043, 1000);  // width: changes of 1 m
  r.tc.command(kMaximum, 0, 0x0074, 500);  // area: when under 500 m^2
  r.tc.command(kMinimum, 0, 0x0077, 60);   // time: when over 60 s
  r.run(2);
  EXPECT_EQ(r.tc.values_of(1, 0x008D).size(), 1u) << "the reference value";
  EXPECT_EQ(r.tc.values_of(1, 0x0043).size(), 1u);
  EXPECT_EQ(r.tc.values_of(0, 0x0074).size(), 1u) << "0 is under 500";
  EXPECT_EQ(r.tc.values_of(0, 0x0077).size(), 0u) << "0 is not over 60";
  r.view.work_state = 1;
  r.view.working_width_mm = 600;  // under the 1 m change
  r.run(2);
  EXPECT_EQ(r.tc.values_of(1, 0x008D).size(), 2u);
  EXPECT_EQ(r.tc.values_of(1, 0x008D).back().value, 1);
  EXPECT_EQ(r.tc.values_of(1, 0x0043).size(), 1u);
  r.view.working_width_mm = 1200;
  r.run(2);
  ASSERT_EQ(r.tc.values_of(1, 0x0043).size(), 2u);
  EXPECT_EQ(r.tc.values_of(1, 0x0043).back().value, 1200);
  r.run(50);
  EXPECT_EQ(r.tc.values_of(1, 0x008D).size(), 2u) << "no change, nothing sent";
  r.view.effective_total_time_s = 61;
  r.view.total_area_m2 = 800;
  r.run(2);
  ASSERT_EQ(r.tc.values_of(0, 0x0077).size(), 1u);
  EXPECT_EQ(r.tc.values_of(0, 0x0077).back().value, 61);
  r.view.effective_total_time_s = 70;
  r.run(2);
  EXPECT_EQ(r.tc.values_of(0, 0x0077).size(), 1u) << "once a crossing";
  r.view.total_area_m2 = 100;  // back under 500
  r.run(2);
  ASSERT_EQ(r.tc.values_of(0, 0x0074).size(), 2u);
  EXPECT_EQ(r.tc.values_of(0, 0x0074).back().value, 100);
  // A trigger the DPD does not offer (thresholds on the work state), one on a property.
  r.tc.command(kMinimum, 1, 0x008D, 0);
  r.tc.command(kTime, 2, 0x0043, 1000);
  r.run(2);
  ASSERT_EQ(r.tc.pdacks.size(), 2u);
  EXPECT_EQ(r.tc.pdacks[0].error, 0x08);
  EXPECT_EQ(r.tc.pdacks[1].error, 0x08);
}

TEST(TcClient, EachVariableHoldsOneTriggerOfEachKindItOffers) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  // The three DPDs with thresholds, every kind: 15 triggers, the table's slots for them.
  const std::uint16_t vars[][2] = {{0, 0x0074}, {0, 0x0077}, {1, 0x0043}};
  for (const auto& v : vars)
    for (std::uint8_t cmd : {kTime, kDistance, kMinimum, kMaximum, kChange})
      r.tc.command(cmd, v[0], v[1], 100'000);
  r.run(2);
  EXPECT_EQ(r.client->triggers(), 15u);
  EXPECT_TRUE(r.tc.pdacks.empty());
  // The same kind again replaces it (a 200 s interval instead of 100 s).
  r.tc.command(kTime, 0, 0x0074, 200'000);
  r.run(2);
  EXPECT_EQ(r.client->triggers(), 15u);
  r.tc.command(kTime, 0, 0x0074, 0);  // ends it
  r.run(2);
  EXPECT_EQ(r.client->triggers(), 14u);
}

TEST(TcClient, TheBudgetBoundsTheValuesASecond) {
  Rig r(8, 8'000);  // 50 frames a second
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  r.run(200);  // the bucket full again
  // 6 variables on change, every value changing every cycle: 600 values/s wanted.
  const std::uint16_t vars[][2] = {{0, 0x0074}, {0, 0x0077}, {1, 0x008D},
                                   {1, 0x0043}, {1, 0x00A0}, {1, 0x00A1}};
  for (const auto& v : vars) r.tc.command(kChange, v[0], v[1], 0);
  auto change = [&r](int k) {
    r.view.total_area_m2 = static_cast<std::uint32_t>(k);
    r.view.effective_total_time_s = static_cast<std::uint32_t>(k);
    r.view.work_state = static_cast<std::uint8_t>(k % 2);
    r.view.working_width_mm = static_cast<std::uint32_t>(k * 10);
    r.view.section_control_state = static_cast<std::uint8_t>(k % 2);
    r.view.sections[0] = static_cast<std::uint8_t>(k % 2);
    r.cycle();
  };
  for (int k = 0; k < 100; ++k) change(k);  // the bucket's one second spent
  const std::size_t before = r.tc.values.size();
  for (int k = 100; k < 400; ++k) change(k);  // 3 s
  const std::size_t sent = r.tc.values.size() - before;
  std::printf("values in 3 s at 8 kbit/s (160 bits each, Client Task included): %zu\n", sent);
  EXPECT_LE(sent, 3u * 50u + 2u);
  EXPECT_GE(sent, 3u * 50u * 8u / 10u);
  // Each variable served in turn: the 0/1 ones are due only every other cycle (a change
  // back to the value last sent is none), so at least a third of an equal share each.
  for (const auto& v : vars) EXPECT_GE(r.tc.values_of(v[0], v[1]).size(), sent / 6 / 3) << v[1];
  EXPECT_GT(r.client->counters().values_deferred.value(), 0u);
}

TEST(TcClient, ALostTcIsFoundAgainAndTheTriggersAreSetAnew) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  r.tc.command(kTime, 0, 0x0074, 1000);
  r.run(150);
  EXPECT_EQ(r.tc.values_of(0, 0x0074).size(), 1u);
  r.tc_on = false;  // the TC powers off
  r.run(620);
  EXPECT_EQ(r.client->state(), TcClient::State::kWaitTc);
  EXPECT_EQ(r.client->counters().tc_losses.value(), 1u);
  EXPECT_EQ(r.client->triggers(), 0u);
  r.tc.forget_client();
  r.tc_on = true;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  EXPECT_EQ(r.tc.masters, 2) << "Working Set Master again";
  EXPECT_EQ(r.tc.pools_received, 1) << "the stored pool is activated";
  EXPECT_EQ(r.client->counters().connects.value(), 2u);
  r.run(300);
  EXPECT_TRUE(r.tc.values.empty()) << "no trigger of the old connection";
}

TEST(TcClient, ARefusedPoolIsNamed) {
  {
    Rig r;
    r.tc.enough_memory = false;
    ASSERT_TRUE(r.run_until(TcClient::State::kRefused));
    EXPECT_EQ(r.client->refusal(), TcClient::Refusal::kMemory);
    EXPECT_EQ(r.tc.pools_received, 0);
  }
  {
    Rig r;
    r.tc.transfer_error = 0x02;
    ASSERT_TRUE(r.run_until(TcClient::State::kRefused));
    EXPECT_EQ(r.client->refusal(), TcClient::Refusal::kTransfer);
    EXPECT_EQ(r.client->refusal_code(), 0x02);
  }
  {
    Rig r;
    r.tc.parse_on_activate = false;
    ASSERT_TRUE(r.run_until(TcClient::State::kRefused));
    EXPECT_EQ(r.client->refusal(), TcClient::Refusal::kActivation);
    EXPECT_EQ(r.client->refusal_code(), 0x01);
    EXPECT_EQ(r.client->pool_error(), 0x02);
    EXPECT_EQ(r.client->faulty_object(), 10);
    EXPECT_STREQ(describe(r.client->refusal()), "the TC could not activate the pool");
    r.run(300);
    EXPECT_EQ(r.client->state(), TcClient::State::kRefused) << "until the TC is lost";
  }
}

TEST(TcClient, AStepWithoutAnAnswerIsTriedAgainThenTheConnectionStartsOver) {
  {
    Rig r;
    r.tc.answer = false;
    r.run(250);  // one response timeout (2 s): the request again, not a new connection
    EXPECT_EQ(r.client->counters().step_timeouts.value(), 1u);
    r.tc.answer = true;
    ASSERT_TRUE(r.run_until(TcClient::State::kConnected, 300));
    EXPECT_EQ(r.tc.masters, 1);
  }
  Rig r;
  r.tc.answer = false;
  r.run(900);  // 3 tries of 2 s each, then the next TC Status starts a new connection
  EXPECT_GE(r.client->counters().step_timeouts.value(), 3u);
  EXPECT_GE(r.tc.masters, 2) << "started over";
  EXPECT_NE(r.client->state(), TcClient::State::kConnected);
  r.tc.answer = true;
  EXPECT_TRUE(r.run_until(TcClient::State::kConnected, 1500));
}

TEST(TcClient, MalformedFramesAndASecondTcAreCounted) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  bus::CanFrame f = testing::frame(kPgnProcessData, kTc, kTcEcu, {});
  f.len = 3;  // too short
  r.in.inject(f);
  constexpr std::uint8_t kReserved = 0x0B;  // a command ISO 11783-10 does not define
  r.in.inject(testing::frame(kPgnProcessData, kTc, kTcEcu, {kReserved, 0, 0, 0, 0, 0, 0, 0}));
  constexpr std::uint8_t kOtherTc = 0xF6;
  r.in.inject(testing::frame(kPgnProcessData, kOtherTc, j1939::kGlobalAddress,
                             {0xFE, 0xFF, 0xFF, 0xFF, 0, 0, 0, 0xFF}));
  r.run(3);
  EXPECT_EQ(r.client->counters().malformed.value(), 2u);
  EXPECT_EQ(r.client->counters().foreign_tc.value(), 1u);
  ASSERT_EQ(r.tc.pdacks.size(), 1u);
  EXPECT_EQ(r.tc.pdacks[0].error, 0x01) << "command not supported";
  EXPECT_EQ(r.client->tc_address(), kTc);
  EXPECT_EQ(r.client->state(), TcClient::State::kConnected);
}

TEST(TcClient, ConnectedItAllocatesNothing) {
  Rig r;
  ASSERT_TRUE(r.run_until(TcClient::State::kConnected));
  r.tc.command(kTime, 0, 0x0074, 100);
  r.tc.command(kChange, 1, 0x00A1, 0);
  r.tc.command(kDistance, 0, 0x0077, 1000);
  r.run(2);
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (int k = 0; k < 300; ++k) {
    r.view.total_area_m2 = static_cast<std::uint32_t>(k);
    r.view.sections[1] = static_cast<std::uint8_t>(k % 2);
    r.view.distance_mm += 100;
    // Request Value every cycle.
    const bus::CanFrame f =
        testing::frame(kPgnProcessData, kTc, kTcEcu, {0x02, 0x00, 0x74, 0x00, 0, 0, 0, 0});
    r.now += Rig::kCycleUs;
    r.client->on_frame(f, kTc, kTcEcu, r.now);
    r.client->poll(r.now, kTcEcu, r.view, r.out, r.tp);
    r.out.clear_sent();
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  EXPECT_GT(r.client->counters().values_sent.value(), 100u) << "within the budget";
}

}  // namespace
}  // namespace fg::isobus
