// Test support: a task controller as AgIsoStack++'s TaskControllerServer answers (TC Status
// every 2 s, a client known only after its Working Set Master, the version asked on it and
// after our request, labels matched against the stored pool, the pool received by its own
// transport and parsed on activation, measurement commands sent, values recorded), and a
// parser of the binary DDOP as its deserialize_binary_object_pool() reads it (TC version 4),
// for the TC client's tests (docs/isobus-tc.md).
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "bus/fake_can_port.h"
#include "isobus/scripted_bus_test_support.h"
#include "isobus/tc_client.h"
#include "isobus/vt_client.h"
#include "j1939/id.h"
#include "j1939/transport.h"

namespace fg::isobus::testing {

using TcPort = bus::BasicFakeCanPort<512, 512>;
inline constexpr std::uint8_t kTcEcu = 0x80;
inline constexpr std::uint8_t kTc = 0xF7;

/// A parsed binary DDOP: what each object said.
struct ParsedDdop {
  struct Device {
    std::string designator, software_version, serial;
    std::uint64_t name = 0;
    std::string structure_label;
    std::array<std::uint8_t, 7> localization{};
    std::size_t extended_label_bytes = 0;
  };
  struct Element {
    std::uint16_t id = 0;
    std::uint8_t type = 0;
    std::string designator;
    std::uint16_t number = 0, parent = 0;
    std::vector<std::uint16_t> children;
  };
  struct ProcessData {
    std::uint16_t id = 0, ddi = 0, presentation = 0;
    std::uint8_t properties = 0, triggers = 0;
    std::string designator;
  };
  struct Property {
    std::uint16_t id = 0, ddi = 0, presentation = 0;
    std::int32_t value = 0;
    std::string designator;
  };
  struct Presentation {
    std::uint16_t id = 0;
    std::int32_t offset = 0;
    float scale = 0;
    std::uint8_t decimals = 0;
    std::string unit;
  };
  int devices = 0;
  Device device;
  std::map<std::uint16_t, Element> elements;  ///< by object ID
  std::map<std::uint16_t, ProcessData> dpds;
  std::map<std::uint16_t, Property> dpts;
  std::map<std::uint16_t, Presentation> dvps;
  std::vector<std::uint16_t> ids;  ///< every object's ID, in pool order

