#pragma once
// The machine around the servo loop: what the stage is allowed to do in each cycle. Pure (no
// I/O, clock or threads); SessionLoop::rt_step runs it for `stagectl sim` and for the daemon's
// loop thread alike. docs/stops.md describes the states and transitions.
//
//   disabled ──enable──▶ enabled (hold at the measured position; the profile, after an
//      ▲                  approach move when the stage is not at its start)
//      │                       │ stop command, finish, category-1 cause
//      │                       ▼
//      │                  stopping (the set-point decelerates from its state to rest within
//      │                       │   the planner's bounds: trajectory/stop_profile.hpp)
//      │                       ▼
//      │                  stop hold (stop.hold_s at rest, closed loop)
//      │                       ▼
//      └──── confirmed ── disabling (enable = 0; the drive must clear its enabled bit within
//                                    safety.disable_confirm_cycles frames)
//   any state ──category-0 cause──▶ fault (enable = 0 in the same cycle); a category-1 cause
//   latches the fault too and stops first; only the clear command leaves fault (to disabled).
//
// The drive is enabled only by the enable command; nothing re-enables it after a fault, a
// clear or a restart. Finished: the run is over (a finish command or the end of a finite
// profile, after the stop; or a fault in a finite run, once the disable is confirmed).
//
// Commanded motion (enabled, set-point at rest): a move (kMove) or a profile (kProfile) from
// where the set-point rests; a halt (kHalt) brings any motion to rest along the stop profile
// and the stage holds there, still enabled. kStop also disables. docs/stops.md, "Commanded
// motion".

#include <cstdint>
#include <string_view>
#include <type_traits>

#include "stagectl/control/safety.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

enum class LoopCommand : std::uint8_t {
  kNone = 0,
  kEnable,   // enable the drive: hold where the stage is, then play the profile (once)
  kStop,     // controlled stop, hold, disable; stay up
  kClear,    // release a latched fault (the loop comes up disabled)
  kFinish,   // controlled stop, hold, disable, then end the run (SIGTERM, SIGINT)
  kMove,     // move from the set-point's rest to LoopRequest::target (enabled, at rest)
  kProfile,  // play LoopRequest::schedule from the set-point's rest (enabled, at rest)
  kHalt,     // stop the motion along the stop profile; hold there, enabled (stop_motion)
};
std::string_view loop_command_name(LoopCommand command);

// One element of the loop's command queue: a command and its arguments. Trivially copyable (the
// queue copies it by value); a bare LoopCommand converts to a request without arguments.
struct LoopRequest {
  LoopCommand command = LoopCommand::kNone;
  // Non-zero: the loop publishes its answer to this request (RtStats::motion_answer).
  std::uint32_t tag = 0;
  // kMove, kProfile: where the requester found the set-point at rest, the start its travel
  // check planned from [m]. The loop refuses the request unless its set-point rests exactly
  // there (it moved in between).
  double from = 0.0;
  double target = 0.0;    // kMove: the absolute target [m]
  double velocity = 0.0;  // kMove: the velocity bound, in (0, trajectory.velocity] [m/s]
  // kProfile: the schedule to play (start_position == from), checked against the travel by the
  // requester, which owns it and keeps it alive until the loop no longer uses it
  // (RtStats::motion_profile_tag).
  const SetpointSchedule* schedule = nullptr;

  // Implicit on purpose: `input.command = LoopCommand::kEnable`, `queue.rt_push(kStop)`.
  constexpr LoopRequest(LoopCommand c = LoopCommand::kNone) noexcept : command(c) {}
};
static_assert(std::is_trivially_copyable_v<LoopRequest>, "the command queue copies it by value");

