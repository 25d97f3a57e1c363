#pragma once
// The loop side of the servo session (from_rt): the per-cycle servo step with the θ it applies,
// the machine around it (stagectl/session/loop_machine.hpp, docs/stops.md), and the numbered
// sample it hands to the learning side. rt_* only: no allocation, no lock, no exception.
// stagectl/session/servo_session.hpp builds it together with the learning side.

#include <array>
#include <cstddef>
#include <cstdint>

#include "stagectl/config/config.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/control/servo.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/session/loop_machine.hpp"
#include "stagectl/trajectory/profile.hpp"
#include "stagectl/trajectory/stop_profile.hpp"

namespace stagectl {

// One closed-loop cycle, loop side → learning side.
struct RtSample {
  LearningSample learning;
  double time = 0.0;                // t_k [s]
  std::int64_t cycle = 0;           // k
  std::uint64_t push_sequence = 0;  // samples produced before this one (a jump: some were lost)
  int move_index = -1;
  // The loop closed cycles it did not hand over (a stop) since the previous sample: the window
  // restarts here however short the stop was.
  bool after_gap = false;
};

// What the session decided in one cycle.
struct LoopOutput {
  bool send = false;    // send an actuator frame this cycle
  bool enable = false;  // its enable bit
  double force = 0.0;   // its force [N] (saturated; 0 unless enable)
  bool closed = false;  // the servo ran this cycle: `cycle` is valid
  ServoCycle cycle{};
  bool has_sample = false;  // `sample` goes to the learning side
  RtSample sample{};
  SafetyDecision safety{};
  MachineState state = MachineState::kDisabled;
  bool command_refused = false;  // the command does not apply in this state
  bool cleared = false;          // a fault was cleared this cycle (reset the frame sequence)
  bool finished = false;         // the run is over
  // Why the command was refused (kNone unless command_refused).
  CommandRefusal refusal = CommandRefusal::kNone;
  // Commanded motion: its state after this cycle, where the set-point rests (when idle and
  // enabled; NaN otherwise), the tag of the commanded profile in use (0: none), and whether a
  // commanded move or profile came to rest at its end in this cycle.
  MotionState motion = MotionState::kIdle;
  double rest_position = 0.0;
  std::uint32_t profile_tag = 0;
  bool move_done = false;
  bool profile_done = false;
  // The stage's speed over the last kVelocityWindow fresh samples [m/s]; NaN until that many
  // came (SessionLoop::measured_velocity).
  double measured_velocity = 0.0;
};

// θ from the learning side to the loop. `theta` is the learner's θ. A handover number the loop
// has not seen yet marks a θ the adaptation did not move it to (a reset, a restore, the
// watchdog's restore): the loop ramps from the θ it applies to `theta` over
// learning.handover_s (SessionLoop::rt_follow_theta). The same number: `theta` follows the
// adaptation and applies as it comes (docs/learning.md, "Bumpless θ changes").
struct ThetaTarget {
  Theta theta{};
  std::uint64_t handover = 0;
};

// A live retune of the loop (a reload, docs/reload.md): built and validated off the loop thread,
// handed to it as a whole (RtLoop::offer_retune), applied between two cycles
// (SessionLoop::rt_retune), handed back holding what it replaced, to be freed off the loop.
struct RetuneSet {
  // The new feedback controller, for the loop's sample time; after rt_retune the old one.
  FeedbackController feedback;
  std::uint64_t generation = 0;  // the reload's number (1, 2, ...), for the statistics
  // Written by the loop when applied: its cycle, and D_new − D_old (FeedbackController::
  // direct_gain), which bounds the force step at the switch: (D_new − D_old)(e_k − e_{k−1}).
  std::int64_t applied_cycle = -1;
  double direct_gain_change = 0.0;
};

class SessionLoop {
 public:
  // Throws std::invalid_argument on bad safety settings.
  SessionLoop(const ControllerConfig& config, const SetpointSchedule& schedule,
              const Theta& theta_initial, const MachineSettings& machine,
              std::int64_t handover_cycles = 1);

  // One cycle of the machine (stagectl/session/loop_machine.hpp): commands, the servo step on
  // the set-point of the current state, safety, the frame to send. Never throws.
  LoopOutput rt_step(const LoopInput& input) noexcept;

  // The bare servo cycle k of the profile on y_k (no machine), with the θ of this cycle
  // (rt_follow_theta first).
  ServoCycle rt_cycle(std::int64_t k, double measured_position) noexcept;
  // The learning side's input from cycle k, numbered in the order the samples are produced.
  // Call once per cycle whose sample goes to the learning side.
  RtSample rt_sample(std::int64_t k, const ServoCycle& cycle) noexcept;
  // θ from the learning side: followed from the next rt_step or rt_cycle on.
  void rt_apply(const ThetaTarget& target) noexcept { target_ = target; }
  // The slot a wait-free reader copies the newest θ into (TripleBuffer::rt_read).
  ThetaTarget& rt_theta_slot() noexcept { return target_; }
  // Re-close the loop from a clean controller state (after the safe state cleared).
  void rt_reset() noexcept;
  // Between cycles: the retune's controller takes over bumplessly from the running one and is
  // swapped in (ServoController::rt_retune); `set` then holds the old one and the record of
  // the switch. From the next rt_step on the new gains act. No allocation.
  void rt_retune(RetuneSet& set, std::int64_t cycle) noexcept;
  const FeedbackController& feedback() const noexcept { return servo_.feedback(); }
  // The θ the loop applies (in the last cycle), and the one it follows.
  const Theta& theta() const noexcept { return theta_; }
  const ThetaTarget& theta_target() const noexcept { return target_; }
  // Cycles the handover ramp still has to go (0: θ is the target's).
  std::int64_t handover_remaining() const noexcept { return ramp_remaining_; }

