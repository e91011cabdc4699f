# ISOBUS test peers: a VT server, a TC server and a VT+TC client built on AgIsoStack++ (MIT), an
# independent stack, for testing fieldgrid's own ISOBUS clients against. Configured by
# tools/build-isobus-peer.sh, which unpacks the pristine AgIsoStack++ archive into the build
# directory and passes its location as AGISOSTACK_DIR. Nothing here downloads anything.
cmake_minimum_required(VERSION 3.16)
project(fieldgrid_isobus_peer LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

if(NOT AGISOSTACK_DIR OR NOT EXISTS "${AGISOSTACK_DIR}/CMakeLists.txt")
  message(FATAL_ERROR "AGISOSTACK_DIR must name the unpacked AgIsoStack++ source tree")
endif()
get_filename_component(FIELDGRID_REPO "${CMAKE_CURRENT_LIST_DIR}/../.." ABSOLUTE)

# AgIsoStack++ offline: no tests (they FetchContent GoogleTest), no examples, SocketCAN driver
# only (our udp_multicast plugin lives here, not in the stack).
set(BUILD_TESTING OFF CACHE BOOL "" FORCE)
set(BUILD_EXAMPLES OFF CACHE BOOL "" FORCE)
set(CAN_DRIVER "SocketCAN" CACHE STRING "" FORCE)
set(FETCHCONTENT_FULLY_DISCONNECTED ON CACHE BOOL "" FORCE)
add_subdirectory("${AGISOSTACK_DIR}" agisostack EXCLUDE_FROM_ALL)

# fieldgrid's python-can udp_multicast port (firmware/bus), compiled from the firmware sources
# as they are; only what the port needs (fg_core's clock).
add_library(fg_peer_bus STATIC
  ${FIELDGRID_REPO}/firmware/core/clock.cc
  ${FIELDGRID_REPO}/firmware/bus/msgpack_frame.cc
  ${FIELDGRID_REPO}/firmware/bus/udp_multicast_port.cc)
target_include_directories(fg_peer_bus PUBLIC ${FIELDGRID_REPO}/firmware)

add_library(isobus_peer_common STATIC
  udp_multicast_plugin.cpp
  peer_common.cpp)
target_include_directories(isobus_peer_common PUBLIC ${CMAKE_CURRENT_LIST_DIR})
target_link_libraries(isobus_peer_common PUBLIC fg_peer_bus isobus::Isobus
                      isobus::HardwareIntegration isobus::Utility)
target_compile_options(isobus_peer_common PRIVATE -Wall -Wextra)

foreach(peer isobus_vt_peer isobus_tc_peer isobus_client_peer)
  add_executable(${peer} ${peer}.cpp)
  target_link_libraries(${peer} PRIVATE isobus_peer_common)
  target_compile_options(${peer} PRIVATE -Wall -Wextra)
endforeach()
