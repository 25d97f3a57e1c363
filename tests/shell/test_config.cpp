// Configuration loader: full example configs round-trip into the typed structs, and every
// class of bad input is refused with `<file>:<line>:<col>: <key.path>: <what is allowed>`.
// Expected positions are computed from the text itself (the 1-based line and column of the
// offending token), independently of yaml-cpp's 0-based marks.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "stagectl/control/loop_analysis.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/travel_check.hpp"
#include "stagectl/schema/field.hpp"
#include "stagectl/trajectory/travel.hpp"

namespace stagectl {
namespace {

// The learning paper's three-body case study (van Keulen et al., section 4), with every
// section of the schema present.
const std::string kController =
    R"(loop: {rate_hz: 10000, clock: encoder, priority: 70, cpu: 1, rx_window_us: 25, require_realtime: true}
trajectory: {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5.0e5}
feedback:
  pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}
  lowpass: {frequency_hz: 250, damping: 0.5}
  notches:
    - {frequency_hz: 1000, zero_damping: 0.005, pole_damping: 0.1}
    - {frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.1}
  force_limit: 500
feedforward:
  mass: 4.08
  damping: 0.5
  theta: {velocity: 0.1, jerk: -2.0e-5}
  time_advance_samples: 1.5
learning:
  enabled: true
  parameters: [snap, acceleration]
  estimator: lowpass
  horizon: 0.01
  adaptation_rate: {acceleration: 2.0, snap: 1.5}
  instruments: {acceleration: 6.12, snap: -4.217e-7}
  time_scale_ratio: 0.25
  trust_region: {acceleration: [-10, 10]}
  lowpass_gain: [[1.0, 0.25], [0.5, 2.0]]
  model: {mass: 4.0, damping: 0.1, lowpass: {frequency_hz: 300, damping: 0.6}, include_notches: true}
  adaptation_system:
    snap: {A: [[-1.0, 0.0], [1.0, 0.0]], B: [[1.5], [0.0]], C: [[0.0, 1.0]]}
  collinearity_tolerance: 1.0e-5
  divergence_factor: 3.0
  publish_hz: 500
  thread: {priority: 10, ring_capacity: 4096}
can: {interface: vcan1, node_id: 5, bitrate: 500000, data_bitrate: 10000000, brs: true, tx_interface: vcan2, rx_interface: vcan3}
encoder: {counts_per_meter: 1.0e9}
actuator: {newton_per_count: 1.0e-5}
safety: {encoder_timeout_cycles: 5, following_error_limit: 2.0e-3, following_error_warning: 1.5e-3, enable_confirm_cycles: 30, disable_confirm_cycles: 40, max_consecutive_overruns: 7, max_frame_age_periods: 0.75, peer_timeout_s: 2.5, on_learning_divergence: stop}
limits: {position: [-0.4, 0.3]}
start: {enable: on_start}
stop: {hold_s: 0.25}
drive: {command_timeout_cycles: 9}
)";

// The experimental paper's PID form, with only the required sections.
const std::string kMinimalController =
    R"(trajectory: {velocity: 0.5, acceleration: 10, jerk: 1000, snap: 1.0e5}
feedback:
  pid: {kp: 5.0e5, wd_hz: 33, wi_hz: 10}
  lowpass: {frequency_hz: 250}
  force_limit: 300
feedforward: {mass: 4.08}
)";

const std::string kPlant = R"(masses: [1.0, 2.0, 1.0]
springs: [4.0e7, 4.0e7]
dampers: [20.0, 20.0]
force_body: 0
measured_body: 2
viscous_friction: 0.5
coulomb_friction: 1.5
coulomb_velocity: 2.0e-4
force_ripple: {amplitude: 0.01, period: 0.02}
mass_drift_per_s: 1.0e-3
delay_samples: 1.0
noise_rms: 1.0e-9
quantization: 1.0e-10
seed: 18446744073709551615
substeps: 4
)";

const std::string kMovesProfile = R"(moves:
  - {to: 0.10, dwell: 0.02}
  - {to: -0.05, dwell: 0.03, bounds: {velocity: 0.5, acceleration: 5, jerk: 500, snap: 1.0e5}}
  - {to: 0.0}
repeat: 3
start_position: 0.01
initial_dwell: 0.1
)";

const std::string kRandomProfile =
    R"(random: {count: 60, min_distance: 0.001, max_distance: 0.2, min_dwell: 0.01, max_dwell: 0.05, seed: 7, limit: 0.15}
repeat: 2
)";

// Replaces the nth (0-based) occurrence of `from` in `text`; fails the test when absent.
std::string replace(std::string text, const std::string& from, const std::string& to, int nth = 0) {
  std::size_t pos = text.find(from);
  for (int i = 0; i < nth && pos != std::string::npos; ++i) pos = text.find(from, pos + 1);
  EXPECT_NE(pos, std::string::npos) << "test bug: '" << from << "' not in the text";
  if (pos == std::string::npos) return text;
  return text.replace(pos, from.size(), to);
}

// "source:line:col: " of the start of the nth occurrence of `needle`, 1-based.
std::string at(const std::string& source, const std::string& text, const std::string& needle,
               int nth = 0) {
  std::size_t pos = text.find(needle);
  for (int i = 0; i < nth && pos != std::string::npos; ++i) pos = text.find(needle, pos + 1);
  EXPECT_NE(pos, std::string::npos) << "test bug: '" << needle << "' not in the text";
  if (pos == std::string::npos) return "?";
  std::size_t line = 1, line_start = 0;
  for (std::size_t i = 0; i < pos; ++i) {
    if (text[i] == '\n') {
      ++line;
      line_start = i + 1;
    }
  }
  return source + ":" + std::to_string(line) + ":" + std::to_string(pos - line_start + 1) + ": ";
}

// at() for the first `needle` at or after offset `from` (e.g. inside an appended line).
std::string at_after(const std::string& source, const std::string& text, const std::string& needle,
                     std::size_t from) {
  const std::size_t pos = text.find(needle, from);
  EXPECT_NE(pos, std::string::npos) << "test bug: '" << needle << "' not in the text";
  if (pos == std::string::npos) return "?";
  const std::string head = text.substr(0, pos);
  const std::size_t line = static_cast<std::size_t>(std::count(head.begin(), head.end(), '\n')) + 1;
  const std::size_t line_start = head.rfind('\n') == std::string::npos ? 0 : head.rfind('\n') + 1;
  return source + ":" + std::to_string(line) + ":" + std::to_string(pos - line_start + 1) + ": ";
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no ConfigError thrown";
  return "";
}

std::string controller_error(const std::string& text) {
  return error_of([&] { parse_controller_config(text, "c.yaml"); });
}
std::string plant_error(const std::string& text) {
  return error_of([&] { parse_plant_config(text, "p.yaml"); });
}
std::string profile_error(const std::string& text) {
  return error_of([&] { parse_profile(text, "r.yaml"); });
}

// The message has the exact `file:line:col: key.path: ` prefix and states what is allowed.
void expect_error(const std::string& message, const std::string& where, const std::string& path,
                  const std::string& allowed) {
  EXPECT_EQ(message.rfind(where + path + ": ", 0), 0u)
      << "message: " << message << "\nexpected prefix: " << where << path << ": ";
  EXPECT_NE(message.find(allowed), std::string::npos)
      << "message: " << message << "\nexpected to contain: " << allowed;
}

constexpr std::size_t kV = 0, kA = 1, kJ = 2, kS = 3;

// The travel range: [min, max] with min < max, finite, and nothing else under limits.
TEST(ConfigErrors, LimitsPositionGarbage) {
  const auto with = [](const std::string& value) {
    return kMinimalController + "limits: {position: " + value + "}\n";
  };
  for (const std::string bad : {"[1, -1]", "[0.5]", "[0.2, 0.2]"}) {
    const std::string text = with(bad);
    expect_error(controller_error(text), at("c.yaml", text, bad), "limits.position", "min < max");
  }
  const std::string word = with("abc");
  expect_error(controller_error(word), at("c.yaml", word, "abc"), "limits.position",
               "a finite number");
  const std::string inf = with("[0, .inf]");
  expect_error(controller_error(inf), at("c.yaml", inf, ".inf"), "limits.position[1]",
               "a finite number");
  const std::string unknown = kMinimalController + "limits: {speed: 1}\n";
  expect_error(controller_error(unknown), at("c.yaml", unknown, "speed"), "limits.speed",
               "allowed keys: position");
  // A good range is read as written; the default is [-0.5, 0.5] m.
  const ControllerConfig c = parse_controller_config(with("[-0.2, 0.3]"), "c.yaml");
  EXPECT_EQ(c.limits.position_min, -0.2);
  EXPECT_EQ(c.limits.position_max, 0.3);
  const ControllerConfig d = parse_controller_config(kMinimalController, "c.yaml");
  EXPECT_EQ(d.limits.position_min, -0.5);
  EXPECT_EQ(d.limits.position_max, 0.5);
}

