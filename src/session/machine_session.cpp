#include "stagectl/session/machine_session.hpp"

#include <stdexcept>
#include <utility>

#include "stagectl/protocol/messages.hpp"

namespace stagectl {

namespace {

constexpr std::uint8_t kFaultBits = EncoderStatus::kDriveFault | EncoderStatus::kEncoderFault;

bool machine_command(LoopCommand c) {
  return c == LoopCommand::kNone || c == LoopCommand::kEnable || c == LoopCommand::kStop ||
         c == LoopCommand::kClear || c == LoopCommand::kFinish || c == LoopCommand::kHalt;
}

void check_sizes(const MachineConfig& machine, std::size_t schedules, std::size_t options) {
  const std::size_t n = machine.axes.size();
  if (n < 1 || n > kMaxAxes || machine.drives.size() != n || schedules != n || options != n) {
    throw std::invalid_argument(
        "machine session: " + std::to_string(n) + " axes, " +
        std::to_string(machine.drives.size()) + " drives, " + std::to_string(schedules) +
        " schedules, " + std::to_string(options) + " option sets: one of each per axis, 1 to " +
        std::to_string(kMaxAxes) + " axes");
  }
}

}  // namespace

MachineLoop::MachineLoop(const MachineConfig& machine,
                         const std::vector<SetpointSchedule>& schedules,
                         const std::vector<SessionOptions>& options)
    : map_((check_sizes(machine, schedules.size(), options.size()), machine_map(machine))) {
  const std::size_t n = machine.axes.size();
  loops_.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const ControllerConfig config = axis_config(machine, i);
    const SessionPlan plan = session_plan(config, options[i]);
    loops_.push_back(std::make_unique<SessionLoop>(
        config, schedules[i], plan.theta_initial,
        session_machine_settings(config, schedules[i], options[i]), plan.handover_cycles));
    for (std::size_t j = 0; j < n; ++j) uses_drive_[i][j] = map_.axis_from_drive(i, j) != 0.0;
  }
}

void MachineLoop::rt_read_inputs(const MachineInput& input) noexcept {
  for (std::size_t j = 0; j < size(); ++j) {
    drive_in_[j] = input.drives[j];
    if (drive_in_[j].fresh) p_[j] = drive_in_[j].position;
  }
}

void MachineLoop::rt_map_to_axes() noexcept {
  AxisVector q{};
  map_.rt_axis_positions(q_, p_, q);
  q_ = q;
}

void MachineLoop::rt_step_axes(const MachineInput& input) noexcept {
  const bool command_ok = machine_command(input.command);
  LoopCommand command = command_ok ? input.command : LoopCommand::kNone;
  if (stop_pending_ && command == LoopCommand::kNone) command = LoopCommand::kStop;
  stop_pending_ = false;
  out_.command_refused = !command_ok;
  for (std::size_t i = 0; i < size(); ++i) {
    // The axis's sample: its own drive's, fresh when every drive its position is made of is;
    // any of those drives' fault bits are its own (coupled drives fault together).
    const DriveInput& own = drive_in_[i];
    LoopInput in;
    in.cycle = input.cycle;
    in.fresh = true;
    in.missed_cycles = own.missed_cycles;
    in.lost_samples = own.lost_samples;
    in.status = own.status;
    for (std::size_t j = 0; j < size(); ++j) {
      if (!uses_drive_[i][j]) continue;
      const DriveInput& d = drive_in_[j];
      in.fresh = in.fresh && d.fresh;
      if (d.missed_cycles > in.missed_cycles) in.missed_cycles = d.missed_cycles;
      if (d.lost_samples > in.lost_samples) in.lost_samples = d.lost_samples;
      if (d.fresh) in.status = static_cast<std::uint8_t>(in.status | (d.status & kFaultBits));
    }
    in.measured_position = q_[i];
    in.shell_fault = own.shell_fault;
    in.shell_fault_value = own.shell_fault_value;
    // The other axes' fault reaches every axis not in the fault state already (the first
    // faulted axis too, in its controlled stop, when a category-0 cause escalates it).
    if (in.shell_fault == SafetyCause::kNone && pending_cause_ != SafetyCause::kNone &&
        loops_[i]->state() != MachineState::kFault) {
      in.shell_fault = pending_cause_;
      in.shell_fault_value = pending_value_;
    }
    in.command = command;
    out_.axes[i] = loops_[i]->rt_step(in);
    out_.command_refused = out_.command_refused || out_.axes[i].command_refused;
  }
  pending_cause_ = SafetyCause::kNone;
  // An enable that some axis refused (moving, outside its travel) leaves no axis enabled: the
  // ones that took it stop again.
  if (command == LoopCommand::kEnable) {
    for (std::size_t i = 0; i < size(); ++i) {
      if (out_.axes[i].command_refused) stop_pending_ = true;
    }
  }
  if (command == LoopCommand::kClear) {
    bool latched = false;
    for (std::size_t i = 0; i < size(); ++i) latched = latched || loops_[i]->safety().latched();
    if (!latched) fault_ = MachineFault{};
  }
}

