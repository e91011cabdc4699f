#include "app/config.h"
#include "app/cost_model.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <map>
#include <sstream>

#include "core/math.h"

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
  EXPECT_EQ(c.j1939.preferred_address, 128);
  EXPECT_EQ(c.implement.section_count, 8);
  EXPECT_EQ(c.cycle.period_us, 10'000u);
  EXPECT_EQ(c.publish.status_period_us, 200'000u);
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
)",
                           "test.toml", c, errors))
      << (errors.empty() ? "" : errors[0]);
  EXPECT_EQ(c.j1939.preferred_address, 0x90);
  EXPECT_EQ(c.j1939.name.identity_number, 4242u);
  EXPECT_FALSE(c.j1939.name.arbitrary_address_capable);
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
  const auto e = errors_of(
      "[cycle]\nperiod_ms = \"fast\"\n[implement]\nsection_width = 3\n"
      "offset_lateral_m = 99\n");
  ASSERT_EQ(e.size(), 3u);
  EXPECT_NE(e[0].find("cycle.period_ms = 'fast': expected integer, allowed 2 .. 100 ms"),
            std::string::npos);
  EXPECT_NE(e[1].find("implement.offset_lateral_m = 99: out of range, allowed -50 .. 50 m"),
            std::string::npos);
  EXPECT_EQ(e[2], "implement.section_width: unknown key (see docs/configuration.md)");
}

TEST(Config, ArraysAndCrossFieldLimits) {
  EXPECT_NE(errors_of("[implement]\nsection_widths_m = []\n")[0].find("array of 1 .. 16"),
            std::string::npos);
  EXPECT_NE(errors_of("[implement]\nsection_widths_m = [1, 0.01]\n")[0].find(
                "out of range, allowed 0.05 .. 50 m"),
            std::string::npos);
  EXPECT_NE(errors_of("[grid]\nsize_cells = 100\n")[0].find("power of two"), std::string::npos);
  EXPECT_NE(
      errors_of("[global_map]\nwidth_cells = 65536\nheight_cells = 65536\n")[0].find("capacity"),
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
  EXPECT_NE(md.find("`implement.section_widths_m` | array of float | `[1.5, 1.5, 1.5, 1.5, 1.5, "
                    "1.5, 1.5, 1.5]`"),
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
)",
                           "t.toml", c, errors))
      << (errors.empty() ? "" : errors[0]);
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
    many += "[[grid.layers]]\nname = \"" +
            (l == 0 ? std::string("processed") : "e" + std::to_string(l)) + "\"\n" +
            (l == 0 ? "" : "kind = \"evidence\"\n");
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
  ASSERT_TRUE(
      parse_config("[storage]\nenabled = false\ndirectory = \"/data/fg\"\n"
                   "fsync_interval_ms = 250\nsnapshot_interval_s = 60\n",
                   "t.toml", c, errors));
  EXPECT_FALSE(c.storage.enabled);
  EXPECT_EQ(c.storage.directory, "/data/fg");
  EXPECT_EQ(c.storage.fsync_interval_us, 250'000u);
  EXPECT_EQ(c.storage.snapshot_interval_us, 60'000'000u);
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
  EXPECT_EQ(errors[0],
            "implement.processed_probability = 0.6: allowed 0.65 .. 0.97 (the "
            "occupied_probability .. clamp_max_probability of layer \"processed\")");
}