// The keys of the safety upgrade (start, stop, drive and the new safety keys): a value outside
// each key's range is refused at that value with the allowed range.
TEST(ConfigErrors, SafetyUpgradeKeysOutOfRange) {
  struct Bad {
    std::string line;   // appended to the minimal controller
    std::string value;  // the offending value as written (where the error must point)
    std::string path;
    std::string allowed;
  };
  const std::vector<Bad> cases = {
      {"safety: {following_error_warning: -1.0e-4}", "-1.0e-4", "safety.following_error_warning",
       "must be a finite number >= 0 (got -0.0001)"},
      {"safety: {enable_confirm_cycles: 0}", "0}", "safety.enable_confirm_cycles",
       "must be an integer in [1, 1000000] (got 0)"},
      {"safety: {disable_confirm_cycles: 1000001}", "1000001", "safety.disable_confirm_cycles",
       "must be an integer in [1, 1000000] (got 1000001)"},
      {"safety: {max_consecutive_overruns: 2.5}", "2.5", "safety.max_consecutive_overruns",
       "must be an integer in [1, 1000000] (got '2.5')"},
      {"safety: {max_frame_age_periods: 0}", "0}", "safety.max_frame_age_periods",
       "must be a finite number in (0, 1000] (got 0)"},
      {"safety: {peer_timeout_s: 3601}", "3601", "safety.peer_timeout_s",
       "must be a finite number in (0, 3600] (got 3601)"},
      {"safety: {on_learning_divergence: halt}", "halt", "safety.on_learning_divergence",
       "must be one of: freeze, stop (got 'halt')"},
      {"start: {enable: auto}", "auto", "start.enable",
       "must be one of: command, on_start (got 'auto')"},
      {"start: {enabled: command}", "enabled", "start.enabled", "allowed keys: enable"},
      {"start: {standstill_velocity: 0}", "0}", "start.standstill_velocity",
       "must be a finite number in (0, 1] (got 0)"},
      {"start: {standstill_velocity: 2}", "2}", "start.standstill_velocity",
       "must be a finite number in (0, 1] (got 2)"},
      {"start: {standstill_velocity: slow}", "slow", "start.standstill_velocity",
       "must be a finite number in (0, 1]"},
      {"stop: {hold_s: 61}", "61", "stop.hold_s", "must be a finite number in [0, 60] (got 61)"},
      {"stop: {hold_s: -0.1}", "-0.1", "stop.hold_s", "must be a finite number in [0, 60]"},
      {"drive: {command_timeout_cycles: 0}", "0}", "drive.command_timeout_cycles",
       "must be an integer in [1, 1000000] (got 0)"},
      {"learning: {from_commanded_motion: sometimes}", "sometimes",
       "learning.from_commanded_motion", "must be true or false (got 'sometimes')"},
  };
  for (const Bad& b : cases) {
    const std::string text = kMinimalController + b.line + "\n";
    expect_error(controller_error(text),
                 at_after("c.yaml", text, b.value, kMinimalController.size()), b.path, b.allowed);
  }
  // The ends of each range are accepted.
  const ControllerConfig ends = parse_controller_config(
      kMinimalController +
          "safety: {enable_confirm_cycles: 1, disable_confirm_cycles: 1000000, "
          "max_frame_age_periods: 1000, peer_timeout_s: 3600}\nstop: {hold_s: 0}\n",
      "c.yaml");
  EXPECT_EQ(ends.safety.enable_confirm_cycles, 1);
  EXPECT_EQ(ends.safety.disable_confirm_cycles, 1000000);
  EXPECT_DOUBLE_EQ(ends.safety.max_frame_age_periods, 1000.0);
  EXPECT_DOUBLE_EQ(ends.safety.peer_timeout_s, 3600.0);
  EXPECT_DOUBLE_EQ(ends.stop.hold_s, 0.0);
  // Commanded-motion learning is on unless turned off.
  EXPECT_TRUE(ends.learning.from_commanded_motion);
  EXPECT_FALSE(parse_controller_config(
                   kMinimalController + "learning: {from_commanded_motion: false}\n", "c.yaml")
                   .learning.from_commanded_motion);
}

// learning.handover_s is the time a reset or restored θ ramps in over: anything but a finite
// time > 0 is refused at the value, with its key path and what is allowed; a good one is kept.
TEST(ConfigErrors, LearningHandoverIsAPositiveTime) {
  struct Bad {
    std::string value;  // as written
    std::string got;    // as the message quotes it
  };
  const std::vector<Bad> cases = {{"-0.5", "(got -0.5)"},   {"0", "(got 0)"},
                                  {"soon", "(got 'soon')"}, {".nan", "(got nan)"},
                                  {".inf", "(got inf)"},    {"[0.5]", ""}};
  for (const Bad& b : cases) {
    const std::string text = kMinimalController + "learning: {handover_s: " + b.value + "}\n";
    expect_error(controller_error(text),
                 at_after("c.yaml", text, b.value, kMinimalController.size()),
                 "learning.handover_s", "must be a finite number > 0 " + b.got);
  }
  const ControllerConfig kept =
      parse_controller_config(kMinimalController + "learning: {handover_s: 0.25}\n", "c.yaml");
  ASSERT_TRUE(kept.learning.handover_s.has_value());
  EXPECT_EQ(*kept.learning.handover_s, 0.25);
}

// The warning stops under control before the limit trips: it must lie below the limit.
TEST(ConfigErrors, FollowingErrorWarningBelowTheLimit) {
  const auto with = [](const std::string& safety) {
    return kMinimalController + "safety: {" + safety + "}\n";
  };
  const std::string equal = with("following_error_limit: 1.0e-3, following_error_warning: 1.0e-3");
  expect_error(controller_error(equal), at("c.yaml", equal, "1.0e-3}"),
               "safety.following_error_warning",
               "must be 0 (off) or a finite number in (0, 0.001) below "
               "safety.following_error_limit, which trips first (got 0.001)");
  // Against the default limit (1 mm) when only the warning is given.
  const std::string above = with("following_error_warning: 2.0e-3");
  expect_error(controller_error(above), at("c.yaml", above, "2.0e-3"),
               "safety.following_error_warning", "(got 0.002)");
  const ControllerConfig below =
      parse_controller_config(with("following_error_limit: 1.0e-3, following_error_warning: "
                                   "0.999e-3"),
                              "c.yaml");
  EXPECT_DOUBLE_EQ(below.safety.following_error_warning, 0.999e-3);
  // 0 is off, whatever the limit.
  EXPECT_NO_THROW(parse_controller_config(with("following_error_warning: 0"), "c.yaml"));
}

// auto_clear_s was removed: a fault latches until the clear command. An old file is refused
// at the key rather than silently losing its auto-clear.
TEST(ConfigErrors, AutoClearIsRefused) {
  const std::string text = kMinimalController + "safety: {auto_clear_s: 0.5}\n";
  expect_error(controller_error(text), at("c.yaml", text, "auto_clear_s"), "safety.auto_clear_s",
               "unknown key 'auto_clear_s'; allowed keys: encoder_timeout_cycles");
}

// --- The travel check of a profile (stagectl/io/travel_check.hpp) -----------------------------

TEST(ConfigTravel, ProfileOutsideTheLimitsNamesTheMoveAndWhereTheLimitsAre) {
  const std::string text = kMinimalController + "limits: {position: [-0.5, 0.5]}\n";
  const ControllerConfig c = parse_controller_config(text, "c.yaml");
  const std::string limits_at = at("c.yaml", text, "[-0.5, 0.5]");
  const std::string where = limits_at.substr(0, limits_at.size() - 2);
  const auto travel_error = [&](const std::string& profile_text) {
    const ProfileSpec p = parse_profile(profile_text, "r.yaml");
    return error_of([&] { check_profile_travel(c, SetpointSchedule(p, c.trajectory), "r.yaml"); });
  };
  EXPECT_NO_THROW(check_profile_travel(
      c,
      SetpointSchedule(parse_profile("moves: [{to: 0.1}, {to: -0.2}]\n", "r.yaml"), c.trajectory),
      "r.yaml"));
  EXPECT_EQ(travel_error("moves: [{to: 0.1}, {to: 0.6}]\n"),
            "r.yaml: move 1 (to 0.6 m): the target is outside limits.position [-0.5, 0.5] (" +
                where + ")");
  EXPECT_EQ(
      travel_error("start_position: -0.7\nmoves: [{to: 0.1}]\n"),
      "r.yaml: the start position -0.7 m is outside limits.position [-0.5, 0.5] (" + where + ")");
  // A target inside by less than the overshoot of a stop begun while the move brakes.
  const Move edge = Move::plan(0.0, 0.5, c.trajectory);
  const double overshoot = stop_rest_extent(edge, c.trajectory).farthest - 0.5;
  ASSERT_GT(overshoot, 1e-4);
  const double target = 0.5 - overshoot / 2.0;
  const ProfileSpec p = parse_profile("moves: [{to: " + schema::num(target) + "}]\n", "r.yaml");
  const SetpointSchedule schedule(p, c.trajectory);
  const auto v = check_schedule_travel(schedule, c.trajectory, {-0.5, 0.5});
  ASSERT_TRUE(v.has_value());
  ASSERT_TRUE(v->stop_overshoot);
  EXPECT_GT(v->position, 0.5);
  EXPECT_EQ(error_of([&] { check_profile_travel(c, schedule, "r.yaml"); }),
            "r.yaml: move 0 (to " + schema::approx(target) + " m): a controlled stop begun " +
                schema::approx(v->time) + " s into the move comes to rest at " +
                schema::approx(v->position) + " m, outside limits.position [-0.5, 0.5] (" + where +
                ")");
  // Without limits in the file: the file and the key are named.
  const ControllerConfig d = parse_controller_config(kMinimalController, "d.yaml");
  const std::string e = error_of([&] {
    check_profile_travel(d, SetpointSchedule(parse_profile("moves: [{to: 0.6}]\n"), d.trajectory),
                         "r.yaml");
  });
  EXPECT_NE(e.find("(d.yaml (limits.position: default))"), std::string::npos) << e;
}

