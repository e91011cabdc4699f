fg_module(fg_summary SOURCES tile_view.cc publisher.cc DEPS fg_core fg_grid fg_j1939)
fg_test(fg_summary_test SOURCES summary_test.cc DEPS fg_summary)
