#pragma once
// The servo session: what `stagectl sim` and `stagectld` both run, built from a
// ControllerConfig in one place (the set-point schedule, the servo controller, the learner, the
// θ publication schedule, the metrics and the learning-event log). It has two halves that share
// nothing mutable, so that each can run on its own thread:
//   - SessionLoop, the loop side (from_rt, stagectl/session/session_loop.hpp): the per-cycle
//     servo step with the θ it applies, and the numbered sample it hands to the learning side.
//     rt_* only: no allocation, no lock, no exception.
//   - SessionLearning, the learning side (from_non_rt): consumes the loop's samples in order,
//     steps the learner, decides when θ is published, records the error metrics and the
//     learning events. It allocates (one record per move, one per event).
// Handover: RtSample loop → learning side, θ learning side → loop. The daemon carries them
// through its SPSC ring and triple buffer (src/runtime), `stagectl sim` by direct calls in one
// thread (src/sim); a θ published after sample k is applied from the loop's next cycle on.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "stagectl/config/config.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/session/metrics.hpp"
#include "stagectl/session/session_loop.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

struct LearningEventRecord {
  double t = 0.0;  // [s]
  LearnerEvent event = LearnerEvent::kNone;
};

// Overrides of the configuration (`stagectl sim` options), and how long the run is.
struct SessionOptions {
  std::optional<bool> learning_enabled;  // default: learning.enabled
  std::optional<Theta> fixed_theta;  // θ for the loop instead of feedforward.theta; no learning
  // Profile cycles of a finite run: after cycle end_cycle − 1 of the profile the session stops
  // (controlled), holds, disables and finishes. 0: no end (hold after the profile until told).
  std::int64_t end_cycle = 0;
  // False: no profile; enabling holds where the stage is.
  bool has_profile = true;
  // Without a profile (has_profile false): the profile whose excitation sets the learner's
  // default lowpass gain C (learning.estimator lowpass without learning.lowpass_gain), though
  // it is not played; null: the played one. Read during construction only.
  const ProfileSpec* nominal_profile = nullptr;
};

// The machine's settings of a session: the configuration's (machine_settings_from_config,
// config/derived.hpp) from the schedule's start, with the run's options.
MachineSettings session_machine_settings(const ControllerConfig& config,
                                         const SetpointSchedule& schedule,
                                         const SessionOptions& options);

// What the configuration makes of a session.
struct SessionPlan {
  Theta theta_initial{};  // the loop's θ at k = 0, and the learner's starting point
  bool learning = false;
  // θ is published every round(loop.rate_hz / learning.publish_hz) samples (at least 1), after
  // the sample whose count is a multiple of it (docs/daemon.md, "publication").
  std::int64_t publish_every = 1;
  // Cycle gaps up to this many cycles (one horizon) are tolerated, longer ones restart the
  // learner's window: a few missing samples in a window of horizon/Ts perturb the least squares
  // negligibly, while a restart stops learning for the model loops' hold-off.
  std::int64_t max_cycle_gap = 1;
  // A handover ramps over this many cycles (learning.handover_s, at least 1: a step).
  std::int64_t handover_cycles = 1;
};
SessionPlan session_plan(const ControllerConfig& config, const SessionOptions& options = {});

// The learning side's counters, one line each: SessionLearningStats holds them and the JSON
// summaries use the names as keys ("learning" object).
#define STAGECTL_LEARNING_COUNTERS(X)                                                     \
  X(samples)          /* loop samples consumed */                                         \
  X(publications)     /* θ publications */                                               \
  X(gaps)             /* jumps in push_sequence: samples lost between the sides */        \
  X(lost_samples)     /* samples lost in them */                                          \
  X(cycle_gaps)       /* cycles the loop did not close between two consecutive samples */ \
  X(freezes_external) /* freezes because the loop entered the safe state */               \
  X(events_dropped)   /* learner events beyond the newest kMaxLearningEvents, oldest first */

// The learner's event list keeps the newest this many (16 B each, reserved at construction):
// a daemon that trips once a minute for months keeps the last few hours' events and a count of
// the rest (SessionLearningStats::events_dropped), not a list that grows with its age.
inline constexpr std::size_t kMaxLearningEvents = 1000;

struct SessionLearningStats {
#define STAGECTL_X(name) std::uint64_t name = 0;
  STAGECTL_LEARNING_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  // f(name, value) for every counter, in the order above.
  template <typename F>
  void visit(F&& f) const {
#define STAGECTL_X(name) f(#name, name);
    STAGECTL_LEARNING_COUNTERS(STAGECTL_X)
#undef STAGECTL_X
  }
};

class SessionLearning {
 public:
  // Builds the learner when plan.learning (starting from plan.theta_initial). Throws
  // std::invalid_argument on bad learning parameters.
  // nominal: the schedule the default lowpass gain C comes from (null: `schedule`); both must
  // outlive the session.
  SessionLearning(const ControllerConfig& config, const SetpointSchedule& schedule,
                  const SessionPlan& plan, const SetpointSchedule* nominal = nullptr);
  ~SessionLearning();
  SessionLearning(const SessionLearning&) = delete;
  SessionLearning& operator=(const SessionLearning&) = delete;