// --- Valid configurations --------------------------------------------------------------------

TEST(ConfigValid, FullControllerRoundTrip) {
  const ControllerConfig c = parse_controller_config(kController, "three-body.yaml");
  EXPECT_EQ(c.source, "three-body.yaml");
  EXPECT_EQ(c.feedback_location, "three-body.yaml:4:3");
  EXPECT_DOUBLE_EQ(c.loop.rate_hz, 10000.0);
  EXPECT_DOUBLE_EQ(c.loop.sample_time(), 1e-4);
  EXPECT_EQ(c.loop.clock, LoopParams::Clock::kEncoder);
  EXPECT_EQ(c.loop.priority, 70);
  EXPECT_EQ(c.loop.cpu, 1);
  EXPECT_DOUBLE_EQ(c.loop.rx_window_us, 25.0);
  EXPECT_TRUE(c.loop.require_realtime);

  EXPECT_DOUBLE_EQ(c.trajectory.velocity, 1.0);
  EXPECT_DOUBLE_EQ(c.trajectory.acceleration, 20.0);
  EXPECT_DOUBLE_EQ(c.trajectory.jerk, 2000.0);
  EXPECT_DOUBLE_EQ(c.trajectory.snap, 5.0e5);

  EXPECT_EQ(c.feedback.pid.form, PidParams::Form::kGains);
  EXPECT_DOUBLE_EQ(c.feedback.pid.kp, 5.9218e5);
  EXPECT_DOUBLE_EQ(c.feedback.pid.ki, 3.10e7);
  EXPECT_DOUBLE_EQ(c.feedback.pid.kd, 1.5708e3);
  EXPECT_DOUBLE_EQ(c.feedback.lowpass.frequency_hz, 250.0);
  EXPECT_DOUBLE_EQ(c.feedback.lowpass.damping, 0.5);
  ASSERT_EQ(c.feedback.notches.size(), 2u);
  EXPECT_DOUBLE_EQ(c.feedback.notches[1].frequency_hz, 1420.0);
  EXPECT_DOUBLE_EQ(c.feedback.notches[1].zero_damping, 0.005);
  EXPECT_DOUBLE_EQ(c.feedback.notches[1].pole_damping, 0.1);
  EXPECT_DOUBLE_EQ(c.feedback.force_limit, 500.0);

  EXPECT_DOUBLE_EQ(c.feedforward.mass, 4.08);
  EXPECT_DOUBLE_EQ(c.feedforward.damping, 0.5);
  EXPECT_DOUBLE_EQ(c.feedforward.theta[kV], 0.1);
  EXPECT_DOUBLE_EQ(c.feedforward.theta[kA], 0.0);  // omitted: default 0
  EXPECT_DOUBLE_EQ(c.feedforward.theta[kJ], -2.0e-5);
  EXPECT_DOUBLE_EQ(c.feedforward.theta[kS], 0.0);
  EXPECT_DOUBLE_EQ(c.feedforward.time_advance_samples, 1.5);

  const LearningParams& l = c.learning;
  EXPECT_TRUE(l.enabled);
  EXPECT_FALSE(l.learn[kV]);
  EXPECT_TRUE(l.learn[kA]);
  EXPECT_FALSE(l.learn[kJ]);
  EXPECT_TRUE(l.learn[kS]);
  EXPECT_EQ(l.estimator, EstimatorKind::kLowpass);
  EXPECT_DOUBLE_EQ(l.horizon, 0.01);
  EXPECT_DOUBLE_EQ(l.adaptation_rate[kA], 2.0);
  EXPECT_DOUBLE_EQ(l.adaptation_rate[kS], 1.5);
  EXPECT_DOUBLE_EQ(l.instruments[kA], 6.12);
  EXPECT_DOUBLE_EQ(l.instruments[kS], -4.217e-7);
  EXPECT_DOUBLE_EQ(l.time_scale_ratio, 0.25);
  // Given trust region for acceleration; the documented default 10·(|θ^IV| + |θ₀|) around θ₀
  // for the others.
  EXPECT_DOUBLE_EQ(l.theta_min[kA], -10.0);
  EXPECT_DOUBLE_EQ(l.theta_max[kA], 10.0);
  EXPECT_DOUBLE_EQ(l.theta_min[kS], -10.0 * 4.217e-7);
  EXPECT_DOUBLE_EQ(l.theta_max[kS], 10.0 * 4.217e-7);
  EXPECT_DOUBLE_EQ(l.theta_min[kJ], -2.0e-5 - 10.0 * 2.0e-5);
  EXPECT_DOUBLE_EQ(l.theta_max[kV], 0.1 + 10.0 * 0.1);
  // C was written in the order of `parameters` [snap, acceleration]; stored in basis order
  // [acceleration, snap]: the transposition by the permutation swaps both rows and columns.
  ASSERT_EQ(l.lowpass_gain.size(), 4u);
  EXPECT_DOUBLE_EQ(l.lowpass_gain[0], 2.0);   // (acc, acc) = written (1, 1)
  EXPECT_DOUBLE_EQ(l.lowpass_gain[1], 0.5);   // (acc, snap) = written (1, 0)
  EXPECT_DOUBLE_EQ(l.lowpass_gain[2], 0.25);  // (snap, acc) = written (0, 1)
  EXPECT_DOUBLE_EQ(l.lowpass_gain[3], 1.0);   // (snap, snap) = written (0, 0)
  ASSERT_TRUE(l.model.mass.has_value());
  EXPECT_DOUBLE_EQ(*l.model.mass, 4.0);
  EXPECT_DOUBLE_EQ(*l.model.damping, 0.1);
  EXPECT_FALSE(l.model.pid.has_value());
  ASSERT_TRUE(l.model.lowpass.has_value());
  EXPECT_DOUBLE_EQ(l.model.lowpass->frequency_hz, 300.0);
  EXPECT_TRUE(l.model.include_notches);
  ASSERT_TRUE(l.adaptation_system.has_value());
  const AdaptationSystem& snap = (*l.adaptation_system)[kS];
  ASSERT_EQ(snap.A.rows(), 2);
  EXPECT_DOUBLE_EQ(snap.A(1, 0), 1.0);
  EXPECT_DOUBLE_EQ(snap.B(0, 0), 1.5);
  EXPECT_DOUBLE_EQ(snap.C(0, 1), 1.0);
  // Without a system of its own, acceleration gets the integrator A = 0, B = ω_F, C = 1.
  const AdaptationSystem& acc = (*l.adaptation_system)[kA];
  ASSERT_EQ(acc.A.rows(), 1);
  EXPECT_DOUBLE_EQ(acc.A(0, 0), 0.0);
  EXPECT_DOUBLE_EQ(acc.B(0, 0), 2.0);
  EXPECT_DOUBLE_EQ(acc.C(0, 0), 1.0);
  EXPECT_DOUBLE_EQ(l.collinearity_tolerance, 1.0e-5);
  EXPECT_DOUBLE_EQ(l.divergence_factor, 3.0);
  EXPECT_DOUBLE_EQ(l.publish_hz, 500.0);
  EXPECT_EQ(c.learning_thread.priority, 10);
  EXPECT_EQ(c.learning_thread.ring_capacity, 4096);

  EXPECT_EQ(c.can.interface, "vcan1");
  EXPECT_TRUE(c.can.fd);
  EXPECT_EQ(c.can.node_id, 5);
  EXPECT_EQ(c.can.bitrate, 500000);
  EXPECT_EQ(c.can.data_bitrate, 10000000);
  EXPECT_TRUE(c.can.brs);
  EXPECT_EQ(c.can.tx_interface, "vcan2");
  EXPECT_EQ(c.can.rx_interface, "vcan3");
  EXPECT_DOUBLE_EQ(c.encoder.counts_per_meter, 1.0e9);
  EXPECT_DOUBLE_EQ(c.actuator.newton_per_count, 1.0e-5);
  EXPECT_EQ(c.safety.encoder_timeout_cycles, 5);
  EXPECT_DOUBLE_EQ(c.safety.following_error_limit, 2.0e-3);
  EXPECT_DOUBLE_EQ(c.safety.following_error_warning, 1.5e-3);
  EXPECT_EQ(c.safety.enable_confirm_cycles, 30);
  EXPECT_EQ(c.safety.disable_confirm_cycles, 40);
  EXPECT_EQ(c.safety.max_consecutive_overruns, 7);
  EXPECT_DOUBLE_EQ(c.safety.max_frame_age_periods, 0.75);
  EXPECT_DOUBLE_EQ(c.safety.peer_timeout_s, 2.5);
  EXPECT_EQ(c.safety.on_learning_divergence, SafetyParams::LearningDivergence::kStop);
  EXPECT_EQ(c.limits.position_min, -0.4);
  EXPECT_EQ(c.limits.position_max, 0.3);
  const std::string limits_at = at("three-body.yaml", kController, "[-0.4, 0.3]");
  EXPECT_EQ(c.limits_location, limits_at.substr(0, limits_at.size() - 2));  // without ": "
  EXPECT_EQ(c.start.enable, StartParams::Enable::kOnStart);
  EXPECT_DOUBLE_EQ(c.stop.hold_s, 0.25);
  EXPECT_EQ(c.drive.command_timeout_cycles, 9);
}

