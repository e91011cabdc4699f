# io: crash-safe persistence of the global processed-area map and the global tile store.
find_package(Threads REQUIRED)

fg_module(fg_io SOURCES crc32.cc file_ops.cc coverage_store.cc coverage_link.cc tile_store.cc
          global_map.cc
          DEPS fg_core fg_grid Threads::Threads)

fg_test(fg_io_test SOURCES crc32_test.cc spsc_ring_test.cc coverage_store_test.cc
        coverage_store_faults_test.cc coverage_link_test.cc coverage_store_archive_test.cc global_map_test.cc DEPS fg_io)
# Own binary: it replaces malloc/new to count allocations in record_change and the writer.
fg_test(fg_io_alloc_test SOURCES coverage_store_alloc_test.cc DEPS fg_io)
fg_test(fg_io_global_map_alloc_test SOURCES global_map_alloc_test.cc DEPS fg_io)

# Figures, not pass/fail: writer throughput, snapshot and restore time of an 8 Mi-cell map.
add_executable(fg_io_bench coverage_store_bench.cc)
target_compile_options(fg_io_bench PRIVATE ${FIELDGRID_TEST_WARNINGS})
target_link_libraries(fg_io_bench PRIVATE fg_io)

# Figures: bytes per tile and hectare, step() against recenter(), late tiles at 20 m/s.
add_executable(fg_io_global_map_bench global_map_bench.cc)
target_compile_options(fg_io_global_map_bench PRIVATE ${FIELDGRID_TEST_WARNINGS})
target_link_libraries(fg_io_global_map_bench PRIVATE fg_io)
