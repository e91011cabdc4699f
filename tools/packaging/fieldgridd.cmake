# Debian package of the daemon (CPack DEB): what goes where besides the binary and the
# reference configuration (firmware/app/CMakeLists.txt), and the package metadata.
#
#   cmake --build build/host --target fieldgridd && cpack --config build/host/CPackConfig.cmake
#   -> build/host/packages/fieldgridd_<version>-<release>_<arch>.deb   (docs/deployment.md)

# The binary's layout is the package's: CPack installs under /usr; the unit, the conffiles and
# the state directory are absolute because Debian fixes them (/lib: bookworm's unit directory).
set(FIELDGRID_PKG_DIR ${CMAKE_CURRENT_LIST_DIR})
install(FILES ${FIELDGRID_PKG_DIR}/fieldgridd.service DESTINATION /lib/systemd/system)
install(FILES ${FIELDGRID_PKG_DIR}/fieldgridd.env DESTINATION /etc/fieldgrid)
# networkd examples only: an active .network would take over the machine's can0 (docs).
install(FILES ${FIELDGRID_PKG_DIR}/80-fieldgrid-can0.network
              ${FIELDGRID_PKG_DIR}/80-fieldgrid-can1.network
              ${PROJECT_SOURCE_DIR}/firmware/app/fieldgridd.toml
        DESTINATION share/doc/fieldgridd/examples)
# The VT object pool of the reference configuration (vt.object_pool's default; docs/isobus-vt.md).
install(FILES ${PROJECT_SOURCE_DIR}/firmware/isobus/default.fgvp DESTINATION share/fieldgrid/vt)
install(FILES ${FIELDGRID_PKG_DIR}/copyright
              ${PROJECT_SOURCE_DIR}/docs/deployment.md
              ${PROJECT_SOURCE_DIR}/docs/configuration.md
              ${PROJECT_SOURCE_DIR}/docs/reliability.md
        DESTINATION share/doc/fieldgridd)

set(FIELDGRID_PACKAGE_RELEASE "1" CACHE STRING "Debian revision of the fieldgridd package")
set(FIELDGRID_PACKAGE_MAINTAINER "fieldgrid maintainers <fieldgrid@example.invalid>"
    CACHE STRING "Maintainer field of the fieldgridd package")

# dpkg architecture of the TARGET: CPack would ask the build host's dpkg (amd64 when cross).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64)$")
  set(FIELDGRID_DEB_ARCH arm64)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(FIELDGRID_DEB_ARCH amd64)
else()
  message(WARNING "fieldgridd package: no dpkg architecture known for ${CMAKE_SYSTEM_PROCESSOR}")
  set(FIELDGRID_DEB_ARCH ${CMAKE_SYSTEM_PROCESSOR})
endif()
if(FIELDGRID_SANITIZE)
  message(WARNING "fieldgridd package: this is a sanitizer build; do not ship its package")
endif()

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME fieldgridd)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_DIRECTORY ${CMAKE_BINARY_DIR}/packages)
set(CPACK_STRIP_FILES ON)
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "fieldgrid mapping ECU daemon for ISOBUS machines")
set(CPACK_DEBIAN_PACKAGE_DESCRIPTION
    "fieldgridd maps section work states, GNSS and sensor data of an agricultural machine\n\
into occupancy grids and a persisted processed-area map, and publishes them on the\n\
ISOBUS (SAE J1939 / ISO 11783). Runs as the systemd service fieldgridd.service\n\
(Type=notify with a watchdog); configuration in /etc/fieldgrid, state in\n\
/var/lib/fieldgrid.")
set(CPACK_DEBIAN_PACKAGE_MAINTAINER ${FIELDGRID_PACKAGE_MAINTAINER})
set(CPACK_DEBIAN_PACKAGE_SECTION misc)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_RELEASE ${FIELDGRID_PACKAGE_RELEASE})
set(CPACK_DEBIAN_PACKAGE_ARCHITECTURE ${FIELDGRID_DEB_ARCH})
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
if(CMAKE_CROSSCOMPILING)
  # dpkg-shlibdeps cannot see the cross sysroot's libraries: what it finds for the same code
  # built natively on bookworm (tools/test-package.sh checks them against the binary).
  set(CPACK_DEBIAN_PACKAGE_DEPENDS "libc6 (>= 2.35), libgcc-s1 (>= 3.0), libstdc++6 (>= 12)")
  if(LIBGPIOD_FOUND)  # firmware/gpio found the target's libgpiod (its pkg_check_modules)
    string(APPEND CPACK_DEBIAN_PACKAGE_DEPENDS ", libgpiod2 (>= 1.6)")  # also libgpiodcxx
  endif()
else()
  set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
endif()
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "systemd")
set(CPACK_DEBIAN_PACKAGE_SUGGESTS "can-utils")
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${FIELDGRID_PKG_DIR}/debian/conffiles ${FIELDGRID_PKG_DIR}/debian/postinst
    ${FIELDGRID_PKG_DIR}/debian/prerm ${FIELDGRID_PKG_DIR}/debian/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
# cpack must not build every test and benchmark first: build the target fieldgridd, then pack.
set(CMAKE_SKIP_INSTALL_ALL_DEPENDENCY ON)
include(CPack)
