# Tools built with the firmware, not shipped.

# Encodes/decodes messages on stdin/stdout so the DBC and navigation agreement tests can drive
# the firmware's codecs (and its geodesy) from Python (hil_tests/test_dbc_agreement.py,
# hil_tests/test_navigation_agreement.py).
add_executable(fieldgrid_codec codec_cli.cc)
target_compile_options(fieldgrid_codec PRIVATE ${FIELDGRID_FIRMWARE_WARNINGS})
target_link_libraries(fieldgrid_codec PRIVATE fg_proto fg_pose)
