#include "stagectl/sim/simulator.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "stagectl/config/derived.hpp"
#include "stagectl/protocol/messages.hpp"
#include "stagectl/protocol/scaling.hpp"
#include "stagectl/session/theta_optimal.hpp"

namespace stagectl {

double convergence_time(const std::vector<ThetaEvent>& history, const Theta& initial,
                        const Theta& final_theta, const BasisVector<bool>& learned,
                        double fraction) {
  // θ keeps moving a little after convergence where the plant is position dependent (the
  // experimental paper's Fig. 4 insets). The band around the final value is therefore the
  // larger of `fraction` of the total travel and four standard deviations of θ over the last
  // quarter of the run, centred on the mean of that quarter, so that continuous learning does
  // not read as "never converged".
  double last_outside = -1.0;
  bool any = false;
  const std::size_t tail_begin = history.size() - history.size() / 4;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!learned[i]) continue;
    any = true;
    double mean = 0.0, sq = 0.0;
    const auto tail_n = static_cast<double>(history.size() - tail_begin);
    for (std::size_t h = tail_begin; h < history.size(); ++h) mean += history[h].theta[i];
    mean = tail_n > 0 ? mean / tail_n : final_theta[i];
    for (std::size_t h = tail_begin; h < history.size(); ++h) {
      sq += (history[h].theta[i] - mean) * (history[h].theta[i] - mean);
    }
    const double spread = tail_n > 1 ? std::sqrt(sq / (tail_n - 1)) : 0.0;
    const double band = std::max(fraction * std::abs(final_theta[i] - initial[i]), 4.0 * spread);
    for (const auto& h : history) {
      if (std::abs(h.theta[i] - mean) > band) last_outside = std::max(last_outside, h.t);
    }
  }
  if (!any) return -1.0;
  return last_outside < 0.0 ? 0.0 : last_outside;
}

SimResult simulate(const ControllerConfig& config, const PlantParams& plant_model,
                   const ProfileSpec& profile, const SimOptions& options) {
  MachineSimOptions machine_options;
  machine_options.common = options;
  machine_options.common.trace = nullptr;
  machine_options.fixed_theta = {options.fixed_theta};
  if (options.trace) {
    machine_options.trace = [&options](std::size_t, const TraceRow& row) { options.trace(row); };
  }
  std::vector<SetpointSchedule> schedules;
  schedules.emplace_back(profile, config.trajectory);
  MachineSimResult r = simulate_machine(machine_of_one(config), {plant_model}, std::move(schedules),
                                        machine_options);
  return std::move(r.axes.front());
}

