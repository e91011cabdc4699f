# Fuzz targets for every parser (docs/testing.md, "Fuzzing"). Each target is one
# LLVMFuzzerTestOneInput in <name>_fuzz.cc with its seed corpus (and every finding, as a
# regression input) in corpus/<name>/.
#
# Two builds of the same source:
# - every preset: fuzz_<name> linked with standalone_main.cc runs each file of corpus/<name>/
#   once; ctest runs it as fuzz_regression.<name> (release and ASan + UBSan tiers), so a finding
#   stays fixed without clang.
# - the `fuzz` preset (clang, FIELDGRID_FUZZ=ON): fuzz_<name> is a libFuzzer binary with ASan +
#   UBSan; tools/fuzz.sh runs it for a while from the corpus.

# fg_fuzzer(NAME DEPS ...): fuzz_<name> from <name>_fuzz.cc.
function(fg_fuzzer name)
  cmake_parse_arguments(ARG "" "" "DEPS" ${ARGN})
  set(target fuzz_${name})
  if(FIELDGRID_FUZZ)
    add_executable(${target} ${name}_fuzz.cc)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(${target} ${name}_fuzz.cc standalone_main.cc)
  endif()
  target_compile_options(${target} PRIVATE ${FIELDGRID_TEST_WARNINGS})
  target_link_libraries(${target} PRIVATE ${ARG_DEPS})
  add_dependencies(fuzzers ${target})
  if(FIELDGRID_TESTS AND NOT FIELDGRID_FUZZ)
    add_test(NAME fuzz_regression.${name}
             COMMAND ${target} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  endif()
endfunction()

# The seed corpora of the parser targets (messages, fast_packet, lidar_frames, camera_frames,
# msgpack_frame) from the firmware's encoders: built and run by hand (make_corpus.cc).
add_executable(make_fuzz_corpus EXCLUDE_FROM_ALL make_corpus.cc)
target_link_libraries(make_fuzz_corpus PRIVATE fg_proto)

add_custom_target(fuzzers)
# Targets (one line each): fg_fuzzer(<name> DEPS <libraries>)
fg_fuzzer(messages DEPS fg_proto)
fg_fuzzer(fast_packet DEPS fg_proto)
fg_fuzzer(lidar_frames DEPS fg_proto)
fg_fuzzer(camera_frames DEPS fg_proto)
fg_fuzzer(msgpack_frame DEPS fg_bus)
fg_fuzzer(transport DEPS fg_j1939)
fg_fuzzer(j1939_network DEPS fg_j1939)
fg_fuzzer(config DEPS fg_app)
fg_fuzzer(store_restore DEPS fg_io)
fg_fuzzer(nmea0183 DEPS fg_proto)
fg_fuzzer(prior_tile DEPS fg_io)
fg_fuzzer(vt_client DEPS fg_isobus)
fg_fuzzer(tc_client DEPS fg_isobus)
