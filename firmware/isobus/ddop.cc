#include "isobus/ddop.h"

#include <algorithm>
#include <cstring>

#include "io/crc32.h"

namespace fg::isobus {
namespace {

constexpr std::size_t kMaxStringBytes = 32;  ///< TC version 3's designator limit, held by v4
constexpr std::uint8_t kDefaultSet = 0x01;   ///< DPD property: member of the default set
constexpr std::uint16_t kNoPresentation = 0xFFFF;

// Object IDs (docs/isobus-tc.md).
constexpr std::uint16_t kDeviceId = 0;
constexpr std::uint16_t kDeviceElementId = 1;
constexpr std::uint16_t kBoomId = 2;
constexpr std::uint16_t kFirstSectionId = 10;
constexpr std::uint16_t kTotalAreaId = 100;
constexpr std::uint16_t kTotalTimeId = 101;
constexpr std::uint16_t kWorkStateId = 110;
constexpr std::uint16_t kWidthId = 111;
constexpr std::uint16_t kSectionControlId = 112;
constexpr std::uint16_t kCondensedId = 113;
constexpr std::uint16_t kBoomOffsetXId = 200;
constexpr std::uint16_t kBoomOffsetYId = 201;
constexpr std::uint16_t kFirstSectionPropertyId = 300;  ///< 300 + 3 k: X, Y, width
constexpr std::uint16_t kMetresId = 900;                ///< mm shown as m
constexpr std::uint16_t kHectaresId = 901;              ///< m^2 shown as ha
constexpr std::uint16_t kHoursId = 902;                 ///< s shown as h

// Localisation label (ISO 11783-10 B.6, the language command's layout): "en", decimal point
// and time format 0, date format 0, every unit system 0 (metric), reserved 0xFF. The same
// bytes the gateway's TaskData export writes (`G`).
constexpr std::array<std::uint8_t, kTcLabelBytes> kLocalization{'e', 'n', 0, 0, 0, 0, 0xFF};

}  // namespace

Ddop::Ddop(const DdopConfig& config)
    : config_(config),
      sections_(std::clamp(config.sections, 1, kMaxTcSections)),
      localization_(kLocalization) {
  // DVC (A.2): designator, software version, NAME, serial, structure label, localisation
  // label, extended structure label (v4: its length, 0).
  put_tag("DVC");
  put16(kDeviceId);
  put_string("fieldgrid");
  put_string(config_.software_version);
  for (std::uint8_t b : config_.name) put(b);
  put_string(config_.serial_number);
  const std::size_t label_at = size_;
  for (std::size_t k = 0; k < kTcLabelBytes; ++k) put(0);
  for (std::uint8_t b : localization_) put(b);
  put(0);

  // DET (A.3): type, designator, element number, parent object, children.
  auto put_det = [this](std::uint16_t id, std::uint8_t type, const char* designator,
                        std::uint16_t element, std::uint16_t parent, const std::uint16_t* children,
                        std::size_t count) {
    put_tag("DET");
    put16(id);
    put(type);
    put_string(designator);
    put16(element);
    put16(parent);
    put16(static_cast<std::uint32_t>(count));
    for (std::size_t k = 0; k < count; ++k) put16(children[k]);
  };
  const std::uint16_t device_children[] = {kTotalAreaId, kTotalTimeId};
  put_det(kDeviceElementId, 1, "fieldgrid", tc_element::kDevice, kDeviceId, device_children, 2);
  // A DET's children are its DPDs and DPTs only (AgIsoStack++ refuses other kinds); the
  // sections hang from the boom through their parent field.
  const std::uint16_t boom_children[] = {kWorkStateId, kWidthId,       kSectionControlId,
                                         kCondensedId, kBoomOffsetXId, kBoomOffsetYId};
  put_det(kBoomId, 2, "boom", tc_element::kBoom, kDeviceElementId, boom_children, 6);
  for (int k = 0; k < sections_; ++k) {
    // "section 1" .. "section 16".
    char designator[] = "section 16";
    const int number = k + 1;
    std::size_t at = 8;
    if (number >= 10) designator[at++] = static_cast<char>('0' + number / 10);
    designator[at++] = static_cast<char>('0' + number % 10);
    designator[at] = '\0';
    const auto first = static_cast<std::uint16_t>(kFirstSectionPropertyId + 3 * k);
    const std::uint16_t children[] = {first, static_cast<std::uint16_t>(first + 1),
                                      static_cast<std::uint16_t>(first + 2)};
    put_det(static_cast<std::uint16_t>(kFirstSectionId + k), 4, designator,
            static_cast<std::uint16_t>(tc_element::kFirstSection + k), kBoomId, children, 3);
  }

  // DPD (A.4): the variables. Totals go on the device element (a TC logs totals there), the
  // boom's state on the boom. Every DPD offers time, distance and on-change triggers; the
  // totals thresholds and the total bit as well.
  constexpr std::uint8_t kState =
      trigger::kTimeInterval | trigger::kDistanceInterval | trigger::kOnChange;
  constexpr std::uint8_t kTotals = kState | trigger::kThresholdLimits | trigger::kTotal;
  variables_ = {{
      {tc_element::kDevice, ddi::kTotalArea, kTotalAreaId, kTotals},
      {tc_element::kDevice, ddi::kEffectiveTotalTime, kTotalTimeId, kTotals},
      {tc_element::kBoom, ddi::kActualWorkState, kWorkStateId, kState},
      {tc_element::kBoom, ddi::kActualWorkingWidth, kWidthId, kState | trigger::kThresholdLimits},
      {tc_element::kBoom, ddi::kSectionControlState, kSectionControlId, kState},
      {tc_element::kBoom, ddi::kActualCondensedWorkState1To16, kCondensedId, kState},
  }};
  put_dpd(kTotalAreaId, ddi::kTotalArea, kDefaultSet, kTotals, "Total area", kHectaresId);
  put_dpd(kTotalTimeId, ddi::kEffectiveTotalTime, kDefaultSet, kTotals, "Work time", kHoursId);
  put_dpd(kWorkStateId, ddi::kActualWorkState, kDefaultSet, kState, "Work state", kNoPresentation);
  put_dpd(kWidthId, ddi::kActualWorkingWidth, kDefaultSet, kState | trigger::kThresholdLimits,
          "Working width", kMetresId);
  put_dpd(kSectionControlId, ddi::kSectionControlState, 0, kState, "Section control",
          kNoPresentation);
  put_dpd(kCondensedId, ddi::kActualCondensedWorkState1To16, kDefaultSet, kState, "Sections 1-16",
          kNoPresentation);

  // DPT (A.5): the geometry.
  put_dpt(kBoomOffsetXId, ddi::kDeviceElementOffsetX, config_.boom_offset_x_mm, "Offset X",
          kMetresId);
  put_dpt(kBoomOffsetYId, ddi::kDeviceElementOffsetY, config_.boom_offset_y_mm, "Offset Y",
          kMetresId);
  for (int k = 0; k < sections_; ++k) {
    const auto ks = static_cast<std::size_t>(k);
    const auto first = static_cast<std::uint16_t>(kFirstSectionPropertyId + 3 * k);
    put_dpt(first, ddi::kDeviceElementOffsetX, config_.section_offset_x_mm[ks], "Offset X",
            kMetresId);
    put_dpt(static_cast<std::uint16_t>(first + 1), ddi::kDeviceElementOffsetY,
            config_.section_offset_y_mm[ks], "Offset Y", kMetresId);
    put_dpt(static_cast<std::uint16_t>(first + 2), ddi::kActualWorkingWidth,
            config_.section_width_mm[ks], "Width", kMetresId);
  }

  // DVP (A.6): shown value = (value + offset) x scale.
  put_dvp(kMetresId, 0, 0.001f, 2, "m");
  put_dvp(kHectaresId, 0, 0.0001f, 2, "ha");
  put_dvp(kHoursId, 0, 1.0f / 3600.0f, 1, "h");

  // The structure label: 7 hex digits of the CRC over the pool with the label zeroed.
  const std::uint32_t crc = io::crc32(bytes_.data(), size_) & 0x0FFFFFFFu;
  constexpr char kHex[] = "0123456789ABCDEF";
  for (std::size_t k = 0; k < kTcLabelBytes; ++k)
    structure_[k] = static_cast<std::uint8_t>(kHex[(crc >> (4 * (6 - k))) & 0xF]);
  std::memcpy(bytes_.data() + label_at, structure_.data(), kTcLabelBytes);
}

const DdopVariable* Ddop::find(std::uint16_t element, std::uint16_t ddi_) const {
  for (const DdopVariable& v : variables_)
    if (v.element == element && v.ddi == ddi_) return &v;
  return nullptr;
}

bool Ddop::property(std::uint16_t element, std::uint16_t ddi_, std::int32_t& value) const {
  if (element == tc_element::kBoom && ddi_ == ddi::kDeviceElementOffsetX) {
    value = config_.boom_offset_x_mm;
    return true;
  }
  if (element == tc_element::kBoom && ddi_ == ddi::kDeviceElementOffsetY) {
    value = config_.boom_offset_y_mm;
    return true;
  }
  if (element < tc_element::kFirstSection || element >= elements()) return false;
  const auto k = static_cast<std::size_t>(element - tc_element::kFirstSection);
  switch (ddi_) {
    case ddi::kDeviceElementOffsetX: value = config_.section_offset_x_mm[k]; return true;
    case ddi::kDeviceElementOffsetY: value = config_.section_offset_y_mm[k]; return true;
    case ddi::kActualWorkingWidth: value = config_.section_width_mm[k]; return true;
    default: return false;
  }
}

void Ddop::put(std::uint8_t b) {
  // kMaxDdopBytes holds 16 sections and 32-byte strings (1 857 bytes; the Ddop tests).
  if (size_ < bytes_.size()) bytes_[size_++] = b;
}
void Ddop::put16(std::uint32_t v) {
  put(static_cast<std::uint8_t>(v & 0xFF));
  put(static_cast<std::uint8_t>((v >> 8) & 0xFF));
}
void Ddop::put32(std::uint32_t v) {
  put16(v & 0xFFFF);
  put16(v >> 16);
}
void Ddop::put_tag(const char* tag) {
  for (int k = 0; k < 3; ++k) put(static_cast<std::uint8_t>(tag[k]));
}
void Ddop::put_string(const char* s) {
  const std::size_t n = s == nullptr ? 0 : std::min(std::strlen(s), kMaxStringBytes);
  put(static_cast<std::uint8_t>(n));
  for (std::size_t k = 0; k < n; ++k) put(static_cast<std::uint8_t>(s[k]));
}
void Ddop::put_dpd(std::uint16_t id, std::uint16_t ddi_, std::uint8_t properties,
                   std::uint8_t triggers, const char* designator, std::uint16_t presentation) {
  put_tag("DPD");
  put16(id);
  put16(ddi_);
  put(properties);
  put(triggers);
  put_string(designator);
  put16(presentation);
}
void Ddop::put_dpt(std::uint16_t id, std::uint16_t ddi_, std::int32_t value, const char* designator,
                   std::uint16_t presentation) {
  put_tag("DPT");
  put16(id);
  put16(ddi_);
  put32(static_cast<std::uint32_t>(value));
  put_string(designator);
  put16(presentation);
}
void Ddop::put_dvp(std::uint16_t id, std::int32_t offset, float scale, std::uint8_t decimals,
                   const char* unit) {
  put_tag("DVP");
  put16(id);
  put32(static_cast<std::uint32_t>(offset));
  std::uint32_t bits = 0;
  static_assert(sizeof bits == sizeof scale, "IEEE 754 single");
  std::memcpy(&bits, &scale, sizeof bits);
  put32(bits);  // little-endian, as the pool's integers
  put(decimals);
  put_string(unit);
}

}  // namespace fg::isobus
