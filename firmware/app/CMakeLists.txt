# The configuration: config.cc parses; config/ holds the schema rows per section, the checks
# across keys with the ISM configurations built from them, and the TOML guard. The daemon:
# daemon.cc owns the stages (ingest, pose_stage, map_stage, publications), the sensor channels
# and the fault monitor. service_notify.cc: sd_notify(3) spoken directly (no libsystemd):
# READY / WATCHDOG / STATUS / STOPPING.
fg_module(fg_app
          SOURCES config.cc config/schema.cc config/schema_node.cc config/schema_machine.cc
                  config/schema_lidar.cc config/schema_ultrasonic.cc config/schema_camera.cc
                  config/schema_map_gpio.cc config/schema_isobus.cc config/resolve.cc config/toml_guard.cc
                  daemon.cc ingest.cc pose_stage.cc map_stage.cc cost_model.cc lidar_channel.cc
                  ultrasonic_channel.cc camera_channel.cc fault_monitor.cc publications.cc
                  anchor_gate.cc source_selector.cc pose_inputs.cc service_notify.cc new_field.cc
                  prior_delivery.cc vt_display.cc tc_display.cc
                  config_objects.cc config_file.cc eds.cc canopen_sensors.cc
          DEPS fg_bus fg_canopen fg_core fg_gpio fg_grid fg_io fg_ism fg_ism_camera fg_ism_implement
               fg_isobus fg_ism_lidar fg_ism_ultrasonic fg_j1939 fg_pose fg_proto fg_sensor
               fg_summary)
target_include_directories(fg_app PRIVATE ${TOMLPLUSPLUS_INCLUDE_DIR})
# 1018h sub 3 and the EDS carry the product version.
target_compile_definitions(fg_app PRIVATE FIELDGRID_VERSION="${PROJECT_VERSION}")

add_executable(fieldgridd main.cc)
target_compile_options(fieldgridd PRIVATE ${FIELDGRID_FIRMWARE_WARNINGS})
target_link_libraries(fieldgridd PRIVATE fg_app)
# --version: the project's version, and git describe of the tree it was configured from
# ("unknown" outside a git checkout, e.g. a source package).
execute_process(COMMAND git describe --always --dirty --tags
                WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} OUTPUT_VARIABLE FIELDGRID_GIT_DESCRIBE
                OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET RESULT_VARIABLE fieldgrid_git_rc)
if(NOT fieldgrid_git_rc EQUAL 0 OR FIELDGRID_GIT_DESCRIBE STREQUAL "")
  set(FIELDGRID_GIT_DESCRIBE "unknown")
endif()
# A commit or checkout appends to the git directory's logs/HEAD: configure again then, so the
# describe follows the tree (edits since the last configure show only at the next one).
execute_process(COMMAND git rev-parse --absolute-git-dir WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                OUTPUT_VARIABLE fieldgrid_git_dir OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(EXISTS "${fieldgrid_git_dir}/logs/HEAD")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${fieldgrid_git_dir}/logs/HEAD")
endif()
target_compile_definitions(fieldgridd PRIVATE FIELDGRID_VERSION="${PROJECT_VERSION}"
                           FIELDGRID_GIT_DESCRIBE="${FIELDGRID_GIT_DESCRIBE}"
                           FIELDGRID_BUILD_TYPE="$<IF:$<CONFIG:>,none,$<CONFIG>>")

add_test(NAME fieldgridd_version COMMAND fieldgridd --version)
set_tests_properties(fieldgridd_version PROPERTIES
  PASS_REGULAR_EXPRESSION "^fieldgridd ${PROJECT_VERSION} \\([^,]+, [A-Za-z]+\\)\n$")

# The EDS the gateway ships must be the one the firmware's dictionary writes (regenerate with
# tools/gen_docs.py; docs/canopen.md). The daemon runs under the cross build's emulator, if any
# (sh is the command, so ctest does not add it itself).
add_test(NAME fieldgridd_eds_shipped
         COMMAND sh -c "eds=\"$1\"; shift; \"$@\" --print-eds | diff -u \"$eds\" -" sh
                 ${PROJECT_SOURCE_DIR}/gateway/src/fieldgrid/protocol/fieldgrid.eds
                 ${CMAKE_CROSSCOMPILING_EMULATOR} $<TARGET_FILE:fieldgridd>)

# Installed layout of the Debian package (tools/packaging/fieldgridd.cmake adds the unit,
# the environment file and the docs; CPack's prefix is /usr).
install(TARGETS fieldgridd RUNTIME DESTINATION bin)
install(FILES fieldgridd.toml DESTINATION /etc/fieldgrid)

fg_test(fg_app_test SOURCES config_test.cc daemon_test.cc network_test.cc executive_test.cc
        anchor_gate_test.cc source_selector_test.cc trust_test.cc coverage_link_sweep_test.cc
        gnss_serial_test.cc
        canopen_test.cc canopen_sensors_test.cc global_layers_test.cc prior_delivery_test.cc
        vt_display_test.cc
        DEPS fg_app)
if(TARGET fg_app_test)
  target_compile_definitions(fg_app_test PRIVATE FIELDGRID_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
# The EKF driven from wire frames through the codecs and pose_inputs, and its change indicator:
# the committed CSV in the source tree (pose/testdata/, the pose module's numbers); the test
# reads it and, with FIELDGRID_REGENERATE_CHANGE_INDICATOR=1 in the environment, rewrites it.
fg_test(fg_app_ekf_test SOURCES ekf_test.cc DEPS fg_app)
if(TARGET fg_app_ekf_test)
  target_compile_definitions(fg_app_ekf_test PRIVATE
    FIELDGRID_POSE_TESTDATA_DIR="${PROJECT_SOURCE_DIR}/firmware/pose/testdata")
endif()
# The daemon with the work switch, LED and watchdog on gpio's fakes (GPIO injected, no hardware).
fg_test(fg_app_gpio_test SOURCES daemon_gpio_test.cc DEPS fg_app)
# Own binary: it replaces malloc/new to count allocations in the loaded steady state.
fg_test(fg_app_alloc_test SOURCES alloc_test.cc DEPS fg_app)
# Own binary: fork + SIGKILL at >= 50 random moments of a real-time pass of the store (~40 s),
# here because the pass sweeps a real footprint (io and ism together).
fg_test(fg_app_store_kill_test SOURCES coverage_store_kill_test.cc DEPS fg_app)
# Own binary too (it counts allocations): a real AF_UNIX socket stands in for systemd's.
fg_test(fg_service_notify_test SOURCES service_notify_test.cc DEPS fg_app)