void MachineLoop::rt_check_faults() noexcept {
  out_.tripped = false;
  all_off_ = false;
  for (std::size_t i = 0; i < size(); ++i) {
    const LoopOutput& o = out_.axes[i];
    if (o.safety.tripped && !fault_.any()) {
      fault_.axis = i;
      fault_.latch = loops_[i]->safety().latch();
      out_.tripped = true;
    }
    // A category-0 cause on any axis (its first fault, or one that escalates a controlled
    // stop) takes every drive's force off now and trips the others in the next cycle.
    const bool immediate_trip =
        o.safety.tripped &&
        stop_category(loops_[i]->safety().latch().cause) == StopCategory::kImmediate;
    const bool immediate_detected = o.safety.detected != SafetyCause::kNone &&
                                    stop_category(o.safety.detected) == StopCategory::kImmediate;
    if (immediate_trip || immediate_detected) all_off_ = true;
  }
  if (!fault_.any()) return;
  if (all_off_) {
    pending_cause_ = SafetyCause::kOtherAxisTrip;
  } else if (out_.tripped) {
    pending_cause_ = SafetyCause::kOtherAxisFault;
  }
  pending_value_ = static_cast<double>(fault_.axis);
}

void MachineLoop::rt_map_to_drives() noexcept {
  for (std::size_t i = 0; i < size(); ++i) {
    axis_force_[i] = out_.axes[i].enable ? out_.axes[i].force : 0.0;
  }
  map_.rt_drive_forces(q_, axis_force_, drive_force_);
}

void MachineLoop::rt_write_outputs() noexcept {
  for (std::size_t j = 0; j < size(); ++j) {
    const LoopOutput& tied = out_.axes[j];
    DriveOutput& d = out_.drives[j];
    d.send = tied.send || all_off_;
    d.enable = tied.enable && !all_off_;
    d.force = d.enable ? drive_force_[j] : 0.0;
  }
}

MachineState MachineLoop::rt_machine_state() const noexcept {
  // The most urgent state any axis is in.
  constexpr std::array<MachineState, 6> kUrgency = {
      MachineState::kFault,     MachineState::kStopping, MachineState::kStopHold,
      MachineState::kDisabling, MachineState::kEnabled,  MachineState::kDisabled};
  for (const MachineState s : kUrgency) {
    for (std::size_t i = 0; i < size(); ++i) {
      if (out_.axes[i].state == s) return s;
    }
  }
  return MachineState::kFinished;
}

const MachineOutput& MachineLoop::rt_step(const MachineInput& input) noexcept {
  rt_read_inputs(input);
  rt_map_to_axes();
  rt_step_axes(input);
  rt_check_faults();
  rt_map_to_drives();
  rt_write_outputs();
  out_.fault = fault_;
  out_.state = rt_machine_state();
  out_.finished = out_.state == MachineState::kFinished;
  return out_;
}

MachineSession::MachineSession(const MachineConfig& machine,
                               std::vector<SetpointSchedule> schedules,
                               const std::vector<SessionOptions>& options)
    : machine_(machine), schedules_(std::move(schedules)) {
  check_sizes(machine_, schedules_.size(), options.size());
  for (std::size_t i = 0; i < size(); ++i) {
    configs_.push_back(stagectl::axis_config(machine_, i));
    plans_.push_back(session_plan(configs_[i], options[i]));
  }
  loop_ = std::make_unique<MachineLoop>(machine_, schedules_, options);
  for (std::size_t i = 0; i < size(); ++i) {
    learning_.add(std::make_unique<SessionLearning>(configs_[i], schedules_[i], plans_[i]));
  }
}

}  // namespace stagectl
