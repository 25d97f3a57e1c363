#include "stagectl/sim/simulator.hpp"

#include <algorithm>
#include <cmath>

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
  const PlantParams plant_params =
      options.transport_delay ? with_transport_delay(plant_model, config) : plant_model;
  const double ts = config.loop.sample_time();
  const double ts_for_end = config.loop.sample_time();
  const double duration_for_end =
      options.duration > 0.0
          ? options.duration
          : SetpointSchedule(profile, config.trajectory).duration() + options.tail;
  const auto end_cycle = static_cast<std::int64_t>(std::ceil(duration_for_end / ts_for_end));
  ServoSession session(
      config, profile,
      SessionOptions{options.learning_enabled, options.fixed_theta, end_cycle, true});
  SessionLoop& loop = session.loop();
  SessionLearning& learning = session.learning();
  const SetpointSchedule& schedule = session.schedule();
  ChainPlant plant(plant_params, ts);

  SimResult result;
  result.transport_delay_s =
      (plant_params.delay_samples - plant_model.delay_samples) * config.loop.sample_time();
  result.theta_optimal = basis_theta_optimal(plant_params, config.feedforward, ts);
  result.theta_initial = session.plan().theta_initial;
  result.learning_enabled = session.plan().learning;
  if (result.learning_enabled) result.learned = config.learning.learn;

  const double duration =
      options.duration > 0.0 ? options.duration : schedule.duration() + options.tail;
  const auto samples = static_cast<std::int64_t>(std::ceil(duration / ts));
  const auto history_every = static_cast<std::int64_t>(std::max(1.0, std::round(0.01 / ts)));
  const FrameScaling scaling = frame_scaling(config);

  // The drive as the emulator models it, ideally: it applies the force of the frame answering
  // sample k over [t_k, t_(k+1)) and reports its enabled state in the next sample's status.
  bool drive_enabled = false;
  // The profile's samples count from its first cycle; an approach move before it (the stage
  // not at the profile's start) adds its own cycles. 10^7 cycles bound the approach (the
  // planner's bounds would have to be absurd to need more; a fault ends it anyway).
  constexpr std::int64_t kMaxApproachCycles = 10'000'000;
  std::int64_t k = 0;
  for (;; ++k) {
    const std::int64_t k0 = loop.profile_begin_cycle();
    if (k0 >= 0 ? k - k0 >= samples : k >= kMaxApproachCycles) break;
    // What the controller sees: the encoder reading carried in the frame.
    double measured = plant.measured_position();
    if (options.frame_quantization) measured = quantize_position(measured, scaling);
    LoopInput input;
    input.cycle = k;
    input.fresh = true;
    input.measured_position = measured;
    input.status = drive_enabled ? EncoderStatus::kDriveEnabled : std::uint8_t{0};
    // An end stop is the drive's limit switch: its fault bit, as the emulator reports it.
    if (plant.at_end_stop()) input.status |= EncoderStatus::kDriveFault;
    if (k == 0) input.command = LoopCommand::kEnable;  // the run is commanded at its start
    const LoopOutput out = loop.rt_step(input);
    const ServoCycle& cycle = out.cycle;
    double force = out.enable ? out.force : 0.0;
    if (options.frame_quantization) force = quantize_force(force, scaling);
    if (out.closed && cycle.saturated) ++result.saturated_samples;
    if (out.send) drive_enabled = out.enable;

    const double y_true = plant.true_position();
    const double e_true = cycle.reference.position - y_true;
    if (options.trace && k % options.trace_decimation == 0) {
      options.trace(TraceRow{cycle.time, cycle.reference.position, y_true, e_true, force,
                             cycle.u_ff, loop.theta()});
    }
    if (k % history_every == 0) result.theta_history.push_back({cycle.time, loop.theta()});
    // The learning side records the true error; a published θ is applied from cycle k + 1 on,
    // as the daemon's loop picks it up on its next cycle.
    if (out.has_sample && learning.consume(out.sample, e_true)) {
      loop.rt_apply(learning.published());
    }
    plant.step(force);
    if (out.finished || out.safety.latched) {
      // A fault stops the run at the trip: nothing more is played against a disabled plant.
      if (out.safety.latched) {
        ++k;
        break;
      }
    }
  }
  const std::int64_t run_samples = k;
  result.run_end = loop.safety().latched() ? RunEnd::kFault : RunEnd::kProfileDone;
  result.fault = loop.safety().latched() ? loop.safety().latch() : SafetyLatch{};
  result.approach_cycles = std::max<std::int64_t>(0, loop.profile_begin_cycle());
  result.end_stop_hits = plant.end_stop_hits();
  result.simulated_s = static_cast<double>(run_samples) * ts;
  result.samples = static_cast<double>(run_samples);
  result.metrics = learning.metrics();
  result.moves = learning.moves();
  result.theta_final = loop.theta();
  result.learning_events = learning.events();
  result.learner_status = learning.learner_status();
  result.learning_stats = learning.stats();
  if (result.learning_enabled) {
    result.converged_s = convergence_time(result.theta_history, result.theta_initial,
                                          result.theta_final, result.learned);
  }
  return result;
}

}  // namespace stagectl
