# Benchmarks of the grid engine and the LiDAR ISMs beside naive baselines (docs/performance.md).
# Optional: built only in optimised builds and only when Google Benchmark (Debian:
# libbenchmark-dev) is found.
# `cmake --build build/host --target bench` builds and runs them.
option(FIELDGRID_BENCH_ANY_BUILD "Build fg_bench in non-release builds too (figures meaningless)" OFF)

if(NOT CMAKE_BUILD_TYPE MATCHES "^(Release|RelWithDebInfo)$" AND NOT FIELDGRID_BENCH_ANY_BUILD)
  message(STATUS "fieldgrid bench: skipped in the ${CMAKE_BUILD_TYPE} build (use the host preset)")
  return()
endif()
# The maximum configured load (max_load.toml) through the real daemon on fake ports
# (max_load.{h,cc}): fg_bench_daemon prints its cycle and stage times (no Google Benchmark
# needed); fg_bench_max_load_test checks the file and that a short run exercises every input.
set(FIELDGRID_MAX_LOAD_SOURCES max_load.cc workloads.cc)
set(FIELDGRID_MAX_LOAD_TOML "${CMAKE_CURRENT_SOURCE_DIR}/max_load.toml")
add_executable(fg_bench_daemon daemon_bench.cc ${FIELDGRID_MAX_LOAD_SOURCES})
target_compile_options(fg_bench_daemon PRIVATE ${FIELDGRID_TEST_WARNINGS})
target_compile_definitions(fg_bench_daemon PRIVATE FIELDGRID_MAX_LOAD_TOML="${FIELDGRID_MAX_LOAD_TOML}")
target_link_libraries(fg_bench_daemon PRIVATE fg_app)
add_custom_target(bench_daemon COMMAND fg_bench_daemon DEPENDS fg_bench_daemon USES_TERMINAL
                  COMMENT "fg_bench_daemon: the maximum configured load through the daemon (docs/performance.md)")
fg_test(fg_bench_max_load_test SOURCES max_load_test.cc ${FIELDGRID_MAX_LOAD_SOURCES}
        DEPS fg_app)
if(TARGET fg_bench_max_load_test)
  target_compile_definitions(fg_bench_max_load_test PRIVATE
                             FIELDGRID_MAX_LOAD_TOML="${FIELDGRID_MAX_LOAD_TOML}")
endif()

find_package(benchmark QUIET)
if(NOT benchmark_FOUND)
  message(STATUS "fieldgrid bench: Google Benchmark not found (apt install libbenchmark-dev), skipped")
  return()
endif()

add_executable(fg_bench grid_bench.cc lidar_bench.cc workloads.cc ultrasonic_bench.cc camera_bench.cc summary_bench.cc)
target_compile_options(fg_bench PRIVATE ${FIELDGRID_TEST_WARNINGS})
target_link_libraries(fg_bench PRIVATE fg_grid fg_ism fg_ism_implement fg_ism_lidar fg_ism_ultrasonic fg_ism_camera fg_summary benchmark::benchmark)

# Optional peer: MRPT's occupancy grid beside the planar ISM (mrpt_bench.cc). Its imported
# targets' headers are system headers, so our warning flags (and -Werror) do not reach them.
find_package(mrpt-maps QUIET)
find_package(mrpt-obs QUIET)
if(mrpt-maps_FOUND AND mrpt-obs_FOUND)
  message(STATUS "fieldgrid bench: MRPT ${mrpt-maps_VERSION} found, the MRPT peer is built")
  target_sources(fg_bench PRIVATE mrpt_bench.cc)
  target_compile_definitions(fg_bench PRIVATE FIELDGRID_HAVE_MRPT)
  target_link_libraries(fg_bench PRIVATE mrpt::maps mrpt::obs)
  if(FIELDGRID_TESTS)
    # The bench's start-up checks (beam landing, map agreement floor) fail the run; then one
    # repetition of the two MRPT cases (one lap each, about 0.2 s).
    add_test(NAME fg_bench.mrpt_agreement
             COMMAND fg_bench --benchmark_filter=mrpt --benchmark_repetitions=1)
  endif()
else()
  message(STATUS "fieldgrid bench: MRPT not found (apt-get install libmrpt-maps-dev "
                 "libmrpt-obs-dev), the MRPT peer is skipped")
endif()

add_custom_target(bench COMMAND fg_bench DEPENDS fg_bench USES_TERMINAL
                  COMMENT "fg_bench: grid engine and LiDAR ISMs vs baselines (docs/performance.md)")
