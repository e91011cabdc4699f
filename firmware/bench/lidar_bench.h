// The LiDAR ISM part of fg_bench (lidar_bench.cc), run by grid_bench.cc's main.
#pragma once

namespace fg::bench {

/// Prints how closely each LiDAR baseline matches fieldgrid on the first scans of the drive.
void print_lidar_agreement();
/// Registers the LiDAR benchmarks: ISM + fusion per scan, and one second of sensor data.
void register_lidar();

}  // namespace fg::bench
