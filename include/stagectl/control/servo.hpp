#pragma once
// One servo cycle: feedback plus feedforward on the set-point. The same code runs in
// `stagectl sim` and in the daemon's real-time loop. rt_cycle allocates nothing, never throws.

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

struct ServoCycle {
  double time = 0.0;            // t_k since the profile start [s]
  SetpointSample reference;     // r(t_k)
  SetpointSample ff_reference;  // r(t_k + advance·Ts), what the feedforward used
  double measured = 0.0;        // y_k as measured
  double error = 0.0;           // r(t_k) − y_k
  double u_ff = 0.0;
  double u_fb = 0.0;
  double force = 0.0;  // saturated total
  bool saturated = false;
  bool moving = false;
  int move_index = -1;
};

class ServoController {
 public:
  ServoController(const FeedbackParams& feedback, const FeedforwardParams& feedforward,
                  const SetpointSchedule& schedule, double sample_time);

  // Cycle k: time k·Ts. Real-time safe.
  ServoCycle rt_cycle(std::int64_t k, double measured_position, const Theta& theta) noexcept;
  // A cycle on a set-point that is not the schedule's (a hold, an approach, a controlled stop):
  // r(t_k) and r(t_k + advance·Ts) given. moving is false and move_index −1. Real-time safe.
  ServoCycle rt_cycle_on(double time, const SetpointSample& reference,
                         const SetpointSample& ff_reference, double measured_position,
                         const Theta& theta) noexcept;
  void reset() noexcept;
  // A retuned feedback controller (built off the loop thread, same sample time) takes over
  // bumplessly (FeedbackController::rt_take_over) and is swapped in: `next` then holds the
  // previous controller, for its owner to free off the loop thread. No allocation (the swap
  // moves vectors). Call between cycles. Real-time safe.
  void rt_retune(FeedbackController& next, FeedbackController::Handover handover =
                                               FeedbackController::Handover::kBumpless) noexcept;
  const FeedbackController& feedback() const { return feedback_; }
  const SetpointSchedule& schedule() const { return schedule_; }
  double sample_time() const { return sample_time_; }
  const FeedforwardParams& feedforward() const { return feedforward_; }

 private:
  FeedbackController feedback_;
  FeedforwardParams feedforward_;
  SetpointSchedule schedule_;
  double sample_time_;
};

}  // namespace stagectl
