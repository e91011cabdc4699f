// Capacities of the whole system that more than one module sizes its fixed memory by.
#pragma once

namespace fg::core {

/// Working sections of the implement: the wire's section fields (proto/messages.h) and the
/// footprint's section table (ism/implement) are sized by it.
inline constexpr unsigned kMaxSections = 16;

}  // namespace fg::core
