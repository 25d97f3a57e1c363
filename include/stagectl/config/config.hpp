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
  // Timer clock: how the deadline grid follows the drive. pll: phase-locked to the encoder
  // frames' receive times (control/clock_pll.hpp); free: the host's CLOCK_MONOTONIC grid.
  enum class ClockSync { kPll, kFree };
  ClockSync clock_sync = ClockSync::kPll;
  // Timer clock with the PLL: the loop's deadline this long after the encoder frame arrives.
  double rx_phase_us = 20.0;
  bool require_realtime = false;
  double sample_time() const { return 1.0 / rate_hz; }
};

struct CanParams {
  std::string interface = "vcan0";  // "virtual": in-process bus + embedded emulator
  bool fd = true;
  int node_id = 1;
  std::int64_t bitrate = 1000000;
  std::int64_t data_bitrate = 8000000;
  bool brs = true;  // CAN FD bit-rate switch: the data phase at data_bitrate
  // Optional: the encoder frames on rx_interface, the actuator frames on tx_interface (two
  // buses for rates one bus cannot carry). Empty: `interface`.
  std::string tx_interface;
  std::string rx_interface;
};

// position = counts / counts_per_meter + offset_m (stagectl/protocol/scaling.hpp); a negative
// scale is an encoder or actuator that counts the other way.
struct EncoderParams {
  double counts_per_meter = 1.0e10;
  double offset_m = 0.0;  // [m] the position at count 0
};

struct ActuatorParams {
  double newton_per_count = 1.0e-6;
};

// The trips of the safety monitor and the stops they cause. A category 0 trip (stop
// category 0, IEC 60204-1) removes the force at once; a category 1 (controlled) stop brings
// the set-point to rest along a StopProfile, holds (stop.hold_s), then disables.
// A latched fault stays until the clear command or a restart.
struct SafetyParams {
  int encoder_timeout_cycles = 3;
  double following_error_limit = 1.0e-3;  // [m] |e| above this: category 0 trip
  double following_error_warning = 0.0;   // [m] |e| above this: category 1 stop; 0: off
  int enable_confirm_cycles = 20;         // the drive must report enabled within this many frames
  int disable_confirm_cycles = 20;        // the drive must report disabled within this many frames
  int max_consecutive_overruns = 10;      // timer clock: this many overruns in a row trip
  double max_frame_age_periods = 0.5;     // timer clock: an older encoder frame is stale
  double peer_timeout_s = 0.5;            // encoder clock (lockstep): no frame for this long trips
  enum class LearningDivergence { kFreeze, kStop };
  LearningDivergence on_learning_divergence = LearningDivergence::kFreeze;
};

// The stage's travel: every target and every stopping distance must lie inside it.
struct LimitsParams {
  double position_min = -0.5;  // limits.position[0] [m]
  double position_max = 0.5;   // limits.position[1] [m]
};

// start: how the drive gets enabled.
struct StartParams {
  // kCommand: the drive stays disabled until the enable command (a service config);
  // kOnStart: the daemon enables it at start (the demo and the lockstep profile runs).
  enum class Enable { kCommand, kOnStart };
  Enable enable = Enable::kCommand;
  // At enable the stage counts as at the profile's start within this distance, and the
  // profile begins at once (the reference steps by at most this much, a measurement-noise
  // level); farther away an approach move brings it there from where it is.
  double position_tolerance = 1.0e-7;  // [m]
  // An enable is refused while the stage moves faster than this (a coasting stage caught by
  // the servo takes the force of stopping it in one step, or trips following_error).
  double standstill_velocity = 1.0e-3;  // [m/s]
};

// stop: the controlled (category 1) stop.
struct StopParams {
  double hold_s = 0.1;  // [s] hold at rest after a controlled stop, then disable
};

// drive: what the drive is programmed with (the emulator plays the drive with these).
struct DriveParams {
  // Actuator frames the drive may miss in a row before it removes the force on its own.
  int command_timeout_cycles = 3;
};

struct LearningThreadParams {
  int priority = 0;  // 0: SCHED_OTHER; else a low SCHED_FIFO priority
  int ring_capacity = 16384;
};

// learning: how the learned θ is kept across restarts (in state_dir).
struct LearningStateParams {
  double save_interval_s = 60.0;  // [s] θ is written this often (and on save and stop); 0: never
};

// control: the daemon's control socket (JSON lines; docs/control.md).
struct ControlParams {
  std::string socket = "/run/stagectl/control.sock";  // empty: no control socket
  std::string group;                                  // the socket's group; empty: the daemon's
};

// metrics: the Prometheus text exposition written for node_exporter's textfile collector.
struct MetricsParams {
  std::string textfile;     // empty: not written
  double interval_s = 5.0;  // [s]
};

// trace: recording of the loop's signals (stagectl trace, and the capture around a trigger).
struct TraceParams {
  double pre_trigger_s = 0.05;   // [s] full-rate capture kept before a trigger
  double post_trigger_s = 0.05;  // [s] and recorded after it
  int keep_captures = 100;       // capture files kept in their directory, the newest
};

struct ControllerConfig {
  std::string source;  // file it was loaded from
  // "<file>:<line>:<col>" of the feedback section, so that later checks against a plant
  // (check_loop_stable) can point at it.
  std::string feedback_location;
  // "<file>:<line>:<col>" of limits.position (or of the file when the key was not given), so
  // that the travel check of a profile (check_profile_travel) can point at it.
  std::string limits_location;
  // run: {plant, profile} — the plant the embedded emulator runs (can.interface: virtual) and
  // the profile a finite run plays when the command line names none (choose_run_profile:
  // a --run-forever service only derives the lowpass gain C from it). Resolved against the
  // config file's folder; empty when not given.
  std::string run_plant;
  std::string run_profile;
  LoopParams loop;
  MotionBounds trajectory;
  FeedbackParams feedback;
  FeedforwardParams feedforward;
  LearningParams learning;
  LearningThreadParams learning_thread;
  LearningStateParams learning_state;
  CanParams can;
  EncoderParams encoder;
  ActuatorParams actuator;
  SafetyParams safety;
  LimitsParams limits;
  StartParams start;
  StopParams stop;
  DriveParams drive;
  ControlParams control;
  MetricsParams metrics;
  TraceParams trace;
  // Where the daemon keeps what it learned (θ) across restarts.
  std::string state_dir = "/var/lib/stagectl";
};

}  // namespace stagectl
