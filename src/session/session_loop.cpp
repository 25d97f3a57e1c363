// The loop side of the servo session (stagectl/session/session_loop.hpp): the servo cycle, the
// θ handover, and the machine around it (SessionLoop::rt_step and its helpers, docs/stops.md).
// Everything here but the constructor runs on the loop thread: no allocation, no lock, no
// exception.

#include "stagectl/session/session_loop.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "stagectl/config/derived.hpp"
#include "stagectl/protocol/messages.hpp"

namespace stagectl {

SessionLoop::SessionLoop(const ControllerConfig& config, const SetpointSchedule& schedule,
                         const Theta& theta_initial, const MachineSettings& machine,
                         std::int64_t handover_cycles)
    : servo_(config.feedback, config.feedforward, schedule, config.loop.sample_time()),
      safety_(safety_limits_from_config(config)),
      machine_(machine),
      sample_time_(config.loop.sample_time()),
      ff_advance_s_(config.feedforward.time_advance_samples * config.loop.sample_time()),
      theta_(theta_initial),
      target_{theta_initial, 0},
      handover_cycles_(std::max<std::int64_t>(1, handover_cycles)) {}

void SessionLoop::rt_follow_theta() noexcept {
  if (target_.handover != handover_seen_) {
    // A ramp in progress starts over from where it is: the offset is always the applied θ's.
    handover_seen_ = target_.handover;
    for (std::size_t i = 0; i < theta_.size(); ++i) ramp_offset_[i] = theta_[i] - target_.theta[i];
    ramp_remaining_ = handover_cycles_;
  }
  if (ramp_remaining_ > 0) --ramp_remaining_;
  const double weight =
      static_cast<double>(ramp_remaining_) / static_cast<double>(handover_cycles_);
  for (std::size_t i = 0; i < theta_.size(); ++i) {
    theta_[i] =
        ramp_remaining_ > 0 ? target_.theta[i] + weight * ramp_offset_[i] : target_.theta[i];
  }
}

ServoCycle SessionLoop::rt_cycle(std::int64_t k, double measured_position) noexcept {
  rt_follow_theta();
  return servo_.rt_cycle(k, measured_position, theta_);
}

RtSample SessionLoop::rt_sample(std::int64_t k, const ServoCycle& cycle) noexcept {
  RtSample sample;
  sample.learning =
      LearningSample{cycle.ff_reference, cycle.error, theta_, cycle.moving, ramp_remaining_ > 0};
  sample.time = cycle.time;
  sample.cycle = k;
  sample.push_sequence = produced_++;
  sample.move_index = cycle.move_index;
  sample.after_gap = sample_gap_pending_;
  sample_gap_pending_ = false;
  return sample;
}

void SessionLoop::rt_reset() noexcept {
  servo_.reset();
}

void SessionLoop::rt_retune(RetuneSet& set, std::int64_t cycle) noexcept {
  const double before = servo_.feedback().direct_gain();
  servo_.rt_retune(set.feedback);
  set.direct_gain_change = servo_.feedback().direct_gain() - before;
  set.applied_cycle = cycle;
}

double SessionLoop::measured_velocity() const noexcept {
  if (recent_count_ < kVelocityWindow) return std::numeric_limits<double>::quiet_NaN();
  const int newest = (recent_next_ + kVelocityWindow - 1) % kVelocityWindow;
  const int oldest = recent_next_;
  const auto cycles = recent_cycle_[static_cast<std::size_t>(newest)] -
                      recent_cycle_[static_cast<std::size_t>(oldest)];
  if (cycles <= 0) return std::numeric_limits<double>::quiet_NaN();
  return (recent_position_[static_cast<std::size_t>(newest)] -
          recent_position_[static_cast<std::size_t>(oldest)]) /
         (static_cast<double>(cycles) * sample_time_);
}

namespace {

SetpointSample rest_at(double position) noexcept {
  SetpointSample s;
  s.position = position;
  return s;
}

bool powered(MachineState state) noexcept {
  return state == MachineState::kEnabled || state == MachineState::kStopping ||
         state == MachineState::kStopHold;
}

bool usable(const MotionBounds& b) noexcept {
  const auto ok = [](double x) { return std::isfinite(x) && x > 0.0; };
  return ok(b.velocity) && ok(b.acceleration) && ok(b.jerk) && ok(b.snap);
}

}  // namespace

bool SessionLoop::rt_begin_enable(std::int64_t k, double y) noexcept {
  if (!(y >= machine_.travel_min && y <= machine_.travel_max)) return false;
  state_ = MachineState::kEnabled;
  servo_.reset();  // the integrator and filters start from rest: no stored force
  hold_position_ = y;
  status_mismatch_ = 0;
  source_ = Source::kHold;
  rt_end_motion();
  if (!machine_.has_profile || profile_started_) return true;  // a profile plays once per run
  profile_started_ = true;
  const double distance = machine_.start_position - y;
  if (std::fabs(distance) <= machine_.start_tolerance) {
    source_ = Source::kProfile;
    profile_k0_ = k;
    return true;
  }
  // Bumpless: the reference starts where the stage is and an approach move brings it to the
  // profile's start within the planner's bounds (validated at construction, so plan() does
  // not throw; the distance is finite because y came out of a frame).
  approach_ = Move::plan(y, distance, machine_.stop_bounds);
  approach_k0_ = k;
  source_ = Source::kApproach;
  return true;
}

SetpointSample SessionLoop::rt_setpoint_at(std::int64_t k) const noexcept {
  switch (source_) {
    case Source::kHold:
      break;
    case Source::kProfile:
      return servo_.schedule().sample(static_cast<double>(k - profile_k0_) * sample_time_);
    case Source::kApproach:
      return approach_.sample(static_cast<double>(k - approach_k0_) * sample_time_);
    case Source::kStop:
      return stop_.sample(static_cast<double>(k - stop_k0_) * sample_time_);
    case Source::kMove:
      return move_.sample(static_cast<double>(k - move_k0_) * sample_time_);
    case Source::kSchedule:
      return commanded_->sample(static_cast<double>(k - commanded_k0_) * sample_time_);
  }
  return rest_at(hold_position_);
}

MotionState SessionLoop::motion_state(std::int64_t k) const noexcept {
  if (state_ != MachineState::kEnabled) return MotionState::kIdle;
  switch (source_) {
    case Source::kHold:
      return MotionState::kIdle;
    case Source::kApproach:
      return MotionState::kStartup;
    case Source::kProfile:
      // A finite run ends at its profile's end (after the tail): never idle before.
      return machine_.end_cycle == 0 && static_cast<double>(k - profile_k0_) * sample_time_ >=
                                            servo_.schedule().duration()
                 ? MotionState::kIdle
                 : MotionState::kStartup;
    case Source::kStop:
      return MotionState::kHalting;
    case Source::kMove:
      return MotionState::kMoving;
    case Source::kSchedule:
      return MotionState::kProfile;
  }
  return MotionState::kIdle;
}

double SessionLoop::rest_position(std::int64_t k) const noexcept {
  if (motion_state(k) != MotionState::kIdle || state_ != MachineState::kEnabled) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  return rt_setpoint_at(k).position;
}

void SessionLoop::rt_end_motion() noexcept {
  commanded_ = nullptr;
  profile_tag_ = 0;
}

void SessionLoop::rt_begin_stop(std::int64_t k, const SetpointSample& state) noexcept {
  stop_ = StopProfile::plan(state, machine_.stop_bounds);
  stop_k0_ = k;
  source_ = Source::kStop;
  state_ = MachineState::kStopping;
  rt_end_motion();
}

void SessionLoop::rt_enter_fault() noexcept {
  state_ = MachineState::kFault;
  fault_cycles_ = 0;
  pending_enable_ = false;  // nothing enables the drive after a fault but a new command
  rt_end_motion();
}

bool SessionLoop::rt_begin_motion(const LoopRequest& r, std::int64_t k, LoopOutput& out) noexcept {
  auto refuse = [&](CommandRefusal why) {
    out.refusal = why;
    return false;
  };
  if (safety_.latched()) return refuse(CommandRefusal::kFaultLatched);
  if (state_ == MachineState::kStopping || state_ == MachineState::kStopHold ||
      state_ == MachineState::kDisabling) {
    return refuse(CommandRefusal::kDisabling);
  }
  if (state_ != MachineState::kEnabled) return refuse(CommandRefusal::kNotEnabled);
  if (machine_.end_cycle > 0) return refuse(CommandRefusal::kFiniteRun);
  switch (motion_state(k)) {
    case MotionState::kIdle:
      break;
    case MotionState::kStartup:
      return refuse(CommandRefusal::kBusyStartup);
    case MotionState::kMoving:
      return refuse(CommandRefusal::kBusyMove);
    case MotionState::kProfile:
      return refuse(CommandRefusal::kBusyProfile);
    case MotionState::kHalting:
      return refuse(CommandRefusal::kBusyHalting);
  }
  // At rest: this is the set-point of cycle k, so the motion starts from it without a step.
  const double rest = rt_setpoint_at(k).position;
  // Exactly: the requester's travel check planned from this start (a planned rest position is
  // reproduced bit for bit; anything else means the set-point moved in between).
  if (!(r.from == rest)) return refuse(CommandRefusal::kMovedSinceCheck);
  // The trajectory bounds are the stop's bounds (machine_settings_from_config): the planner's, as
  // for the profile.
  const MotionBounds& trajectory = machine_.stop_bounds;
  if (r.command == LoopCommand::kMove) {
    if (!std::isfinite(r.target) || !usable(trajectory) || !(r.velocity > 0.0) ||
        !(r.velocity <= trajectory.velocity)) {
      return refuse(CommandRefusal::kBadRequest);
    }
    // The target alone is cheap to check here; the stops begun during the move (hundreds of
    // stop plans, check_move_travel) are the requester's check, off this thread.
    if (!(r.target >= machine_.travel_min && r.target <= machine_.travel_max)) {
      return refuse(CommandRefusal::kOutsideTravel);
    }
    MotionBounds bounds = trajectory;
    bounds.velocity = r.velocity;
    // Finite start and distance, positive finite bounds: Move::plan does not throw.
    move_ = Move::plan(rest, r.target - rest, bounds);
    move_k0_ = k;
    source_ = Source::kMove;
    commanded_ = nullptr;
    profile_tag_ = 0;
  } else {
    if (r.schedule == nullptr) return refuse(CommandRefusal::kBadRequest);
    if (!(r.schedule->start_position() == rest)) return refuse(CommandRefusal::kMovedSinceCheck);
    commanded_ = r.schedule;
    commanded_k0_ = k;
    profile_tag_ = r.tag;
    source_ = Source::kSchedule;
  }
  return true;
}

bool SessionLoop::rt_halt(std::int64_t k, LoopOutput& out) noexcept {
  if (safety_.latched()) {
    out.refusal = CommandRefusal::kFaultLatched;
    return false;
  }
  if (state_ == MachineState::kStopping || state_ == MachineState::kStopHold ||
      state_ == MachineState::kDisabling) {
    out.refusal = CommandRefusal::kDisabling;
    return false;
  }
  if (state_ != MachineState::kEnabled) {
    out.refusal = CommandRefusal::kNotEnabled;
    return false;
  }
  pending_enable_ = false;
  const MotionState motion = motion_state(k);
  if (motion == MotionState::kIdle || motion == MotionState::kHalting) return true;  // at rest
  // From the set-point's state at t_k, as the controlled stop; the state stays enabled, and a
  // start-up profile halted here does not resume (it plays once per run).
  stop_ = StopProfile::plan(rt_setpoint_at(k), machine_.stop_bounds);
  stop_k0_ = k;
  source_ = Source::kStop;
  rt_end_motion();
  return true;
}

// Returns false when the command was refused in this state.
bool SessionLoop::rt_apply_command(const LoopInput& in, LoopOutput& out) noexcept {
  const std::int64_t k = in.cycle;
  switch (in.command.command) {
    case LoopCommand::kNone:
      return true;
    case LoopCommand::kEnable:
      if (state_ != MachineState::kDisabled || safety_.latched()) return false;
      pending_enable_ = true;  // applied on the next fresh sample (it needs a position)
      return true;
    case LoopCommand::kFinish:
      finish_requested_ = true;
      if (run_end_ == RunEnd::kNone) run_end_ = RunEnd::kStopped;
      [[fallthrough]];
    case LoopCommand::kStop:
      pending_enable_ = false;
      if (state_ == MachineState::kEnabled) {
        // From the set-point's state at t_k (this cycle's reference), before the cycle runs.
        rt_begin_stop(k, rt_setpoint_at(k));
      } else if (state_ == MachineState::kDisabled ||
                 (state_ == MachineState::kFault && finish_requested_)) {
        if (finish_requested_) state_ = MachineState::kFinished;
      } else if (state_ == MachineState::kFault || state_ == MachineState::kFinished) {
        return in.command.command == LoopCommand::kFinish;
      }
      return true;
    case LoopCommand::kMove:
    case LoopCommand::kProfile:
      return rt_begin_motion(in.command, k, out);
    case LoopCommand::kHalt:
      return rt_halt(k, out);
    case LoopCommand::kClear:
      if (state_ != MachineState::kFault) return false;
      safety_.rt_clear();
      state_ = MachineState::kDisabled;
      pending_enable_ = false;
      status_mismatch_ = 0;
      out.cleared = true;
      return true;
  }
  return false;
}

ServoCycle SessionLoop::rt_closed_cycle(std::int64_t k, double y) noexcept {
  switch (source_) {
    case Source::kProfile:
      break;
    case Source::kHold: {
      const SetpointSample r = rest_at(hold_position_);
      return servo_.rt_cycle_on(static_cast<double>(k) * sample_time_, r, r, y, theta_);
    }
    case Source::kApproach: {
      const double t = static_cast<double>(k - approach_k0_) * sample_time_;
      if (t < approach_.duration()) {
        return servo_.rt_cycle_on(t, approach_.sample(t), approach_.sample(t + ff_advance_s_), y,
                                  theta_);
      }
      // The approach is at rest on the profile's start: the profile begins now.
      source_ = Source::kProfile;
      profile_k0_ = k;
      break;
    }
    case Source::kStop: {
      const double t = static_cast<double>(k - stop_k0_) * sample_time_;
      if (state_ != MachineState::kEnabled || t < stop_.duration()) {
        return servo_.rt_cycle_on(t, stop_.sample(t), stop_.sample(t + ff_advance_s_), y, theta_);
      }
      // A halt at rest: the stage holds its rest position (the same set-point), enabled.
      source_ = Source::kHold;
      hold_position_ = stop_.rest_position();
      return rt_closed_cycle(k, y);
    }
    case Source::kMove: {
      // Loop time, not time since the move: the learning side's samples and events stay on
      // one monotonic clock across moves.
      const double t = static_cast<double>(k - move_k0_) * sample_time_;
      if (t < move_.duration()) {
        ServoCycle c = servo_.rt_cycle_on(static_cast<double>(k) * sample_time_, move_.sample(t),
                                          move_.sample(t + ff_advance_s_), y, theta_);
        c.moving = true;  // the learner's excitation gate (LearningSample::moving)
        return c;
      }
      // At rest on the target (Move::sample rests exactly at end()): hold there.
      source_ = Source::kHold;
      hold_position_ = move_.end();
      move_done_ = true;
      return rt_closed_cycle(k, y);
    }
    case Source::kSchedule: {
      const double t = static_cast<double>(k - commanded_k0_) * sample_time_;
      if (t < commanded_->duration()) {
        ServoCycle c =
            servo_.rt_cycle_on(static_cast<double>(k) * sample_time_, commanded_->sample(t),
                               commanded_->sample(t + ff_advance_s_), y, theta_);
        c.moving = commanded_->moving_at(t);
        return c;
      }
      // The profile is over: hold its final rest position, and let go of the schedule.
      source_ = Source::kHold;
      hold_position_ = commanded_->sample(t).position;
      commanded_ = nullptr;
      profile_tag_ = 0;
      profile_done_ = true;
      return rt_closed_cycle(k, y);
    }
  }
  return servo_.rt_cycle(k - profile_k0_, y, theta_);
}

LoopOutput SessionLoop::rt_step(const LoopInput& in) noexcept {
  LoopOutput out;
  const std::int64_t k = in.cycle;
  rt_follow_theta();
  move_done_ = false;
  profile_done_ = false;
  if (!rt_apply_command(in, out)) {
    out.command_refused = true;
    if (out.refusal == CommandRefusal::kNone) out.refusal = CommandRefusal::kNotApplicable;
    ++refused_commands_;
  }
  if (in.fresh) {
    recent_position_[static_cast<std::size_t>(recent_next_)] = in.measured_position;
    recent_cycle_[static_cast<std::size_t>(recent_next_)] = k;
    recent_next_ = (recent_next_ + 1) % kVelocityWindow;
    if (recent_count_ < kVelocityWindow) ++recent_count_;
  }
  out.measured_velocity = measured_velocity();
  if (pending_enable_ && in.fresh && state_ == MachineState::kDisabled) {
    pending_enable_ = false;
    if (moving_too_fast_to_enable(out.measured_velocity, machine_.standstill_velocity)) {
      out.command_refused = true;  // coasting: the servo would have to stop it in one step
      out.refusal = CommandRefusal::kMoving;
      ++refused_commands_;
    } else if (!rt_begin_enable(k, in.measured_position)) {
      out.command_refused = true;  // outside the travel: nothing moves
      ++refused_commands_;
    }
  }
  // The end of a finite profile: stop (from rest, so at once), hold, disable, finish.
  if (state_ == MachineState::kEnabled && source_ == Source::kProfile && machine_.end_cycle > 0 &&
      k - profile_k0_ >= machine_.end_cycle) {
    finish_requested_ = true;
    if (run_end_ == RunEnd::kNone) run_end_ = RunEnd::kProfileDone;
    rt_begin_stop(k, servo_.schedule().sample(static_cast<double>(k - profile_k0_) * sample_time_));
  }

  // The servo cycle, on the set-point of the current state.
  const bool drive_enabled = (in.status & EncoderStatus::kDriveEnabled) != 0;
  if (in.fresh && powered(state_)) {
    out.cycle = rt_closed_cycle(k, in.measured_position);
    out.closed = true;
  } else if (in.fresh) {
    hold_position_ = in.measured_position;  // disabled: the next enable holds here
  }
  // Learned from: the start-up profile and its dwells; with learning.from_commanded_motion
  // also commanded moves and profiles and the holds between them, where each move's settling
  // tail is (the window counts one horizon past a move as excited, docs/learning.md 4.2: a
  // move handed over without its hold biased θa by ~0.005 kg per move on the three-body case).
  // Never the approach to the profile's start (the simulator's samples begin with the profile)
  // nor a stop, whose deceleration is the stop profile's; the window restarts after it.
  const bool learning_cycle =
      out.closed && (source_ == Source::kProfile ||
                     (machine_.learn_commanded_motion && state_ == MachineState::kEnabled &&
                      source_ != Source::kApproach && source_ != Source::kStop));

  // Safety: the monitor's own checks, the shell's faults, the drive's enabled bit.
  SafetyInput si;
  si.encoder_fresh = in.fresh;
  si.missed_cycles = in.missed_cycles;
  si.lost_samples = in.lost_samples;
  si.encoder_status = in.fresh ? in.status : std::uint8_t{0};
  si.closed = out.closed;
  si.following_error = out.cycle.error;
  si.force_demand = out.cycle.u_ff + out.cycle.u_fb;
  out.safety = safety_.rt_update(k, si);
  SafetyCause detected = out.safety.detected;
  auto trip = [&](SafetyCause cause, double value) {
    const bool was = safety_.latched();
    safety_.rt_trip(k, cause, value);
    out.safety.tripped = out.safety.tripped || (!was && safety_.latched());
    out.safety.latched = safety_.latched();
    if (detected == SafetyCause::kNone || stop_category(cause) == StopCategory::kImmediate) {
      detected = cause;
    }
  };
  if (in.shell_fault != SafetyCause::kNone) trip(in.shell_fault, in.shell_fault_value);
  if (in.fresh) {
    // The status answers the frames sent before it: its enabled bit must follow ours.
    status_mismatch_ = drive_enabled == enable_sent_ ? 0 : status_mismatch_ + 1;
    const int allowed =
        enable_sent_ ? machine_.enable_confirm_cycles : machine_.disable_confirm_cycles;
    if (status_mismatch_ > allowed) {
      trip(enable_sent_ ? SafetyCause::kDriveNotEnabled : SafetyCause::kDriveNotDisabled,
           status_mismatch_);
    }
  }

  // Reaction: category 0 disables in this cycle; category 1 stops first.
  if (detected != SafetyCause::kNone && state_ != MachineState::kFinished) {
    if (stop_category(detected) == StopCategory::kImmediate || !powered(state_)) {
      if (state_ != MachineState::kFault) rt_enter_fault();
    } else if (state_ == MachineState::kEnabled) {
      rt_begin_stop(k, out.closed ? out.cycle.reference : rt_setpoint_at(k));
    }
  }

  // Progress of the stop.
  if (state_ == MachineState::kStopping &&
      static_cast<double>(k - stop_k0_) * sample_time_ >= stop_.duration()) {
    state_ = MachineState::kStopHold;
    hold_until_ = k + machine_.hold_cycles;
  }
  if (state_ == MachineState::kStopHold && k >= hold_until_) {
    state_ = MachineState::kDisabling;  // this cycle's frame is the first with enable = 0
  } else if (state_ == MachineState::kDisabling && in.fresh && enable_sent_ == false &&
             !drive_enabled) {
    if (safety_.latched()) {
      rt_enter_fault();
    } else if (finish_requested_ || machine_.end_cycle > 0) {
      // A finite run whose profile was stopped cannot resume it: it is over.
      state_ = MachineState::kFinished;
    } else {
      state_ = MachineState::kDisabled;
    }
  }
  if (state_ == MachineState::kFault) {
    // A finite (or finishing) run ends at the fault, once the drive confirmed the disable or
    // had its chance to (drive_not_disabled is reported then).
    ++fault_cycles_;
    if ((machine_.end_cycle > 0 || finish_requested_) &&
        ((in.fresh && !drive_enabled && !enable_sent_) ||
         fault_cycles_ > machine_.disable_confirm_cycles + 1)) {
      state_ = MachineState::kFinished;
    }
  }
  // A fault ends the run when it tripped in a finite run or while finishing; a service that
  // waited in the safe state and is then told to finish has stopped.
  if (out.safety.tripped && (machine_.end_cycle > 0 || finish_requested_)) fault_ends_run_ = true;
  if (state_ == MachineState::kFinished) {
    if (fault_ends_run_) {
      run_end_ = RunEnd::kFault;
    } else if (run_end_ == RunEnd::kNone) {
      run_end_ = RunEnd::kStopped;
    }
  }

  // The frame: powered states answer every fresh sample with the servo's force; a fault sends
  // enable = 0 every cycle (a drive that missed one still stops); otherwise every fresh sample
  // is answered with enable = 0 (lockstep drives wait for the answer).
  out.enable = out.closed && powered(state_);
  out.force = out.enable ? out.cycle.force : 0.0;
  out.send = in.fresh || state_ == MachineState::kFault || out.safety.tripped;
  if (out.send) enable_sent_ = out.enable;
  if (learning_cycle && out.enable &&
      (machine_.end_cycle == 0 || k - profile_k0_ < machine_.end_cycle)) {
    // Numbered on one monotonic count from the profile's first cycle (from k = −1 without a
    // profile), so that the learning side sees a hold it was not given (a stop) as a gap.
    out.sample = rt_sample(k - profile_k0_, out.cycle);
    out.has_sample = true;
  } else if (out.closed && produced_ > 0) {
    sample_gap_pending_ = true;  // the next sample carries after_gap
  }
  out.state = state_;
  out.motion = motion_state(k);
  out.rest_position = rest_position(k);
  out.profile_tag = profile_tag_;
  out.move_done = move_done_;
  out.profile_done = profile_done_;
  out.finished = state_ == MachineState::kFinished;
  return out;
}

}  // namespace stagectl
