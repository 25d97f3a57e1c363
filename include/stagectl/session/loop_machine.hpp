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

#include <cstdint>
#include <string_view>

#include "stagectl/control/safety.hpp"

namespace stagectl {

enum class LoopCommand : std::uint8_t {
  kNone = 0,
  kEnable,  // enable the drive: hold where the stage is, then play the profile (once)
  kStop,    // controlled stop, hold, disable; stay up
  kClear,   // release a latched fault (the loop comes up disabled)
  kFinish,  // controlled stop, hold, disable, then end the run (SIGTERM, SIGINT)
};
std::string_view loop_command_name(LoopCommand command);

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
  LoopCommand command = LoopCommand::kNone;
};

}  // namespace stagectl
