#include "app/config.h"

#include <gtest/gtest.h>

#include <fstream>

namespace fg::app {
namespace {

std::vector<std::string> errors_of(const std::string& text) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(parse_config(text, "test.toml", c, errors));
  return errors;
}

TEST(Config, EmptyFileGivesDefaults) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config("", "test.toml", c, errors));
  EXPECT_EQ(c.preferred_address, 128);
  EXPECT_EQ(c.implement.section_count, 8);
  EXPECT_EQ(c.cycle_period_us, 10'000u);
  EXPECT_EQ(c.status_period_us, 200'000u);
}

TEST(Config, ReadsEveryKind) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config(R"(
[j1939]
preferred_address = 0x90
[j1939.name]
identity_number = 4242
arbitrary_address_capable = false
[implement]
section_widths_m = [3, 3.5, 3]
offset_longitudinal_m = -2.5
[global_map]
resolution_m = 0.5
)", "test.toml", c, errors)) << (errors.empty() ? "" : errors[0]);
  EXPECT_EQ(c.preferred_address, 0x90);
  EXPECT_EQ(c.name.identity_number, 4242u);
  EXPECT_FALSE(c.name.arbitrary_address_capable);
  EXPECT_EQ(c.implement.section_count, 3);
  EXPECT_DOUBLE_EQ(c.implement.section_width_m[1], 3.5);
  EXPECT_DOUBLE_EQ(c.implement.offset_longitudinal_m, -2.5);
  EXPECT_DOUBLE_EQ(c.global_map.resolution_m, 0.5);
}

TEST(Config, OutOfRangeNamesKeyValueAndRange) {
  const auto e = errors_of("[j1939]\npreferred_address = 254\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "j1939.preferred_address = 254: out of range, allowed 0 .. 253");
}

TEST(Config, WrongTypeAndUnknownKeyAndAllErrorsReported) {
  const auto e = errors_of("[cycle]\nperiod_ms = \"fast\"\n[implement]\nsection_width = 3\n"
                           "offset_lateral_m = 99\n");
  ASSERT_EQ(e.size(), 3u);
  EXPECT_NE(e[0].find("cycle.period_ms = 'fast': expected integer, allowed 2 .. 100 ms"), std::string::npos);
  EXPECT_NE(e[1].find("implement.offset_lateral_m = 99: out of range, allowed -50 .. 50 m"), std::string::npos);
  EXPECT_EQ(e[2], "implement.section_width: unknown key (see docs/configuration.md)");
}

TEST(Config, ArraysAndCrossFieldLimits) {
  EXPECT_NE(errors_of("[implement]\nsection_widths_m = []\n")[0].find("array of 1 .. 16"), std::string::npos);
  EXPECT_NE(errors_of("[implement]\nsection_widths_m = [1, 0.01]\n")[0].find("out of range, allowed 0.05 .. 50 m"),
            std::string::npos);
  EXPECT_NE(errors_of("[grid]\nsize_cells = 100\n")[0].find("power of two"), std::string::npos);
  EXPECT_NE(errors_of("[global_map]\nwidth_cells = 65536\nheight_cells = 65536\n")[0].find("capacity"),
            std::string::npos);
}

TEST(Config, ParseErrorHasLine) {
  const auto e = errors_of("[cycle\nperiod_ms = 3\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].rfind("test.toml:1:", 0), 0u) << e[0];
}

TEST(Config, MissingFileNamesPath) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(load_config("/nonexistent/fieldgridd.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "/nonexistent/fieldgridd.toml: cannot read the configuration file");
}

TEST(Config, ShippedConfigIsValid) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_TRUE(load_config(FIELDGRID_SOURCE_DIR "/firmware/app/fieldgridd.toml", c, errors))
      << (errors.empty() ? "" : errors[0]);
  EXPECT_EQ(c.implement.section_count, 8);
}

TEST(Config, ReferenceListsEveryKey) {
  const std::string md = config_reference_markdown();
  EXPECT_NE(md.find("`implement.section_widths_m` | array of float | `[1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5]`"),
            std::string::npos);
  EXPECT_NE(md.find("`j1939.preferred_address` | integer | `128` | 0 .. 253"), std::string::npos);
}

}  // namespace
}  // namespace fg::app

