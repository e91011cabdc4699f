// The inverse particle filter part of fg_bench (ultrasonic_bench.cc), run by grid_bench.cc's main.
#pragma once

namespace fg::bench {

/// Prints how closely the naive ultrasonic baseline matches fieldgrid over one pass.
void print_ultrasonic_agreement();
/// Registers the ultrasonic benchmarks: ISM + fusion of one pass, fieldgrid vs baseline.
void register_ultrasonic();

}  // namespace fg::bench