  MachineState state() const noexcept { return state_; }
  RunEnd run_end() const noexcept { return run_end_; }
  const SafetyMonitor& safety() const noexcept { return safety_; }
  const MachineSettings& machine() const noexcept { return machine_; }
  // The last controlled stop: its profile and the cycle it began (−1: none yet).
  const StopProfile& stop_profile() const noexcept { return stop_; }
  std::int64_t stop_begin_cycle() const noexcept { return stop_k0_; }
  // The cycle the profile began (−1: not yet).
  std::int64_t profile_begin_cycle() const noexcept { return profile_k0_; }
  std::uint64_t refused_commands() const noexcept { return refused_commands_; }
  // Commanded motion at cycle k: what the set-point does, and (idle and enabled) where it
  // rests, the `from` a move or profile request must carry (NaN when not idle).
  MotionState motion_state(std::int64_t k) const noexcept;
  double rest_position(std::int64_t k) const noexcept;
  // The stage's speed [m/s]: the slope between the oldest and the newest of the last
  // kVelocityWindow fresh samples (16: 1.6 ms at 10 kHz, enough to average the encoder's
  // quantisation below 10 µm/s). NaN until that many samples came: the start-up enable, at
  // the first sample, has no speed to check.
  static constexpr int kVelocityWindow = 16;
  double measured_velocity() const noexcept;
  // The last commanded move (its plan) and the cycle it began (−1: none yet).
  const Move& commanded_move() const noexcept { return move_; }
  std::int64_t commanded_move_begin_cycle() const noexcept { return move_k0_; }

 private:
  // kMove: a commanded move; kSchedule: a commanded profile. kStop in the enabled state is a
  // halt (kHalt): the stop profile, after which the stage holds at its rest, enabled.
  enum class Source : std::uint8_t { kHold, kApproach, kProfile, kStop, kMove, kSchedule };
  bool rt_begin_enable(std::int64_t k, double y) noexcept;
  void rt_begin_stop(std::int64_t k, const SetpointSample& state) noexcept;
  // The set-point of the current source at cycle k.
  SetpointSample rt_setpoint_at(std::int64_t k) const noexcept;
  bool rt_apply_command(const LoopInput& input, LoopOutput& out) noexcept;
  ServoCycle rt_closed_cycle(std::int64_t k, double y) noexcept;
  void rt_enter_fault() noexcept;
  // Once per cycle, before the servo step: the applied θ from the target. A new handover
  // number starts a ramp from the θ applied now: θ = target + (remaining/N)·(θ₀ − target₀), so
  // the offset falls by 1/N of itself per cycle while θ follows the target's adaptation.
  void rt_follow_theta() noexcept;
  // kMove, kProfile, kHalt (the set-point from where it rests, or decelerating to rest).
  bool rt_begin_motion(const LoopRequest& request, std::int64_t k, LoopOutput& out) noexcept;
  bool rt_halt(std::int64_t k, LoopOutput& out) noexcept;
  // Leaves a commanded move or profile: the schedule is no longer used, samples stop.
  void rt_end_motion() noexcept;

  ServoController servo_;
  SafetyMonitor safety_;
  MachineSettings machine_;
  double sample_time_;
  double ff_advance_s_;
  Theta theta_{};         // applied
  ThetaTarget target_{};  // followed (the learning side's)
  std::uint64_t handover_seen_ = 0;
  Theta ramp_offset_{};  // θ applied − target when the handover began
  std::int64_t handover_cycles_ = 1;
  std::int64_t ramp_remaining_ = 0;
  std::uint64_t produced_ = 0;
  // A closed cycle went by without a sample after samples had begun (learning.from_commanded_
  // motion: a stop); the next sample says so (RtSample::after_gap).
  bool sample_gap_pending_ = false;

  MachineState state_ = MachineState::kDisabled;
  RunEnd run_end_ = RunEnd::kNone;
  Source source_ = Source::kHold;
  bool pending_enable_ = false;
  bool profile_started_ = false;
  bool finish_requested_ = false;
  bool fault_ends_run_ = false;
  bool enable_sent_ = false;  // the enable bit of the last frame sent
  int status_mismatch_ = 0;   // frames whose enabled bit disagrees with enable_sent_
  std::int64_t fault_cycles_ = 0;
  double hold_position_ = 0.0;
  Move approach_{};
  std::int64_t approach_k0_ = 0;
  std::int64_t profile_k0_ = -1;
  StopProfile stop_{};
  std::int64_t stop_k0_ = -1;
  std::int64_t hold_until_ = 0;
  std::uint64_t refused_commands_ = 0;
  // Commanded motion (handed to the learning side with learning.from_commanded_motion only:
  // docs/stops.md, "Learning").
  Move move_{};
  std::int64_t move_k0_ = -1;
  const SetpointSchedule* commanded_ = nullptr;
  std::int64_t commanded_k0_ = 0;
  std::uint32_t profile_tag_ = 0;
  bool move_done_ = false;  // set by rt_closed_cycle, reported by rt_step
  bool profile_done_ = false;
  // The last kVelocityWindow fresh samples, a ring: position [m] and cycle.
  std::array<double, kVelocityWindow> recent_position_{};
  std::array<std::int64_t, kVelocityWindow> recent_cycle_{};
  int recent_count_ = 0;  // up to kVelocityWindow
  int recent_next_ = 0;   // the slot the next sample goes to (the oldest when full)
};

}  // namespace stagectl
