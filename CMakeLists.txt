cmake_minimum_required(VERSION 3.25)
project(fieldgrid VERSION 0.1.0 LANGUAGES CXX)

# One place for the language level and the warning policy of everything we build.
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(FIELDGRID_WERROR "Treat firmware warnings as errors" ON)
option(FIELDGRID_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(FIELDGRID_TESTS "Build the firmware unit tests" ON)

if(FIELDGRID_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

# Pin floating-point contraction so x86-64 and aarch64 compute the same bits.
add_compile_options(-ffp-contract=off)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_path(TOMLPLUSPLUS_INCLUDE_DIR toml++/toml.h REQUIRED)

if(FIELDGRID_TESTS)
  enable_testing()
  if(CMAKE_CROSSCOMPILING)
    # The packaged prebuilt gtest is host-only; build it from Debian's sources.
    add_subdirectory(/usr/src/googletest ${CMAKE_BINARY_DIR}/googletest EXCLUDE_FROM_ALL)
  else()
    find_package(GTest REQUIRED)
  endif()
  include(GoogleTest)
endif()

add_subdirectory(firmware)
