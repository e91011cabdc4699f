# Benchmarks of the grid engine and the LiDAR ISMs beside naive baselines (docs/performance.md).
# Optional: built only in optimised builds and only when Google Benchmark (Debian:
# libbenchmark-dev) is found.
# `cmake --build build/host --target bench` builds and runs them.
option(FIELDGRID_BENCH_ANY_BUILD "Build fg_bench in non-release builds too (figures meaningless)" OFF)

if(NOT CMAKE_BUILD_TYPE MATCHES "^(Release|RelWithDebInfo)$" AND NOT FIELDGRID_BENCH_ANY_BUILD)
  message(STATUS "fieldgrid bench: skipped in the ${CMAKE_BUILD_TYPE} build (use the host preset)")
  return()
endif()
find_package(benchmark QUIET)
if(NOT benchmark_FOUND)
  message(STATUS "fieldgrid bench: Google Benchmark not found (apt install libbenchmark-dev), skipped")
  return()
endif()

add_executable(fg_bench grid_bench.cc lidar_bench.cc workloads.cc ultrasonic_bench.cc camera_bench.cc summary_bench.cc)
target_compile_options(fg_bench PRIVATE ${FIELDGRID_TEST_WARNINGS})
target_link_libraries(fg_bench PRIVATE fg_grid fg_ism fg_ism_implement fg_ism_lidar fg_ism_ultrasonic fg_ism_camera fg_summary benchmark::benchmark)

add_custom_target(bench COMMAND fg_bench DEPENDS fg_bench USES_TERMINAL
                  COMMENT "fg_bench: grid engine and LiDAR ISMs vs baselines (docs/performance.md)")
