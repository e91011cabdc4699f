fg_module(fg_ism SOURCES implement_footprint.cc DEPS fg_core fg_grid fg_pose fg_proto)
fg_test(fg_ism_test SOURCES implement_footprint_test.cc DEPS fg_ism)