  /// The element with `number`, or nullptr.
  const Element* element(std::uint16_t number) const {
    for (const auto& e : elements)
      if (e.second.number == number) return &e.second;
    return nullptr;
  }
  /// The DDI of each child of element `number` that is a DPD (true) or DPT (false).
  std::vector<std::uint16_t> ddis(std::uint16_t number, bool process_data) const {
    std::vector<std::uint16_t> out;
    const Element* e = element(number);
    if (e == nullptr) return out;
    for (std::uint16_t c : e->children) {
      if (process_data && dpds.count(c)) out.push_back(dpds.at(c).ddi);
      if (!process_data && dpts.count(c)) out.push_back(dpts.at(c).ddi);
    }
    return out;
  }
};

/// Parses `pool` as AgIsoStack++'s deserialize_binary_object_pool() does at TC version 4
/// (the same offsets and length checks); false, with the offset in `error_at`, where it fails.
inline bool parse_ddop(const std::vector<std::uint8_t>& pool, ParsedDdop& out,
                       std::size_t* error_at = nullptr) {
  const std::uint8_t* p = pool.data();
  std::size_t left = pool.size();
  auto u16 = [](const std::uint8_t* q) { return static_cast<std::uint16_t>(q[0] | q[1] << 8); };
  auto i32 = [](const std::uint8_t* q) {
    std::uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v |= static_cast<std::uint32_t>(q[k]) << (8 * k);
    return static_cast<std::int32_t>(v);
  };
  auto str = [](const std::uint8_t* q, std::size_t n) {
    return std::string(reinterpret_cast<const char*>(q), n);
  };
  auto fail = [&]() {
    if (error_at != nullptr) *error_at = pool.size() - left;
    return false;
  };
  if (left == 0) return fail();
  while (left != 0) {
    if (left <= 3) return fail();
    const std::string ns = str(p, 3);
    std::size_t size = 0;
    if (ns == "DVC") {
      if (left < 6 || p[5] >= 128) return fail();
      const std::size_t n = p[5];
      if (left < 7 + n || p[6 + n] >= 128) return fail();
      const std::size_t m = p[6 + n];
      if (left < 16 + n + m || p[15 + n + m] >= 128) return fail();
      const std::size_t o = p[15 + n + m];
      if (left < 31 + n + m + o || p[30 + n + m + o] > 32) return fail();
      const std::size_t x = p[30 + n + m + o];
      size = 31 + n + m + o + x;
      if (left < size) return fail();
      ParsedDdop::Device& d = out.device;
      d.designator = str(p + 6, n);
      d.software_version = str(p + 7 + n, m);
      d.name = 0;
      for (std::size_t k = 0; k < 8; ++k)
        d.name |= static_cast<std::uint64_t>(p[7 + n + m + k]) << (8 * k);
      d.serial = str(p + 16 + n + m, o);
      d.structure_label = str(p + 16 + n + m + o, 7);
      std::memcpy(d.localization.data(), p + 23 + n + m + o, 7);
      d.extended_label_bytes = x;
      ++out.devices;
    } else if (ns == "DET") {
      if (left < 7) return fail();
      const std::size_t n = p[6];
      if (left < 12 + n) return fail();
      const std::size_t count = p[11 + n];
      if (p[5] > 7) return fail();
      size = 13 + 2 * count + n;
      if (left < size) return fail();
      ParsedDdop::Element e;
      e.id = u16(p + 3);
      e.type = p[5];
      e.designator = str(p + 7, n);
      e.number = u16(p + 7 + n);
      e.parent = u16(p + 9 + n);
      for (std::size_t k = 0; k < count; ++k) e.children.push_back(u16(p + 13 + 2 * k + n));
      out.elements[e.id] = e;
    } else if (ns == "DPD") {
      if (left < 10 || p[9] >= 128) return fail();
      const std::size_t n = p[9];
      size = 12 + n;
      if (left < size) return fail();
      ParsedDdop::ProcessData d;
      d.id = u16(p + 3);
      d.ddi = u16(p + 5);
      d.properties = p[7];
      d.triggers = p[8];
      d.designator = str(p + 10, n);
      d.presentation = u16(p + 10 + n);
      out.dpds[d.id] = d;
    } else if (ns == "DPT") {
      if (left < 12 || p[11] >= 128) return fail();
      const std::size_t n = p[11];
      size = 14 + n;
      if (left < size) return fail();
      ParsedDdop::Property d;
      d.id = u16(p + 3);
      d.ddi = u16(p + 5);
      d.value = i32(p + 7);
      d.designator = str(p + 12, n);
      d.presentation = u16(p + 12 + n);
      out.dpts[d.id] = d;
    } else if (ns == "DVP") {
      if (left < 15 || p[14] >= 128) return fail();
      const std::size_t n = p[14];
      size = 15 + n;
      if (left < size) return fail();
      ParsedDdop::Presentation d;
      d.id = u16(p + 3);
      d.offset = i32(p + 5);
      std::memcpy(&d.scale, p + 9, 4);
      d.decimals = p[13];
      d.unit = str(p + 15, n);
      out.dvps[d.id] = d;
    } else {
      return fail();
    }
    out.ids.push_back(u16(p + 3));
    p += size;
    left -= size;
  }
  return true;
}

/// The checks AgIsoStack++'s DeviceDescriptorObjectPool makes of a parsed pool: object IDs
/// unique and not 0 / 0xFFFF except the DVC's (always 0; check_object_id_unique()), and those of
/// resolve_parent_ids_to_objects(): a DET's parent a DET or the DVC, its children DPDs or DPTs
/// only, every presentation a DVP. False, with the faulty object in `faulty`, when one fails.
inline bool check_ddop(const ParsedDdop& p, std::uint16_t* faulty = nullptr) {
  auto fail = [&](std::uint16_t id) {
    if (faulty != nullptr) *faulty = id;
    return false;
  };
  if (p.devices != 1) return fail(0);
  std::vector<std::uint16_t> ids;
  for (const auto& e : p.elements) ids.push_back(e.first);
  for (const auto& e : p.dpds) ids.push_back(e.first);
  for (const auto& e : p.dpts) ids.push_back(e.first);
  for (const auto& e : p.dvps) ids.push_back(e.first);
  std::vector<std::uint16_t> sorted = ids;
  std::sort(sorted.begin(), sorted.end());
  for (std::size_t k = 0; k < sorted.size(); ++k)
    if (sorted[k] == 0 || sorted[k] == 0xFFFF || (k > 0 && sorted[k] == sorted[k - 1]))
      return fail(sorted[k]);
  if (ids.size() + 1 != p.ids.size()) return fail(0xFFFF);  // an ID twice in the pool
  for (const auto& e : p.elements) {
    const std::uint16_t parent = e.second.parent;
    if (parent != 0 && p.elements.count(parent) == 0) return fail(e.first);
    for (std::uint16_t c : e.second.children)
      if (p.dpds.count(c) == 0 && p.dpts.count(c) == 0) return fail(e.first);
  }
  for (const auto& d : p.dpds)
    if (d.second.presentation != 0xFFFF && p.dvps.count(d.second.presentation) == 0)
      return fail(d.first);
  for (const auto& d : p.dpts)
    if (d.second.presentation != 0xFFFF && p.dvps.count(d.second.presentation) == 0)
      return fail(d.first);
  return true;
}

/// A TC as AgIsoStack++'s TaskControllerServer (with a derived class that stores one pool
/// per client and activates it when it parses) answers.
struct FakeTc {
  struct Value {
    core::TimeUs at = 0;
    std::uint16_t element = 0, ddi = 0;
    std::int32_t value = 0;
  };
  struct Pdack {
    std::uint16_t element = 0, ddi = 0;
    std::uint8_t error = 0, command = 0;
  };
  TcPort* ecu_in = nullptr;  ///< what the TC sends, the client's receive side
  std::uint8_t ecu = kTcEcu;
  j1939::TransportProtocol tp{kTc};
  TcPort tp_out;
  bool answer = true;         ///< answer the connection's requests at all
  bool client_known = false;  ///< a Working Set Master seen
  bool enough_memory = true;
  std::uint8_t transfer_error = 0;  ///< Object-pool Transfer Response error bits
  bool parse_on_activate = true;    ///< activation fails (0x01 error, pool error 0x02) if not
  std::uint8_t client_version = 0xFF;
  std::uint8_t client_options = 0xFF;  ///< its Version's options byte
  std::array<std::uint8_t, 2> client_section_control{0xFF, 0xFF};  ///< booms, sections
  std::vector<std::uint8_t> pool;  ///< the pool received (without 0x61)
  std::string stored_structure;    ///< the activated pool's labels, kept across clients
  std::array<std::uint8_t, 7> stored_localization{};
  bool stored = false;
  int pools_received = 0, masters = 0, client_tasks = 0, nacks = 0, version_answers = 0;
  std::vector<std::uint8_t> commands;  ///< every 0xCB00 byte 0 from the ECU, in order
  std::vector<Value> values;
  std::vector<Pdack> pdacks;