TEST(ConfigValid, MinimalControllerTakesStructDefaults) {
  const ControllerConfig c = parse_controller_config(kMinimalController, "min.yaml");
  const ControllerConfig defaults;
  EXPECT_EQ(c.feedback.pid.form, PidParams::Form::kFrequencies);
  EXPECT_DOUBLE_EQ(c.feedback.pid.kp, 5.0e5);
  EXPECT_DOUBLE_EQ(c.feedback.pid.wd_hz, 33.0);
  EXPECT_DOUBLE_EQ(c.feedback.pid.wi_hz, 10.0);
  EXPECT_DOUBLE_EQ(c.feedback.lowpass.damping, LowpassParams{}.damping);
  EXPECT_TRUE(c.feedback.notches.empty());
  EXPECT_DOUBLE_EQ(c.feedforward.damping, 0.0);
  EXPECT_DOUBLE_EQ(c.feedforward.time_advance_samples, 0.5);
  EXPECT_DOUBLE_EQ(c.loop.rate_hz, defaults.loop.rate_hz);
  EXPECT_EQ(c.loop.clock, defaults.loop.clock);
  EXPECT_EQ(c.loop.priority, defaults.loop.priority);
  EXPECT_EQ(c.can.interface, defaults.can.interface);
  EXPECT_EQ(c.can.node_id, defaults.can.node_id);
  EXPECT_DOUBLE_EQ(c.encoder.counts_per_meter, defaults.encoder.counts_per_meter);
  EXPECT_EQ(c.safety.encoder_timeout_cycles, defaults.safety.encoder_timeout_cycles);
  EXPECT_FALSE(c.learning.enabled);
  for (std::size_t i = 0; i < kBasisCount; ++i) EXPECT_FALSE(c.learning.learn[i]);
  EXPECT_FALSE(c.learning.adaptation_system.has_value());
  EXPECT_EQ(c.learning_thread.ring_capacity, defaults.learning_thread.ring_capacity);
  // The documented defaults of the safety upgrade's keys (docs/configuration.md).
  EXPECT_DOUBLE_EQ(c.safety.following_error_warning, 0.0);  // off
  EXPECT_EQ(c.safety.enable_confirm_cycles, 20);
  EXPECT_EQ(c.safety.disable_confirm_cycles, 20);
  EXPECT_EQ(c.safety.max_consecutive_overruns, 10);
  EXPECT_DOUBLE_EQ(c.safety.max_frame_age_periods, 0.5);
  EXPECT_DOUBLE_EQ(c.safety.peer_timeout_s, 0.5);
  EXPECT_EQ(c.safety.on_learning_divergence, SafetyParams::LearningDivergence::kFreeze);
  EXPECT_EQ(c.start.enable, StartParams::Enable::kCommand);
  EXPECT_DOUBLE_EQ(c.stop.hold_s, 0.1);
  EXPECT_EQ(c.drive.command_timeout_cycles, 3);
  EXPECT_EQ(c.limits_location, "min.yaml (limits.position: default)");
}

TEST(ConfigValid, PlantRoundTrip) {
  const PlantParams p = parse_plant_config(kPlant, "plant.yaml");
  ASSERT_EQ(p.masses.size(), 3u);
  EXPECT_DOUBLE_EQ(p.masses[1], 2.0);
  ASSERT_EQ(p.springs.size(), 2u);
  EXPECT_DOUBLE_EQ(p.springs[1], 4.0e7);
  ASSERT_EQ(p.dampers.size(), 2u);
  EXPECT_DOUBLE_EQ(p.dampers[0], 20.0);
  EXPECT_EQ(p.force_body, 0);
  EXPECT_EQ(p.measured_body, 2);
  EXPECT_DOUBLE_EQ(p.viscous_friction, 0.5);
  EXPECT_DOUBLE_EQ(p.coulomb_friction, 1.5);
  EXPECT_DOUBLE_EQ(p.coulomb_velocity, 2.0e-4);
  EXPECT_DOUBLE_EQ(p.force_ripple.amplitude, 0.01);
  EXPECT_DOUBLE_EQ(p.force_ripple.period, 0.02);
  EXPECT_DOUBLE_EQ(p.mass_drift_per_s, 1.0e-3);
  EXPECT_DOUBLE_EQ(p.delay_samples, 1.0);
  EXPECT_DOUBLE_EQ(p.noise_rms, 1.0e-9);
  EXPECT_DOUBLE_EQ(p.quantization, 1.0e-10);
  EXPECT_EQ(p.seed, 18446744073709551615ull);  // the full unsigned 64-bit range
  EXPECT_EQ(p.substeps, 4);

  // A single body needs no springs; dampers default to zeros of size n - 1.
  const PlantParams one = parse_plant_config("masses: [4.0]\n");
  EXPECT_TRUE(one.springs.empty());
  EXPECT_TRUE(one.dampers.empty());
  const PlantParams two = parse_plant_config("masses: [1, 3]\nsprings: [1.0e6]\n");
  ASSERT_EQ(two.dampers.size(), 1u);
  EXPECT_DOUBLE_EQ(two.dampers[0], 0.0);
}

TEST(ConfigValid, ProfileRoundTrip) {
  const ProfileSpec p = parse_profile(kMovesProfile, "moves.yaml");
  ASSERT_EQ(p.moves.size(), 3u);
  EXPECT_FALSE(p.random.has_value());
  EXPECT_DOUBLE_EQ(p.moves[0].target, 0.10);
  EXPECT_DOUBLE_EQ(p.moves[0].dwell, 0.02);
  EXPECT_FALSE(p.moves[0].bounds.has_value());
  ASSERT_TRUE(p.moves[1].bounds.has_value());
  EXPECT_DOUBLE_EQ(p.moves[1].bounds->jerk, 500.0);
  EXPECT_DOUBLE_EQ(p.moves[2].dwell, 0.0);
  EXPECT_EQ(p.repeat, 3);
  EXPECT_DOUBLE_EQ(p.start_position, 0.01);
  EXPECT_DOUBLE_EQ(p.initial_dwell, 0.1);

  const ProfileSpec r = parse_profile(kRandomProfile, "random.yaml");
  EXPECT_TRUE(r.moves.empty());
  ASSERT_TRUE(r.random.has_value());
  EXPECT_EQ(r.random->count, 60);
  EXPECT_DOUBLE_EQ(r.random->min_distance, 0.001);
  EXPECT_DOUBLE_EQ(r.random->max_distance, 0.2);
  EXPECT_DOUBLE_EQ(r.random->min_dwell, 0.01);
  EXPECT_DOUBLE_EQ(r.random->max_dwell, 0.05);
  EXPECT_EQ(r.random->seed, 7u);
  EXPECT_DOUBLE_EQ(r.random->limit, 0.15);
  EXPECT_EQ(r.repeat, 2);
}

