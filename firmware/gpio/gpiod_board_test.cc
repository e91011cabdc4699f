// The libgpiod backend against a real gpio-sim chip, which each test creates through configfs
// (VM tier: tools/vm/run.sh; the test skips where gpio-sim or root is missing). The missing-chip
// error is checked everywhere.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <sstream>
#include <string>

#include "core/allocation_counter_test_support.h"
#include "gpio/gpiod_board.h"

namespace fg::gpio {
namespace {

const std::string kConfigfs = "/sys/kernel/config/gpio-sim";

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  std::string t = s.str();
  while (!t.empty() && (t.back() == '\n' || t.back() == ' ')) t.pop_back();
  return t;
}

bool write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
  out.close();
  return static_cast<bool>(out);
}

/// A live gpio-sim chip with lines "WORK", "LED", "WDOG" and one unnamed line, its label
/// unique to this process. Removed on destruction.
class SimChip {
 public:
  SimChip() : label_("fgtest-" + std::to_string(::getpid())), dir_(kConfigfs + "/" + label_) {
    if (::mkdir(dir_.c_str(), 0755) != 0 || ::mkdir((dir_ + "/bank0").c_str(), 0755) != 0) return;
    write_text(dir_ + "/bank0/label", label_);
    write_text(dir_ + "/bank0/num_lines", "4");
    const char* names[] = {"WORK", "LED", "WDOG"};
    for (int i = 0; i < 3; ++i) {
      const std::string line = dir_ + "/bank0/line" + std::to_string(i);
      ::mkdir(line.c_str(), 0755);
      write_text(line + "/name", names[i]);
    }
    if (!write_text(dir_ + "/live", "1")) return;
    chip_ = read_text(dir_ + "/bank0/chip_name");
    device_ = read_text(dir_ + "/dev_name");
  }
  ~SimChip() {
    write_text(dir_ + "/live", "0");
    for (int i = 0; i < 3; ++i) ::rmdir((dir_ + "/bank0/line" + std::to_string(i)).c_str());
    ::rmdir((dir_ + "/bank0").c_str());
    ::rmdir(dir_.c_str());
  }
  bool live() const { return !chip_.empty(); }
  const std::string& chip() const { return chip_; }
  const std::string& label() const { return label_; }
  std::string sim(unsigned offset, const char* attr) const {
    return "/sys/devices/platform/" + device_ + "/" + chip_ + "/sim_gpio" + std::to_string(offset) +
           "/" + attr;
  }
  void pull(unsigned offset, bool up) const {
    ASSERT_TRUE(write_text(sim(offset, "pull"), up ? "pull-up" : "pull-down"));
  }
  /// The level the chip's user drives an output line to (physical).
  std::string value(unsigned offset) const { return read_text(sim(offset, "value")); }

 private:
  std::string label_, dir_, chip_, device_;
};

GpioConfig config_for(const std::string& chip) {
  GpioConfig c;
  c.enabled = true;
  c.chip = chip;
  c.work_switch_line = "WORK";
  c.work_switch_active_low = true;
  c.led_line = "1";  // by offset
  c.watchdog_line = "WDOG";
  return c;
}

class GpiodBoardSim : public ::testing::Test {
 protected:
  void SetUp() override {
    struct stat st {};
    if (::stat(kConfigfs.c_str(), &st) != 0)
      GTEST_SKIP() << "no gpio-sim (" << kConfigfs << "): run in the VM tier";
    if (::geteuid() != 0) GTEST_SKIP() << "creating a gpio-sim chip needs root";
    chip_ = std::make_unique<SimChip>();
    ASSERT_TRUE(chip_->live()) << "gpio-sim chip did not go live";
  }
  std::unique_ptr<SimChip> chip_;
};

TEST(GpiodBoard, AMissingChipIsAStartUpErrorNamingTheKey) {
  std::string error;
  EXPECT_EQ(open_gpiod_board(config_for("fg-no-such-chip"), error), nullptr);
  EXPECT_EQ(error.rfind("gpio.chip = \"fg-no-such-chip\": no such GPIO chip (found: ", 0), 0u)
      << error;
}

