// The CANopen node of the daemon (docs/canopen.md): the object dictionary's places against the
// schema, the EDS, the configuration file's rewrite, and the node on the sensor bus of a
// cycling daemon: boot-up, heartbeat, SDO reads, and safe writes (locked, moving, out of
// range, invalid, a failing disk: nothing changes; accepted: persisted, logged).
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "app/config_file.h"
#include "app/config_objects.h"
#include "app/daemon_test_support.h"
#include "app/eds.h"
#include "app/od_index.h"

namespace fg::app {
namespace {

namespace ac = canopen::abort_code;

TEST(OdIndex, EveryKeyHasOnePlaceAndNoPlaceIsReused) {
  std::set<std::string> keys;
  for (const auto& r : schema::schema().keys) keys.insert(r.key);
  std::set<std::string> placed;
  std::set<std::pair<int, int>> places;
  for (const OdPlace& p : kConfigPlaces) {
    EXPECT_TRUE(places.insert({p.index, p.sub}).second)
        << p.key << ": place " << std::hex << p.index << " sub " << int{p.sub} << " reused";
    EXPECT_TRUE(placed.insert(p.key).second) << p.key << " placed twice";
    EXPECT_GE(p.sub, 1);
    ASSERT_GE(p.index, 0x2000);
    ASSERT_LT(p.index, 0x2000 + kConfigSections.size()) << p.key;
    const std::string section = kConfigSections[p.index - 0x2000];
    EXPECT_EQ(std::string(p.key).substr(0, section.size() + 1), section + ".") << p.key;
    if (!p.retired) {
      EXPECT_EQ(keys.count(p.key), 1u) << p.key << ": not a key; retire it";
    }
  }
  for (const std::string& k : keys) {
    EXPECT_EQ(placed.count(k), 1u) << k << ": give it the next subindex of its section";
  }
}

TEST(OdIndex, PlacesKeepTheirNumbers) {
  // A few places as released: they never move.
  auto place = [](const char* key) {
    for (const OdPlace& p : kConfigPlaces) {
      if (std::string(p.key) == key) return std::pair<int, int>{p.index, p.sub};
    }
    return std::pair<int, int>{0, 0};
  };
  EXPECT_EQ(place("j1939.preferred_address"), (std::pair<int, int>{0x2000, 1}));
  EXPECT_EQ(place("pose.max_speed_mps"), (std::pair<int, int>{0x2007, 5}));
  EXPECT_EQ(place("implement.section_widths_m").first, 0x2008);
  EXPECT_EQ(place("canopen.node_id"), (std::pair<int, int>{0x2010, 2}));
}

TEST(ConfigObjects, TypesFollowTheSchema) {
  const ConfigObjects od(default_config(), nullptr);
  std::size_t config_objects = 0;
  for (const auto& e : od.entries()) {
    for (const auto& o : e.subs) {
      if (o.row == nullptr) continue;
      ++config_objects;
      EXPECT_EQ(o.access, ConfigObjects::Access::kRw) << o.name;
      switch (o.row->kind) {
        case schema::Kind::kFloat: EXPECT_EQ(o.type, canopen::DataType::kReal64) << o.name; break;
        case schema::Kind::kInt:
          EXPECT_EQ(o.type,
                    o.row->min < 0 ? canopen::DataType::kInteger32 : canopen::DataType::kUnsigned32)
              << o.name;
          EXPECT_GE(o.row->min, -2147483648.0) << o.name;
          EXPECT_LE(o.row->max, o.row->min < 0 ? 2147483647.0 : 4294967295.0) << o.name;
          break;
        case schema::Kind::kBool: EXPECT_EQ(o.type, canopen::DataType::kBoolean) << o.name; break;
        default: EXPECT_EQ(o.type, canopen::DataType::kVisibleString) << o.name;
      }
    }
  }
  EXPECT_EQ(config_objects, schema::schema().keys.size());
}

TEST(ConfigObjects, EdsNamesEveryObject) {
  const ConfigObjects od(default_config(), nullptr);
  const std::string eds = eds_text(od);
  EXPECT_NE(eds.find("[1018sub2]\nParameterName=Product code\nObjectType=0x7\nDataType=0x0007\n"
                     "AccessType=ro\nDefaultValue=1179058177\n"),
            std::string::npos);
  EXPECT_NE(eds.find("[2007sub5]\nParameterName=pose.max_speed_mps\nObjectType=0x7\n"
                     "DataType=0x0011\nAccessType=rw\nDefaultValue=20\nLowLimit=0.5\n"
                     "HighLimit=40\nPDOMapping=0\nUnit=m/s\n"),
            std::string::npos);
  EXPECT_NE(eds.find("[2F00sub1]\nParameterName=Unlock key\nObjectType=0x7\nDataType=0x0007\n"
                     "AccessType=wo\n"),
            std::string::npos);
}

TEST(SetTomlKey, RewritesTheKeysLineAndKeepsTheRest) {
  const std::string text = "# my machine\n[pose]\nmax_speed_mps = 12 # slow\n[grid]\n";
  EXPECT_EQ(set_toml_key(text, "pose.max_speed_mps", "15.0"),
            "# my machine\n[pose]\nmax_speed_mps = 15.0  # slow\n[grid]\n");
  // A '#' in a string is no comment.
  EXPECT_EQ(set_toml_key("[storage]\ndirectory = \"/a#b\" # c\n", "storage.directory", "\"/d\""),
            "[storage]\ndirectory = \"/d\"  # c\n");
  EXPECT_EQ(set_toml_key("[storage]\ndirectory = '/a#b'\n", "storage.directory", "\"/d\""),
            "[storage]\ndirectory = \"/d\"\n");
  EXPECT_EQ(set_toml_key("pose.max_speed_mps=3\n", "pose.max_speed_mps", "4.0"),
            "pose.max_speed_mps = 4.0\n");
  EXPECT_EQ(set_toml_key("[j1939]\nname . function = 3\n", "j1939.name.function", "4"),
            "[j1939]\nname . function = 4\n");
}

TEST(SetTomlKey, AddsUnderItsTableOrAppendsTheTable) {
  EXPECT_EQ(set_toml_key("[pose]\nspeed_timeout_ms = 500\n", "pose.max_speed_mps", "4.0"),
            "[pose]\nmax_speed_mps = 4.0\nspeed_timeout_ms = 500\n");
  EXPECT_EQ(set_toml_key("[grid]\nresolution_m = 0.2", "pose.max_speed_mps", "4.0"),
            "[grid]\nresolution_m = 0.2\n\n[pose]\nmax_speed_mps = 4.0\n");
  // A key of the same name in an array of tables is not the key.
  EXPECT_EQ(set_toml_key("[[grid.layers]]\nname = \"processed\"\n", "grid.name", "\"x\""),
            "[[grid.layers]]\nname = \"processed\"\n\n[grid]\nname = \"x\"\n");
}

std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

TEST(ConfigFileSet, TheShippedFileKeepsEverythingButTheValue) {
  const std::string shipped = read_file(FIELDGRID_SOURCE_DIR "/firmware/app/fieldgridd.toml");
  ASSERT_NE(shipped.find("offset_lateral_m = 0.0\n"), std::string::npos);
  char dir[] = "/tmp/fg_config_file_XXXXXX";
  ASSERT_NE(::mkdtemp(dir), nullptr);
  const std::string path = std::string(dir) + "/fieldgridd.toml";
  std::ofstream(path) << shipped;
  io::PosixFileOps files;
  ConfigFile file(path, files);
  const schema::Row<Config>* row = nullptr;
  for (const auto& r : schema::schema().keys) {
    row = std::string(r.key) == "implement.blur_max_sigma_m" ? &r : row;
  }
  ASSERT_NE(row, nullptr);
  Config stored;
  std::string message;
  EXPECT_EQ(file.set(*row, "0.5", schema::Input{{0.5}, ""}, stored, message), 0u) << message;
  EXPECT_EQ(stored.implement.blur_max_sigma_m, 0.5);
  std::string expected = shipped;
  const std::string line = "blur_max_sigma_m = 1.0           # edges";
  expected.replace(expected.find(line), line.size(), "blur_max_sigma_m = 0.5  # edges");
  EXPECT_EQ(read_file(path), expected);
  std::remove(path.c_str());
  ::rmdir(dir);
}

/// A rename that fails (EIO): the temporary file is written, the config file not replaced.
struct FailingRename : io::PosixFileOps {
  int rename(const char*, const char*) override { return -EIO; }
};

/// The daemon with its CANopen node (id 0x22) on the rig's sensor port and its configuration
/// file in a temporary directory; an SDO client driving it one cycle per request.
class CanopenDaemonTest : public ::testing::Test {
 protected:
  static constexpr std::uint8_t kNode = 0x22;
  static constexpr const char* kToml =
      "# the machine's configuration\n[storage]\nenabled = false\n\n[canopen]\nenabled = true\n"
      "node_id = 34\nheartbeat_period_ms = 100\n";

