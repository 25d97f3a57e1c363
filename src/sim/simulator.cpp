#include "stagectl/sim/simulator.hpp"

#include <algorithm>
#include <cmath>

#include "stagectl/protocol/scaling.hpp"

namespace stagectl {

double convergence_time(const std::vector<ThetaEvent>& history, const Theta& initial,
                        const Theta& final_theta, const std::array<bool, kBasisCount>& learned,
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

SimResult simulate(const ControllerConfig& config, const PlantParams& plant_params,
                   const ProfileSpec& profile, const SimOptions& options) {
  const double ts = config.loop.sample_time();
  ServoSession session(config, profile,
                       SessionOptions{options.learning_enabled, options.fixed_theta});
  SessionLoop& loop = session.loop();
  SessionLearning& learning = session.learning();
  const SetpointSchedule& schedule = session.schedule();
  ChainPlant plant(plant_params, ts);

  SimResult result;
  result.theta_optimal =
      theta_optimal(plant_params, config.feedforward.mass, config.feedforward.damping, ts);
  result.theta_initial = session.plan().theta_initial;
  result.learning_enabled = session.plan().learning;
  if (result.learning_enabled) result.learned = config.learning.learn;

  const double duration =
      options.duration > 0.0 ? options.duration : schedule.duration() + options.tail;
  const auto samples = static_cast<std::int64_t>(std::ceil(duration / ts));
  const auto history_every = static_cast<std::int64_t>(std::max(1.0, std::round(0.01 / ts)));
  const FrameScaling scaling{config.encoder.counts_per_meter, config.actuator.newton_per_count};

  for (std::int64_t k = 0; k < samples; ++k) {
    // What the controller sees: the encoder reading carried in the frame.
    double measured = plant.measured_position();
    if (options.frame_quantization) measured = quantize_position(measured, scaling);
    const ServoCycle cycle = loop.rt_cycle(k, measured);
    double force = cycle.force;
    if (options.frame_quantization) force = quantize_force(force, scaling);
    if (cycle.saturated) ++result.saturated_samples;

    const double y_true = plant.true_position();
    const double e_true = cycle.reference.position - y_true;
    if (options.trace && k % options.trace_decimation == 0) {
      options.trace(TraceRow{cycle.time, cycle.reference.position, y_true, e_true, force,
                             cycle.u_ff, loop.theta()});
    }
    if (k % history_every == 0) result.theta_history.push_back({cycle.time, loop.theta()});
    // The learning side records the true error; a published θ is applied from cycle k + 1 on,
    // as the daemon's loop picks it up on its next cycle.
    if (learning.consume(loop.rt_sample(k, cycle), e_true)) loop.rt_apply(learning.published());
    plant.step(force);
  }
  result.simulated_s = static_cast<double>(samples) * ts;
  result.samples = static_cast<double>(samples);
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
