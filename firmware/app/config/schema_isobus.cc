// Schema rows of [vt], the tractor's Universal Terminal (docs/isobus-vt.md), and [tc], its task
// controller (docs/isobus-tc.md).
#include "app/config/schema.h"

namespace fg::app::schema {

std::vector<Row<Config>> vt_keys() {
  return {
      flag(
          "vt.enabled",
          "Show the ECU on the tractor's Universal Terminal (ISO 11783-6 VT client): upload "
          "vt.object_pool, keep the numbers, sections and coverage picture up to date.",
          [](auto& c) -> auto& { return c.vt.enabled; }),
      text(
          "vt.object_pool", "a .fgvp file made by fieldgrid vt pool",
          "The object pool for this implement (its section count must match "
          "implement.section_widths_m); a missing or damaged file is a start-up error.",
          [](auto& c) -> auto& { return c.vt.object_pool; }),
      number(
          "vt.picture_cell_m", 0.25, 50, kM,
          "Ground size of one cell of the coverage picture around the machine.",
          [](auto& c) -> auto& { return c.vt.picture_cell_m; }),
      number(
          "vt.bus_budget_percent", 0.5, 30, kPercent,
          "Share of the ISOBUS bit rate for commands to the VT and their responses (8-byte "
          "frames, 2 x 160 bits a change); changes beyond it wait.",
          [](auto& c) -> auto& { return c.vt.bus_budget_percent; }),
      number(
          "vt.upload_bus_percent", 1, 80, kPercent,
          "Share of the bit rate the object pool's transfer may take (once per pool version: "
          "the VT stores it and loads it on the next start).",
          [](auto& c) -> auto& { return c.vt.upload_bus_percent; }),
      flag(
          "tc.enabled",
          "Document the work through the tractor's task controller (ISO 11783-10 TC client): "
          "the device description of the implement, processed area, time, width and section "
          "states on the TC's requests and measurement triggers.",
          [](auto& c) -> auto& { return c.tc.enabled; }),
      number(
          "tc.bus_budget_percent", 0.5, 30, kPercent,
          "Share of the ISOBUS bit rate for values, answers and acknowledgements to the TC "
          "(8-byte frames, 160 bits each); due values beyond it wait.",
          [](auto& c) -> auto& { return c.tc.bus_budget_percent; }),
  };
}

}  // namespace fg::app::schema
