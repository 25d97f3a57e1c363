#include "stagectl/sim/simulator.hpp"

#include <cmath>
#include <memory>
#include <optional>
#include <stdexcept>

#include "stagectl/control/servo.hpp"
#include "stagectl/learning/learner.hpp"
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
  const SetpointSchedule schedule(profile, config.trajectory);
  ServoController servo(config.feedback, config.feedforward, schedule, ts);
  ChainPlant plant(plant_params, ts);

  SimResult result;
  result.theta_optimal =
      theta_optimal(plant_params, config.feedforward.mass, config.feedforward.damping, ts);
  Theta theta = options.fixed_theta.value_or(config.feedforward.theta);
  result.theta_initial = theta;

  bool learning = options.learning_enabled.value_or(config.learning.enabled);
  if (options.fixed_theta) learning = false;
  result.learning_enabled = learning;
  std::unique_ptr<Learner> learner;
  if (learning) {
    LearningParams lp = config.learning;
    // The learner starts from the θ the loop starts with.
    learner = std::make_unique<Learner>(
        lp, config.feedback,
        FeedforwardParams{config.feedforward.mass, config.feedforward.damping, theta,
                          config.feedforward.time_advance_samples},
        ts, &schedule);
    result.learned = lp.learn;
  }
  // The daemon's learning thread publishes θ every publish period; the loop picks it up on its
  // next cycle. Model exactly that (docs/daemon.md, "publication").
  const auto publish_every = static_cast<std::int64_t>(
      std::max(1.0, std::round(config.loop.rate_hz / config.learning.publish_hz)));

  const double duration =
      options.duration > 0.0 ? options.duration : schedule.duration() + options.tail;
  const auto samples = static_cast<std::int64_t>(std::ceil(duration / ts));
  const auto history_every = static_cast<std::int64_t>(std::max(1.0, std::round(0.01 / ts)));

  const FrameScaling scaling{config.encoder.counts_per_meter, config.actuator.newton_per_count};
  MetricsCollector metrics;
  LearnerEvent last_event = LearnerEvent::kNone;
  const auto& moves = schedule.moves();

  for (std::int64_t k = 0; k < samples; ++k) {
    // What the controller sees: the encoder reading carried in the frame.
    double measured = plant.measured_position();
    if (options.frame_quantization) measured = quantize_position(measured, scaling);
    const ServoCycle cycle = servo.rt_cycle(k, measured, theta);
    double force = cycle.force;
    if (options.frame_quantization) force = quantize_force(force, scaling);
    if (cycle.saturated) ++result.saturated_samples;

    const double y_true = plant.true_position();
    const double e_true = cycle.reference.position - y_true;
    if (cycle.move_index >= 0) {
      const auto& m = moves[static_cast<std::size_t>(cycle.move_index)];
      metrics.add(cycle.time, cycle.move_index, cycle.moving, m.start_time,
                  m.start_time + m.move.duration(), m.move.distance(), e_true);
    }
    if (options.trace && k % options.trace_decimation == 0) {
      options.trace(
          TraceRow{cycle.time, cycle.reference.position, y_true, e_true, force, cycle.u_ff, theta});
    }
    if (k % history_every == 0) result.theta_history.push_back({cycle.time, theta});

    if (learner) {
      learner->step(LearningSample{cycle.ff_reference, cycle.error, theta, cycle.moving});
      const LearnerEvent event = learner->status().last_event;
      if (event != last_event && event != LearnerEvent::kNone) {
        result.learning_events.push_back({cycle.time, event});
      }
      last_event = event;
      if ((k + 1) % publish_every == 0) theta = learner->theta();
    }
    plant.step(force);
  }
  result.simulated_s = static_cast<double>(samples) * ts;
  result.samples = static_cast<double>(samples);
  result.metrics = metrics.summary();
  result.moves = metrics.moves();
  result.theta_final = theta;
  if (learner) result.learner_status = learner->status();
  if (learning) {
    result.converged_s =
        convergence_time(result.theta_history, result.theta_initial, theta, result.learned);
  }
  return result;
}

}  // namespace stagectl
