// The MRPT peer of fg_bench (mrpt_bench.cc), run by grid_bench.cc's main. Built only when CMake
// finds MRPT (FIELDGRID_HAVE_MRPT); without it the stubs below say how to get it.
#pragma once

#include <cstdio>

namespace fg::bench {

#ifdef FIELDGRID_HAVE_MRPT
/// Checks that both libraries land the first, middle and last beam in the same cell, drives the
/// room once through both and prints the cell-by-cell agreement of the final maps. False (after
/// a message on stderr) when a check fails or agreement is below its floor.
bool print_mrpt_agreement();
/// Registers planar scan insertion per scan: fieldgrid's planar ISM + fuse, and MRPT's
/// COccupancyGridMap2D::insertObservation, on the same scans.
void register_mrpt();
#else
inline bool print_mrpt_agreement() {
  std::printf(
      "\nMRPT peer skipped: MRPT was not found at configure time (apt-get install "
      "libmrpt-maps-dev libmrpt-obs-dev, or tools/bench.sh --with-mrpt)\n");
  return true;
}
inline void register_mrpt() {}
#endif

}  // namespace fg::bench