MachineSimResult simulate_machine(const MachineConfig& machine,
                                  const std::vector<PlantParams>& plant_models,
                                  std::vector<SetpointSchedule> schedules,
                                  const MachineSimOptions& machine_options) {
  const SimOptions& options = machine_options.common;
  const std::size_t n = machine.axes.size();
  if (n == 0 || n > kMaxAxes) {
    throw std::invalid_argument("simulate_machine: 1 to " + std::to_string(kMaxAxes) +
                                " axes, got " + std::to_string(n));
  }
  if (plant_models.size() != n || schedules.size() != n ||
      (!machine_options.fixed_theta.empty() && machine_options.fixed_theta.size() != n)) {
    throw std::invalid_argument("simulate_machine: one plant, schedule (and fixed θ) per axis");
  }
  const double ts = machine.wide.loop.sample_time();
  double longest = 0.0;
  for (const SetpointSchedule& s : schedules) longest = std::max(longest, s.duration());
  const double duration = options.duration > 0.0 ? options.duration : longest + options.tail;
  const auto end_cycle = static_cast<std::int64_t>(std::ceil(duration / ts));
  std::vector<SessionOptions> session_options(n);
  for (std::size_t i = 0; i < n; ++i) {
    const std::optional<Theta> fixed =
        machine_options.fixed_theta.empty() ? std::nullopt : machine_options.fixed_theta[i];
    session_options[i] = SessionOptions{options.learning_enabled, fixed, end_cycle, true};
  }
  MachineSession session(machine, std::move(schedules), session_options);
  MachineLoop& loop = session.loop();
  const AxisMap& map = loop.map();

  MachineSimResult machine_result;
  std::vector<PlantParams> plant_params;
  std::vector<ChainPlant> plants;
  std::vector<FrameScaling> scaling;
  machine_result.axes.resize(n);
  plants.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const ControllerConfig& config = session.axis_config(i);
    machine_result.axis_names.push_back(machine.axes[i].name);
    plant_params.push_back(options.transport_delay ? with_transport_delay(plant_models[i], config)
                                                   : plant_models[i]);
    plants.emplace_back(plant_params[i], ts);
    // Drive i's scalings: the drive the map ties to axis i.
    scaling.push_back(frame_scaling(config));
    SimResult& result = machine_result.axes[i];
    result.transport_delay_s =
        (plant_params[i].delay_samples - plant_models[i].delay_samples) * config.loop.sample_time();
    result.theta_optimal = basis_theta_optimal(plant_params[i], config.feedforward, ts);
    result.theta_initial = session.plan(i).theta_initial;
    result.learning_enabled = session.plan(i).learning;
    if (result.learning_enabled) result.learned = config.learning.learn;
  }

  const auto samples = static_cast<std::int64_t>(std::ceil(duration / ts));
  const auto history_every = static_cast<std::int64_t>(std::max(1.0, std::round(0.01 / ts)));

  // The drives as the emulator models them, ideally: each applies the force of the frame
  // answering sample k over [t_k, t_(k+1)) and reports its enabled state in the next sample's
  // status.
  std::array<bool, kMaxAxes> drive_enabled{};
  // The profile's samples count from its first cycle; an approach move before it (the stage
  // not at the profile's start) adds its own cycles. 10^7 cycles bound the approach (the
  // planner's bounds would have to be absurd to need more; a fault ends it anyway).
  constexpr std::int64_t kMaxApproachCycles = 10'000'000;
  const auto run_over = [&](std::int64_t k) {
    for (std::size_t i = 0; i < n; ++i) {
      const std::int64_t k0 = loop.axis(i).profile_begin_cycle();
      if (!(k0 >= 0 ? k - k0 >= samples : k >= kMaxApproachCycles)) return false;
    }
    return true;
  };
  AxisVector measured_axes{};
  AxisVector measured_drives{};
  AxisVector drive_force{};
  AxisVector axis_force{};
  std::int64_t k = 0;
  for (;; ++k) {
    if (run_over(k)) break;
    // What the controller sees: the encoder readings carried in the drives' frames.
    for (std::size_t i = 0; i < n; ++i) measured_axes[i] = plants[i].measured_position();
    map.rt_drive_positions(loop.axis_positions(), measured_axes, measured_drives);
    MachineInput input;
    input.cycle = k;
    // n ≤ kMaxAxes (checked above); the bound says so to GCC 12, which at -O3 otherwise
    // warns of a write past input.drives.
    for (std::size_t j = 0; j < std::min(n, kMaxAxes); ++j) {
      DriveInput& d = input.drives[j];
      d.fresh = true;
      d.position = options.frame_quantization ? quantize_position(measured_drives[j], scaling[j])
                                              : measured_drives[j];
      d.status = drive_enabled[j] ? EncoderStatus::kDriveEnabled : std::uint8_t{0};
      // An end stop is the drive's limit switch: its fault bit, as the emulator reports it.
      if (plants[j].at_end_stop()) d.status |= EncoderStatus::kDriveFault;
    }
    if (k == 0) input.command = LoopCommand::kEnable;  // the run is commanded at its start
    const MachineOutput& out = loop.rt_step(input);
    for (std::size_t j = 0; j < n; ++j) {
      const DriveOutput& d = out.drives[j];
      double force = d.enable ? d.force : 0.0;
      if (options.frame_quantization) force = quantize_force(force, scaling[j]);
      drive_force[j] = force;
      if (d.send) drive_enabled[j] = d.enable;
    }
    map.rt_axis_forces(loop.axis_positions(), drive_force, axis_force);
    bool latched = false;
    for (std::size_t i = 0; i < n; ++i) {
      const LoopOutput& axis_out = out.axes[i];
      SessionLoop& axis_loop = loop.axis(i);
      SessionLearning& learning = session.learning().axis(i);
      SimResult& result = machine_result.axes[i];
      const ServoCycle& cycle = axis_out.cycle;
      if (axis_out.closed && cycle.saturated) ++result.saturated_samples;
      const double y_true = plants[i].true_position();
      const double e_true = cycle.reference.position - y_true;
      if (machine_options.trace && k % options.trace_decimation == 0) {
        machine_options.trace(i, TraceRow{cycle.time, cycle.reference.position, y_true, e_true,
                                          axis_force[i], cycle.u_ff, axis_loop.theta()});
      }
      if (k % history_every == 0) {
        result.theta_history.push_back({cycle.time, axis_loop.theta()});
      }
      // The learning side records the true error; a published θ is applied from cycle k + 1
      // on, as the daemon's loop picks it up on its next cycle.
      if (axis_out.has_sample && learning.consume(axis_out.sample, e_true)) {
        axis_loop.rt_apply(learning.target());
      }
      plants[i].step(axis_force[i]);
      latched = latched || axis_out.safety.latched;
    }
    // A fault stops the run once every axis has it (the others a cycle after the first):
    // nothing more is played against disabled plants.
    bool all_latched = latched;
    for (std::size_t i = 0; i < n && all_latched; ++i) {
      all_latched = loop.axis(i).safety().latched();
    }
    if (all_latched) {
      ++k;
      break;
    }
  }
  const std::int64_t run_samples = k;
  machine_result.simulated_s = static_cast<double>(run_samples) * ts;
  machine_result.samples = static_cast<double>(run_samples);
  machine_result.fault = loop.fault();
  machine_result.run_end = RunEnd::kProfileDone;
  for (std::size_t i = 0; i < n; ++i) {
    const SessionLoop& axis_loop = loop.axis(i);
    const SessionLearning& learning = session.learning().axis(i);
    SimResult& result = machine_result.axes[i];
    result.run_end = axis_loop.safety().latched() ? RunEnd::kFault : RunEnd::kProfileDone;
    if (result.run_end == RunEnd::kFault) machine_result.run_end = RunEnd::kFault;
    result.fault = axis_loop.safety().latched() ? axis_loop.safety().latch() : SafetyLatch{};
    result.approach_cycles = std::max<std::int64_t>(0, axis_loop.profile_begin_cycle());
    result.end_stop_hits = plants[i].end_stop_hits();
    result.simulated_s = machine_result.simulated_s;
    result.samples = machine_result.samples;
    result.metrics = learning.metrics();
    result.moves = learning.moves();
    result.theta_final = axis_loop.theta();
    result.learning_events = learning.events();
    result.learner_status = learning.learner_status();
    result.learning_stats = learning.stats();
    if (result.learning_enabled) {
      result.converged_s = convergence_time(result.theta_history, result.theta_initial,
                                            result.theta_final, result.learned);
    }
  }
  return machine_result;
}

}  // namespace stagectl