  void send(const std::array<std::uint8_t, 8>& d, std::uint8_t to = 0) {
    ecu_in->inject(frame(kPgnProcessData, kTc, to == 0 ? ecu : to, d));
  }
  static std::array<std::uint8_t, 8> blank(std::uint8_t b0) {
    std::array<std::uint8_t, 8> d;
    d.fill(0xFF);
    d[0] = b0;
    return d;
  }
  bool task_active = false;
  std::uint8_t last_client_task_status = 0xFF;
  void status() {
    send({0xFE, 0xFF, 0xFF, 0xFF, static_cast<std::uint8_t>(task_active ? 1 : 0), 0, 0, 0xFF},
         j1939::kGlobalAddress);
  }
  /// A process data command to the client (measurement, request value, set value).
  void command(std::uint8_t cmd, std::uint16_t element, std::uint16_t ddi, std::int32_t value) {
    std::array<std::uint8_t, 8> d;
    d[0] = static_cast<std::uint8_t>(cmd | (element & 0x0F) << 4);
    d[1] = static_cast<std::uint8_t>(element >> 4);
    d[2] = static_cast<std::uint8_t>(ddi);
    d[3] = static_cast<std::uint8_t>(ddi >> 8);
    const auto v = static_cast<std::uint32_t>(value);
    for (int k = 0; k < 4; ++k)
      d[static_cast<std::size_t>(4 + k)] = static_cast<std::uint8_t>(v >> (8 * k));
    send(d);
  }
  std::vector<Value> values_of(std::uint16_t element, std::uint16_t ddi) const {
    std::vector<Value> out;
    for (const Value& v : values)
      if (v.element == element && v.ddi == ddi) out.push_back(v);
    return out;
  }

