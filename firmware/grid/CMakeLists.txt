fg_module(fg_grid SOURCES coverage_map.cc evidence.cc semantic_grid.cc DEPS fg_core)
fg_test(fg_grid_test SOURCES polygon_raster_test.cc coverage_map_test.cc evidence_test.cc
        log_odds_test.cc semantic_grid_test.cc
        DEPS fg_grid)
