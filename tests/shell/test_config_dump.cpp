// The running configuration as a controller file (stagectl/io/config_dump.hpp, `stagectl
// config`): for every shipped configuration and for one with a non-default value in every
// section, dump → load → dump gives the same text, the loaded configuration equals the original
// in every key (its JSON, config_json.hpp), and check-config accepts the dump. The daemon's dump
// carries the command line's --socket and --state-dir.

#include <gtest/gtest.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "stagectl/io/config_dump.hpp"
#include "stagectl/io/config_json.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/config_report.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/schema/field.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

namespace fs = std::filesystem;

// Non-default values in every section and both PID forms (frequency form in feedback, gains
// form in learning.model), the lowpass estimator with its gain matrix in a non-basis parameter
// order, an adaptation system, reversed scalings with an offset and relative run: files.
const std::string kEverySection =
    R"(loop: {rate_hz: 8000, clock: timer, priority: 70, cpu: 1, rx_window_us: 25, clock_sync: free, rx_phase_us: 30, require_realtime: true}
trajectory: {velocity: 0.8, acceleration: 15.0, jerk: 1500.0, snap: 4.0e5}
feedback:
  pid: {kp: 5.9218e5, wd_hz: 60, wi_hz: 8.3}
  lowpass: {frequency_hz: 260, damping: 0.55}
  notches:
    - {frequency_hz: 1000, zero_damping: 0.004, pole_damping: 0.12}
    - {frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.1}
  force_limit: 450
feedforward:
  mass: 4.08
  damping: 0.5
  theta: {velocity: 0.1, jerk: -2.0e-5}
  time_advance_samples: 1.5
learning:
  enabled: true
  parameters: [snap, acceleration]
  estimator: lowpass
  horizon: 0.0125
  adaptation_rate: {acceleration: 2.0, snap: 1.5}
  instruments: {acceleration: 6.12, snap: -4.217e-7}
  time_scale_ratio: 0.25
  trust_region: {acceleration: [-10, 10]}
  lowpass_gain: [[1.0, 0.25], [0.5, 2.0]]
  model: {mass: 4.0, damping: 0.1, pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}, lowpass: {frequency_hz: 300, damping: 0.6}, include_notches: true}
  adaptation_system:
    snap: {A: [[-1.0, 0.0], [1.0, 0.0]], B: [[1.5], [0.0]], C: [[0.0, 1.0]]}
  collinearity_tolerance: 1.0e-5
  divergence_factor: 3.0
  significance: 8
  estimate_limit: 0.5
  unexcited_ratio: 1.0e-10
  divergence_blocks: 4
  divergence_explained: 0.6
  divergence_block_s: 0.3
  from_commanded_motion: false
  publish_hz: 500
  save_interval_s: 30
  thread: {priority: 10, ring_capacity: 4096}
can: {interface: vcan1, fd: true, node_id: 5, bitrate: 1000000, data_bitrate: 8000000, brs: true, tx_interface: vcan2, rx_interface: vcan3}
encoder: {counts_per_meter: -1.0e9, offset_m: 0.0125}
actuator: {newton_per_count: -1.0e-5}
safety: {encoder_timeout_cycles: 5, following_error_limit: 2.0e-3, following_error_warning: 1.5e-3, enable_confirm_cycles: 30, disable_confirm_cycles: 40, max_consecutive_overruns: 7, max_frame_age_periods: 0.75, peer_timeout_s: 2.5, on_learning_divergence: stop}
limits: {position: [-0.4, 0.3]}
start: {enable: on_start, position_tolerance: 2.0e-7, standstill_velocity: 2.0e-3}
stop: {hold_s: 0.25}
drive: {command_timeout_cycles: 9}
run: {plant: plant/p.yaml, profile: ../profiles/r.yaml}
control: {socket: /run/stagectl/x.sock, group: motion}
metrics: {textfile: /var/lib/node_exporter/stagectl.prom, interval_s: 2}
trace: {pre_trigger_s: 0.02, post_trigger_s: 0.08, keep_captures: 7}
state_dir: /var/lib/stagectl-x
)";