  // One loop sample, in production order. metric_error is the error the metrics record (the
  // simulator's true error, the daemon's measured one). True when θ is to be published now:
  // published() is then the new value.
  bool consume(const RtSample& sample, double metric_error);
  // The loop entered the safe state: freeze the learner (no sample follows, so the event is
  // recorded here at the last sample's time). resume(): learning continues on a fresh window.
  void freeze_external();
  void resume();
  bool frozen_external() const { return frozen_external_; }
  // An operator's freeze (the daemon's freeze-learning): the learner freezes and stays frozen,
  // through safe-state edges too, until replace_learner. The learner's θ is published at once
  // (published() is then the θ held). False when there is no learner or it is held already.
  bool hold();
  bool held() const { return held_; }
  // The operator's hold ends (the daemon's resume-learning): the learner goes on from the θ it
  // held, on a fresh window after the model loops' hold-off; it stays frozen while a safe state
  // is in force (and resumes with it). A freeze of the learner's own (divergence, numerics)
  // ends too: the operator decided. False when there is no learner or it was not held.
  bool release_hold();
  // A fresh learner starting from theta, built from this session's learning settings. Reads
  // only what the constructor fixed: any thread may call it while the learning thread runs.
  // Throws what Learner's constructor throws (θ outside the trust region, ...).
  std::unique_ptr<Learner> make_learner(const Theta& theta) const;
  // Replaces the learner (the daemon's reset-learning) with one from make_learner, which starts
  // on a fresh window after the model loops' hold-off (the set-point may be mid-move). Its θ
  // is published at once; a hold ends; a safe state in force freezes the new learner too.
  // Learning thread only. No-op without a learner (learning off).
  void replace_learner(std::unique_ptr<Learner> learner);

  const Learner* learner() const { return learner_.get(); }
  bool learning() const { return learner_ != nullptr; }
  // The last θ published (plan.theta_initial before the first publication), and with it its
  // handover number: what the loop is to follow (SessionLoop::rt_apply).
  const Theta& published() const { return published_; }
  ThetaTarget target() const { return ThetaTarget{published_, handover_}; }
  // The θ the loop applied in the last sample consumed (plan.theta_initial before the first):
  // the one to persist, which the loop has applied whatever handover is in progress.
  const Theta& applied() const { return applied_; }
  // The learner's current θ (published() without a learner).
  const Theta& learner_theta() const;
  LearnerStatus learner_status() const;
  const SessionLearningStats& stats() const { return stats_; }
  MetricsSummary metrics() const { return metrics_.summary(); }
  const std::vector<MoveRecord>& moves() const { return metrics_.moves(); }
  // Edges of LearnerStatus::last_event (a new event other than kNone) and external freezes;
  // the newest kMaxLearningEvents of them, oldest first.
  const std::vector<LearningEventRecord>& events() const { return events_; }
  // push_sequence + 1 of the last consumed sample.
  std::uint64_t consumed() const { return expected_sequence_; }

 private:
  void record_event(double t, LearnerEvent event);
  void add_event(double t, LearnerEvent event);

  const SetpointSchedule& schedule_;
  const SetpointSchedule& nominal_;  // make_learner's lowpass gain C
  // The learner's construction settings (make_learner); never changed after construction.
  LearningParams learning_params_;
  FeedbackParams feedback_params_;
  FeedforwardParams feedforward_params_;
  double sample_time_;
  std::unique_ptr<Learner> learner_;
  std::int64_t publish_every_;
  std::int64_t max_cycle_gap_;
  Theta published_{};
  Theta applied_{};
  std::uint64_t handover_ = 0;  // ThetaTarget::handover: one more per θ the adaptation did not make
  MetricsCollector metrics_;
  std::vector<LearningEventRecord> events_;
  SessionLearningStats stats_;
  LearnerEvent last_event_ = LearnerEvent::kNone;
  std::uint64_t expected_sequence_ = 0;
  std::int64_t previous_cycle_ = -1;
  double last_time_ = 0.0;
  bool frozen_external_ = false;
  bool held_ = false;
};

// Both halves over one schedule. Neither copyable nor movable (the halves refer to the
// schedule). loop() belongs to the loop thread, learning() to the learning thread.
class ServoSession {
 public:
  ServoSession(const ControllerConfig& config, const ProfileSpec& profile,
               const SessionOptions& options = {});
  ServoSession(const ServoSession&) = delete;
  ServoSession& operator=(const ServoSession&) = delete;

  const SetpointSchedule& schedule() const { return schedule_; }
  const SessionPlan& plan() const { return plan_; }
  SessionLoop& loop() { return loop_; }
  SessionLearning& learning() { return learning_; }
  const SessionLearning& learning() const { return learning_; }

 private:
  SetpointSchedule schedule_;
  std::optional<SetpointSchedule> nominal_;  // SessionOptions::nominal_profile's
  SessionPlan plan_;
  SessionLoop loop_;
  SessionLearning learning_;
};

}  // namespace stagectl
