#include "stagectl/control/servo.hpp"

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
  ServoCycle cycle;
  // Time from the integer cycle count, not an accumulated sum, so that t_k is exact for
  // arbitrarily long runs.
  cycle.time = static_cast<double>(k) * sample_time_;
  cycle.reference = schedule_.sample(cycle.time);
  // The zero-order hold applies this cycle's force over [t_k, t_k + Ts): the feedforward
  // samples the set-point at the hold's mean time (docs/learning.md, "half-sample delay").
  cycle.ff_reference =
      schedule_.sample(cycle.time + feedforward_.time_advance_samples * sample_time_);
  cycle.measured = measured_position;
  cycle.error = cycle.reference.position - measured_position;
  cycle.u_ff = feedforward_force(feedforward_, theta, cycle.ff_reference);
  const FeedbackOutput out = feedback_.rt_step(cycle.error, cycle.u_ff);
  cycle.u_fb = out.feedback;
  cycle.force = out.force;
  cycle.saturated = out.saturated;
  cycle.moving = schedule_.moving_at(cycle.time);
  cycle.move_index = schedule_.move_index_at(cycle.time);
  return cycle;
}

void ServoController::reset() {
  feedback_.reset();
}

}  // namespace stagectl