  void on_process_data(const std::uint8_t* d, std::size_t len, core::TimeUs now) {
    commands.push_back(d[0]);
    const std::uint8_t cmd = d[0] & 0x0F;
    if (cmd == 0xF) {
      if (client_known) ++client_tasks;
      last_client_task_status = d[4];
      return;
    }
    // Anything else from a client it does not know: the server NACKs it.
    if (!client_known && (cmd == 0x1)) {
      ++nacks;
      return;
    }
    const auto element = static_cast<std::uint16_t>(d[0] >> 4 | d[1] << 4);
    const auto ddi = static_cast<std::uint16_t>(d[2] | d[3] << 8);
    std::int32_t value = 0;
    std::memcpy(&value, d + 4, 4);
    switch (d[0]) {
      case 0x00:  // Request Version: ours, then we ask for theirs
        if (!answer) return;
        send({0x10, 4, 0xFF, 0x1F, 0x00, 1, 16, 0});
        send(blank(0x00));
        return;
      case 0x10:
        client_version = d[1];
        client_options = d[3];
        client_section_control = {d[5], d[6]};
        ++version_answers;
        EXPECT_EQ(d[2], 0xFF) << "a client's boot time";
        return;
      case 0x01: {
        if (!answer) return;
        std::array<std::uint8_t, 8> r = blank(0x11);
        if (stored && std::string(reinterpret_cast<const char*>(d + 1), 7) == stored_structure)
          std::memcpy(r.data() + 1, d + 1, 7);
        send(r);
        return;
      }
      case 0x21: {
        if (!answer) return;
        std::array<std::uint8_t, 8> r = blank(0x31);
        if (stored && std::memcmp(d + 1, stored_localization.data(), 7) == 0)
          std::memcpy(r.data() + 1, d + 1, 7);
        send(r);
        return;
      }
      case 0x41: {
        if (!answer) return;
        std::array<std::uint8_t, 8> r = blank(0x51);
        r[1] = enough_memory ? 0 : 1;
        send(r);
        return;
      }
      case 0x61: {
        pool.assign(d + 1, d + len);
        ++pools_received;
        std::array<std::uint8_t, 8> r = blank(0x71);
        r[1] = transfer_error;
        const auto n = static_cast<std::uint32_t>(len - 1);
        for (int k = 0; k < 4; ++k)
          r[static_cast<std::size_t>(2 + k)] = static_cast<std::uint8_t>(n >> (8 * k));
        send(r);
        return;
      }
      case 0x81: {
        if (!answer) return;
        EXPECT_EQ(d[1], 0xFF) << "activate";
        ParsedDdop parsed;
        std::uint16_t faulty = 0xFFFF;
        const bool ok = stored || (parse_on_activate && parse_ddop(pool, parsed) &&
                                   check_ddop(parsed, &faulty));
        std::array<std::uint8_t, 8> r = {0x91, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0, 0xFF};
        if (ok && !stored) {
          stored = true;
          stored_structure = parsed.device.structure_label;
          stored_localization = parsed.device.localization;
        }
        if (!ok) {
          r[1] = 0x01;  // errors in the DDOP
          r[2] = 0x00;
          r[3] = 0x00;
          if (!parse_on_activate) faulty = 10;  // a failure the test names
          r[4] = static_cast<std::uint8_t>(faulty & 0xFF);
          r[5] = static_cast<std::uint8_t>(faulty >> 8);  // parent 0, the faulty object
          r[6] = 0x02;                                    // pool error: missing objects
        }
        send(r);
        return;
      }
      default: break;
    }
    if (cmd == 0x3) values.push_back({now, element, ddi, value});
    if (cmd == 0xD) pdacks.push_back({element, ddi, d[4], static_cast<std::uint8_t>(d[5] & 0x0F)});
  }

  /// Takes the ECU's frames (from its port) as the TC sees them.
  void hear(const TcPort& ecu_out, core::TimeUs now) {
    for (std::size_t i = 0; i < ecu_out.sent_count(); ++i) {
      const bus::CanFrame& f = ecu_out.sent(i);
      const j1939::Id id = j1939::decode_id(f.id);
      if (id.pgn == kPgnWorkingSetMaster && f.data[0] >= 1) {
        ++masters;
        if (!client_known) {
          client_known = true;
          send(blank(0x00));  // "New client detected via WorkingSetMaster. Requesting version."
        }
      }
      if (id.pgn == kPgnProcessData && id.destination == kTc)
        on_process_data(f.data.data(), f.len, now);
      tp.on_frame(f, now, tp_out);
    }
    while (const j1939::TransportMessage* m = tp.front_message()) {
      if (m->pgn == kPgnProcessData) on_process_data(m->data, m->len, now);
      tp.pop_message();
    }
  }
  /// The TC restarts: it forgets the client (not the stored pool).
  void forget_client() {
    client_known = false;
    values.clear();
    pdacks.clear();
  }
};

}  // namespace fg::isobus::testing
