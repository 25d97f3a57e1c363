#include "stagectl/control/servo.hpp"

#include <utility>

namespace stagectl {

ServoController::ServoController(const FeedbackParams& feedback,
                                 const FeedforwardParams& feedforward,
                                 const SetpointSchedule& schedule, double sample_time)
    : feedback_(feedback, sample_time),
      feedforward_(feedforward),
      schedule_(schedule),
      sample_time_(sample_time) {}

ServoCycle ServoController::rt_cycle(std::int64_t k, double measured_position,
                                     const Theta& theta) noexcept {
  // Time from the integer cycle count, not an accumulated sum, so that t_k is exact for
  // arbitrarily long runs.
  const double time = static_cast<double>(k) * sample_time_;
  // The zero-order hold applies this cycle's force over [t_k, t_k + Ts): the feedforward
  // samples the set-point at the hold's mean time (docs/learning.md, "half-sample delay").
  ServoCycle cycle =
      rt_cycle_on(time, schedule_.sample(time),
                  schedule_.sample(time + feedforward_.time_advance_samples * sample_time_),
                  measured_position, theta);
  cycle.moving = schedule_.moving_at(time);
  cycle.move_index = schedule_.move_index_at(time);
  return cycle;
}

ServoCycle ServoController::rt_cycle_on(double time, const SetpointSample& reference,
                                        const SetpointSample& ff_reference,
                                        double measured_position, const Theta& theta) noexcept {
  ServoCycle cycle;
  cycle.time = time;
  cycle.reference = reference;
  cycle.ff_reference = ff_reference;
  cycle.measured = measured_position;
  cycle.error = cycle.reference.position - measured_position;
  cycle.u_ff = feedforward_force(feedforward_, theta, cycle.ff_reference);
  const FeedbackOutput out = feedback_.rt_step(cycle.error, cycle.u_ff);
  cycle.u_fb = out.feedback;
  cycle.force = out.force;
  cycle.saturated = out.saturated;
  return cycle;
}

void ServoController::reset() noexcept {
  feedback_.reset();
}

void ServoController::rt_retune(FeedbackController& next,
                                FeedbackController::Handover handover) noexcept {
  next.rt_take_over(feedback_, handover);
  std::swap(feedback_, next);
}
}  // namespace stagectl