TEST(ConfigPose, ReadsTheEstimatorKeysAndTheMapOrigin) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(
      parse_config("[ingest]\ngnss_source_address = 28\n[pose]\nmax_speed_mps = 12.5\n"
                   "heading_sigma_deg = 0.5\ngnss_min_rank = 5\nantenna_x_m = 1.2\n"
                   "origin_latitude_deg = 52.25\norigin_longitude_deg = 10.5\n"
                   "origin_height_m = 80\n",
                   "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.ingest.gnss_source_address, 28);
  EXPECT_EQ(c.pose.max_speed_mps, 12.5);
  EXPECT_NEAR(c.pose.heading_sigma_rad, 0.5 * core::kPi / 180.0, 1e-12);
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
  EXPECT_FALSE(
      parse_config("[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\n"
                   "name = \"crop\"\n[lidar]\nenabled = true\ncrop_layer = \"crop\"\n"
                   "classify_by_height = true\ncrop_min_height_m = 0.5\n"
                   "obstacle_min_height_m = 0.4\n",
                   "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0],
            "lidar.obstacle_min_height_m = 0.4: must exceed lidar.crop_min_height_m = 0.5");
}

TEST(ConfigLidar, MountingAndPlanarLayerAreChecked) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(
      parse_config("[lidar]\nenabled = true\nmounting = \"sideways\"\n", "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "lidar.mounting = \"sideways\": allowed \"downward\" or \"planar\"");
  errors.clear();
  EXPECT_FALSE(
      parse_config("[lidar]\nenabled = true\nmounting = \"planar\"\n"
                   "occupancy_layer = \"walls\"\n",
                   "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "lidar.occupancy_layer = \"walls\": not a layer of grid.layers");
}

TEST(ConfigUltrasonic, SensorTablesAreReadAndCheckedByIndex) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(
      parse_config("[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\n"
                   "name = \"obstacles\"\n[ultrasonic]\nenabled = true\n"
                   "layer = \"obstacles\"\nparticles = 512\n[[ultrasonic.sensors]]\n"
                   "mount_yaw_deg = 90\nhalf_angle_deg = 15\n[[ultrasonic.sensors]]\n"
                   "mount_x_m = 2.5\nbearing = \"gaussian\"\n",
                   "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.resolved.ultrasonic.sensor_count, 2);
  EXPECT_EQ(c.resolved.ultrasonic.particles, 512u);
  EXPECT_NEAR(c.resolved.ultrasonic.sensors[0].mount.yaw_rad, core::kPi / 2, 1e-12);
  EXPECT_NEAR(c.resolved.ultrasonic.sensors[0].half_angle_rad, 15 * core::kPi / 180, 1e-12);
  EXPECT_EQ(c.resolved.ultrasonic.sensors[1].mount.x_m, 2.5);
  EXPECT_EQ(c.resolved.ultrasonic.sensors[1].bearing, ism::BearingModel::kGaussian);
  errors.clear();
  EXPECT_FALSE(
      parse_config("[ultrasonic]\nenabled = true\nlayer = \"processed\"\n"
                   "[[ultrasonic.sensors]]\nhalf_angle_deg = 90\n[[ultrasonic.sensors]]\n"
                   "bearing = \"wide\"\n",
                   "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_EQ(errors[0], "ultrasonic.sensors[0].half_angle_deg = 90: allowed 1 .. 80");
  EXPECT_EQ(errors[1],
            "ultrasonic.sensors[1].bearing = 'wide': allowed \"uniform\" or \"gaussian\"");
}

TEST(ConfigUltrasonic, TheModelAndTheFiltersKeysAreReadAndRangeChecked) {
  const std::string base =
      "[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\nname = \"obstacles\"\n"
      "[ultrasonic]\nenabled = true\nlayer = \"obstacles\"\n";
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config(base, "t.toml", c, errors)) << errors[0];
  EXPECT_EQ(c.resolved.ultrasonic.model, ism::RangeModel::kFilter);  // the default
  ASSERT_TRUE(parse_config(base + "model = \"cone\"\ninject_share = 0.5\njitter_m = 0.05\n",
                           "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.resolved.ultrasonic.model, ism::RangeModel::kCone);
  EXPECT_EQ(c.resolved.ultrasonic.inject_share, 0.5);
  EXPECT_EQ(c.resolved.ultrasonic.jitter_m, 0.05);
  errors.clear();
  EXPECT_FALSE(parse_config(base + "model = \"sir\"\ninject_share = 1.5\njitter_m = -1\n", "t.toml",
                            c, errors));
  ASSERT_EQ(errors.size(), 3u);
  auto names = [&](std::size_t k, const char* field, const char* allowed) {
    EXPECT_NE(errors[k].find(field), std::string::npos) << errors[k];
    EXPECT_NE(errors[k].find(allowed), std::string::npos) << errors[k];
  };
  names(0, "ultrasonic.model = \"sir\"", "allowed \"filter\" or \"cone\"");
  names(1, "ultrasonic.inject_share = 1.5", "allowed 0 .. 1");
  names(2, "ultrasonic.jitter_m = -1", "allowed 0 .. 1 m");
}

TEST(ConfigPose, HalfAnOriginAndTooFastForTheSweepBoundsAreErrors) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(parse_config("[pose]\norigin_latitude_deg = 52.0\n", "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0],
            "pose.origin_longitude_deg: missing; a fixed map origin needs both "
            "pose.origin_latitude_deg and pose.origin_longitude_deg");
  errors.clear();
  // 40 m/s over 100 ms with a 12 m implement at 2 cm cells: one sweep exceeds a patch.
  EXPECT_FALSE(
      parse_config("[pose]\nmax_speed_mps = 40\n[grid]\nresolution_m = 0.02\n"
                   "size_cells = 1024\n",
                   "t.toml", c, errors));
  ASSERT_FALSE(errors.empty());
  EXPECT_NE(errors.back().find("pose.max_speed_mps = 40"), std::string::npos) << errors.back();
}

// --- Config as data: enums and NAMEs parsed at load, ISM configurations built once ----------

TEST(ConfigData, EnumsAndNamesAreParsedAtLoad) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(
      parse_config("[lidar]\nmounting = \"planar\"\nmodel = \"simplified\"\n[camera]\n"
                   "plane = \"static\"\n[global_map]\nframe = \"odom\"\n[storage]\n"
                   "enabled = false\n[ingest]\nheading_source_name = \"0xa00086000c0001f0\"\n"
                   "[[camera.classes]]\nid = 3\nsurface = \"crop\"\n",
                   "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.lidar.mounting, LidarMounting::kPlanar);
  EXPECT_EQ(c.lidar.model, ism::ErrorModel::kSimplified);
  EXPECT_EQ(c.camera.plane, ism::PlaneMode::kStatic);
  EXPECT_EQ(c.global_map.frame, MapFrame::kOdom);
  EXPECT_EQ(c.ingest.heading_source_name, 0xA00086000C0001F0u);
  EXPECT_EQ(c.ingest.speed_source_name, 0u);
  ASSERT_EQ(c.camera.classes.size(), 1u);
  EXPECT_EQ(c.camera.classes[0].surface, CameraSurface::kCrop);
  EXPECT_EQ(config_value_text(c, "ingest.heading_source_name"), "\"0xA00086000C0001F0\"");
}

TEST(ConfigData, AnEnumTypoIsAnErrorWhereverItStands) {
  // Before the enums were parsed at load, these passed while their sensor was disabled.
  auto e =
      errors_of("[lidar]\nmounting = \"sideways\"\nmodel = \"ful\"\n[camera]\nplane = \"flat\"\n");
  ASSERT_EQ(e.size(), 3u);
  EXPECT_EQ(e[0], "lidar.mounting = \"sideways\": allowed \"downward\" or \"planar\"");
  EXPECT_EQ(e[1], "lidar.model = \"ful\": allowed \"full\", \"simplified\" or \"none\"");
  EXPECT_EQ(e[2], "camera.plane = \"flat\": allowed \"static\" or \"dynamic\"");
  e = errors_of("[[grid.layers]]\nname = \"processed\"\nkind = 3\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0],
            "grid.layers[0].kind = 3: expected a string, allowed \"log_odds\" or \"evidence\"");
  e = errors_of("[[camera.classes]]\nid = 1\nlayer = \"a\\tb\"\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "camera.classes[0].layer = \"a\\tb\": holds a control character");
}

TEST(ConfigData, TheEnabledSensorsIsmConfigurationsAreBuiltAtLoad) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(
      parse_config("[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\nname = \"walls\"\n"
                   "[[grid.layers]]\nname = \"masses\"\nkind = \"evidence\"\n"
                   "[lidar]\nenabled = true\nmounting = \"planar\"\noccupancy_layer = \"walls\"\n"
                   "beam_count = 360\nsigma_translation_m = 0.01\n"
                   "[camera]\nenabled = true\ncontradicting = true\nevidence_layer = \"masses\"\n"
                   "mount_pitch_deg = 30\n[[camera.classes]]\nid = 1\nsurface = \"ground\"\n"
                   "[[camera.classes]]\nid = 2\nlayer = \"walls\"\nsurface = \"crop\"\n",
                   "t.toml", c, errors))
      << errors[0];
  const ResolvedConfig& r = c.resolved;
  EXPECT_EQ(r.lidar_planar.layer, 1);
  EXPECT_EQ(r.lidar_planar.geometry.beam_count, 360);
  EXPECT_EQ(r.lidar_planar.geometry.noise.sigma_z_m, 0.01);
  ASSERT_EQ(r.camera_ipm.classes.count, 2);
  EXPECT_EQ(r.camera_ipm.classes.entries[0].layer, -1);
  EXPECT_EQ(r.camera_ipm.classes.entries[1].layer, 1);
  EXPECT_NEAR(r.camera_ipm.camera.mount.pitch_rad, 30 * core::kPi / 180, 1e-12);
  EXPECT_EQ(r.camera_contradicting.evidence_layer, 2);
  ASSERT_EQ(r.camera_contradicting.crop_classes.count, 1);
  EXPECT_EQ(r.camera_contradicting.crop_classes.ids[0], 2);
  ASSERT_EQ(r.camera_contradicting.ground_classes.count, 1);
  EXPECT_EQ(r.camera_contradicting.ground_classes.ids[0], 1);
}

TEST(ConfigData, TheReferenceListsTheKeysOfEachArrayOfTables) {
  const std::string md = config_reference_markdown();
  for (const char* row :
       {"| `name` | string | (required) | 1 .. 23 characters, unique | layer name |",
        "| `id` | integer | (required) | 1 .. 254 | class id on the wire |",
        "| `surface` | string | `\"\"` | \"crop\", \"ground\", \"\" |",
        "| `bearing` | string | `\"uniform\"` | `\"uniform\"`, `\"gaussian\"` |",
        "| `half_angle_deg` | float | `20` | 1 .. 80 |"}) {
    EXPECT_NE(md.find(row), std::string::npos) << row;
  }
}

}  // namespace
}  // namespace fg::app

namespace fg::app {
namespace {

// --- Keys match the schema exactly, segment by segment ---------------------------------------

std::vector<std::string> all_errors(const std::string& text) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_FALSE(parse_config(text, "t.toml", c, errors)) << text;
  return errors;
}

TEST(ConfigKeys, AQuotedKeyWithADotIsOneKeyAndAnError) {
  // Before: collect_keys joined the quoted key's dot into "pose.max_speed_mps" (known), the
  // lookup found nothing there, and the default of 20 m/s stayed without a word.
  auto e = all_errors("\"pose.max_speed_mps\" = 1000.0\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0],
            "\"pose.max_speed_mps\": unknown key; a key is letters, digits, '_' and '-', "
            "and a quoted name is one key, its dots are no path (see docs/configuration.md)");
  e = all_errors("[pose]\n\"max_speed_mps.x\" = 1\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].rfind("pose.\"max_speed_mps.x\": unknown key;", 0), 0u) << e[0];
  e = all_errors("[j1939.\"name.identity_number\"]\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].rfind("j1939.\"name.identity_number\": unknown key;", 0), 0u) << e[0];
  // Arrays of tables: the quoted array name, and a quoted key inside a table.
  e = all_errors("[[\"grid.layers\"]]\nname = \"processed\"\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].rfind("\"grid.layers\": unknown key;", 0), 0u) << e[0];
  e = all_errors("[[grid.layers]]\nname = \"processed\"\n\"name.x\" = 1\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "grid.layers[0].\"name.x\": unknown key (see docs/configuration.md)");
  e = all_errors("[[camera.classes]]\nid = 1\n\"layer.x\" = \"a\"\n");
  ASSERT_FALSE(e.empty());
  EXPECT_EQ(e[0], "camera.classes[0].\"layer.x\": unknown key (see docs/configuration.md)");
  e = all_errors("[[ultrasonic.sensors]]\n\"mount_x_m \" = 1\n");
  ASSERT_FALSE(e.empty());
  EXPECT_EQ(e[0], "ultrasonic.sensors[0].\"mount_x_m \": unknown key (see docs/configuration.md)");
}

TEST(ConfigKeys, AQuotedBareNameIsTheSameKey) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config("'grid'.resolution_m = 0.1\n[\"pose\"]\n\"max_speed_mps\" = 12.5\n",
                           "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.pose.max_speed_mps, 12.5);
  EXPECT_EQ(c.grid.resolution_m, 0.1);
}

TEST(ConfigKeys, TablesAndValuesInEachOthersPlace) {
  auto e = all_errors("pose = 5\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "pose = 5: expected a table ([pose])");
  e = all_errors("[implment]\nlayer = \"processed\"\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "implment: unknown table (see docs/configuration.md)");
  e = all_errors("[lidarr]\n");  // empty, but a typo all the same
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "lidarr: unknown table (see docs/configuration.md)");
  e = all_errors("[pose.max_speed_mps]\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "pose.max_speed_mps = {}: expected float, allowed 0.5 .. 40 m/s");
  Config c;
  std::vector<std::string> errors;
  EXPECT_TRUE(parse_config("[pose]\n[j1939.name]\n", "t.toml", c, errors));  // empty known tables
}

/// Numbers as num() in config.cc writes them (what config_value_text shows).
std::string number_text(double v) {
  std::ostringstream s;
  if (std::abs(v) < 1e15 && v == std::floor(v)) {
    s << static_cast<long long>(v);
  } else {
    s << std::setprecision(10) << v;
  }
  return s.str();
}

// Every key of the schema table, written with a valid value other than its default, must reach
// the Config (read back through the schema's own show) and change no other key's value.
TEST(ConfigSchema, EveryKeyIsAppliedAndChangesOnlyItself) {
  const std::string layers =
      "[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\nname = \"other\"\n";
  // Keys valid only with others: those are written too, in the same table (and not compared).
  const std::map<std::string, std::pair<std::vector<std::string>, std::string>> companion = {
      {"pose.origin_latitude_deg", {{"pose.origin_longitude_deg"}, "origin_longitude_deg = 10\n"}},
      {"pose.origin_longitude_deg", {{"pose.origin_latitude_deg"}, "origin_latitude_deg = 52\n"}},
      {"lidar.enabled",
       {{"lidar.ground_layer", "lidar.max_cells_per_splat"},
        "ground_layer = \"other\"\nmax_cells_per_splat = 32\n"}},
      {"ultrasonic.enabled", {{"ultrasonic.layer"}, "layer = \"other\"\n"}},
      {"global_map.frame", {{"storage.enabled"}, "[storage]\nenabled = false\n"}},
      {"camera.enabled", {{}, "[[camera.classes]]\nid = 1\nlayer = \"other\"\n"}},
      {"gpio.enabled",
       {{"gpio.chip", "gpio.work_switch_line", "gpio.led_line"},
        "chip = \"gpiochip0\"\nwork_switch_line = \"3\"\nled_line = \"4\"\n"}}};
  Config base;
  std::vector<std::string> errors;
  ASSERT_TRUE(parse_config(layers, "t.toml", base, errors)) << errors[0];
  const std::vector<ConfigKeyInfo> keys = config_keys();
  ASSERT_GT(keys.size(), 100u);
  std::size_t applied = 0;
  for (const ConfigKeyInfo& k : keys) {
    const std::string before = config_value_text(base, k.key);
    ASSERT_FALSE(before.empty()) << k.key;
    std::vector<std::string> candidates;
    if (k.kind == "bool") {
      candidates = {before == "true" ? "false" : "true"};
    } else if (k.kind == "string") {
      candidates = {"\"other\"",
                    "\"planar\"",
                    "\"static\"",
                    "\"simplified\"",
                    "\"odom\"",
                    "\"cone\"",
                    "\"0xA00086000C0001F0\""};
    } else {
      std::vector<double> values;
      if (k.kind == "integer") {
        values = {k.max, k.min, std::round((k.min + k.max) / 2), k.min + 1, k.max - 1};
      } else {
        values = {(k.min + k.max) / 2, k.max, k.min, k.min + (k.max - k.min) / 4};
      }
      for (double v : values) {
        candidates.push_back(k.kind == "array of float"
                                 ? "[" + number_text(v) + ", " + number_text(v) + "]"
                                 : number_text(v));
      }
    }
    const std::size_t dot = k.key.rfind('.');
    const auto pair = companion.find(k.key);
    std::string why;
    bool ok = false;
    for (const std::string& value : candidates) {
      const std::string text = "[" + k.key.substr(0, dot) + "]\n" + k.key.substr(dot + 1) + " = " +
                               value + "\n" + (pair != companion.end() ? pair->second.second : "") +
                               layers;
      Config c;
      errors.clear();
      if (!parse_config(text, "t.toml", c, errors)) {
        why += "\n  " + value + ": " + errors[0];
        continue;
      }
      const std::string after = config_value_text(c, k.key);
      if (after == before) {
        why += "\n  " + value + ": unchanged";
        continue;
      }
      EXPECT_EQ(after, value) << k.key;  // read back as written
      for (const ConfigKeyInfo& other : keys) {
        if (other.key == k.key ||
            (pair != companion.end() &&
             std::count(pair->second.first.begin(), pair->second.first.end(), other.key))) {
          continue;
        }
        EXPECT_EQ(config_value_text(c, other.key), config_value_text(base, other.key))
            << k.key << " = " << value << " changed " << other.key;
      }
      ok = true;
      break;
    }
    EXPECT_TRUE(ok) << k.key << ": no valid non-default value reached the Config:" << why;
    applied += ok ? 1u : 0u;
  }
  EXPECT_EQ(applied, keys.size());
}

// --- String values that name something --------------------------------------------------------

TEST(ConfigStrings, AnEmptyNameIsAnErrorUnlessAllowed) {
  auto e = all_errors("[storage]\ndirectory = \"\"\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "storage.directory = \"\": empty, allowed a directory path");
  e = all_errors(
      "[implement]\nlayer = \"\"\n[gpio]\nchip = \"\"\nled_line = ''\n[ultrasonic]\nlayer = "
      "\"\"\n");
  ASSERT_EQ(e.size(), 4u);
  EXPECT_EQ(e[0], "implement.layer = \"\": empty, allowed a log_odds layer of grid.layers");
  EXPECT_EQ(e[1], "ultrasonic.layer = \"\": empty, allowed a layer of grid.layers");
  EXPECT_EQ(e[2], "gpio.chip = \"\": empty, allowed a chip name, path, number or label");
  EXPECT_EQ(e[3], "gpio.led_line = \"\": empty, allowed a line name or offset");
  // "" is a documented value of these: "not mapped" / "no watchdog".
  Config c;
  std::vector<std::string> errors;
  EXPECT_TRUE(
      parse_config("[lidar]\nground_layer = \"\"\n[camera]\nconflict_layer = \"\"\n"
                   "[gpio]\nwatchdog_line = \"\"\n",
                   "t.toml", c, errors))
      << errors[0];
  e = all_errors("[storage]\ndirectory = \"/data\\u0000/fg\"\n");  // open() would stop at the NUL
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0].rfind("storage.directory = ", 0), 0u) << e[0];
  EXPECT_NE(e[0].find(": holds a control character, allowed a directory path"), std::string::npos)
      << e[0];
  e = all_errors("[[grid.layers]]\nname = \"proc\\nessed\"\n");
  ASSERT_FALSE(e.empty());
  EXPECT_EQ(e[0].rfind("grid.layers[0].name = ", 0), 0u) << e[0];
  EXPECT_NE(e[0].find("holds a control character"), std::string::npos) << e[0];
}

// --- The guard in front of toml++ 3.3 ----------------------------------------------------------

std::string first_error(const std::string& text) {
  const auto e = all_errors(text);
  return e.empty() ? "" : e[0];
}

TEST(ConfigGuard, InputsThatBreakTomlPlusPlusAreErrorsWithLineAndColumn) {
  // Each of these reached a failed assert or undefined behaviour inside toml++ 3.3.
  EXPECT_EQ(first_error("[[[a]]\n"), "t.toml:1:3: expected a key after '[[', saw '['");
  EXPECT_EQ(first_error("[cycle]\n[=]\n"), "t.toml:2:2: expected a key after '[', saw '='");
  EXPECT_EQ(first_error("[j19\xCD\xBE]\n"),  // U+037E after a bare key in a header
            "t.toml:1:5: expected ']' to close the header, saw U+037E '\xCD\xBE' (non-ASCII "
            "characters are allowed only in strings and comments)");
  EXPECT_EQ(first_error("a = 1\xC3\xA4\n")
                .rfind("t.toml:1:6: expected the end of the line, saw U+00E4", 0),
            0u);
  EXPECT_EQ(first_error("a = \"\\\xC3\xA4\"\n")
                .rfind("t.toml:1:7: expected an escape sequence after '\\'", 0),
            0u);
  EXPECT_EQ(first_error("a = \"\"\"x\\\n   \xC3\xA4\"\"\"\n"),
            "t.toml:2:4: a non-ASCII character first after a line-ending backslash (a limit of "
            "fieldgridd's TOML reader, see docs/configuration.md)");
  EXPECT_EQ(first_error("a = [1979-05-27 0]\n"),
            "t.toml:1:17: expected a time after the date and the space");
  EXPECT_EQ(first_error("a = 1979-05-27T:32:00Z\n"),
            "t.toml:1:5: '1979-05-27T:32:00Z' is not a value (a number, true or false, a date or "
            "time; a string needs quotes)");
  EXPECT_EQ(
      first_error("# ok\n# \xF0\x9F\x98\x80\n"),
      "t.toml:2:3: a 4-byte UTF-8 sequence (a character above U+FFFF, e.g. an emoji) (a limit "
      "of fieldgridd's TOML reader, see docs/configuration.md)");
  EXPECT_EQ(
      first_error("a = \"\xF0\x9F\x98\x80\"\n").rfind("t.toml:1:6: a 4-byte UTF-8 sequence", 0),
      0u);
  EXPECT_EQ(first_error("a = '\xC3\x28'\n"),
            "t.toml:1:6: invalid UTF-8 (byte 0xC3); the file must be UTF-8 text");
  EXPECT_EQ(first_error("a = '\xED\xA0\x80'\n").rfind("t.toml:1:6: invalid UTF-8 (byte 0xED)", 0),
            0u);
  EXPECT_EQ(first_error(std::string("a = 1\0\n", 7)),
            "t.toml:1:6: a NUL byte (is this a text file?)");
  EXPECT_EQ(first_error("a = \"\x01\"\n"),
            "t.toml:1:6: control character U+0001 (only tab and line ends are allowed)");
  EXPECT_EQ(first_error("a = 1\rb = 2\n"),
            "t.toml:1:6: a carriage return (CR) must be followed by a line feed");
  EXPECT_EQ(first_error("a = " + std::string(17, '[') + std::string(17, ']') + "\n"),
            "t.toml:1:21: arrays and inline tables nested more than 16 deep (a limit of "
            "fieldgridd's TOML reader, see docs/configuration.md)");
  EXPECT_EQ(first_error("a.b.c.d.e.f.g.h.i = 1\n"),  // toml++ recurses per part: 200000 overflowed
            "t.toml:1:17: a dotted key of more than 8 parts (a limit of fieldgridd's TOML reader, "
            "see docs/configuration.md)");
  EXPECT_EQ(first_error("[cycle]\nperiod_ms = fast\n"),
            "t.toml:2:13: 'fast' is not a value (a number, true or false, a date or time; a "
            "string needs quotes)");
  EXPECT_EQ(first_error("a = \"abc\nb = 1\n").rfind("t.toml:1:5: unterminated string", 0), 0u);
}

TEST(ConfigGuard, ValidTomlPassesItAndNonAsciiIsFineInStringsAndComments) {
  // Every construct of TOML 1.0 in an unknown table: only the schema's own error remains.
  const auto e = all_errors(
      "\xEF\xBB\xBF# D\xC3\xBCngerstreuer, 12 m \xE2\x80\x93 \xC2\xB0 \xC2\xB1 "
      "\xE2\x80\x9Cx\xE2\x80\x9D\r\n"
      "[x]\r\n"
      "a = [[1, 2], [\"a\", 'b'], [ ], [{ c = 1 }]]\n"
      "b = { c = 1, d.e = \"f\", g = [1,\n 2] }\n"
      "c = \"\"\"\nml \"\" \\\n   z \xC3\xA9\"\"\"\"\"\n"
      "d = '''lit '' \xC3\x9F'''''\n"
      "e = 1979-05-27T07:32:00.5+01:00\n"
      "f = 07:32:00\n"
      "g = [0xDEAD_beef, 0o17, 0b1, -1.5e-3, +inf, -nan, 1_000, 0.0, 6e2]\n"
      "h = 1979-05-27 07:32:00Z\n"
      "\"k l\" = true  # \xE2\x9C\x93\n"
      "'\xC3\xA4' . \"\xC3\xB6\" = \"\\u00e9\\U0001F600 \\\" \\\\\"\n"
      "[[x.y]]\n[ x . z ]\n[[ x.y ]]\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "x: unknown table (see docs/configuration.md)");
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(
      parse_config("[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\n"
                   "name = \"Bodenfeuchte \xE2\x80\x93 nass\"  # \xC2\xB0\n",
                   "t.toml", c, errors))
      << errors[0];
  EXPECT_EQ(c.grid.layers[1].name, "Bodenfeuchte \xE2\x80\x93 nass");
}

TEST(ConfigGuard, ArraysInMessagesAreWrittenWithoutTomlPlusPlusFormatter) {
  // toml++'s formatter took size_t(log10(v)) of these floats: undefined for 0.01, -1e300, nan.
  const auto e = all_errors("[implement]\nsection_widths_m = [0.01, -1e300, nan, inf, 3]\n");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0],
            "implement.section_widths_m = [ 0.01, -1e+300, nan, inf, 3 ]: out of range, "
            "allowed 0.05 .. 50 m");
  EXPECT_EQ(first_error("[cycle]\nperiod_ms = [[], {a = -9223372036854775808, b = 'x'}]\n"),
            "cycle.period_ms = [ [], { a = -9223372036854775808, b = 'x' } ]: expected integer, "
            "allowed 2 .. 100 ms");
}

TEST(ConfigGuard, MessagesAreOneLine) {
  // toml++ writes a multi-line string over several lines (found by fuzz_config); a message is
  // one line of the daemon's stderr, so strings are written here.
  EXPECT_EQ(first_error("[cycle]\nperiod_ms = \"\"\"two\nlines\t'\"\"\"\n"),
            "cycle.period_ms = \"two\\nlines\\t'\": expected integer, allowed 2 .. 100 ms");
  EXPECT_EQ(first_error("[[cycle]]\nA=\"\"\"d\n\"\"\""),
            "cycle = [ { A = \"d\\n\" } ]: expected a table ([cycle])");
  EXPECT_EQ(first_error("[cycle]\nperiod_ms = 'fast'\n"),
            "cycle.period_ms = 'fast': expected integer, allowed 2 .. 100 ms");
}

TEST(ConfigGuard, TheTextIsBounded) {
  Config c;
  std::vector<std::string> errors;
  std::string big(kMaxConfigBytes, '#');
  big.back() = '\n';
  EXPECT_TRUE(parse_config(big, "t.toml", c, errors));  // exactly the bound: a long comment
  big += "\n";
  EXPECT_FALSE(parse_config(big, "t.toml", c, errors));
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(
      errors[0],
      "t.toml: too large (1048577 bytes), a configuration file is at most 1048576 bytes (1 MiB)");
}

// --- The file: what the daemon and --check-config both read -----------------------------------

class ConfigFile : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = ::testing::TempDir() + "fg_config_XXXXXX";
    ASSERT_NE(::mkdtemp(tmpl.data()), nullptr);
    dir_ = tmpl;
  }
  void TearDown() override {
    for (const char* name :
         {"fifo.toml", "big.toml", "max.toml", "a.toml", "locked.toml", "empty.toml", "bad.toml"}) {
      ::unlink((dir_ + "/" + name).c_str());
    }
    ::rmdir(dir_.c_str());
  }
  std::string write(const std::string& name, const std::string& text) {
    const std::string path = dir_ + "/" + name;
    std::ofstream(path, std::ios::binary) << text;
    return path;
  }
  std::vector<std::string> load_errors(const std::string& path) {
    Config c;
    std::vector<std::string> errors;
    const auto start = std::chrono::steady_clock::now();
    EXPECT_FALSE(load_config(path, c, errors)) << path;
    EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(2)) << path;
    return errors;
  }
  std::string dir_;
};

