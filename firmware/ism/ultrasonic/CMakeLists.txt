# Inverse particle filter for ambiguous cone sensors (ultrasonic / IR, paper III.A.3, Fig. 10).
fg_module(fg_ism_ultrasonic SOURCES ultrasonic_ipf.cc DEPS fg_core fg_grid fg_pose fg_sensor)
fg_test(fg_ism_ultrasonic_test SOURCES ultrasonic_ipf_test.cc DEPS fg_ism_ultrasonic)
