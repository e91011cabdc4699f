# Application ISM: the implement's working sections swept into the grids (paper III.C).
fg_module(fg_ism_implement SOURCES implement_footprint.cc section_hints.cc DEPS fg_core fg_grid fg_pose)
fg_test(fg_ism_implement_test SOURCES implement_footprint_test.cc DEPS fg_ism_implement)
