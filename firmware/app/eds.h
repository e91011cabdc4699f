// The EDS (CiA 306 electronic data sheet, INI) of the object dictionary: what
// `fieldgridd --print-eds` writes and the gateway ships (gateway/src/fieldgrid/data/
// fieldgrid.eds, kept equal by the ctest fieldgridd_eds_shipped). Defaults are the schema's.
// Start-up / tool use: allocates.
#pragma once

#include <string>

#include "app/config_objects.h"

namespace fg::app {

/// The EDS text of `objects` (built from the default configuration for the shipped file).
std::string eds_text(const ConfigObjects& objects);

}  // namespace fg::app
