fg_module(fg_pose SOURCES dead_reckoning.cc DEPS fg_core fg_proto)
fg_test(fg_pose_test SOURCES dead_reckoning_test.cc DEPS fg_pose)
