#pragma once
// The machine session: several axes closed in one cycle (docs/machine.md). Pure (no I/O,
// clock or threads), as the single-axis session it composes: one SessionLoop and one
// SessionLearning per axis (stagectl/session/servo_session.hpp), each built from its axis's
// view of the machine (axis_config), so that a machine of one computes exactly what one
// ServoSession does.
//   - MachineLoop, the loop side: per cycle the named steps of MachineLoop::rt_step. rt_*
//     only: no allocation, no lock, no exception (fixed sizes, kMaxAxes).
//   - MachineLearning, the learning side: one SessionLearning per axis, fed that axis's
//     samples. It allocates as SessionLearning does.
// One machine state: enable, stop, clear and finish act on every axis; a fault on any axis
// stops every axis (other_axis_fault, a controlled stop, where the first cause is of category
// 1; other_axis_trip, category 0, with every drive's force off in the same cycle, otherwise).

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "stagectl/config/machine.hpp"
#include "stagectl/kinematics/axis_map.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {

// What the shell knows about one drive's sample of cycle k.
struct DriveInput {
  bool fresh = false;
  int missed_cycles = 1;
  int lost_samples = 0;
  double position = 0.0;    // p_j [m], when fresh
  std::uint8_t status = 0;  // EncoderStatus bits, when fresh
  // A fault the shell detected on this drive (its bus, its silence); kNone otherwise.
  SafetyCause shell_fault = SafetyCause::kNone;
  double shell_fault_value = 0.0;
};

struct MachineInput {
  std::int64_t cycle = 0;
  std::array<DriveInput, kMaxAxes> drives{};
  // For the whole machine: kEnable, kStop, kClear, kFinish, kHalt (others are refused).
  LoopCommand command = LoopCommand::kNone;
};

// One drive's actuator frame.
struct DriveOutput {
  bool send = false;
  bool enable = false;
  double force = 0.0;  // [N], 0 unless enable
};

// The machine's first fault: the axis it came from and that axis's latch (cause, cycle,
// value). axis SIZE_MAX: none.
struct MachineFault {
  static constexpr std::size_t kNoAxis = std::numeric_limits<std::size_t>::max();
  std::size_t axis = kNoAxis;
  SafetyLatch latch{};
  bool any() const noexcept { return axis != kNoAxis; }
};

struct MachineOutput {
  std::array<DriveOutput, kMaxAxes> drives{};
  std::array<LoopOutput, kMaxAxes> axes{};  // each axis's session output
  // The machine's state: fault when any axis is in fault, else the furthest along of
  // stopping, stop hold, disabling; enabled, disabled; finished when every axis is.
  MachineState state = MachineState::kDisabled;
  bool finished = false;         // every axis finished
  bool command_refused = false;  // some axis refused the machine's command
  bool tripped = false;          // the machine's first fault latched in this cycle
  MachineFault fault{};
};

class MachineLoop {
 public:
  // One axis loop per schedule; schedules[i] must outlive the loop. Throws
  // std::invalid_argument on mismatched sizes or a bad map.
  MachineLoop(const MachineConfig& machine, const std::vector<SetpointSchedule>& schedules,
              const std::vector<SessionOptions>& options);
  MachineLoop(const MachineLoop&) = delete;
  MachineLoop& operator=(const MachineLoop&) = delete;

  // One cycle of the machine, as named steps:
  //   rt_read_inputs      the drives' samples (a drive without a fresh one keeps its last)
  //   rt_map_to_axes      q = T⁻¹ p
  //   rt_step_axes        each axis's session cycle, with the machine's command and the
  //                       fault another axis raised in the previous cycle
  //   rt_check_faults     the first fault of the machine, and what the other axes are told
  //   rt_map_to_drives    f = T⁻ᵀ F
  //   rt_write_outputs    the drives' frames (all forces off at once on a category-0 fault)
  // Never throws. The returned reference stays valid until the next rt_step.
  const MachineOutput& rt_step(const MachineInput& input) noexcept;

  std::size_t size() const noexcept { return loops_.size(); }
  SessionLoop& axis(std::size_t i) noexcept { return *loops_[i]; }
  const SessionLoop& axis(std::size_t i) const noexcept { return *loops_[i]; }
  const AxisMap& map() const noexcept { return map_; }
  const MachineFault& fault() const noexcept { return fault_; }
  MachineState state() const noexcept { return out_.state; }
  // The axis positions of the last cycle (q = T⁻¹ p).
  const AxisVector& axis_positions() const noexcept { return q_; }

 private:
  void rt_read_inputs(const MachineInput& input) noexcept;
  void rt_map_to_axes() noexcept;
  void rt_step_axes(const MachineInput& input) noexcept;
  void rt_check_faults() noexcept;
  void rt_map_to_drives() noexcept;
  void rt_write_outputs() noexcept;
  MachineState rt_machine_state() const noexcept;

  std::vector<std::unique_ptr<SessionLoop>> loops_;
  AxisMap map_;
  // Which drives each axis's position is made of (T⁻¹'s non-zero entries): an axis's sample is
  // fresh when all of them are, and their fault bits are its own.
  std::array<std::array<bool, kMaxAxes>, kMaxAxes> uses_drive_{};
  AxisVector p_{};  // drive positions [m]
  AxisVector q_{};  // axis positions [m]
  AxisVector axis_force_{};
  AxisVector drive_force_{};
  std::array<DriveInput, kMaxAxes> drive_in_{};
  MachineOutput out_{};
  MachineFault fault_{};
  // Told to the other axes in the next cycle (kNone: nothing): other_axis_fault or _trip.
  SafetyCause pending_cause_ = SafetyCause::kNone;
  double pending_value_ = 0.0;
  bool all_off_ = false;       // this cycle: every drive's force off (a category-0 fault)
  bool stop_pending_ = false;  // an enable some axis refused: the others stop next cycle
};

// The learning side: one SessionLearning per axis.
class MachineLearning {
 public:
  void add(std::unique_ptr<SessionLearning> axis) { axes_.push_back(std::move(axis)); }
  std::size_t size() const { return axes_.size(); }
  SessionLearning& axis(std::size_t i) { return *axes_[i]; }
  const SessionLearning& axis(std::size_t i) const { return *axes_[i]; }

 private:
  std::vector<std::unique_ptr<SessionLearning>> axes_;
};

// Both sides over the per-axis schedules (owned here). Neither copyable nor movable.
class MachineSession {
 public:
  // schedules[i] for axis i (coordinated or not); options[i] that axis's overrides (end_cycle
  // the same for all in a finite run). Throws std::invalid_argument on mismatched sizes.
  MachineSession(const MachineConfig& machine, std::vector<SetpointSchedule> schedules,
                 const std::vector<SessionOptions>& options);
  MachineSession(const MachineSession&) = delete;
  MachineSession& operator=(const MachineSession&) = delete;

  std::size_t size() const { return schedules_.size(); }
  const MachineConfig& machine() const { return machine_; }
  const ControllerConfig& axis_config(std::size_t i) const { return configs_[i]; }
  const SetpointSchedule& schedule(std::size_t i) const { return schedules_[i]; }
  const SessionPlan& plan(std::size_t i) const { return plans_[i]; }
  MachineLoop& loop() { return *loop_; }
  MachineLearning& learning() { return learning_; }

 private:
  MachineConfig machine_;
  std::vector<ControllerConfig> configs_;
  std::vector<SetpointSchedule> schedules_;
  std::vector<SessionPlan> plans_;
  std::unique_ptr<MachineLoop> loop_;
  MachineLearning learning_;
};

}  // namespace stagectl
