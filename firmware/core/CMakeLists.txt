fg_module(fg_core SOURCES clock.cc DEPS Eigen3::Eigen)
fg_test(fg_core_test SOURCES counter_test.cc DEPS fg_core)
