// The machine profile file (stagectl/io/machine_profile_loader.hpp), the command line's move
// syntax (stagectl/io/move_syntax.hpp) and the travel check of a machine profile along the path
// (stagectl/io/travel_check.hpp). Errors carry `<file>:<line>:<col>: <key.path>: <what is
// allowed>`; expected positions are computed from the text itself.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <string>
#include <vector>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/machine_profile_loader.hpp"
#include "stagectl/io/move_syntax.hpp"
#include "stagectl/io/travel_check.hpp"
#include "stagectl/schema/field.hpp"
#include "stagectl/trajectory/travel.hpp"

namespace stagectl {
namespace {

const std::vector<std::string> kXY = {"x", "y"};
const std::vector<std::string> kX = {"x"};

// "file:line:col: " of the first occurrence of `token` in `text` (1-based).
std::string at(const std::string& source, const std::string& text, const std::string& token) {
  const std::size_t pos = text.find(token);
  if (pos == std::string::npos) return "?";
  const std::string head = text.substr(0, pos);
  const std::size_t line = static_cast<std::size_t>(std::count(head.begin(), head.end(), '\n')) + 1;
  const std::size_t line_start = head.rfind('\n') == std::string::npos ? 0 : head.rfind('\n') + 1;
  return source + ":" + std::to_string(line) + ":" + std::to_string(pos - line_start + 1) + ": ";
}

std::string profile_error(const std::string& text, const std::vector<std::string>& axes = kXY) {
  try {
    parse_machine_profile(text, axes, "m.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no ConfigError for:\n" << text;
  return "";
}

void expect_error(const std::string& message, const std::string& where, const std::string& path,
                  const std::string& allowed) {
  EXPECT_EQ(message.rfind(where + path + ": ", 0), 0u)
      << "message: " << message << "\nexpected prefix: " << where << path << ": ";
  EXPECT_NE(message.find(allowed), std::string::npos)
      << "message: " << message << "\nexpected to contain: " << allowed;
}

TEST(MachineProfileFile, ReadsTheMachineShape) {
  const std::string text = R"(start: {x: 0.0, y: 0.01}
moves:
  - {to: {x: 0.1, y: 0.05}, dwell: 0.05}
  - {to: {y: 0.0}, dwell: 0.04, bounds: {y: {velocity: 0.5, acceleration: 10, jerk: 1000, snap: 1.0e5}}}
repeat: 2
initial_dwell: 0.1
)";
  const MachineProfileSpec p = parse_machine_profile(text, kXY, "m.yaml");
  EXPECT_EQ(p.start, (std::vector<double>{0.0, 0.01}));
  EXPECT_EQ(p.repeat, 2);
  EXPECT_EQ(p.initial_dwell, 0.1);
  ASSERT_EQ(p.moves.size(), 2u);
  EXPECT_EQ(p.moves[0].target[0], 0.1);
  EXPECT_EQ(p.moves[0].target[1], 0.05);
  EXPECT_EQ(p.moves[0].dwell, 0.05);
  EXPECT_TRUE(p.moves[0].bounds.empty());
  EXPECT_FALSE(p.moves[1].target[0].has_value());  // x holds
  EXPECT_EQ(p.moves[1].target[1], 0.0);
  ASSERT_EQ(p.moves[1].bounds.size(), 2u);
  EXPECT_FALSE(p.moves[1].bounds[0].has_value());
  ASSERT_TRUE(p.moves[1].bounds[1].has_value());
  EXPECT_EQ(p.moves[1].bounds[1]->velocity, 0.5);
  EXPECT_EQ(p.moves[1].bounds[1]->snap, 1.0e5);
  // An axis `start` does not name starts at 0, as start_position's default; defaults as today.
  const MachineProfileSpec q = parse_machine_profile("moves: [{to: {y: 0.1}}]\n", kXY, "m.yaml");
  EXPECT_EQ(q.start, (std::vector<double>{0.0, 0.0}));
  EXPECT_EQ(q.repeat, 1);
  EXPECT_EQ(q.initial_dwell, 0.0);
  EXPECT_EQ(q.moves[0].dwell, 0.0);
}

// Today's single-axis file on a one-axis machine: the single-axis reader's profile, so its
// schedule is today's (test_machine_profile.cpp, OneAxisIsTheSingleAxisScheduleExactly).
TEST(MachineProfileFile, SingleAxisFilesStayValidForAOneAxisMachine) {
  for (const char* file : {"config/profiles/three-body.yaml", "config/profiles/wafer-stage.yaml"}) {
    const std::string path = std::string(STAGECTL_SOURCE_DIR) + "/" + file;
    const MachineProfileSpec machine = load_machine_profile(path, kX);
    const MachineProfileSpec single = machine_profile_of(load_profile(path));
    EXPECT_EQ(machine.start, single.start) << file;
    EXPECT_EQ(machine.initial_dwell, single.initial_dwell) << file;
    ASSERT_EQ(machine.moves.size(), single.moves.size()) << file;
    ASSERT_FALSE(machine.moves.empty());
    for (std::size_t k = 0; k < machine.moves.size(); ++k) {
      EXPECT_EQ(machine.moves[k].target, single.moves[k].target) << file << " " << k;
      EXPECT_EQ(machine.moves[k].dwell, single.moves[k].dwell) << file << " " << k;
    }
  }
  const std::string listed = "start_position: 0.02\nmoves: [{to: 0.1, dwell: 0.01}, {to: -0.1}]\n";
  const MachineProfileSpec p = parse_machine_profile(listed, kX, "m.yaml");
  EXPECT_EQ(p.start, std::vector<double>{0.02});
  ASSERT_EQ(p.moves.size(), 2u);
  EXPECT_EQ(p.moves[0].target[0], 0.1);
  EXPECT_EQ(p.moves[1].target[0], -0.1);
  // The machine shape works on one axis too.
  const MachineProfileSpec m =
      parse_machine_profile("start: {x: 0.02}\nmoves: [{to: {x: 0.1}}]\n", kX, "m.yaml");
  EXPECT_EQ(m.start, std::vector<double>{0.02});
  EXPECT_EQ(m.moves[0].target[0], 0.1);
  // The rules expand_profile adds (a start outside ±random.limit) are placed at `random`.
  const std::string outside =
      "start_position: 0.3\nrandom: {count: 3, min_distance: 0.01, max_distance: 0.02, limit: "
      "0.1}\n";
  expect_error(profile_error(outside, kX), at("m.yaml", outside, "{count"), "random",
               "start_position 0.300000 is outside ±random.limit 0.100000");
  // A single-axis file's errors on a one-axis machine are the single-axis reader's.
  const std::string bad = "moves: [{to: 0.1, speed: 2}]\n";
  expect_error(profile_error(bad, kX), at("m.yaml", bad, "speed"), "moves[0].speed",
               "allowed keys: to, dwell, bounds");
}

TEST(MachineProfileFile, ErrorsNameTheKeyPathLineColumnAndWhatIsAllowed) {
  {
    const std::string t = "start: {x: 0.0, z: 0.1}\nmoves: [{to: {x: 0.1}}]\n";
    expect_error(profile_error(t), at("m.yaml", t, "z:"), "start.z",
                 "unknown axis 'z'; the machine's axes: x, y");
  }
  {
    const std::string t = "moves:\n  - {to: {x: 0.1}}\n  - {to: {x: 0.1, w: 2}}\n";
    expect_error(profile_error(t), at("m.yaml", t, "w:"), "moves[1].to.w",
                 "unknown axis 'w'; the machine's axes: x, y");
  }
  {
    const std::string t = "moves:\n  - {to: {x: 0.1, x: 0.2}}\n";
    expect_error(profile_error(t), at("m.yaml", t, "x: 0.2"), "moves[0].to.x", "duplicate key 'x'");
  }
  {
    const std::string t = "moves:\n  - {to: {x: fast}}\n";
    expect_error(profile_error(t), at("m.yaml", t, "fast"), "moves[0].to.x",
                 "must be a finite number");
  }
  {
    const std::string t = "moves:\n  - {to: {}}\n";
    expect_error(profile_error(t), at("m.yaml", t, "{}"), "moves[0].to",
                 "must name at least one axis");
  }
  {
    const std::string t = "moves:\n  - {to: 0.1}\n";
    expect_error(profile_error(t), at("m.yaml", t, "0.1"), "moves[0].to",
                 "must be a mapping from axis names to positions [m]; the machine's axes: x, y");
  }
  {
    const std::string t = "moves:\n  - {to: {x: 0.1}, speed: 3}\n";
    expect_error(profile_error(t), at("m.yaml", t, "speed"), "moves[0].speed",
                 "unknown key 'speed'; allowed keys: to, dwell, bounds");
  }
  {
    const std::string t = "moves: [{to: {x: 0.1}}]\nloops: 3\n";
    expect_error(profile_error(t), at("m.yaml", t, "loops"), "loops",
                 "unknown key 'loops'; allowed keys: start, moves, repeat, initial_dwell");
  }
  {
    const std::string t = "moves:\n  - {to: {x: 0.1}, dwell: -0.1}\n";
    expect_error(profile_error(t), at("m.yaml", t, "-0.1"), "moves[0].dwell",
                 "must be a finite number >= 0");
  }
  {
    const std::string t = "moves: [{to: {x: 0.1}}]\nrepeat: 0\n";
    expect_error(profile_error(t), at("m.yaml", t, "0\n"), "repeat", "an integer in [1, 1000000]");
  }
  {
    const std::string t = "moves: [{to: {x: 0.1}, bounds: {x: {velocity: 1, jerk: 2, snap: 3}}}]\n";
    expect_error(profile_error(t), at("m.yaml", t, "{velocity"), "moves[0].bounds.x.acceleration",
                 "missing required key 'acceleration'");
  }
  {
    const std::string t = "moves: [{to: {x: 0.1}, bounds: {velocity: 1}}]\n";
    expect_error(profile_error(t), at("m.yaml", t, "velocity"), "moves[0].bounds.velocity",
                 "unknown axis 'velocity'; the machine's axes: x, y");
  }
  {
    const std::string t = "start: {x: 0.0}\nmoves: []\n";
    expect_error(profile_error(t), at("m.yaml", t, "[]"), "moves", "must be a non-empty sequence");
  }
  {
    const std::string t = "start: {x: 0.0}\n";
    expect_error(profile_error(t), "m.yaml:1:1: ", "moves", "missing required key 'moves'");
  }
  {
    // A single-axis file on a machine of two axes says what the machine takes instead.
    const std::string t = "start_position: 0.1\nmoves: [{to: 0.2}]\n";
    expect_error(profile_error(t), at("m.yaml", t, "start_position"), "start_position",
                 "a single-axis profile key; a machine of axes x, y takes start: {axis: position}");
  }
  {
    const std::string t = "start: {x: 0.0\n";
    expect_error(profile_error(t), "m.yaml:2:1: ", "(yaml)", "malformed YAML");
  }
}

TEST(MoveSyntax, ParsesPerAxisTargets) {
  const AxisTargets t = parse_axis_targets("x=0.1,y=0.05", kXY);
  ASSERT_TRUE(t.ok()) << t.error;
  EXPECT_EQ(t.target[0], 0.1);
  EXPECT_EQ(t.target[1], 0.05);
  const AxisTargets one = parse_axis_targets(" y = -2.5e-3 ", kXY);
  ASSERT_TRUE(one.ok()) << one.error;
  EXPECT_FALSE(one.target[0].has_value());  // x holds
  EXPECT_EQ(one.target[1], -2.5e-3);
  const AxisTargets plus = parse_axis_targets("x=+0.2, y=0", kXY);
  ASSERT_TRUE(plus.ok()) << plus.error;
  EXPECT_EQ(plus.target[0], 0.2);
  EXPECT_EQ(plus.target[1], 0.0);
}

TEST(MoveSyntax, RefusesBadInputWithAClearError) {
  const auto error_of = [](const std::string& text) {
    const AxisTargets t = parse_axis_targets(text, kXY);
    EXPECT_FALSE(t.ok()) << text;
    EXPECT_EQ(t.target.size(), 2u);
    for (const auto& x : t.target) EXPECT_FALSE(x.has_value()) << text;  // nothing half-parsed
    return t.error;
  };
  EXPECT_EQ(error_of("z=0.1"), "unknown axis 'z' in 'z=0.1'; the machine's axes: x, y");
  EXPECT_EQ(error_of("x=0.1,x=0.2"),
            "axis 'x' named twice (in 'x=0.2'); each axis may appear once");
  EXPECT_EQ(error_of("x=fast"),
            "the position of axis 'x' in 'x=fast' must be a finite number in metres (got 'fast')");
  EXPECT_NE(error_of("x=").find("must be a finite number in metres (got '')"), std::string::npos);
  EXPECT_NE(error_of("x=nan").find("finite number"), std::string::npos);
  EXPECT_NE(error_of("x=inf").find("finite number"), std::string::npos);
  EXPECT_NE(error_of("x=0.1y").find("finite number"), std::string::npos);
  EXPECT_NE(error_of("x=0x10").find("finite number"), std::string::npos);
  EXPECT_NE(error_of("x=++1").find("finite number"), std::string::npos);
  EXPECT_EQ(error_of(""),
            "no target: give axis=position pairs separated by commas, e.g. x=0.1 (the machine's "
            "axes: x, y)");
  EXPECT_NE(error_of("  ").find("no target"), std::string::npos);
  EXPECT_NE(error_of("x=0.1,").find("an empty axis=position pair"), std::string::npos);
  EXPECT_NE(error_of(",x=0.1").find("an empty axis=position pair"), std::string::npos);
  EXPECT_NE(error_of("x0.1").find("no '=' in 'x0.1'"), std::string::npos);
  EXPECT_NE(error_of("=0.1").find("no axis name in '=0.1'"), std::string::npos);
}

// --- The travel check of a machine profile along the path -------------------------------------

const std::string kAxisController =
    R"(trajectory: {velocity: 0.5, acceleration: 10, jerk: 1000, snap: 1.0e5}
feedback:
  pid: {kp: 5.0e5, wd_hz: 33, wi_hz: 10}
  lowpass: {frequency_hz: 250}
  force_limit: 300
feedforward: {mass: 4.08}
limits: {position: [-0.5, 0.5]}
)";

std::string travel_error(const std::vector<ControllerConfig>& axes, const MachineProfileSpec& p) {
  std::vector<MotionBounds> bounds;
  for (const ControllerConfig& c : axes) bounds.push_back(c.trajectory);
  const MachineSchedule schedule(p, bounds);
  try {
    check_machine_profile_travel(axes, kXY, schedule, "m.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(MachineProfileTravel, NamesTheAxisTheMoveAndWhereTheLimitsAre) {
  const ControllerConfig c = parse_controller_config(kAxisController, "c.yaml");
  const std::string limits_at = at("c.yaml", kAxisController, "[-0.5, 0.5]");
  const std::string where = limits_at.substr(0, limits_at.size() - 2);
  const std::vector<ControllerConfig> axes{c, c};
  const auto profile = [](const std::string& text) {
    return parse_machine_profile(text, kXY, "m.yaml");
  };
  EXPECT_EQ(travel_error(axes, profile("moves: [{to: {x: 0.3, y: -0.2}}, {to: {y: 0.1}}]\n")), "");
  EXPECT_EQ(travel_error(axes, profile("moves: [{to: {x: 0.3, y: 0.1}}, {to: {y: 0.6}}]\n")),
            "m.yaml: move 1 (to y=0.6 m): axis y: the target is outside limits.position [-0.5, "
            "0.5] (" +
                where + ")");
  EXPECT_EQ(travel_error(axes, profile("start: {y: -0.7}\nmoves: [{to: {x: 0.1}}]\n")),
            "m.yaml: the start position of axis y -0.7 m is outside limits.position [-0.5, 0.5] (" +
                where + ")");
  // A diagonal move whose y target is inside by less than the overshoot of a stop along the
  // path begun while the move brakes: y is refused, x (inside by far more) is not.
  const std::array<double, 2> start{0.0, 0.0};
  const std::array<double, 2> probe_target{0.2, 0.5};
  const std::array<MotionBounds, 2> bounds{c.trajectory, c.trajectory};
  const CoordinatedMove probe = CoordinatedMove::plan(start, probe_target, bounds);
  const MotionBounds stop =
      bounds_along_path(std::span<const double>(probe.line().cosine.data(), 2), bounds);
  const double overshoot_s = stop_rest_extent(probe.path(), stop).farthest - probe.length();
  const double overshoot_y = probe.cosine(1) * overshoot_s;
  ASSERT_GT(overshoot_y, 1e-4);
  const double y = 0.5 - overshoot_y / 2.0;
  const MachineProfileSpec edge =
      profile("moves: [{to: {x: " + schema::num(y * 0.4) + ", y: " + schema::num(y) + "}}]\n");
  const std::string e = travel_error(axes, edge);
  EXPECT_EQ(e.rfind("m.yaml: move 0 (to x=" + schema::approx(y * 0.4) + ", y=" + schema::approx(y) +
                        " m): axis y: a controlled stop along the path begun ",
                    0),
            0u)
      << e;
  EXPECT_NE(e.find(" m, outside limits.position [-0.5, 0.5] (" + where + ")"), std::string::npos)
      << e;
}

}  // namespace
}  // namespace stagectl
