fg_module(fg_pose SOURCES geodesy.cc ekf.cc odometry_check.cc sensor_pose.cc DEPS fg_core)
fg_test(fg_pose_geodesy_test SOURCES geodesy_test.cc DEPS fg_pose)
fg_test(fg_pose_odometry_check_test SOURCES odometry_check_test.cc DEPS fg_pose)
# The EKF's behaviour tests and its change indicator (testdata/) feed it wire frames through
# app/pose_inputs.h: they are app/ekf_test.cc.
if(FIELDGRID_TESTS)
  # The EKF compiled a second time with Eigen's runtime malloc check and asserts on (in every
  # build type: the check vanishes under NDEBUG), so any heap use inside it aborts the test.
  fg_test(fg_pose_ekf_nomalloc_test SOURCES ekf_nomalloc_test.cc ekf.cc geodesy.cc odometry_check.cc
          DEPS fg_core)
  target_include_directories(fg_pose_ekf_nomalloc_test PRIVATE ${PROJECT_SOURCE_DIR}/firmware)
  target_compile_definitions(fg_pose_ekf_nomalloc_test PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  target_compile_options(fg_pose_ekf_nomalloc_test PRIVATE -UNDEBUG)
endif()
