fg_module(fg_pose SOURCES geodesy.cc ekf.cc odometry_check.cc sensor_pose.cc DEPS fg_core fg_proto)
fg_test(fg_pose_geodesy_test SOURCES geodesy_test.cc DEPS fg_pose)
fg_test(fg_pose_ekf_test SOURCES ekf_test.cc odometry_check_test.cc DEPS fg_pose)
if(FIELDGRID_TESTS)
  # The committed change indicator lives in the source tree (testdata/); the test reads it and,
  # with FIELDGRID_REGENERATE_CHANGE_INDICATOR=1 in the environment, rewrites it.
  target_compile_definitions(fg_pose_ekf_test PRIVATE
    FIELDGRID_POSE_TESTDATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/testdata")
  # The EKF compiled a second time with Eigen's runtime malloc check and asserts on (in every
  # build type: the check vanishes under NDEBUG), so any heap use inside it aborts the test.
  fg_test(fg_pose_ekf_nomalloc_test SOURCES ekf_nomalloc_test.cc ekf.cc geodesy.cc odometry_check.cc
          DEPS fg_core fg_proto)
  target_include_directories(fg_pose_ekf_nomalloc_test PRIVATE ${PROJECT_SOURCE_DIR}/firmware)
  target_compile_definitions(fg_pose_ekf_nomalloc_test PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  target_compile_options(fg_pose_ekf_nomalloc_test PRIVATE -UNDEBUG)
endif()