namespace fg::app {
namespace {

TEST(ConfigLayers, ReadsLayerTables) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config(R"(
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "tramline"
kind = "evidence"
conflict_threshold = 0.3
[[grid.layers]]
name = "crop"
occupied_probability = 0.8
clamp_max_probability = 0.99
)", "t.toml", c, errors)) << (errors.empty() ? "" : errors[0]);
  ASSERT_EQ(c.grid.layer_count, 3);
  EXPECT_EQ(c.grid.layers[1].kind, grid::LayerKind::kEvidence);
  EXPECT_DOUBLE_EQ(c.grid.layers[1].conflict, 0.3);
  EXPECT_DOUBLE_EQ(c.grid.layers[2].occupied_p, 0.8);
  EXPECT_DOUBLE_EQ(c.grid.layers[2].clamp_max_p, 0.99);
}

TEST(ConfigLayers, LayerErrorsNameTheTableAndKey) {
  auto errors_for = [](const std::string& text) {
    Config c;
    std::vector<std::string> errors;
    EXPECT_FALSE(parse_config(text, "t.toml", c, errors));
    return errors;
  };
  auto e = errors_for("[[grid.layers]]\nname = \"processed\"\nkind = \"bayes\"\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "grid.layers[0].kind = 'bayes': allowed \"log_odds\" or \"evidence\"");
  e = errors_for("[[grid.layers]]\nname = \"processed\"\nfree_probability = 0.7\n");
  EXPECT_EQ(e[0], "grid.layers[0].free_probability = 0.7: allowed 0.001 .. 0.499");
  e = errors_for("[[grid.layers]]\nname = \"crop\"\n");  // the footprint's layer is missing
  EXPECT_EQ(e[0], "implement.layer = \"processed\": must name a log_odds layer of grid.layers");
  e = errors_for("[[grid.layers]]\nname = \"processed\"\nkind = \"evidence\"\n");
  EXPECT_EQ(e[0], "implement.layer = \"processed\": must name a log_odds layer of grid.layers");
  e = errors_for("[[grid.layers]]\nname = \"processed\"\ncolour = 3\n");
  EXPECT_EQ(e[0], "grid.layers[0].colour: unknown key (see docs/configuration.md)");
  std::string many = "[grid]\nsize_cells = 1024\n";
  for (int l = 0; l < 8; ++l) {
    many += "[[grid.layers]]\nname = \"" + (l == 0 ? std::string("processed") : "e" + std::to_string(l)) +
            "\"\n" + (l == 0 ? "" : "kind = \"evidence\"\n");
  }
  e = errors_for(many);
  EXPECT_NE(e[0].find("over the fixed budget of 32768 KiB"), std::string::npos) << e[0];
}

}  // namespace
}  // namespace fg::app