TEST(ConfigValid, LoadsFromFileAndNamesIt) {
  const std::string path = std::string(STAGECTL_BINARY_DIR) + "/test_config_controller.yaml";
  {
    std::ofstream out(path);
    out << kController;
  }
  const ControllerConfig c = load_controller_config(path);
  EXPECT_EQ(c.source, path);
  EXPECT_DOUBLE_EQ(c.feedforward.mass, 4.08);
  {
    std::ofstream out(path);
    out << replace(kController, "mass: 4.08", "mass: -4.08");
  }
  const std::string e = error_of([&] { load_controller_config(path); });
  expect_error(e, path + ":11:9: ", "feedforward.mass", "must be a finite number > 0");
  std::remove(path.c_str());
  const std::string missing = error_of([&] { load_plant_config(path); });
  EXPECT_EQ(missing.rfind(path + ": cannot open", 0), 0u) << missing;
}

// --- Bad input -------------------------------------------------------------------------------

TEST(ConfigBad, MalformedYamlReportsYamlCppPosition) {
  // "rate_hz: 10000" inside a block value: the second ':' (line 1, column 14) is illegal.
  const std::string text =
      replace(kController, "loop: {rate_hz: 10000,", "loop: rate_hz: 10000\nx: {");
  const std::string e = controller_error(text);
  expect_error(e, "c.yaml:1:14: ", "(yaml)", "malformed YAML: illegal map value");
  // An unterminated flow mapping is reported where yaml-cpp gave up: at the ':' of the next
  // line's key.
  const std::string text2 = "force_ripple: {amplitude: 0.1\nseed: 1\n";
  expect_error(plant_error(text2), at("p.yaml", text2, ": 1\n"), "(yaml)",
               "malformed YAML: end of map flow not found");
}

TEST(ConfigBad, UnknownKeysAtSeveralDepths) {
  {  // top level
    const std::string t = replace(kController, "safety:", "safty:");
    expect_error(controller_error(t), at("c.yaml", t, "safty"), "safty",
                 "allowed keys: loop, trajectory, feedback, feedforward, learning, can, encoder, "
                 "actuator, safety");
  }
  {  // second level, flow mapping
    const std::string t = replace(kController, "kd: 1.5708e3", "kdd: 1.5708e3");
    expect_error(controller_error(t), at("c.yaml", t, "kdd"), "feedback.pid.kdd",
                 "allowed keys: kp, ki, kd, wd_hz, wi_hz");
  }
  {  // inside a sequence element
    const std::string t = replace(kController, "pole_damping: 0.1", "pole_dampin: 0.1", 1);
    expect_error(controller_error(t), at("c.yaml", t, "pole_dampin:"),
                 "feedback.notches[1].pole_dampin",
                 "allowed keys: frequency_hz, zero_damping, pole_damping");
  }
  {  // four levels deep
    const std::string t = replace(kController, "C: [[0.0, 1.0]]", "C: [[0.0, 1.0]], D: [[0]]");
    expect_error(controller_error(t), at("c.yaml", t, "D:"), "learning.adaptation_system.snap.D",
                 "allowed keys: A, B, C");
  }
  {  // plant and profile
    const std::string t = replace(kPlant, "substeps: 4", "sub_steps: 4");
    expect_error(plant_error(t), at("p.yaml", t, "sub_steps"), "sub_steps", "allowed keys: masses");
    const std::string r = replace(kMovesProfile, "{to: 0.0}", "{to: 0.0, wait: 1}");
    expect_error(profile_error(r), at("r.yaml", r, "wait"), "moves[2].wait",
                 "allowed keys: to, dwell, bounds");
  }
  {  // a repeated key is refused rather than silently taking one of the two
    const std::string t =
        replace(kController, "  force_limit: 500\n", "  force_limit: 500\n  force_limit: 5\n");
    expect_error(controller_error(t), at("c.yaml", t, "force_limit", 1), "feedback.force_limit",
                 "duplicate key 'force_limit'");
  }
}

TEST(ConfigBad, MissingKeysPointAtTheParentMapping) {
  {  // in a flow mapping: the mapping starts at its '{'
    const std::string t = replace(kController, "jerk: 2000.0, ", "");
    expect_error(controller_error(t), at("c.yaml", t, "{velocity: 1.0"), "trajectory.jerk",
                 "missing required key 'jerk'; allowed keys: velocity, acceleration, jerk, snap");
  }
  {  // a required section: the document's first key
    const std::string t2 =
        replace(kMinimalController,
                "trajectory: {velocity: 0.5, acceleration: 10, jerk: 1000, snap: 1.0e5}\n", "");
    expect_error(controller_error(t2), "c.yaml:1:1: ", "trajectory",
                 "missing required key 'trajectory'");
  }
  {  // in a block mapping: its first key
    const std::string t = replace(kController, "  force_limit: 500\n", "");
    expect_error(controller_error(t), at("c.yaml", t, "pid:"), "feedback.force_limit",
                 "missing required key 'force_limit'");
  }
  {  // each learned parameter needs an instrument
    const std::string t = replace(kController, ", snap: -4.217e-7}", "}");
    expect_error(controller_error(t), at("c.yaml", t, "{acceleration: 6.12"),
                 "learning.instruments.snap", "missing required key 'snap'");
  }
  {  // plant: springs for more than one mass
    const std::string t = replace(kPlant, "springs: [4.0e7, 4.0e7]\n", "");
    expect_error(plant_error(t), "p.yaml:1:1: ", "springs", "missing required key 'springs'");
  }
}

TEST(ConfigBad, WrongTypes) {
  {  // a string where a number is expected
    const std::string t = replace(kController, "mass: 4.08", "mass: heavy");
    expect_error(controller_error(t), at("c.yaml", t, "heavy"), "feedforward.mass",
                 "must be a finite number > 0 (got 'heavy')");
  }
  {  // a quoted number is a string
    const std::string t = replace(kController, "force_limit: 500", "force_limit: \"500\"");
    expect_error(controller_error(t), at("c.yaml", t, "\"500\""), "feedback.force_limit",
                 "must be a finite number > 0 (got the quoted string \"500\")");
  }
  {  // a sequence where a mapping is expected
    const std::string t =
        replace(kController, "lowpass: {frequency_hz: 250, damping: 0.5}", "lowpass: [250, 0.5]");
    expect_error(controller_error(t), at("c.yaml", t, "[250"), "feedback.lowpass",
                 "must be a mapping with keys: frequency_hz, damping (got a sequence)");
  }
  {  // a mapping where a sequence is expected
    const std::string t = replace(kPlant, "masses: [1.0, 2.0, 1.0]", "masses: {a: 1}");
    expect_error(plant_error(t), at("p.yaml", t, "{a: 1}"), "masses",
                 "must be a sequence of numbers, each a finite number > 0 (got a mapping)");
  }
  {  // a fraction where an integer is expected
    const std::string t = replace(kController, "priority: 70", "priority: 7.5");
    expect_error(controller_error(t), at("c.yaml", t, "7.5"), "loop.priority",
                 "must be an integer in [0, 99] (got '7.5')");
  }
  {  // a word that is not a boolean
    const std::string t = replace(kController, "require_realtime: true", "require_realtime: maybe");
    expect_error(controller_error(t), at("c.yaml", t, "maybe"), "loop.require_realtime",
                 "must be true or false (got 'maybe')");
  }
  {  // an enumeration
    const std::string t = replace(kController, "clock: encoder", "clock: wall");
    expect_error(controller_error(t), at("c.yaml", t, "wall"), "loop.clock",
                 "must be one of: timer, encoder (got 'wall')");
    const std::string t2 = replace(kController, "estimator: lowpass", "estimator: kalman");
    expect_error(controller_error(t2), at("c.yaml", t2, "kalman"), "learning.estimator",
                 "must be one of: window, lowpass");
  }
  {  // an empty document
    const std::string e = controller_error("");
    EXPECT_EQ(e.rfind("c.yaml: (document): must be a mapping with keys: loop", 0), 0u) << e;
  }
}

// trace.keep_captures decides which capture files are deleted: anything but a whole count in
// range is refused with its place and what is allowed.
TEST(ConfigBad, TraceKeepCapturesIsAWholeCountInRange) {
  const std::string none = kController + "trace: {keep_captures: 0}\n";
  expect_error(controller_error(none), at_after("c.yaml", none, "0}", kController.size()),
               "trace.keep_captures", "must be an integer in [1, 100000] (got 0)");
  const std::string fraction = kController + "trace: {keep_captures: 2.5}\n";
  expect_error(controller_error(fraction), at_after("c.yaml", fraction, "2.5", kController.size()),
               "trace.keep_captures", "must be an integer in [1, 100000] (got '2.5')");
  const std::string word = kController + "trace: {keep_captures: many}\n";
  expect_error(controller_error(word), at_after("c.yaml", word, "many", kController.size()),
               "trace.keep_captures", "must be an integer in [1, 100000] (got 'many')");
  const ControllerConfig kept =
      parse_controller_config(kController + "trace: {keep_captures: 3}\n", "c.yaml");
  EXPECT_EQ(kept.trace.keep_captures, 3);
}