TEST_F(GpiodBoardSim, ReadsTheSwitchActiveLowAndDrivesTheOutputs) {
  std::string error;
  auto board = open_gpiod_board(config_for(chip_->label()), error);  // chip by its label
  ASSERT_NE(board, nullptr) << error;
  EXPECT_EQ(board->describe(), chip_->chip() + " [" + chip_->label() +
                                   "]: work switch \"WORK\" (0) "
                                   "active-low, LED \"LED\" (1), watchdog \"WDOG\" (2)");
  ASSERT_NE(board->watchdog(), nullptr);
  EXPECT_EQ(chip_->value(1), "0");  // requested inactive
  bool lowered = true;
  chip_->pull(0, true);  // pulled up: switch open = raised
  ASSERT_TRUE(board->work_switch().read(lowered));
  EXPECT_FALSE(lowered);
  chip_->pull(0, false);  // closed to ground: lowered
  ASSERT_TRUE(board->work_switch().read(lowered));
  EXPECT_TRUE(lowered);
  ASSERT_TRUE(board->led().write(true));
  EXPECT_EQ(chip_->value(1), "1");
  ASSERT_TRUE(board->watchdog()->write(true));
  EXPECT_EQ(chip_->value(2), "1");
  ASSERT_TRUE(board->watchdog()->write(false));
  EXPECT_EQ(chip_->value(2), "0");

  // The cycle's reads and writes allocate nothing.
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  bool ok = true;
  for (int k = 0; k < 1000; ++k) {
    ok = board->work_switch().read(lowered) && ok;
    ok = board->led().write(k % 2 == 0) && ok;
    ok = board->watchdog()->write(k % 2 == 1) && ok;
  }
  fg::testing::allocations_arm(false);
  EXPECT_TRUE(ok);
  EXPECT_EQ(fg::testing::allocations(), 0);

  board.reset();  // released: the LED left dark
  EXPECT_EQ(chip_->value(1), "0");
}

TEST_F(GpiodBoardSim, OpensTheChipByItsNameAndWithoutAWatchdog) {
  GpioConfig c = config_for(chip_->chip());
  c.watchdog_line.clear();
  c.work_switch_line = "0";
  c.work_switch_active_low = false;
  std::string error;
  auto board = open_gpiod_board(c, error);
  ASSERT_NE(board, nullptr) << error;
  EXPECT_EQ(board->watchdog(), nullptr);
  chip_->pull(0, true);
  bool active = false;
  ASSERT_TRUE(board->work_switch().read(active));
  EXPECT_TRUE(active);  // active high
}

TEST_F(GpiodBoardSim, AMissingLineNamesTheKeyAndListsTheLines) {
  GpioConfig c = config_for(chip_->label());
  c.led_line = "STATUS";
  std::string error;
  EXPECT_EQ(open_gpiod_board(c, error), nullptr);
  EXPECT_EQ(error, "gpio.led_line = \"STATUS\": no line of that name on " + chip_->chip() + " [" +
                       chip_->label() + "] (lines: 0 \"WORK\", 1 \"LED\", 2 \"WDOG\", 3 unnamed)");
  c = config_for(chip_->label());
  c.watchdog_line = "4";
  EXPECT_EQ(open_gpiod_board(c, error), nullptr);
  EXPECT_EQ(error, "gpio.watchdog_line = \"4\": " + chip_->chip() + " [" + chip_->label() +
                       "] has 4 lines (offsets 0 .. 3)");
}

TEST_F(GpiodBoardSim, ALineInUseIsAStartUpError) {
  std::string error;
  auto first = open_gpiod_board(config_for(chip_->label()), error);
  ASSERT_NE(first, nullptr) << error;
  EXPECT_EQ(open_gpiod_board(config_for(chip_->label()), error), nullptr);
  EXPECT_EQ(error, "gpio.work_switch_line = \"WORK\": line 0 of " + chip_->chip() + " [" +
                       chip_->label() + "] is in use by \"fieldgridd\"");
}

}  // namespace
}  // namespace fg::gpio
