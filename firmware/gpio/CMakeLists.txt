# GPIO: the implement work switch, the status LED and an external-watchdog output (docs/gpio.md).
# The libgpiod 1.6 backend is built when pkg-config finds libgpiodcxx; without it a config that
# enables GPIO is refused at start-up (gpiod_board.h).
set(FIELDGRID_LIBGPIOD OFF)
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND AND (NOT CMAKE_CROSSCOMPILING OR DEFINED ENV{PKG_CONFIG_LIBDIR}))
  # A cross build uses pkg-config only when pointed at the target's .pc files, never the build
  # machine's library.
  pkg_check_modules(LIBGPIOD QUIET IMPORTED_TARGET libgpiodcxx>=1.6 libgpiod>=1.6)
  if(LIBGPIOD_FOUND)
    set(FIELDGRID_LIBGPIOD ON)
  endif()
endif()
message(STATUS "fieldgrid GPIO: libgpiod backend ${FIELDGRID_LIBGPIOD}")

fg_module(fg_gpio SOURCES gpio_config.cc work_switch.cc status_led.cc gpiod_board.cc DEPS fg_core)
if(FIELDGRID_LIBGPIOD)
  target_compile_definitions(fg_gpio PRIVATE FIELDGRID_HAVE_LIBGPIOD=1)
  target_link_libraries(fg_gpio PRIVATE PkgConfig::LIBGPIOD)
endif()

# Debounce, blink patterns, panel, config checks on fakes with injected time; no allocation in
# the cycle (this binary counts heap allocations).
fg_test(fg_gpio_test SOURCES gpio_test.cc DEPS fg_gpio)
# The libgpiod backend against a real gpio-sim chip it creates through configfs (the VM tier,
# tools/vm/run.sh); skips where there is none. The missing-chip error is checked everywhere.
if(FIELDGRID_LIBGPIOD)
  fg_test(fg_gpio_gpiod_test SOURCES gpiod_board_test.cc DEPS fg_gpio)
endif()