TEST(ConfigBad, NonFiniteValues) {
  const std::string t = replace(kController, "pole_damping: 0.1", "pole_damping: .nan", 1);
  expect_error(controller_error(t), at("c.yaml", t, ".nan"), "feedback.notches[1].pole_damping",
               "must be a finite number > 0 (got nan)");
  const std::string t2 = replace(kController, "velocity: 0.1,", "velocity: -.inf,");
  expect_error(controller_error(t2), at("c.yaml", t2, "-.inf"), "feedforward.theta.velocity",
               "must be a finite number (got -inf)");
  const std::string t3 = replace(kPlant, "noise_rms: 1.0e-9", "noise_rms: .inf");
  expect_error(plant_error(t3), at("p.yaml", t3, ".inf"), "noise_rms",
               "must be a finite number >= 0 (got inf)");
}

TEST(ConfigBad, NegativeAndOutOfRangeBounds) {
  {
    const std::string t = replace(kController, "snap: 5.0e5", "snap: -5.0e5");
    expect_error(controller_error(t), at("c.yaml", t, "-5.0e5"), "trajectory.snap",
                 "must be a finite number > 0 (got -500000)");
  }
  {
    const std::string r = replace(kMovesProfile, "acceleration: 5,", "acceleration: -5,");
    expect_error(profile_error(r), at("r.yaml", r, "-5,"), "moves[1].bounds.acceleration",
                 "must be a finite number > 0");
  }
  {
    const std::string t = replace(kController, "priority: 70", "priority: 120");
    expect_error(controller_error(t), at("c.yaml", t, "120"), "loop.priority",
                 "must be an integer in [0, 99] (got 120)");
    const std::string t2 = replace(kController, "cpu: 1", "cpu: -2");
    expect_error(controller_error(t2), at("c.yaml", t2, "-2"), "loop.cpu",
                 "must be an integer in [-1, 4095] (got -2)");
    const std::string t3 = replace(kController, "node_id: 5", "node_id: 128");
    expect_error(controller_error(t3), at("c.yaml", t3, "128"), "can.node_id",
                 "must be an integer in [0, 127]");
    const std::string t4 =
        replace(kController, "time_advance_samples: 1.5", "time_advance_samples: 11");
    expect_error(controller_error(t4), at("c.yaml", t4, "11\n"), "feedforward.time_advance_samples",
                 "must be a finite number in [0, 10]");
    const std::string t5 =
        replace(kController, "encoder_timeout_cycles: 5", "encoder_timeout_cycles: 0");
    expect_error(controller_error(t5), at("c.yaml", t5, "0, following"),
                 "safety.encoder_timeout_cycles", "must be an integer in [1, 32767]");
    const std::string t6 = replace(kController, "time_scale_ratio: 0.25", "time_scale_ratio: 1.5");
    expect_error(controller_error(t6), at("c.yaml", t6, "1.5\n  trust"),
                 "learning.time_scale_ratio", "must be a finite number in (0, 1]");
    const std::string t7 = replace(kController, "rx_window_us: 25", "rx_window_us: 100");
    expect_error(controller_error(t7), at("c.yaml", t7, "100, require"), "loop.rx_window_us",
                 "must be a finite number in [0, 100)");
    const std::string t8 = replace(kController, "publish_hz: 500", "publish_hz: 20000");
    expect_error(controller_error(t8), at("c.yaml", t8, "20000\n"), "learning.publish_hz",
                 "must be a finite number in (0, 10000]");
    const std::string t9 = replace(kController, "horizon: 0.01", "horizon: 0.0001");
    expect_error(controller_error(t9), at("c.yaml", t9, "0.0001"), "learning.horizon",
                 "must be a finite number >= 0.0002 (two samples at 10000 Hz)");
  }
  {
    const std::string t = replace(kPlant, "dampers: [20.0, 20.0]", "dampers: [20.0, -1.0]");
    expect_error(plant_error(t), at("p.yaml", t, "-1.0"), "dampers[1]",
                 "must be a finite number >= 0 (got -1)");
    const std::string t2 = replace(kPlant, "springs: [4.0e7, 4.0e7]", "springs: [4.0e7]");
    expect_error(plant_error(t2), at("p.yaml", t2, "[4.0e7]"), "springs", "must list 2 values");
    const std::string t3 = replace(kPlant, "measured_body: 2", "measured_body: 3");
    expect_error(plant_error(t3), at("p.yaml", t3, "3\n"), "measured_body",
                 "must be an integer in [0, 2] (got 3)");
    const std::string t4 = replace(kPlant, "amplitude: 0.01", "amplitude: 1.0");
    expect_error(plant_error(t4), at("p.yaml", t4, "1.0, period"), "force_ripple.amplitude",
                 "must be a finite number in (-1, 1)");
    const std::string t5 = replace(kPlant, "seed: 18446744073709551615", "seed: -1");
    expect_error(plant_error(t5), at("p.yaml", t5, "-1\nsubsteps"), "seed",
                 "must be a non-negative integer");
    const std::string t6 = replace(kPlant, "masses: [1.0, 2.0, 1.0]", "masses: []");
    expect_error(plant_error(t6), at("p.yaml", t6, "[]"), "masses", "must be a non-empty sequence");
  }
  {
    const std::string r = replace(kRandomProfile, "max_distance: 0.2", "max_distance: 0.0005");
    expect_error(profile_error(r), at("r.yaml", r, "0.0005"), "random.max_distance",
                 "must be a finite number >= 0.001");
    const std::string r2 = replace(kRandomProfile, "count: 60", "count: 0");
    expect_error(profile_error(r2), at("r.yaml", r2, "0,"), "random.count",
                 "must be an integer in [1, 10000000]");
    const std::string r3 = replace(kMovesProfile, "repeat: 3", "repeat: 0");
    expect_error(profile_error(r3), at("r.yaml", r3, "0\n"), "repeat", "must be an integer in [1,");
    const std::string both =
        kMovesProfile + kRandomProfile.substr(0, kRandomProfile.find('\n') + 1);
    expect_error(profile_error(both), at("r.yaml", both, "{count"), "random",
                 "exactly one of: moves, random");
  }
}

TEST(ConfigBad, LearningConsistency) {
  {  // trust region: min < max, and it must contain the initial θ
    const std::string t =
        replace(kController, "acceleration: [-10, 10]", "acceleration: [10, -10]");
    expect_error(controller_error(t), at("c.yaml", t, "[10, -10]"),
                 "learning.trust_region.acceleration", "must be [min, max] with min < max");
    const std::string t2 = replace(kController, "acceleration: [-10, 10]", "velocity: [1, 2]");
    expect_error(controller_error(t2), at("c.yaml", t2, "[1, 2]"), "learning.trust_region.velocity",
                 "must contain the initial feedforward.theta.velocity = 0.1");
  }
  {  // learning enabled with nothing to learn
    const std::string t = replace(kMinimalController, "feedforward: {mass: 4.08}",
                                  "feedforward: {mass: 4.08}\nlearning: {enabled: true}");
    expect_error(controller_error(t), at("c.yaml", t, "true}"), "learning.enabled",
                 "is true, but learning.parameters names nothing to learn");
  }
  {  // a learned parameter without an adaptation rate
    const std::string t = replace(kMinimalController, "feedforward: {mass: 4.08}",
                                  "feedforward: {mass: 4.08}\nlearning: {parameters: [jerk], "
                                  "instruments: {jerk: 1.0e-4}}");
    expect_error(controller_error(t), at("c.yaml", t, "{parameters"), "learning.adaptation_rate",
                 "missing required key 'adaptation_rate'");
  }
  {  // an adaptation system for a parameter that is not learned
    const std::string t = replace(kController, "    snap: {A:", "    jerk: {A:");
    expect_error(controller_error(t), at("c.yaml", t, "{A: [[-1.0"),
                 "learning.adaptation_system.jerk",
                 "'jerk' is not a learned parameter (learned: snap, acceleration)");
  }
  {  // the force limit must fit the 32-bit force field of the actuator frame
    const std::string t =
        replace(kController, "newton_per_count: 1.0e-5", "newton_per_count: 1.0e-7");
    expect_error(controller_error(t), at("c.yaml", t, "1.0e-7"), "actuator.newton_per_count",
                 "so that the force limit fits the 32-bit force field");
  }
}

