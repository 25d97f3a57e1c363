// What a reload changes (stagectl/io/config_diff.hpp): the changed keys by path, split by the
// schema's Apply flag into live and restart-only; the live keys taken over; the running
// configuration as YAML; and the errors a bad file gives (file:line:col).

#include <gtest/gtest.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "stagectl/io/config_diff.hpp"
#include "stagectl/io/config_dump.hpp"
#include "stagectl/io/config_loader.hpp"
#include "support/text_match.hpp"

namespace stagectl {
namespace {

const std::string kRoot = STAGECTL_SOURCE_DIR;

std::string read(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

const std::string& three_body_text() {
  static const std::string text = read(kRoot + "/config/three-body.yaml");
  return text;
}

ControllerConfig parse(const std::string& text) {
  return parse_controller_config(text, "three-body.yaml");
}

bool contains(const std::vector<std::string>& v, const std::string& s) {
  return std::find(v.begin(), v.end(), s) != v.end();
}

TEST(ConfigDiff, SameFileChangesNothing) {
  const ControllerConfig a = parse(three_body_text());
  EXPECT_TRUE(diff_config(a, parse(three_body_text())).empty());
}

TEST(ConfigDiff, ChangedGainIsNamedAndLive) {
  const ControllerConfig a = parse(three_body_text());
  const ControllerConfig b = parse(replaced(three_body_text(), "kp: 5.9218e5", "kp: 7.0e5"));
  const ConfigChanges c = diff_config(a, b);
  EXPECT_EQ(c.live, std::vector<std::string>{"feedback.pid.kp"});
  EXPECT_TRUE(c.restart.empty());
}

TEST(ConfigDiff, NotchListChangesAreNamedByIndexOrAsAWhole) {
  const ControllerConfig a = parse(three_body_text());
  const ControllerConfig b = parse(
      replaced(three_body_text(), "{frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.1}",
               "{frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.2}"));
  EXPECT_EQ(diff_config(a, b).live, std::vector<std::string>{"feedback.notches[1].pole_damping"});
  const ControllerConfig c =
      parse(replaced(three_body_text(),
                     "    - {frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.1}\n", ""));
  EXPECT_EQ(diff_config(a, c).live, std::vector<std::string>{"feedback.notches"});
}

TEST(ConfigDiff, RestartOnlyKeysAreRefusedByName) {
  const ControllerConfig a = parse(three_body_text());
  std::string text = replaced(three_body_text(), "loop: {rate_hz: 10000}",
                              "loop: {rate_hz: 8000, priority: 70, cpu: 1}");
  text = replaced(text, "can: {interface: vcan0, tx_interface: vcan1}",
                  "can: {interface: vcan1, tx_interface: vcan1, node_id: 2}");
  text = replaced(text, "kp: 5.9218e5", "kp: 6.0e5");
  text = replaced(text, "mass: 4.08", "mass: 4.2");
  const ConfigChanges c = diff_config(a, parse(text));
  EXPECT_EQ(c.live, std::vector<std::string>{"feedback.pid.kp"});
  for (const char* key : {"loop.rate_hz", "loop.priority", "loop.cpu", "can.interface",
                          "can.node_id", "feedforward.mass"}) {
    EXPECT_TRUE(contains(c.restart, key)) << key;
  }
  EXPECT_EQ(c.restart.size(), 6u);
}

TEST(ConfigDiff, TheFlagLivesInTheSchema) {
  using schema::Apply;
  EXPECT_EQ(key_apply("feedback.pid.kp"), Apply::kLive);
  EXPECT_EQ(key_apply("feedback.notches"), Apply::kLive);
  EXPECT_EQ(key_apply("feedback.notches[3].frequency_hz"), Apply::kLive);
  EXPECT_EQ(key_apply("feedback.force_limit"), Apply::kLive);
  for (const char* key : {"loop.rate_hz", "loop.clock", "loop.cpu", "loop.priority",
                          "can.interface", "can.tx_interface", "can.bitrate", "can.data_bitrate",
                          "can.node_id", "learning.thread.priority", "state_dir", "no.such.key"}) {
    EXPECT_EQ(key_apply(key), Apply::kRestart) << key;
  }
  const std::vector<std::string> live = live_keys();
  EXPECT_TRUE(contains(live, "feedback.pid.kp"));
  EXPECT_TRUE(contains(live, "feedback.notches.pole_damping"));
  for (const auto& key : live) EXPECT_EQ(key.rfind("feedback", 0), 0u) << key;
}

// with_live_keys takes every live key of the file and no other: what is left to differ is
// restart-only.
TEST(ConfigDiff, LiveKeysAreTakenOverAndNothingElse) {
  const ControllerConfig a = parse(three_body_text());
  std::string text = replaced(three_body_text(), "loop: {rate_hz: 10000}", "loop: {rate_hz: 8000}");
  text = replaced(text, "pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}",
                  "pid: {kp: 6.0e5, ki: 3.0e7, kd: 1.6e3}");
  text = replaced(text, "lowpass: {frequency_hz: 250, damping: 0.5}",
                  "lowpass: {frequency_hz: 300, damping: 0.6}");
  text = replaced(text, "force_limit: 500", "force_limit: 400");
  const ControllerConfig b = parse(text);
  EXPECT_EQ(diff_config(a, b).live.size(), 6u);  // kp, ki, kd, lowpass (2), force_limit
  const ControllerConfig merged = with_live_keys(a, b);
  const ConfigChanges left = diff_config(merged, b);
  EXPECT_TRUE(left.live.empty());
  EXPECT_EQ(left.restart, std::vector<std::string>{"loop.rate_hz"});
  EXPECT_EQ(merged.loop.rate_hz, 10000.0);
  EXPECT_EQ(merged.feedback.pid.kp, 6.0e5);
}

// A bad file fails to load with the place of the fault: the reload refuses it as a whole.
TEST(ConfigDiff, InvalidOrUnknownKeysFailWithFileLineColumn) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("stagectl_config_diff_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "bad.yaml").string();
  for (const std::string& bad :
       {replaced(three_body_text(), "kp: 5.9218e5", "kp: -1"),
        replaced(three_body_text(), "force_limit: 500", "force_limit: 500\n  kq: 3"),
        replaced(three_body_text(), "lowpass: {frequency_hz: 250",
                 "lowpass: {frequency_hz: [250")}) {
    std::ofstream(path) << bad;
    try {
      load_controller_config(path);
      ADD_FAILURE() << "accepted:\n" << bad;
    } catch (const ConfigError& e) {
      EXPECT_TRUE(test_support::starts_with_place(e.what(), path)) << e.what();
    }
  }
  std::filesystem::remove_all(dir);
}

TEST(ConfigDiff, RunningConfigurationAsYaml) {
  const ControllerConfig a = parse(replaced(three_body_text(), "kp: 5.9218e5", "kp: 7.0e5"));
  const std::string yaml = config_to_yaml(a, {"feedback.pid.kp"});
  const YAML::Node doc = YAML::Load(yaml);
  EXPECT_EQ(doc["feedback"]["pid"]["kp"].as<double>(), 7.0e5);
  EXPECT_EQ(doc["loop"]["rate_hz"].as<double>(), 10000.0);
  EXPECT_EQ(doc["feedback"]["notches"][1]["frequency_hz"].as<double>(), 1420.0);
  EXPECT_EQ(doc["can"]["interface"].as<std::string>(), a.can.interface);
  EXPECT_EQ(doc["learning"]["parameters"][1].as<std::string>(), "snap");
  // The changed key carries the comment, on its own line, and no other key does.
  std::istringstream lines(yaml);
  std::string line;
  int marked = 0;
  while (std::getline(lines, line)) {
    if (line.find("changed by the last reload") == std::string::npos) continue;
    ++marked;
    EXPECT_NE(line.find("kp: 700000"), std::string::npos) << line;
  }
  EXPECT_EQ(marked, 1);
}

}  // namespace
}  // namespace stagectl