class ConfigDump : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("stagectl_config_dump_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string write(const std::string& name, const std::string& text) const {
    const fs::path path = dir_ / name;
    fs::create_directories(path.parent_path());
    std::ofstream(path) << text;
    return path.string();
  }

  // dump → load → dump: the same text and the same configuration, key by key.
  void expect_round_trip(const ControllerConfig& original, const std::string& label) {
    const std::string dumped = config_to_yaml(original);
    const std::string path = write("dumped/" + label + ".yaml", dumped);
    ControllerConfig loaded;
    try {
      loaded = load_controller_config(path);
    } catch (const ConfigError& e) {
      FAIL() << label << ": the dump does not load: " << e.what() << "\n" << dumped;
    }
    EXPECT_EQ(config_to_yaml(loaded), dumped) << label;
    const nlohmann::json a = config_to_json(original);
    const nlohmann::json b = config_to_json(loaded);
    EXPECT_EQ(a, b) << label << ": differs in " << schema::join(config_diff(original, loaded));
    EXPECT_EQ(loaded.run_plant, original.run_plant) << label;
    EXPECT_EQ(loaded.run_profile, original.run_profile) << label;
  }

  fs::path dir_;
};

TEST_F(ConfigDump, EveryShippedConfigurationRoundTrips) {
  int files = 0;
  for (const auto& e : fs::directory_iterator(fs::path(STAGECTL_SOURCE_DIR) / "config")) {
    if (e.path().extension() != ".yaml") continue;
    const ControllerConfig c = load_controller_config(e.path().string());
    expect_round_trip(c, e.path().stem().string());
    // check-config accepts it as it accepts the file (the run: files found from anywhere).
    const std::string path = (dir_ / "dumped" / (e.path().stem().string() + ".yaml")).string();
    const ConfigCheckReport original = check_config_file(e.path().string());
    const ConfigCheckReport dumped = check_config_file(path);
    EXPECT_FALSE(dumped.has_errors()) << e.path() << ": " << dumped.diagnostics.at(0).message;
    EXPECT_EQ(dumped.exit_code(), original.exit_code()) << e.path();
    ++files;
  }
  EXPECT_GE(files, 3);
}

TEST_F(ConfigDump, EverySectionNonDefaultRoundTrips) {
  const std::string path = write("etc/every.yaml", kEverySection);
  const ControllerConfig c = load_controller_config(path);
  // Defaults and the written values alike differ from a default configuration in every
  // section of the file.
  const ControllerConfig defaults;
  std::vector<std::string> changed = config_diff(defaults, c);
  for (const char* section : {"loop.", "trajectory.", "feedback.", "feedforward.", "learning.",
                              "can.", "encoder.", "actuator.", "safety.", "limits.", "start.",
                              "stop.", "drive.", "control.", "metrics.", "trace.", "state_dir"}) {
    EXPECT_TRUE(std::any_of(changed.begin(), changed.end(), [&](const std::string& k) {
      return k.rfind(section, 0) == 0;
    })) << section;
  }
  // run: resolved against the file's folder, absolute.
  EXPECT_EQ(c.run_plant, (dir_ / "etc" / "plant" / "p.yaml").string());
  EXPECT_EQ(c.run_profile, (dir_ / "profiles" / "r.yaml").string());
  expect_round_trip(c, "every");

  const std::string yaml = config_to_yaml(c);
  // One PID form each, as the file gave them.
  const YAML::Node doc = YAML::Load(yaml);
  EXPECT_FALSE(doc["feedback"]["pid"]["ki"]);
  EXPECT_EQ(doc["feedback"]["pid"]["wd_hz"].as<double>(), 60.0);
  EXPECT_FALSE(doc["learning"]["model"]["pid"]["wd_hz"]);
  EXPECT_EQ(doc["learning"]["model"]["pid"]["kd"].as<double>(), 1.5708e3);
  // The gain matrix in the order the dump lists the parameters (basis order), which is the
  // file's [snap, acceleration] order transposed: C_aa = 2.0, C_as = 0.5, C_sa = 0.25.
  EXPECT_EQ(doc["learning"]["parameters"][0].as<std::string>(), "acceleration");
  EXPECT_EQ(doc["learning"]["lowpass_gain"][0][0].as<double>(), 2.0);
  EXPECT_EQ(doc["learning"]["lowpass_gain"][0][1].as<double>(), 0.5);
  EXPECT_EQ(doc["learning"]["lowpass_gain"][1][0].as<double>(), 0.25);
  // The given system only, not the integrator filled in for acceleration.
  EXPECT_TRUE(doc["learning"]["adaptation_system"]["snap"]);
  EXPECT_FALSE(doc["learning"]["adaptation_system"]["acceleration"]);
  EXPECT_EQ(doc["encoder"]["counts_per_meter"].as<double>(), -1.0e9);
  EXPECT_EQ(doc["encoder"]["offset_m"].as<double>(), 0.0125);
}