// The bases beyond the papers: a basis needs its constant; the ripple's θ^IV and trust region
// default from its table row, the others' do not.
TEST(ConfigBases, ABasisNeedsItsConstantAndTakesItsRowsDefaults) {
  const auto with = [](const std::string& feedforward, const std::string& learning) {
    return replace(kMinimalController, "feedforward: {mass: 4.08}",
                   "feedforward: {mass: 4.08" + feedforward + "}\nlearning: {enabled: true, " +
                       "adaptation_rate: 1.0, " + learning + "}");
  };
  const std::string coulomb = "parameters: [acceleration, coulomb], ";
  const std::string t = with("", coulomb + "instruments: {acceleration: 6.12, coulomb: 2.0}");
  expect_error(controller_error(t), at("c.yaml", t, "[acceleration, coulomb]"),
               "learning.parameters", "basis coulomb needs feedforward.bases.coulomb_band > 0");
  const std::string zero_band = with(", bases: {coulomb_band: 0}",
                                     coulomb + "instruments: {acceleration: 6.12, coulomb: 2.0}");
  expect_error(controller_error(zero_band), at("c.yaml", zero_band, "0}}"),
               "feedforward.bases.coulomb_band",
               "must be > 0: learning.parameters names coulomb (got 0)");
  const ControllerConfig c =
      parse_controller_config(with(", bases: {coulomb_band: 1.0e-3}",
                                   coulomb + "instruments: {acceleration: 6.12, coulomb: 2.0}"));
  EXPECT_EQ(c.feedforward.bases.coulomb_band, 1e-3);
  const std::size_t friction = *basis_index("coulomb");
  EXPECT_TRUE(c.learning.learn[friction]);
  EXPECT_EQ(c.learning.instruments[friction], 2.0);
  // Without a default in its row, coulomb's θ^IV is required.
  const std::string no_iv =
      with(", bases: {coulomb_band: 1.0e-3}", coulomb + "instruments: {acceleration: 6.12}");
  expect_error(controller_error(no_iv), at("c.yaml", no_iv, "{acceleration: 6.12}"),
               "learning.instruments.coulomb", "missing required key 'coulomb'");

  // ripple_sin1 learned without an instrument or trust region: the row's defaults.
  const ControllerConfig r = parse_controller_config(
      with(", bases: {ripple_period: 0.05}",
           "parameters: [acceleration, ripple_sin1], instruments: {acceleration: 6.12}"));
  const std::size_t sin1 = *basis_index("ripple_sin1");
  EXPECT_EQ(r.learning.instruments[sin1], kBasisTable[sin1].instrument);
  EXPECT_EQ(r.learning.theta_min[sin1], -kBasisTable[sin1].bound);
  EXPECT_EQ(r.learning.theta_max[sin1], kBasisTable[sin1].bound);
  // A fixed non-zero cogging θ needs the period too.
  const std::string fixed = replace(kMinimalController, "feedforward: {mass: 4.08}",
                                    "feedforward: {mass: 4.08, theta: {cogging_cos1: 0.5}}");
  expect_error(controller_error(fixed), at("c.yaml", fixed, "0.5}"),
               "feedforward.theta.cogging_cos1",
               "basis cogging_cos1 needs feedforward.bases.cogging_period > 0");
}

TEST(ConfigBad, MixedPidForms) {
  const std::string t = replace(kController, "kd: 1.5708e3}", "kd: 1.5708e3, wd_hz: 30}");
  expect_error(controller_error(t), at("c.yaml", t, "{kp: 5.9218e5"), "feedback.pid",
               "use exactly one of: {kp, ki, kd} (van Keulen et al., eq. (11)) or {kp, wd_hz, "
               "wi_hz}");
  EXPECT_NE(controller_error(t).find("mixes the gains form"), std::string::npos);
  const std::string t2 =
      replace(kController, "{kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}", "{kp: 1}");
  expect_error(controller_error(t2), at("c.yaml", t2, "{kp: 1}"), "feedback.pid",
               "use exactly one of");
}

TEST(ConfigBad, LearningParameterNames) {
  const std::string t =
      replace(kController, "parameters: [snap, acceleration]", "parameters: [snap, accel]");
  expect_error(controller_error(t), at("c.yaml", t, "accel]"), "learning.parameters[1]",
               "must be one of: velocity, acceleration, jerk, snap, coulomb, ripple_sin1");
  EXPECT_NE(controller_error(t).find("cogging_cos2 (got 'accel')"), std::string::npos);
  const std::string t2 = replace(kController, "parameters: [snap, acceleration]",
                                 "parameters: [snap, acceleration, snap]");
  expect_error(controller_error(t2), at("c.yaml", t2, "snap]"), "learning.parameters[2]",
               "duplicate parameter 'snap' (already at learning.parameters[0])");
  const std::string t3 = replace(kController, "adaptation_rate: {acceleration: 2.0, snap: 1.5}",
                                 "adaptation_rate: {acceleration: 2.0, snap: 1.5, snapp: 1}");
  expect_error(controller_error(t3), at("c.yaml", t3, "snapp"), "learning.adaptation_rate.snapp",
               "allowed keys: velocity, acceleration, jerk, snap, coulomb, ripple_sin1");
}

TEST(ConfigBad, AdaptationRateViolatesTimeScaleSeparation) {
  // ω_T = 1/T = 100 rad/s, ratio 0.25: ω_F ≤ 25 rad/s. 30 violates it; 25 is allowed.
  const std::string ok = replace(kController, "{acceleration: 2.0,", "{acceleration: 25,");
  EXPECT_NO_THROW(parse_controller_config(ok));
  const std::string t = replace(kController, "{acceleration: 2.0,", "{acceleration: 30,");
  const std::string e = controller_error(t);
  expect_error(e, at("c.yaml", t, "30,"), "learning.adaptation_rate.acceleration",
               "violates time-scale separation: omega_F = 30 rad/s, but omega_T = 1/horizon = "
               "100 rad/s and time_scale_ratio = 0.25 allow at most ratio * omega_T = 25 rad/s");
  // A single number applies to every parameter and is reported at that number.
  const std::string t2 = replace(kController, "adaptation_rate: {acceleration: 2.0, snap: 1.5}",
                                 "adaptation_rate: 40");
  expect_error(controller_error(t2), at("c.yaml", t2, "40\n"), "learning.adaptation_rate",
               "omega_F = 40 rad/s");
  // A general adaptation system is held to the same bound through its fastest pole.
  const std::string t3 =
      replace(kController, "A: [[-1.0, 0.0], [1.0, 0.0]]", "A: [[-30.0, 0.0], [1.0, 0.0]]");
  expect_error(controller_error(t3), at("c.yaml", t3, "[[-30.0"),
               "learning.adaptation_system.snap.A",
               "violates time-scale separation: its fastest pole has |lambda| = 30 rad/s, but");
  // ... and its learning loop A − B C must converge: B of the wrong sign gives A − B C with
  // characteristic polynomial λ² + λ − 1.5, which has a root λ = 0.82 > 0.
  const std::string t4 = replace(kController, "B: [[1.5], [0.0]]", "B: [[-1.5], [0.0]]");
  expect_error(controller_error(t4), at("c.yaml", t4, "{A: [[-1.0"),
               "learning.adaptation_system.snap", "the learning loop A - B C must be Hurwitz");
  // An integrator with a fast gain has slow poles (0) and a stable loop A − B C = −1000, but
  // |F(jω)| = 1000/ω crosses 1 at 1000 rad/s: the adaptation-system check the loader shares
  // with validate_learning_params() refuses it at the system's own key.
  const std::string t5 =
      replace(kController, "{A: [[-1.0, 0.0], [1.0, 0.0]], B: [[1.5], [0.0]], C: [[0.0, 1.0]]}",
              "{A: [[0.0]], B: [[1000]], C: [[1.0]]}");
  expect_error(controller_error(t5), at("c.yaml", t5, "{A: [[0.0]]"),
               "learning.adaptation_system.snap", "time-scale separation");
  // The rate of a parameter with its own system is not needed.
  EXPECT_NO_THROW(parse_controller_config(replace(kController, ", snap: 1.5}", "}")));
}

TEST(ConfigBad, SingularLowpassGain) {
  const std::string t = replace(kController, "lowpass_gain: [[1.0, 0.25], [0.5, 2.0]]",
                                "lowpass_gain: [[1.0, 2.0], [0.5, 1.0]]");
  expect_error(controller_error(t), at("c.yaml", t, "[[1.0, 2.0]"), "learning.lowpass_gain",
               "must be an invertible 2x2 matrix over [snap, acceleration], but it is singular");
  const std::string t2 = replace(kController, "lowpass_gain: [[1.0, 0.25], [0.5, 2.0]]",
                                 "lowpass_gain: [[1.0, 0.25, 0], [0.5, 2.0, 0]]");
  expect_error(controller_error(t2), at("c.yaml", t2, "[1.0, 0.25, 0]"), "learning.lowpass_gain[0]",
               "must have 2 entries (a 2x2 matrix)");
  const std::string t3 = replace(kController, "B: [[1.5], [0.0]]", "B: [[1.5, 0.0]]");
  expect_error(controller_error(t3), at("c.yaml", t3, "[[1.5, 0.0]]"),
               "learning.adaptation_system.snap.B", "must have 2 rows (a 2x1 matrix)");
}

