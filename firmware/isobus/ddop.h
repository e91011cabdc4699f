// The device description object pool (ISO 11783-10 annex A, binary form) the TC client gives
// a task controller: the implement as a device, a boom and its sections (docs/isobus-tc.md,
// "The TC client (firmware)").
//
// Objects, in pool order (object IDs fixed, element numbers what process data addresses):
//   DVC  id 0      "fieldgrid", software version, the ECU's NAME, serial, labels
//   DET  id 1      type 1 (device)   element 0, parent 0      DPD 116 total area, 119 time
//   DET  id 2      type 2 (function) element 1, parent 1      DPD 141, 67, 160, 161; DPT 134, 135
//   DET  id 10+k   type 4 (section)  element 2+k, parent 2    DPT 134, 135, 67 (k = 0 ..)
//   DPD  id 100..  DPT id 200.. (boom) and 300 + 3 k .. (sections), DVP id 900..
// The layout of each object is what AgIsoStack++'s deserialize_binary_object_pool() reads at
// TC version 4 (the DVC carries the extended structure label's length byte, 0 here).
//
// The structure label is 7 hex digits of the CRC-32 over the pool with the label bytes
// zeroed: a changed implement (sections, widths, offsets, version) gives a new label, so the TC
// asks for the new pool; the same implement gives the same label on every start, so a TC that
// stored it skips the transfer. Built once at start-up into a fixed buffer; no allocation.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace fg::isobus {

inline constexpr int kMaxTcSections = 16;
inline constexpr std::size_t kMaxDdopBytes = 2048;
inline constexpr std::size_t kTcLabelBytes = 7;

/// Data dictionary identifiers (ISO 11783-11) the pool uses.
namespace ddi {
inline constexpr std::uint16_t kActualWorkingWidth = 0x0043;             ///< mm
inline constexpr std::uint16_t kTotalArea = 0x0074;                      ///< m^2
inline constexpr std::uint16_t kEffectiveTotalTime = 0x0077;             ///< s
inline constexpr std::uint16_t kDeviceElementOffsetX = 0x0086;           ///< mm, forward positive
inline constexpr std::uint16_t kDeviceElementOffsetY = 0x0087;           ///< mm, right positive
inline constexpr std::uint16_t kActualWorkState = 0x008D;                ///< 0 off, 1 on
inline constexpr std::uint16_t kSectionControlState = 0x00A0;            ///< 0 manual, 1 auto
inline constexpr std::uint16_t kActualCondensedWorkState1To16 = 0x00A1;  ///< 2 bits a section
}  // namespace ddi

/// Trigger methods of a DPD (ISO 11783-10 A.3, bit field).
namespace trigger {
inline constexpr std::uint8_t kTimeInterval = 0x01;
inline constexpr std::uint8_t kDistanceInterval = 0x02;
inline constexpr std::uint8_t kThresholdLimits = 0x04;
inline constexpr std::uint8_t kOnChange = 0x08;
inline constexpr std::uint8_t kTotal = 0x10;
}  // namespace trigger

/// Element numbers and object IDs (docs/isobus-tc.md's table).
namespace tc_element {
inline constexpr std::uint16_t kDevice = 0;
inline constexpr std::uint16_t kBoom = 1;
inline constexpr std::uint16_t kFirstSection = 2;
}  // namespace tc_element

struct DdopConfig {
  std::array<std::uint8_t, 8> name{};  ///< the ECU's ISO NAME, as claimed (byte 0 first)
  const char* software_version = "0";  ///< up to 32 bytes (longer is cut)
  const char* serial_number = "0";     ///< up to 32 bytes
  int sections = 1;                    ///< 1 .. kMaxTcSections (clamped)
  std::int32_t boom_offset_x_mm = 0;   ///< the boom from the device's reference point
  std::int32_t boom_offset_y_mm = 0;
  std::array<std::int32_t, kMaxTcSections> section_offset_x_mm{};  ///< from the reference
  std::array<std::int32_t, kMaxTcSections> section_offset_y_mm{};  ///< centre, right positive
  std::array<std::int32_t, kMaxTcSections> section_width_mm{};
};

/// One process data variable of the pool (DPD): what a TC may request or trigger.
struct DdopVariable {
  std::uint16_t element = 0;
  std::uint16_t ddi = 0;
  std::uint16_t object_id = 0;
  std::uint8_t triggers = 0;  ///< trigger:: bits
};

class Ddop {
 public:
  static constexpr std::size_t kVariables = 6;

  /// Builds the pool. Linear in the sections; no allocation.
  explicit Ddop(const DdopConfig& config);

  const std::uint8_t* data() const { return bytes_.data(); }
  std::size_t size() const { return size_; }
  const std::array<std::uint8_t, kTcLabelBytes>& structure_label() const { return structure_; }
  const std::array<std::uint8_t, kTcLabelBytes>& localization_label() const {
    return localization_;
  }
  int sections() const { return sections_; }
  std::uint16_t elements() const {
    return static_cast<std::uint16_t>(tc_element::kFirstSection + sections_);
  }
  const std::array<DdopVariable, kVariables>& variables() const { return variables_; }
  /// The DPD of (element, DDI), or nullptr. Constant time (kVariables).
  const DdopVariable* find(std::uint16_t element, std::uint16_t ddi) const;
  /// A DPT's value (the properties: offsets, section widths) of (element, DDI), or false.
  bool property(std::uint16_t element, std::uint16_t ddi, std::int32_t& value) const;

 private:
  void put(std::uint8_t b);
  void put16(std::uint32_t v);
  void put32(std::uint32_t v);
  void put_tag(const char* tag);  ///< the object's three letters ("DVC", "DET", ..)
  void put_string(const char* s);
  void put_dpd(std::uint16_t id, std::uint16_t ddi, std::uint8_t properties, std::uint8_t triggers,
               const char* designator, std::uint16_t presentation);
  void put_dpt(std::uint16_t id, std::uint16_t ddi, std::int32_t value, const char* designator,
               std::uint16_t presentation);
  void put_dvp(std::uint16_t id, std::int32_t offset, float scale, std::uint8_t decimals,
               const char* unit);

  DdopConfig config_;
  int sections_ = 1;
  std::array<std::uint8_t, kMaxDdopBytes> bytes_{};
  std::size_t size_ = 0;
  std::array<std::uint8_t, kTcLabelBytes> structure_{};
  std::array<std::uint8_t, kTcLabelBytes> localization_{};
  std::array<DdopVariable, kVariables> variables_{};
};

}  // namespace fg::isobus