TEST_F(ConfigFile, NotARegularFileIsAnErrorAndNeverHangsOrGrows) {
  auto e = load_errors(dir_);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], dir_ + ": is a directory; the configuration must be a regular file");
  const std::string fifo = dir_ + "/fifo.toml";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  e = load_errors(fifo);  // without O_NONBLOCK, open() waited for a writer for ever
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], fifo + ": is a FIFO; the configuration must be a regular file");
  e = load_errors("/dev/zero");  // was read until memory ran out
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], "/dev/zero: is a character device; the configuration must be a regular file");
}

TEST_F(ConfigFile, SizeIsBoundedBeforeReading) {
  const std::string path = write("big.toml", std::string(kMaxConfigBytes + 1, '\n'));
  auto e = load_errors(path);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(
      e[0],
      path + ": too large (1048577 bytes), a configuration file is at most 1048576 bytes (1 MiB)");
  Config c;
  std::vector<std::string> errors;
  EXPECT_TRUE(load_config(write("max.toml", std::string(kMaxConfigBytes, '\n')), c, errors));
}

TEST_F(ConfigFile, TheWholeFileIsReadWhateverSizeFstatTells) {
  Config c;
  std::vector<std::string> errors;
  ASSERT_TRUE(load_config(
      write("max.toml", std::string(100'000, '#') + "\n[cycle]\nperiod_ms = 20\n"), c, errors))
      << errors[0];
  EXPECT_EQ(c.cycle.period_us, 20'000u);
  // procfs: st_size 0, yet text ("fg_app_test\n", the test's name: not TOML).
  const auto e = load_errors("/proc/self/comm");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_NE(e[0].find("/proc/self/comm:1:"), std::string::npos) << e[0];
}

TEST_F(ConfigFile, UnreadableFilesNameThePathAndTheReason) {
  const std::string file = write("a.toml", "");
  auto e = load_errors(file + "/x.toml");
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], file + "/x.toml: cannot read the configuration file: Not a directory");
  if (::geteuid() != 0) {  // root reads a mode-000 file all the same
    const std::string locked = write("locked.toml", "[cycle]\n");
    ASSERT_EQ(::chmod(locked.c_str(), 0), 0);
    e = load_errors(locked);
    ASSERT_EQ(e.size(), 1u);
    EXPECT_EQ(e[0], locked + ": cannot read the configuration file: Permission denied");
  }
}

TEST_F(ConfigFile, AnEmptyFileIsValidAndGivesTheDefaults) {
  Config c;
  c.j1939.preferred_address = 7;
  std::vector<std::string> errors;
  ASSERT_TRUE(load_config(write("empty.toml", ""), c, errors));
  EXPECT_EQ(c.j1939.preferred_address, 128);
  EXPECT_TRUE(errors.empty());
}

TEST_F(ConfigFile, GuardErrorsNameTheFileLineAndColumn) {
  const std::string path = write("bad.toml", "[pose]\nmax_speed_mps = 10\n[[[a]]\n");
  const auto e = load_errors(path);
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0], path + ":3:3: expected a key after '[[', saw '['");
}

namespace {
/// One ultrasonic layer with `sensors` cone sensors, and `extra` keys of [cycle] and
/// [ultrasonic].
std::string ultrasonic_config(int sensors, const std::string& cycle, const std::string& extra) {
  std::string t = "[cycle]\n" + cycle +
                  "\n[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\nname = \"range\"\n"
                  "[ultrasonic]\nenabled = true\nlayer = \"range\"\nparticles = 1024\n" +
                  extra + "\n";
  for (int k = 0; k < sensors; ++k) t += "[[ultrasonic.sensors]]\nmount_x_m = 1.0\n";
  return t;
}
}  // namespace

TEST(ConfigSchedule, SixteenSensorsAtTheirDefaultRateFitTheDefaultBudget) {
  Config c;
  std::vector<std::string> errors;
  EXPECT_TRUE(parse_config(ultrasonic_config(16, "", ""), "t.toml", c, errors));
  for (const std::string& e : errors) ADD_FAILURE() << e;
  const CostModel m(c);
  EXPECT_EQ(m.budget_us(), 1500u);
  EXPECT_EQ(m.reading_us(), 123u);  // 20 + 1024 x 0.1 us on the reference host, rounded up
  EXPECT_NEAR(m.sustained_us_per_s(), 16 * 10 * 122.4, 1.0);
}

TEST(ConfigSchedule, ASustainedLoadOverTheBudgetNamesTheBudgetAndTheRates) {
  // 4 x 100 readings a second x 122.4 us = 49 ms a second; 80 % of 500 us x 100 cycles = 40 ms.
  const auto e = errors_of(ultrasonic_config(4, "map_budget_percent = 5", "reading_rate_hz = 100"));
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0],
            "cycle.map_budget_percent = 5 of cycle.period_ms = 10 (500 us a cycle, "
            "cycle.cost_scale = 1): the sensors at their configured rates need an estimated "
            "48960 us a second, allowed 40000 (80 % of the budget); raise the budget, lower "
            "lidar.scan_rate_hz, camera.image_rate_hz, camera.detection_rate_hz, "
            "ultrasonic.reading_rate_hz, or make the ISMs cheaper");
  Config c;  // 3 sensors: 36.7 ms a second, it fits

  std::vector<std::string> errors;
  EXPECT_TRUE(parse_config(ultrasonic_config(3, "map_budget_percent = 5", "reading_rate_hz = 100"),
                           "t.toml", c, errors));
}

TEST(ConfigSchedule, AStepLargerThanTheBudgetNamesTheStep) {
  // A 13x slower ECU: one reading is 1591 us, more than 15 % of 10 ms.
  const auto e = errors_of(ultrasonic_config(1, "cost_scale = 13", ""));
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0],
            "cycle.map_budget_percent = 15 of cycle.period_ms = 10 (1500 us a cycle, "
            "cycle.cost_scale = 13): an ultrasonic reading (ultrasonic.particles) is estimated "
            "at 1591 us, more than the budget; raise the budget or make the step smaller");
}

TEST(ConfigSchedule, ABudgetThatLeavesTheOtherStagesNoRoomIsRefused) {
  const auto e = errors_of(ultrasonic_config(1, "period_ms = 2\nmap_budget_percent = 80", ""));
  ASSERT_EQ(e.size(), 1u);
  EXPECT_EQ(e[0],
            "cycle.map_budget_percent = 80 of cycle.period_ms = 2 (1600 us a cycle, "
            "cycle.cost_scale = 1) leaves the receive, pose and publish stages (estimated 600 "
            "us) no room within the period");
}

}  // namespace
}  // namespace fg::app
