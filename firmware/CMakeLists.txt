# Firmware: one library per module folder, tests beside the code they test; the folders and
# what each may include are firmware/layers.txt (docs/architecture.md, "Module graph").

set(FIELDGRID_FIRMWARE_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wsign-conversion
    -Wnon-virtual-dtor -Wold-style-cast -Wcast-align -Wnull-dereference -Wdouble-promotion)
# Tests keep the core warnings but not the narrowing ones (literals everywhere).
set(FIELDGRID_TEST_WARNINGS -Wall -Wextra -Wshadow)
if(FIELDGRID_WERROR)
  list(APPEND FIELDGRID_FIRMWARE_WARNINGS -Werror)
  list(APPEND FIELDGRID_TEST_WARNINGS -Werror)
endif()

# fg_module(NAME [SOURCES...] [DEPS ...]): a module library with the firmware warning policy;
# without sources a header-only (INTERFACE) one.
function(fg_module name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  if(NOT ARG_SOURCES)
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE ${PROJECT_SOURCE_DIR}/firmware)
    target_link_libraries(${name} INTERFACE ${ARG_DEPS})
    return()
  endif()
  add_library(${name} STATIC ${ARG_SOURCES})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR}/firmware)
  target_compile_options(${name} PRIVATE ${FIELDGRID_FIRMWARE_WARNINGS})
  target_link_libraries(${name} PUBLIC ${ARG_DEPS})
endfunction()

# fg_test(NAME SOURCES... [DEPS ...]): a GoogleTest binary registered with ctest.
function(fg_test name)
  if(NOT FIELDGRID_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_compile_options(${name} PRIVATE ${FIELDGRID_TEST_WARNINGS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  gtest_discover_tests(${name} TEST_PREFIX "${name}." DISCOVERY_TIMEOUT 60)
endfunction()

add_subdirectory(core)
add_subdirectory(sensor)
add_subdirectory(bus)
add_subdirectory(j1939)
add_subdirectory(proto)
add_subdirectory(pose)
add_subdirectory(grid)
add_subdirectory(io)
add_subdirectory(ism)
add_subdirectory(summary)
add_subdirectory(gpio)
add_subdirectory(canopen)
add_subdirectory(isobus)
add_subdirectory(app)
if(NOT FIELDGRID_FUZZ)
  add_subdirectory(bench)
endif()
add_subdirectory(fuzz)
# Last: its layer check lists every target above.
add_subdirectory(tools)