// Why the machine refused a command (LoopOutput::refusal), with the words a reply uses.
#define STAGECTL_COMMAND_REFUSALS(X)                                                         \
  X(kNone, "")                                                                               \
  X(kNotApplicable, "the command does not apply in this state")                              \
  X(kNotEnabled, "not enabled")                                                              \
  X(kFaultLatched, "a fault is latched")                                                     \
  X(kDisabling, "stopping: the drive is being disabled")                                     \
  X(kFiniteRun,                                                                              \
    "the run plays its start-up profile to its end (commanded motion needs "                 \
    "--run-forever or no profile)")                                                          \
  X(kBusyStartup, "busy: the start-up profile is playing")                                   \
  X(kBusyMove, "busy: a move is running")                                                    \
  X(kBusyProfile, "busy: a profile is playing")                                              \
  X(kBusyHalting, "busy: the motion is stopping")                                            \
  X(kMovedSinceCheck, "the set-point moved since the request was checked")                   \
  X(kOutsideTravel, "target outside limits.position")                                        \
  X(kMoving, "the stage is moving faster than start.standstill_velocity: enable it at rest") \
  X(kBadRequest,                                                                             \
    "bad request (non-finite target, velocity outside (0, trajectory.velocity]"              \
    " or no schedule)")

enum class CommandRefusal : std::uint8_t {
#define STAGECTL_X(name, text) name,
  STAGECTL_COMMAND_REFUSALS(STAGECTL_X)
#undef STAGECTL_X
};
std::string_view command_refusal_text(CommandRefusal refusal);
// The enable rule on the stage's speed [m/s] (NaN: not known yet, the start-up enable at the
// first sample) against start.standstill_velocity. The loop applies it to every enable; the
// control socket's enable asks it first, on the speed the loop published, to say why.
bool moving_too_fast_to_enable(double velocity, double standstill_velocity) noexcept;

// What the set-point is doing while the machine is enabled (idle in every other state).
#define STAGECTL_MOTION_STATES(X)                                             \
  X(kIdle, "idle")               /* at rest: a move or a profile may begin */ \
  X(kStartup, "startup_profile") /* the start-up profile or its approach */   \
  X(kMoving, "moving")           /* a commanded move */                       \
  X(kProfile, "profile")         /* a commanded profile */                    \
  X(kHalting, "halting")         /* kHalt: decelerating along the stop profile */

enum class MotionState : std::uint8_t {
#define STAGECTL_X(name, json) name,
  STAGECTL_MOTION_STATES(STAGECTL_X)
#undef STAGECTL_X
};
std::string_view motion_state_name(MotionState state);

#define STAGECTL_MACHINE_STATES(X) \
  X(kDisabled, "disabled")         \
  X(kEnabled, "enabled")           \
  X(kStopping, "stopping")         \
  X(kStopHold, "stop_hold")        \
  X(kDisabling, "disabling")       \
  X(kFault, "fault")               \
  X(kFinished, "finished")

enum class MachineState : std::uint8_t {
#define STAGECTL_X(name, json) name,
  STAGECTL_MACHINE_STATES(STAGECTL_X)
#undef STAGECTL_X
};
std::string_view machine_state_name(MachineState state);

// Why a run ended (the summaries' stop_reason).
enum class RunEnd : std::uint8_t { kNone = 0, kProfileDone, kStopped, kFault };
std::string_view run_end_name(RunEnd end);

// What the loop's shell knows about cycle k before the session decides.
struct LoopInput {
  std::int64_t cycle = 0;  // k on the loop's clock (the drive's sample index, or the timer tick)
  bool fresh = false;      // a new encoder sample is used this cycle
  int missed_cycles = 1;   // !fresh: cycles without one this update stands for (≥ 1)
  int lost_samples = 0;    // fresh: samples lost right before this one (forward sequence jump)
  double measured_position = 0.0;  // y_k [m], when fresh
  std::uint8_t status = 0;         // the frame's status bits (EncoderStatus), when fresh
  // A fault the shell detected (transport, overruns, a silent peer, the learning side's
  // divergence escalated by configuration); kNone otherwise.
  SafetyCause shell_fault = SafetyCause::kNone;
  double shell_fault_value = 0.0;
  LoopRequest command{};
};

}  // namespace stagectl
