// The names of the machine's commands, states and refusals, and its enable rule
// (stagectl/session/loop_machine.hpp). SessionLoop::rt_step, in session_loop.cpp, runs the
// machine.

#include "stagectl/session/loop_machine.hpp"

#include <cmath>

namespace stagectl {

std::string_view loop_command_name(LoopCommand command) {
  switch (command) {
    case LoopCommand::kNone:
      return "none";
    case LoopCommand::kEnable:
      return "enable";
    case LoopCommand::kStop:
      return "stop";
    case LoopCommand::kClear:
      return "clear";
    case LoopCommand::kFinish:
      return "finish";
    case LoopCommand::kMove:
      return "move";
    case LoopCommand::kProfile:
      return "profile";
    case LoopCommand::kHalt:
      return "halt";
  }
  return "unknown";
}

std::string_view command_refusal_text(CommandRefusal refusal) {
  switch (refusal) {
#define STAGECTL_X(name, text) \
  case CommandRefusal::name:   \
    return text;
    STAGECTL_COMMAND_REFUSALS(STAGECTL_X)
#undef STAGECTL_X
  }
  return "unknown";
}

bool moving_too_fast_to_enable(double velocity, double standstill_velocity) noexcept {
  return std::fabs(velocity) > standstill_velocity;  // false for NaN
}

std::string_view motion_state_name(MotionState state) {
  switch (state) {
#define STAGECTL_X(name, json) \
  case MotionState::name:      \
    return json;
    STAGECTL_MOTION_STATES(STAGECTL_X)
#undef STAGECTL_X
  }
  return "unknown";
}

std::string_view machine_state_name(MachineState state) {
  switch (state) {
#define STAGECTL_X(name, json) \
  case MachineState::name:     \
    return json;
    STAGECTL_MACHINE_STATES(STAGECTL_X)
#undef STAGECTL_X
  }
  return "unknown";
}

std::string_view run_end_name(RunEnd end) {
  switch (end) {
    case RunEnd::kNone:
      return "none";
    case RunEnd::kProfileDone:
      return "profile_done";
    case RunEnd::kStopped:
      return "stopped";
    case RunEnd::kFault:
      return "fault";
  }
  return "unknown";
}

}  // namespace stagectl