TEST(ConfigBad, NotchAboveNyquist) {
  // At 10 kHz the Nyquist frequency is 5 kHz.
  const std::string t = replace(kController, "frequency_hz: 1420", "frequency_hz: 5000");
  expect_error(controller_error(t), at("c.yaml", t, "5000"), "feedback.notches[1].frequency_hz",
               "must be a finite number in (0, 5000)");
  // The same notch is fine at 20 kHz, whose Nyquist frequency is 10 kHz (on buses that carry
  // 20 kHz: 34 bits at 1 Mbit/s + 113 at 10 Mbit/s is 90.6 % of the cycle, docs/bus.md).
  const std::string fast = replace(replace(t, "rate_hz: 10000", "rate_hz: 20000"),
                                   "bitrate: 500000", "bitrate: 1000000");
  EXPECT_NO_THROW(parse_controller_config(fast));
}

TEST(ConfigBad, UnstableLoopIsRefused) {
  // Without derivative action the PI loop with a second-order low-pass on 1/(m s²) has the
  // characteristic polynomial m s³ (s²/ω² + 2β s/ω + 1) + kp s + ki, whose s² coefficient is
  // zero: by the necessary condition of Routh-Hurwitz it is unstable for any gains, and so is
  // its sampled version at 10 kHz. Van Keulen et al., Assumption 2 is violated.
  const std::string t =
      R"(trajectory: {velocity: 0.5, acceleration: 10, jerk: 1000, snap: 1.0e5}
feedback:
  pid: {kp: 5.0e5, ki: 3.0e7, kd: 0}
  lowpass: {frequency_hz: 250, damping: 0.5}
  force_limit: 300
feedforward: {mass: 4.08}
)";
  const std::string e = controller_error(t);
  expect_error(e, at("c.yaml", t, "pid:"), "feedback",
               "must stabilise its own rigid-body model 1/(m s^2 + d s) with m = "
               "feedforward.mass = 4.08 kg");
  EXPECT_NE(e.find("Assumption 2"), std::string::npos) << e;
  // With derivative action the same loop is stable: the check is not a blanket refusal.
  EXPECT_NO_THROW(parse_controller_config(replace(t, "kd: 0", "kd: 1.5708e3")));
}

TEST(ConfigBad, CheckLoopStableAgainstAPlant) {
  const ControllerConfig c = parse_controller_config(kController, "c.yaml");
  // The paper's three-body plant, measured at the force body: stabilised by the paper's
  // controller (van Keulen et al., section 4).
  const std::string collocated = replace(kPlant, "measured_body: 2", "measured_body: 0");
  PlantParams plant = parse_plant_config(collocated, "p.yaml");
  plant.delay_samples = 0.0;
  EXPECT_NO_THROW(check_loop_stable(c, plant, "p.yaml"));

  // A pure delay of d samples lags the phase at the gain crossover fc by 360° fc d Ts without
  // changing |L|. A delay that eats the phase margin plus 30° must destabilise the loop.
  PlantParams rigid;
  rigid.masses = {c.feedforward.mass};
  const LoopAnalysis a =
      analyze_loop(FeedbackController(c.feedback, c.loop.sample_time()),
                   rigid_body_plant(c.feedforward.mass, 0.0, c.loop.sample_time()));
  ASSERT_TRUE(a.stable);
  ASSERT_GT(a.gain_crossover_hz, 0.0);
  const double lag_per_sample = 360.0 * a.gain_crossover_hz * c.loop.sample_time();
  rigid.delay_samples = std::ceil((a.phase_margin_deg + 30.0) / lag_per_sample);
  const std::string e = error_of([&] { check_loop_stable(c, rigid, "rigid.yaml"); });
  EXPECT_EQ(e.rfind("c.yaml:4:3: feedback: must stabilise the plant of rigid.yaml", 0), 0u) << e;
  EXPECT_NE(e.find("unstable"), std::string::npos) << e;
}

TEST(ConfigBad, ZeroInstrumentIsRefused) {
  // θ^IV scales the regressor of its parameter (van Keulen et al., eq. (31)): zero makes the
  // estimate undefined.
  const std::string t = replace(kController, "snap: -4.217e-7}", "snap: 0}");
  expect_error(controller_error(t), at("c.yaml", t, "0}"), "learning.instruments.snap",
               "must be a finite nonzero number");
}

TEST(ConfigBad, AnErrorLosesNothing) {
  // The API returns by value: a failed load cannot touch an earlier result.
  const ControllerConfig good = parse_controller_config(kController, "good.yaml");
  ControllerConfig kept = good;
  EXPECT_THROW(
      kept = parse_controller_config(replace(kController, "mass: 4.08", "mass: 0"), "bad.yaml"),
      ConfigError);
  EXPECT_EQ(kept.source, "good.yaml");
  EXPECT_DOUBLE_EQ(kept.feedforward.mass, good.feedforward.mass);
  EXPECT_EQ(kept.feedback.notches.size(), good.feedback.notches.size());
  EXPECT_EQ(kept.learning.lowpass_gain, good.learning.lowpass_gain);
  EXPECT_EQ(kept.learning.learn, good.learning.learn);

  PlantParams plant = parse_plant_config(kPlant);
  EXPECT_THROW(plant = parse_plant_config("masses: [1, -1]\nsprings: [1]\n"), ConfigError);
  EXPECT_EQ(plant.masses.size(), 3u);
  ProfileSpec profile = parse_profile(kMovesProfile);
  EXPECT_THROW(profile = parse_profile("moves: []\n"), ConfigError);
  EXPECT_EQ(profile.moves.size(), 3u);
}

// The ripple's phase and harmonics and the cogging section are read from the plant file; the
// ripple's bound over all its orders is blamed at force_ripple's line and column.
TEST(ConfigValid, PlantRippleHarmonicsAndCogging) {
  const std::string text = kPlant +
                           "cogging: {amplitude: 0.3, period: 0.016, phase: -0.5, harmonics: "
                           "[{amplitude: 0.1, phase: 2.0}]}\n";
  const std::string with_phase = replace(
      text, "force_ripple: {amplitude: 0.01, period: 0.02}",
      "force_ripple: {amplitude: 0.01, period: 0.02, phase: 0.4, harmonics: [{amplitude: 0.003, "
      "phase: 1.5}, {amplitude: 0.001}]}");
  const PlantParams p = parse_plant_config(with_phase, "plant.yaml");
  EXPECT_DOUBLE_EQ(p.force_ripple.phase, 0.4);
  ASSERT_EQ(p.force_ripple.harmonics.size(), 2u);
  EXPECT_DOUBLE_EQ(p.force_ripple.harmonics[0].amplitude, 0.003);
  EXPECT_DOUBLE_EQ(p.force_ripple.harmonics[0].phase, 1.5);
  EXPECT_DOUBLE_EQ(p.force_ripple.harmonics[1].amplitude, 0.001);
  EXPECT_DOUBLE_EQ(p.force_ripple.harmonics[1].phase, 0.0);
  EXPECT_DOUBLE_EQ(p.cogging.amplitude, 0.3);
  EXPECT_DOUBLE_EQ(p.cogging.period, 0.016);
  EXPECT_DOUBLE_EQ(p.cogging.phase, -0.5);
  ASSERT_EQ(p.cogging.harmonics.size(), 1u);
  EXPECT_DOUBLE_EQ(p.cogging.harmonics[0].amplitude, 0.1);
  EXPECT_DOUBLE_EQ(p.cogging.harmonics[0].phase, 2.0);
  // Absent: no phase, no harmonics, no cogging.
  const PlantParams plain = parse_plant_config(kPlant, "plant.yaml");
  EXPECT_EQ(plain.force_ripple.phase, 0.0);
  EXPECT_TRUE(plain.force_ripple.harmonics.empty());
  EXPECT_EQ(plain.cogging.amplitude, 0.0);
  EXPECT_TRUE(plain.cogging.harmonics.empty());

  const std::string sum = replace(kPlant, "force_ripple: {amplitude: 0.01, period: 0.02}",
                                  "force_ripple: {amplitude: 0.7, period: 0.02, harmonics: "
                                  "[{amplitude: -0.4}]}");
  expect_error(plant_error(sum), at("p.yaml", sum, "{amplitude: 0.7"), "force_ripple",
               "|amplitude| + Σ |harmonics[i].amplitude| must be < 1");
  const std::string bad_key =
      replace(kPlant, "force_ripple: {amplitude: 0.01, period: 0.02}",
              "force_ripple: {amplitude: 0.01, period: 0.02, harmonics: [{amplitud: 0.1}]}");
  expect_error(plant_error(bad_key), at("p.yaml", bad_key, "amplitud:"),
               "force_ripple.harmonics[0].amplitud", "allowed keys: amplitude, phase");
}

}  // namespace
}  // namespace stagectl