namespace fg::app {
namespace {

TEST(ConfigStorage, ReadsAndBoundsTheStorageKeys) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config("[storage]\nenabled = false\ndirectory = \"/data/fg\"\n"
                           "fsync_interval_ms = 250\nsnapshot_interval_s = 60\n",
                           "t.toml", c, errors));
  EXPECT_FALSE(c.storage_enabled);
  EXPECT_EQ(c.storage_directory, "/data/fg");
  EXPECT_EQ(c.storage_fsync_interval_us, 250'000u);
  EXPECT_EQ(c.storage_snapshot_interval_us, 60'000'000u);
  Config d;
  errors.clear();
  EXPECT_FALSE(parse_config("[storage]\nfsync_interval_ms = 2000\n", "t.toml", d, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "storage.fsync_interval_ms = 2000: out of range, allowed 50 .. 1000 ms");
}

TEST(ConfigStorage, SweptCellsMustReadAsProcessed) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(parse_config("[implement]\nprocessed_probability = 0.6\n", "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "implement.processed_probability = 0.6: allowed 0.65 .. 0.97 (the "
                       "occupied_probability .. clamp_max_probability of layer \"processed\")");
}

TEST(ConfigPose, ReadsTheEstimatorKeysAndTheMapOrigin) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config("[ingest]\ngnss_source_address = 28\n[pose]\nmax_speed_mps = 12.5\n"
                           "heading_sigma_deg = 0.5\ngnss_min_rank = 5\nantenna_x_m = 1.2\n"
                           "origin_latitude_deg = 52.25\norigin_longitude_deg = 10.5\n"
                           "origin_height_m = 80\n",
                           "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.gnss_source, 28);
  EXPECT_EQ(c.pose.max_speed_mps, 12.5);
  EXPECT_NEAR(c.pose.heading_sigma_rad, 0.5 * 3.141592653589793 / 180.0, 1e-12);
  EXPECT_EQ(c.pose.min_gnss_rank, 5);
  EXPECT_EQ(c.pose.antenna_x_m, 1.2);
  EXPECT_TRUE(c.pose.has_origin);
  EXPECT_EQ(c.pose.origin.latitude_deg, 52.25);
  EXPECT_EQ(c.pose.origin.longitude_deg, 10.5);
  EXPECT_EQ(c.pose.origin.height_m, 80.0);
  Config d;
  EXPECT_TRUE(parse_config("", "t.toml", d, errors));
  EXPECT_FALSE(d.pose.has_origin);  // the first good fix becomes the origin
}

TEST(ConfigLidar, HeightClassesMustBeOrdered) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(parse_config("[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\n"
                            "name = \"crop\"\n[lidar]\nenabled = true\ncrop_layer = \"crop\"\n"
                            "classify_by_height = true\ncrop_min_height_m = 0.5\n"
                            "obstacle_min_height_m = 0.4\n",
                            "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "lidar.obstacle_min_height_m = 0.4: must exceed lidar.crop_min_height_m = 0.5");
}

TEST(ConfigLidar, MountingAndPlanarLayerAreChecked) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(parse_config("[lidar]\nenabled = true\nmounting = \"sideways\"\n", "t.toml", c,
                            errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "lidar.mounting = \"sideways\": allowed \"downward\" or \"planar\"");
  errors.clear();
  EXPECT_FALSE(parse_config("[lidar]\nenabled = true\nmounting = \"planar\"\n"
                            "occupancy_layer = \"walls\"\n",
                            "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "lidar.occupancy_layer = \"walls\": not a layer of grid.layers");
}

TEST(ConfigUltrasonic, SensorTablesAreReadAndCheckedByIndex) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config("[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\n"
                           "name = \"obstacles\"\n[ultrasonic]\nenabled = true\n"
                           "layer = \"obstacles\"\nparticles = 512\n[[ultrasonic.sensors]]\n"
                           "mount_yaw_deg = 90\nhalf_angle_deg = 15\n[[ultrasonic.sensors]]\n"
                           "mount_x_m = 2.5\nbearing = \"gaussian\"\n",
                           "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.ultrasonic.ism.sensor_count, 2);
  EXPECT_EQ(c.ultrasonic.ism.particles, 512u);
  EXPECT_NEAR(c.ultrasonic.ism.sensors[0].mount.yaw_rad, 3.141592653589793 / 2, 1e-12);
  EXPECT_NEAR(c.ultrasonic.ism.sensors[0].half_angle_rad, 15 * 3.141592653589793 / 180, 1e-12);
  EXPECT_EQ(c.ultrasonic.ism.sensors[1].mount.x_m, 2.5);
  EXPECT_EQ(c.ultrasonic.ism.sensors[1].bearing, ism::BearingModel::kGaussian);
  errors.clear();
  EXPECT_FALSE(parse_config("[ultrasonic]\nenabled = true\nlayer = \"processed\"\n"
                            "[[ultrasonic.sensors]]\nhalf_angle_deg = 90\n[[ultrasonic.sensors]]\n"
                            "bearing = \"wide\"\n",
                            "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_EQ(errors[0], "ultrasonic.sensors[0].half_angle_deg = 90: allowed 1 .. 80");
  EXPECT_EQ(errors[1], "ultrasonic.sensors[1].bearing = 'wide': allowed \"uniform\" or \"gaussian\"");
}

TEST(ConfigPose, HalfAnOriginAndTooFastForTheSweepBoundsAreErrors) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(parse_config("[pose]\norigin_latitude_deg = 52.0\n", "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "pose.origin_longitude_deg: missing; a fixed map origin needs both "
                       "pose.origin_latitude_deg and pose.origin_longitude_deg");
  errors.clear();
  // 40 m/s over 100 ms with a 12 m implement at 2 cm cells: one sweep exceeds a patch.
  EXPECT_FALSE(parse_config("[pose]\nmax_speed_mps = 40\n[grid]\nresolution_m = 0.02\n"
                            "size_cells = 1024\n",
                            "t.toml", c, errors));
  ASSERT_FALSE(errors.empty());
  EXPECT_NE(errors.back().find("pose.max_speed_mps = 40"), std::string::npos) << errors.back();
}

}  // namespace
}  // namespace fg::app
