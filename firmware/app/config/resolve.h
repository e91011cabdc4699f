// Validation across keys, in one place, and what is built once from the validated keys.
// Internal to fg_app; start-up only.
#pragma once

#include <string>
#include <vector>

#include "app/config.h"

namespace fg::app::schema {

/// The checks that involve several keys, run once every key has passed its row: one message
/// per problem, naming the keys, the values and what is allowed. Builds `c.resolved` (the
/// enabled sensors' ISM configurations, whose builders are part of the checks) and the
/// estimator's origin from the pose.origin_* keys.
void check_and_resolve(Config& c, std::vector<std::string>& errors);

}  // namespace fg::app::schema