  void SetUp() override {
    char dir[] = "/tmp/fg_canopen_XXXXXX";
    ASSERT_NE(::mkdtemp(dir), nullptr);
    dir_ = dir;
    path_ = dir_ + "/fieldgridd.toml";
    std::ofstream(path_) << kToml;
    config_ = testing::DaemonRig<>::config_from(kToml);
    rig_.create(config_, true);
    file_ = std::make_unique<ConfigFile>(path_, files_);
    rig_.daemon().attach_config_file(file_.get());
    rig_.start();
  }
  void TearDown() override {
    std::remove(path_.c_str());
    std::remove((path_ + ".sdo-tmp").c_str());
    ::rmdir(dir_.c_str());
  }

  /// The node's SDO responses to `request`, sent within one cycle.
  bus::CanFrame exchange(std::initializer_list<std::uint8_t> request) {
    bus::CanFrame f = canopen::make_frame(canopen::kSdoRxBase + kNode, 8);
    std::size_t k = 0;
    for (std::uint8_t b : request) f.data[k++] = b;
    rig_.sensor.clear_sent();
    rig_.sensor.inject(f);
    bus::CanFrame response;
    int n = 0;
    // A configuration write is answered once the writer thread is done: cycles until then.
    for (int cycles = 0; n == 0 && cycles < 2000; ++cycles) {
      if (cycles > 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
      rig_.run(1);
      for (std::size_t i = 0; i < rig_.sensor.sent_count(); ++i) {
        if (rig_.sensor.sent(i).id == canopen::kSdoTxBase + kNode) {
          response = rig_.sensor.sent(i);
          ++n;
        }
      }
    }
    EXPECT_EQ(n, 1);
    return response;
  }
  static std::uint32_t abort_of(const bus::CanFrame& r) {
    if (r.data[0] != 0x80) return 0;
    std::uint32_t code;
    std::memcpy(&code, &r.data[4], 4);
    return code;
  }
  /// Upload (expedited or segmented): the bytes, or empty and `abort` set.
  std::string upload(std::uint16_t index, std::uint8_t sub, std::uint32_t& abort) {
    const auto lo = static_cast<std::uint8_t>(index), hi = static_cast<std::uint8_t>(index >> 8);
    bus::CanFrame r = exchange({0x40, lo, hi, sub});
    abort = abort_of(r);
    if (abort != 0) return "";
    if ((r.data[0] & 0x02) != 0) {
      return std::string(reinterpret_cast<const char*>(&r.data[4]), 4u - ((r.data[0] >> 2) & 3));
    }
    std::string value;
    for (std::uint8_t t = 0;; t ^= 0x10) {
      r = exchange({static_cast<std::uint8_t>(0x60 | t)});
      value.append(reinterpret_cast<const char*>(&r.data[1]), 7u - ((r.data[0] >> 1) & 7));
      if ((r.data[0] & 1) != 0) return value;
    }
  }
  /// Download (expedited up to 4 bytes, else segmented): 0 or the abort code.
  std::uint32_t download(std::uint16_t index, std::uint8_t sub, const std::string& value) {
    const auto lo = static_cast<std::uint8_t>(index), hi = static_cast<std::uint8_t>(index >> 8);
    if (!value.empty() && value.size() <= 4) {
      const auto cmd = static_cast<std::uint8_t>(0x23 | (4 - value.size()) << 2);
      std::uint8_t d[4] = {};
      std::memcpy(d, value.data(), value.size());
      return abort_of(exchange({cmd, lo, hi, sub, d[0], d[1], d[2], d[3]}));
    }
    bus::CanFrame r =
        exchange({0x21, lo, hi, sub, static_cast<std::uint8_t>(value.size()), 0, 0, 0});
    if (abort_of(r) != 0) return abort_of(r);
    std::uint8_t t = 0;
    // At least one segment: an empty value is one empty last segment.
    for (std::size_t off = 0; off == 0 || off < value.size(); off += 7, t ^= 0x10) {
      const std::size_t n = std::min<std::size_t>(7, value.size() - off);
      const bool last = off + n == value.size();
      std::uint8_t d[7] = {};
      std::memcpy(d, value.data() + off, n);
      r = exchange({static_cast<std::uint8_t>(t | (7 - n) << 1 | (last ? 1 : 0)), d[0], d[1], d[2],
                    d[3], d[4], d[5], d[6]});
      if (abort_of(r) != 0) return abort_of(r);
    }
    return 0;
  }
  template <typename T>
  static std::string bytes(T v) {
    std::string s(sizeof v, '\0');
    std::memcpy(s.data(), &v, sizeof v);
    return s;
  }
  std::uint32_t unlock() { return download(0x2F00, 1, bytes(ConfigObjects::kUnlockKey)); }
  void stop_the_tractor() {
    rig_.tractor.speed_mps = 0.0;
    rig_.run(50);  // the stationary speed is the latest
  }

  std::string dir_, path_;
  Config config_;
  io::PosixFileOps files_;  // before the rig: the daemon's writer thread outlives neither
  std::unique_ptr<ConfigFile> file_;
  testing::DaemonRig<> rig_;
};

TEST_F(CanopenDaemonTest, BootUpAndHeartbeatOnTheSensorBus) {
  // start() sent the boot-up; the rig has not cycled yet.
  ASSERT_GE(rig_.sensor.sent_count(), 1u);
  EXPECT_EQ(rig_.sensor.sent(0).id, 0x722u);
  EXPECT_EQ(rig_.sensor.sent(0).data[0], 0x00);
  rig_.sensor.clear_sent();
  rig_.run(100);  // 1 s: ten heartbeats, pre-operational
  int beats = 0;
  for (std::size_t i = 0; i < rig_.sensor.sent_count(); ++i) {
    const bus::CanFrame& f = rig_.sensor.sent(i);
    if (f.id == 0x722u && f.data[0] == 0x7F) ++beats;
  }
  EXPECT_EQ(beats, 10);
  ASSERT_NE(rig_.daemon().canopen(), nullptr);
  EXPECT_EQ(rig_.daemon().canopen()->state(), canopen::NmtState::kPreOperational);
}

TEST_F(CanopenDaemonTest, ReadsIdentityConfigurationAndLiveFigures) {
  std::uint32_t abort = 0;
  EXPECT_EQ(upload(0x1018, 2, abort), bytes(ConfigObjects::kProductCode));
  EXPECT_EQ(upload(0x1018, 3, abort), bytes(revision_number()));
  EXPECT_EQ(upload(0x1017, 0, abort), bytes(std::uint16_t{100}));
  EXPECT_EQ(upload(0x2007, 5, abort), bytes(20.0));  // pose.max_speed_mps, segmented REAL64
  EXPECT_EQ(upload(0x2010, 2, abort), bytes(std::uint32_t{34}));
  EXPECT_EQ(upload(0x200A, 2, abort), "/var/lib/fieldgrid");  // storage.directory
  rig_.run(300);  // the tractor drives 12 m with its sections on
  std::string area = upload(0x2100, 1, abort);
  double m2 = 0;
  std::memcpy(&m2, area.data(), 8);
  EXPECT_DOUBLE_EQ(m2, rig_.daemon().coverage().processed_area_m2());
  std::string cycles = upload(0x2100, 6, abort);
  std::uint32_t n = 0;
  std::memcpy(&n, cycles.data(), 4);
  EXPECT_EQ(n + 1, rig_.daemon().cycle_stats().runs);  // read in the receive stage of the last
  EXPECT_EQ(upload(0x1234, 0, abort), "");
  EXPECT_EQ(abort, ac::kNoObject);
  upload(0x2007, 99, abort);
  EXPECT_EQ(abort, ac::kNoSubindex);
  upload(0x2F00, 1, abort);
  EXPECT_EQ(abort, ac::kWriteOnly);
}

TEST_F(CanopenDaemonTest, TheErrorRegisterAndFieldShowTheDm1Faults) {
  rig_.feed_tractor = false;
  rig_.run(300);  // speed and process data missing
  std::uint32_t abort = 0;
  ASSERT_GT(rig_.daemon().faults().active_count(), 0u);
  EXPECT_EQ(upload(0x1001, 0, abort), std::string(1, '\1'));
  EXPECT_EQ(upload(0x1003, 0, abort),
            std::string(1, static_cast<char>(rig_.daemon().faults().active_count())));
  std::size_t first = 0;
  while (!rig_.daemon().faults().active(first)) ++first;
  EXPECT_EQ(upload(0x1003, 1, abort), bytes(0xFF00u + static_cast<std::uint32_t>(first)));
}

TEST_F(CanopenDaemonTest, WritesNeedTheUnlockAndAStandstill) {
  const std::string before = read_file(path_);
  EXPECT_EQ(download(0x2007, 5, bytes(12.0)), ac::kDeviceState);  // locked
  EXPECT_EQ(unlock(), 0u);
  rig_.run(50);                                                   // the tractor drives at 4 m/s
  EXPECT_EQ(download(0x2007, 5, bytes(12.0)), ac::kDeviceState);  // moving
  EXPECT_EQ(download(0x2F00, 1, bytes(std::uint32_t{1234})), ac::kInvalidValue);  // locks
  stop_the_tractor();
  EXPECT_EQ(download(0x2007, 5, bytes(12.0)), ac::kDeviceState);  // still locked
  EXPECT_EQ(read_file(path_), before);
  EXPECT_FALSE(rig_.daemon().config_objects()->restart_required());
  EXPECT_EQ(rig_.daemon().config_objects()->writes_refused(), 4u);
}

TEST_F(CanopenDaemonTest, AnAcceptedWriteIsPersistedAndReadBack) {
  stop_the_tractor();
  ASSERT_EQ(unlock(), 0u);
  EXPECT_EQ(download(0x2007, 5, bytes(12.5)), 0u);                // pose.max_speed_mps
  EXPECT_EQ(download(0x200A, 2, "/srv/fieldgrid/state"), 0u);     // storage.directory, segmented
  EXPECT_EQ(download(0x2010, 3, bytes(std::uint32_t{250})), 0u);  // canopen.heartbeat_period_ms
  const std::string text = read_file(path_);
  EXPECT_EQ(text,
            "# the machine's configuration\n[storage]\ndirectory = \"/srv/fieldgrid/state\"\n"
            "enabled = false\n\n[canopen]\nenabled = true\nnode_id = 34\n"
            "heartbeat_period_ms = 250\n\n[pose]\nmax_speed_mps = 12.5\n");
  Config reloaded;
  std::vector<std::string> errors;
  ASSERT_TRUE(load_config(path_, reloaded, errors)) << errors.front();
  EXPECT_EQ(reloaded.pose.max_speed_mps, 12.5);
  EXPECT_EQ(reloaded.storage.directory, "/srv/fieldgrid/state");
  EXPECT_EQ(reloaded.canopen.heartbeat_period_us, 250'000);
  std::uint32_t abort = 0;
  EXPECT_EQ(upload(0x2007, 5, abort), bytes(12.5));           // the stored value
  EXPECT_EQ(upload(0x2F00, 3, abort), std::string(1, '\1'));  // restart required
  EXPECT_EQ(upload(0x2F00, 4, abort), bytes(std::uint32_t{3}));
  // The running daemon keeps its configuration until the restart (the heartbeat too).
  EXPECT_EQ(rig_.daemon().canopen()->heartbeat_ms(), 100);
}

TEST_F(CanopenDaemonTest, AnExpeditedDownloadThatDoesNotSayItsSizeHasTheObjectsSize) {
  // CiA 301 lets a client leave the size out (e = 1, s = 0): four data bytes, of which the
  // object's length counts. A BOOLEAN and an UNSIGNED32 key.
  stop_the_tractor();
  ASSERT_EQ(unlock(), 0u);
  EXPECT_EQ(abort_of(exchange({0x22, 0x0C, 0x20, 11, 0x00, 0xAA, 0xBB, 0xCC})), 0u);
  EXPECT_EQ(abort_of(exchange({0x22, 0x10, 0x20, 3, 0xFA, 0x00, 0x00, 0x00})), 0u);
  const std::string text = read_file(path_);
  EXPECT_NE(text.find("[ultrasonic]\nno_echo_clears = false\n"), std::string::npos) << text;
  EXPECT_NE(text.find("heartbeat_period_ms = 250\n"), std::string::npos) << text;
}

TEST_F(CanopenDaemonTest, AFailedWriteChangesNothing) {
  stop_the_tractor();
  ASSERT_EQ(unlock(), 0u);
  const std::string before = read_file(path_);
  EXPECT_EQ(download(0x2007, 5, bytes(40.5)), ac::kValueTooHigh);
  EXPECT_EQ(download(0x2007, 5, bytes(0.25)), ac::kValueTooLow);
  EXPECT_EQ(download(0x2007, 5, bytes(std::nan(""))), ac::kInvalidValue);
  EXPECT_EQ(download(0x2007, 5, bytes(std::uint32_t{3})), ac::kLengthMismatch);
  EXPECT_EQ(download(0x2010, 2, bytes(std::uint32_t{128})), ac::kValueTooHigh);  // node id
  EXPECT_EQ(download(0x200B, 1, std::string(1, '\2')), ac::kInvalidValue);       // a BOOLEAN 2
  // A choice the key does not allow: the whole configuration does not validate.
  std::size_t mounting = 0;
  for (const OdPlace& p : kConfigPlaces)
    mounting = p.key == std::string("lidar.mounting") ? p.sub : mounting;
  ASSERT_NE(mounting, 0u);
  EXPECT_EQ(download(0x200B, static_cast<std::uint8_t>(mounting), "sideways"), ac::kInvalidValue);
  EXPECT_EQ(download(0x200A, 2, "a\nb = 1"), ac::kInvalidValue);  // no line injection
  std::size_t widths = 0;
  for (const OdPlace& p : kConfigPlaces) {
    widths = p.key == std::string("implement.section_widths_m") ? p.sub : widths;
  }
  ASSERT_NE(widths, 0u);
  const auto widths_sub = static_cast<std::uint8_t>(widths);
  EXPECT_EQ(download(0x2008, widths_sub, ""), ac::kInvalidValue);
  EXPECT_EQ(download(0x2008, widths_sub, "[1.5, 99]"), ac::kValueTooHigh);
  EXPECT_EQ(download(0x2008, widths_sub, "[1.5]\nx = 1"), ac::kInvalidValue);
  EXPECT_EQ(download(0x1018, 1, bytes(std::uint32_t{5})), ac::kReadOnly);
  EXPECT_EQ(download(0x2100, 1, bytes(1.0)), ac::kReadOnly);
  EXPECT_EQ(read_file(path_), before);
  std::uint32_t abort = 0;
  EXPECT_EQ(upload(0x2007, 5, abort), bytes(20.0));
  EXPECT_FALSE(rig_.daemon().config_objects()->restart_required());
  EXPECT_EQ(rig_.daemon().config_objects()->stored().pose.max_speed_mps, 20.0);
}

TEST_F(CanopenDaemonTest, AFailingDiskChangesNothing) {
  FailingRename failing;  // in use until the answer came: the writer is idle again then
  ConfigFile file(path_, failing);
  rig_.daemon().attach_config_file(&file);
  stop_the_tractor();
  ASSERT_EQ(unlock(), 0u);
  const std::string before = read_file(path_);
  EXPECT_EQ(download(0x2007, 5, bytes(12.0)), ac::kCannotStore);
  EXPECT_EQ(read_file(path_), before);
  EXPECT_EQ(::access((path_ + ".sdo-tmp").c_str(), F_OK), -1);  // the temporary file removed
  EXPECT_EQ(rig_.daemon().config_objects()->stored().pose.max_speed_mps, 20.0);
  rig_.daemon().attach_config_file(file_.get());
}

TEST_F(CanopenDaemonTest, AFileThatNoLongerParsesIsNotOverwritten) {
  stop_the_tractor();
  ASSERT_EQ(unlock(), 0u);
  std::ofstream(path_) << "[pose]\nmax_speed_mps = \"fast\"\n";
  const std::string before = read_file(path_);
  EXPECT_EQ(download(0x2007, 5, bytes(12.0)), ac::kCannotStore);
  EXPECT_EQ(read_file(path_), before);
}

TEST_F(CanopenDaemonTest, TheUnlockTimesOut) {
  stop_the_tractor();
  ASSERT_EQ(unlock(), 0u);
  std::uint32_t abort = 0;
  std::uint32_t remaining = 0;
  std::memcpy(&remaining, upload(0x2F00, 2, abort).data(), 4);
  EXPECT_GT(remaining, 59'000u);
  EXPECT_LE(remaining, 60'000u);
  rig_.run(6'000);  // 60 s
  EXPECT_EQ(download(0x2007, 5, bytes(12.0)), ac::kDeviceState);
}

}  // namespace
}  // namespace fg::app
