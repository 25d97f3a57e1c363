#include "stagectl/session/servo_session.hpp"

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <utility>

#include "stagectl/config/derived.hpp"
#include "stagectl/plant/chain_plant.hpp"

namespace stagectl {

SessionPlan session_plan(const ControllerConfig& config, const SessionOptions& options) {
  SessionPlan plan;
  plan.theta_initial = options.fixed_theta.value_or(config.feedforward.theta);
  plan.learning = options.learning_enabled.value_or(config.learning.enabled);
  if (options.fixed_theta) plan.learning = false;
  plan.publish_every = static_cast<std::int64_t>(
      std::max(1.0, std::round(config.loop.rate_hz / config.learning.publish_hz)));
  plan.max_cycle_gap =
      static_cast<std::int64_t>(std::round(config.learning.horizon * config.loop.rate_hz));
  plan.handover_cycles =
      std::max<std::int64_t>(1, std::llround(handover_s(config.learning) * config.loop.rate_hz));
  return plan;
}

MachineSettings session_machine_settings(const ControllerConfig& config,
                                         const SetpointSchedule& schedule,
                                         const SessionOptions& options) {
  MachineSettings m = machine_settings_from_config(config, schedule.start_position());
  m.end_cycle = options.end_cycle;
  m.has_profile = options.has_profile;
  return m;
}

SessionLearning::SessionLearning(const ControllerConfig& config, const SetpointSchedule& schedule,
                                 const SessionPlan& plan, const SetpointSchedule* nominal)
    : schedule_(schedule),
      nominal_(nominal != nullptr ? *nominal : schedule),
      learning_params_(config.learning),
      feedback_params_(config.feedback),
      feedforward_params_(config.feedforward),
      sample_time_(config.loop.sample_time()),
      publish_every_(plan.publish_every),
      max_cycle_gap_(plan.max_cycle_gap),
      published_(plan.theta_initial),
      applied_(plan.theta_initial) {
  // The learner starts from the θ the loop starts with.
  if (plan.learning) learner_ = make_learner(plan.theta_initial);
  events_.reserve(kMaxLearningEvents);
}

void SessionLearning::add_event(double t, LearnerEvent event) {
  if (events_.size() == kMaxLearningEvents) {
    events_.erase(events_.begin());  // 16 kB moved, once per event beyond the bound
    ++stats_.events_dropped;
  }
  events_.push_back({t, event});
}

std::unique_ptr<Learner> SessionLearning::make_learner(const Theta& theta) const {
  FeedforwardParams ff = feedforward_params_;
  ff.theta = theta;
  return std::make_unique<Learner>(learning_params_, feedback_params_, ff, sample_time_, &nominal_);
}

bool SessionLearning::hold() {
  if (!learner_ || held_) return false;
  learner_->freeze(LearnerEvent::kFrozenExternal);
  add_event(last_time_, LearnerEvent::kFrozenExternal);
  last_event_ = LearnerEvent::kFrozenExternal;
  held_ = true;
  published_ = learner_->theta();
  ++stats_.publications;
  return true;
}

bool SessionLearning::release_hold() {
  if (!learner_ || !held_) return false;
  held_ = false;
  if (!frozen_external_) {
    learner_->unfreeze();
    learner_->restart_window();
  }
  return true;
}

void SessionLearning::replace_learner(std::unique_ptr<Learner> learner) {
  if (!learner_ || !learner) return;
  learner_ = std::move(learner);
  learner_->restart_window();
  if (frozen_external_) learner_->freeze(LearnerEvent::kFrozenExternal);
  held_ = false;
  published_ = learner_->theta();
  ++handover_;  // the loop ramps to it (docs/learning.md, "Bumpless θ changes")
  ++stats_.publications;
}

SessionLearning::~SessionLearning() = default;

const Theta& SessionLearning::learner_theta() const {
  return learner_ ? learner_->theta() : published_;
}

LearnerStatus SessionLearning::learner_status() const {
  return learner_ ? learner_->status() : LearnerStatus{};
}

void SessionLearning::record_event(double t, LearnerEvent event) {
  if (event != last_event_ && event != LearnerEvent::kNone) add_event(t, event);
  last_event_ = event;
}

void SessionLearning::freeze_external() {
  if (!learner_ || frozen_external_) return;
  learner_->freeze(LearnerEvent::kFrozenExternal);
  // Recorded whatever the previous event was: every external freeze is an edge.
  add_event(last_time_, LearnerEvent::kFrozenExternal);
  last_event_ = LearnerEvent::kFrozenExternal;
  frozen_external_ = true;
  ++stats_.freezes_external;
}

void SessionLearning::resume() {
  if (!learner_ || !frozen_external_) return;
  if (held_) {  // the operator's hold outlives the safe state
    frozen_external_ = false;
    return;
  }
  learner_->unfreeze();
  learner_->restart_window();
  frozen_external_ = false;
}

bool SessionLearning::consume(const RtSample& sample, double metric_error) {
  const bool lost = sample.push_sequence != expected_sequence_;
  if (lost) {
    // Samples expected_sequence_ .. push_sequence − 1 never arrived: restart the window
    // cleanly instead of learning across the gap.
    ++stats_.gaps;
    stats_.lost_samples += sample.push_sequence - expected_sequence_;
    if (learner_) learner_->restart_window();
  }
  expected_sequence_ = sample.push_sequence + 1;
  if (!lost && previous_cycle_ >= 0 && sample.cycle != previous_cycle_ + 1) {
    // Nothing lost, but cycles the loop did not close (missed encoder frames, a safe state that
    // cleared in between): beyond max_cycle_gap_ the samples are too far from contiguous for
    // the receding-horizon window to span them. Cycles it closed but did not hand over (a
    // stop's deceleration) restart it however few they were: the set-point moved in them.
    ++stats_.cycle_gaps;
    if (learner_ && (sample.after_gap || sample.cycle - previous_cycle_ - 1 > max_cycle_gap_)) {
      learner_->restart_window();
    }
  }
  previous_cycle_ = sample.cycle;
  ++stats_.samples;
  last_time_ = sample.time;
  applied_ = sample.learning.theta_applied;

  if (sample.move_index >= 0) {
    const auto& m = schedule_.moves()[static_cast<std::size_t>(sample.move_index)];
    metrics_.add(sample.time, sample.move_index, sample.learning.moving, m.start_time,
                 m.start_time + m.move.duration(), m.move.distance(), metric_error);
  }
  if (!learner_) return false;
  learner_->step(sample.learning);
  const LearnerEvent event = learner_->status().last_event;
  // The watchdog restored the last good θ: a jump the loop ramps in, not a step.
  if (event == LearnerEvent::kFrozenDivergence && last_event_ != event) ++handover_;
  record_event(sample.time, event);
  if (static_cast<std::int64_t>(stats_.samples) % publish_every_ != 0) return false;
  published_ = learner_->theta();
  ++stats_.publications;
  return true;
}

ServoSession::ServoSession(const ControllerConfig& config, const ProfileSpec& profile,
                           const SessionOptions& options)
    : schedule_(profile, config.trajectory),
      nominal_(options.nominal_profile != nullptr && !options.has_profile
                   ? std::optional<SetpointSchedule>(std::in_place, *options.nominal_profile,
                                                     config.trajectory)
                   : std::nullopt),
      plan_(session_plan(config, options)),
      loop_(config, schedule_, plan_.theta_initial,
            session_machine_settings(config, schedule_, options), plan_.handover_cycles),
      learning_(config, schedule_, plan_, nominal_ ? &*nominal_ : nullptr) {}

}  // namespace stagectl
