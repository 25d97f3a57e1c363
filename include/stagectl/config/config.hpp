#pragma once
// The typed, validated configuration. The YAML loader (stagectl/io/config_loader.hpp) fills
// these once at start-up; nothing reads YAML after that. Units are SI.

#include <cstdint>
#include <optional>
#include <string>

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/trajectory/profile.hpp"
#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

struct LoopParams {
  double rate_hz = 10000.0;
  enum class Clock { kTimer, kEncoder };
  Clock clock = Clock::kTimer;
  int priority = 80;  // SCHED_FIFO priority; 0: SCHED_OTHER
  int cpu = -1;       // CPU affinity; -1: none
  double rx_window_us = 30.0;
  bool require_realtime = false;
  double sample_time() const { return 1.0 / rate_hz; }
};

struct CanParams {
  std::string interface = "vcan0";  // "virtual": in-process bus + embedded emulator
  bool fd = true;
  int node_id = 1;
  std::int64_t bitrate = 1000000;
  std::int64_t data_bitrate = 8000000;
};

struct EncoderParams {
  double counts_per_meter = 1.0e10;
};

struct ActuatorParams {
  double newton_per_count = 1.0e-6;
};

struct SafetyParams {
  int encoder_timeout_cycles = 3;
  double following_error_limit = 1.0e-3;
  double following_error_warning = 0.0;
  int enable_confirm_cycles = 20;
  int disable_confirm_cycles = 20;
  int max_consecutive_overruns = 10;
  double max_frame_age_periods = 0.5;
  double peer_timeout_s = 0.5;
  enum class LearningDivergence { kFreeze, kStop };
  LearningDivergence on_learning_divergence = LearningDivergence::kFreeze;
};
struct StartParams {
  enum class Enable { kCommand, kOnStart };
  Enable enable = Enable::kCommand;
};
struct StopParams {
  double hold_s = 0.1;
};
struct DriveParams {
  int command_timeout_cycles = 3;
};

// The stage's travel: every target and every stopping distance must lie inside it.
struct LimitsParams {
  double position_min = -0.5;  // limits.position[0] [m]
  double position_max = 0.5;   // limits.position[1] [m]
};

struct LearningThreadParams {
  int priority = 0;  // 0: SCHED_OTHER; else a low SCHED_FIFO priority
  int ring_capacity = 16384;
};

struct ControllerConfig {
  std::string source;  // file it was loaded from
  // "<file>:<line>:<col>" of the feedback section, so that later checks against a plant
  // (check_loop_stable) can point at it.
  std::string feedback_location;
  // run: {plant, profile} — the plant the embedded emulator runs (can.interface: virtual) and
  // the profile the daemon plays when the command line names none. Resolved against the
  // config file's folder; empty when not given.
  std::string run_plant;
  std::string run_profile;
  LoopParams loop;
  MotionBounds trajectory;
  FeedbackParams feedback;
  FeedforwardParams feedforward;
  LearningParams learning;
  LearningThreadParams learning_thread;
  CanParams can;
  EncoderParams encoder;
  ActuatorParams actuator;
  SafetyParams safety;
  LimitsParams limits;
  StartParams start;
  StopParams stop;
  DriveParams drive;
};

}  // namespace stagectl
