// Every configuration file shipped in config/ loads, validates, and is stable against the
// plant it is meant for; the run: section resolves relative to the config file.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "stagectl/config/derived.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/config_report.hpp"
#include "stagectl/io/travel_check.hpp"

namespace stagectl {
namespace {

namespace fs = std::filesystem;
const fs::path kConfig = fs::path(STAGECTL_SOURCE_DIR) / "config";

TEST(RepoConfigs, EveryFileLoads) {
  int controllers = 0, plants = 0, profiles = 0;
  for (const auto& e : fs::directory_iterator(kConfig)) {
    if (e.path().extension() != ".yaml") continue;
    EXPECT_NO_THROW(load_controller_config(e.path().string())) << e.path();
    ++controllers;
  }
  for (const auto& e : fs::directory_iterator(kConfig / "plant")) {
    EXPECT_NO_THROW(load_plant_config(e.path().string())) << e.path();
    ++plants;
  }
  for (const auto& e : fs::directory_iterator(kConfig / "profiles")) {
    EXPECT_NO_THROW(load_profile(e.path().string())) << e.path();
    ++profiles;
  }
  EXPECT_GE(controllers, 3);
  EXPECT_GE(plants, 2);
  EXPECT_GE(profiles, 2);
}

TEST(RepoConfigs, ControllersAreStableAgainstTheirPlants) {
  for (const char* name : {"three-body", "wafer-stage"}) {
    const ControllerConfig c =
        load_controller_config((kConfig / (std::string(name) + ".yaml")).string());
    const std::string plant = (kConfig / "plant" / (std::string(name) + ".yaml")).string();
    EXPECT_NO_THROW(check_loop_stable(c, load_plant_config(plant), plant)) << name;
  }
}

TEST(RepoConfigs, DemoRunSectionResolvesNextToTheConfig) {
  const ControllerConfig c = load_controller_config((kConfig / "demo.yaml").string());
  EXPECT_EQ(c.can.interface, "virtual");
  ASSERT_FALSE(c.run_plant.empty());
  ASSERT_FALSE(c.run_profile.empty());
  EXPECT_TRUE(fs::exists(c.run_plant)) << c.run_plant;
  EXPECT_TRUE(fs::exists(c.run_profile)) << c.run_profile;
  EXPECT_EQ(fs::path(c.run_plant).filename(), "three-body.yaml");
}

// Every controller file in config/ passes check-config with no finding, the bus load's warning
// included: at 10 kHz each has a bus per direction (docs/bus.md, "Two buses").
TEST(RepoConfigs, EveryControllerPassesCheckConfigWithoutAWarning) {
  int checked = 0;
  for (const auto& e : fs::directory_iterator(kConfig)) {
    if (e.path().extension() != ".yaml") continue;
    const ConfigCheckReport report = check_config_file(e.path().string());
    EXPECT_EQ(report.exit_code(), 0) << e.path();
    for (const ConfigDiagnostic& d : report.diagnostics) {
      ADD_FAILURE() << e.path() << ": " << d.message;
    }
    const ControllerConfig c = load_controller_config(e.path().string());
    if (c.loop.rate_hz >= 10000.0) {
      EXPECT_NE(rx_interface(c.can), tx_interface(c.can)) << e.path();
    }
    ++checked;
  }
  EXPECT_GE(checked, 3);
}

// The demo and the lockstep configs play a profile on their own: they enable the drive at
// start, and their profiles, stops included, stay inside the travel.
TEST(RepoConfigs, ProfileConfigsEnableOnStartAndStayInsideTheTravel) {
  const std::vector<std::pair<std::string, std::string>> runs = {
      {"demo", ""}, {"wafer-stage", ""}, {"three-body", "profiles/three-body.yaml"}};
  for (const auto& [name, profile] : runs) {
    const std::string path = (kConfig / (name + ".yaml")).string();
    const ControllerConfig c = load_controller_config(path);
    EXPECT_EQ(c.start.enable, StartParams::Enable::kOnStart) << name;
    const std::string profile_path = profile.empty() ? c.run_profile : (kConfig / profile).string();
    ASSERT_FALSE(profile_path.empty()) << name;
    const SetpointSchedule schedule(load_profile(profile_path), c.trajectory);
    EXPECT_NO_THROW(check_profile_travel(c, schedule, profile_path)) << name;
  }
}

TEST(RepoConfigs, RunSectionRejectsUnknownKeysWithTheirLocation) {
  const std::string text =
      "trajectory: {velocity: 1, acceleration: 20, jerk: 2000, snap: 5.0e5}\n"
      "feedback:\n"
      "  pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}\n"
      "  lowpass: {frequency_hz: 250, damping: 0.5}\n"
      "  force_limit: 500\n"
      "feedforward: {mass: 4.08}\n"
      "run: {plant: p.yaml, profil: x.yaml}\n";
  try {
    parse_controller_config(text, "c.yaml");
    FAIL() << "unknown key accepted";
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("c.yaml:7:"), std::string::npos) << what;
    EXPECT_NE(what.find("run.profil"), std::string::npos) << what;
    EXPECT_NE(what.find("profile"), std::string::npos) << what;
  }
}

}  // namespace
}  // namespace stagectl

namespace stagectl {
namespace {

// The learner's gate and watchdog keys added to learning: reject garbage with their location.
TEST(RepoConfigs, LearnerGateKeysRejectOutOfRangeValues) {
  const std::string head =
      "trajectory: {velocity: 1, acceleration: 20, jerk: 2000, snap: 5.0e5}\n"
      "feedback:\n"
      "  pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}\n"
      "  lowpass: {frequency_hz: 250, damping: 0.5}\n"
      "  force_limit: 500\n"
      "feedforward: {mass: 4.08}\n"
      "learning:\n";
  for (const auto& [line, key] : std::vector<std::pair<std::string, std::string>>{
           {"  significance: -1\n", "learning.significance"},
           {"  estimate_limit: 0\n", "learning.estimate_limit"},
           {"  unexcited_ratio: .nan\n", "learning.unexcited_ratio"},
           {"  divergence_blocks: 2.5\n", "learning.divergence_blocks"},
           {"  divergence_explained: 1.5\n", "learning.divergence_explained"},
           {"  divergence_block_s: abc\n", "learning.divergence_block_s"}}) {
    try {
      parse_controller_config(head + line, "c.yaml");
      ADD_FAILURE() << "accepted: " << line;
    } catch (const ConfigError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("c.yaml:8:"), std::string::npos) << what;
      EXPECT_NE(what.find(key), std::string::npos) << what;
    }
  }
}

}  // namespace
}  // namespace stagectl