TEST_F(ConfigDump, DefaultsAreWrittenOutAndLoadBack) {
  // The smallest file: what it leaves out comes back as written-out defaults.
  const std::string path =
      write("min.yaml",
            "trajectory: {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5.0e5}\n"
            "feedback:\n  pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}\n  force_limit: 500\n"
            "feedforward: {mass: 4.08}\n");
  const ControllerConfig c = load_controller_config(path);
  expect_round_trip(c, "min");
  const YAML::Node doc = YAML::Load(config_to_yaml(c));
  EXPECT_EQ(doc["safety"]["encoder_timeout_cycles"].as<int>(), 3);
  EXPECT_EQ(doc["encoder"]["offset_m"].as<double>(), 0.0);
  EXPECT_EQ(doc["state_dir"].as<std::string>(), "/var/lib/stagectl");
  EXPECT_EQ(doc["control"]["socket"].as<std::string>(), "/run/stagectl/control.sock");
  // No low-pass in the file: none in the dump (frequency_hz 0 is the loader's "absent").
  EXPECT_FALSE(doc["feedback"]["lowpass"]);
  EXPECT_TRUE(doc["feedback"]["notches"].IsSequence());
  EXPECT_EQ(doc["learning"]["enabled"].as<bool>(), false);
}

TEST_F(ConfigDump, ChangedKeysAndHeaderAreComments) {
  const ControllerConfig c = load_controller_config(test::source("config/three-body.yaml"));
  const std::string yaml =
      config_to_yaml(c, {"feedback.pid.kp"}, {"the running configuration", "changed: kp"});
  EXPECT_EQ(yaml.rfind("# the running configuration\n# changed: kp\n", 0), 0u) << yaml;
  EXPECT_NE(yaml.find("kp: 592180  # changed by the last reload"), std::string::npos) << yaml;
  EXPECT_EQ(config_to_json(parse_controller_config(yaml, test::source("config/x.yaml"))),
            config_to_json(c));
}

// The daemon's `config` reply: the socket and state_dir it uses (the command line's), and a
// text check-config accepts.
TEST_F(ConfigDump, DaemonReflectsSocketAndStateDirOverrides) {
  DaemonOptions o = test::three_body_lockstep();
  o.config.control.socket = "/run/stagectl/from-the-file.sock";
  o.config.state_dir = "/var/lib/from-the-file";
  const std::string socket = (dir_ / "cli.sock").string();
  const std::string state = (dir_ / "cli-state").string();
  o.control_socket = socket;
  o.state_dir = state;
  Daemon daemon(o);
  const ControlOutcome shown = daemon.request("config");
  ASSERT_TRUE(shown.ok);
  const std::string yaml = shown.data["yaml"].get<std::string>();
  EXPECT_EQ(yaml.rfind("# the running configuration of stagectld: ", 0), 0u) << yaml;
  const std::string path = write("running.yaml", yaml);
  const ControllerConfig loaded = load_controller_config(path);
  EXPECT_EQ(loaded.control.socket, socket);
  EXPECT_EQ(loaded.state_dir, state);
  // Everything else as the daemon runs it.
  ControllerConfig expected = o.config;
  expected.control.socket = socket;
  expected.state_dir = state;
  EXPECT_EQ(config_to_json(loaded), config_to_json(expected))
      << schema::join(config_diff(expected, loaded));
  EXPECT_FALSE(check_config_file(path).has_errors());

  // An empty override (no socket) is written as such.
  o.control_socket = std::string();
  Daemon without(o);
  const ControllerConfig none =
      parse_controller_config(without.request("config").data["yaml"].get<std::string>(), path);
  EXPECT_EQ(none.control.socket, "");
}

}  // namespace
}  // namespace stagectl
