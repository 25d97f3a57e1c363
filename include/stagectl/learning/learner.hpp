#pragma once
// Online feedforward-parameter learning: regressors from the set-point through a model of the
// controlled plant scaled by instrumental-variable parameters, receding-horizon least squares
// (or its low-pass approximation), and slow adaptation by time-scale separation.
// van Keulen et al., section 3; van Keulen, Kleefstra, Beerens, section III.
// Construction allocates; step() allocates nothing and never throws.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

enum class EstimatorKind { kWindow, kLowpass };

// Overrides of the model the regressors are built from (learning.model in YAML). Unset fields
// default to the feedforward's m̂, ζ̂ and the configured feedback.
struct LearningModelParams {
  std::optional<double> mass;
  std::optional<double> damping;
  std::optional<PidParams> pid;
  std::optional<LowpassParams> lowpass;
  bool include_notches = false;
};

// General linear adaptation per parameter, van Keulen et al., eqs. (33)-(35):
// ẋ = A x − B θ̃, θ = θ₀ + C x, with θ̃ = θ^IV θ^δ the estimated parameter error in the
// parameter's own units. The integrator of van Keulen, Kleefstra, Beerens, eq. (17) is
// A = 0, B = ω_F, C = 1.
struct AdaptationSystem {
  Eigen::MatrixXd A;
  Eigen::MatrixXd B;
  Eigen::MatrixXd C;
};

struct LearningParams {
  bool enabled = false;
  BasisVector<bool> learn{};  // which parameters learn
  EstimatorKind estimator = EstimatorKind::kWindow;
  double horizon = 0.01;                  // T [s], ω_T = 1/T
  BasisVector<double> adaptation_rate{};  // ω_F per parameter [rad/s]
  BasisVector<double> instruments{};      // θ^IV per parameter
  std::optional<std::array<AdaptationSystem, kBasisCount>> adaptation_system;
  double time_scale_ratio = 1.0 / 20.0;  // every adaptation rate ≤ ratio · ω_T
  // Trust region: θᵢ is clamped to [min, max].
  BasisVector<double> theta_min{};
  BasisVector<double> theta_max{};
  // lowpass estimator gain C (row-major k×k over the learned parameters); empty: derived.
  std::vector<double> lowpass_gain;
  LearningModelParams model;
  // Excitation gate: a direction whose normalised Gram eigenvalue is below this gets no update.
  double collinearity_tolerance = 1e-6;
  // Divergence watchdog: freeze when the normalised error grows by this factor while θ moves.
  double divergence_factor = 4.0;
  double publish_hz = 1000.0;
  // Commanded moves and profiles, and the holds between them, are learned from too (the
  // session's concern: the learner sees samples either way). On by default: a machine in
  // production learns from the moves it is told to make (docs/stops.md, "Learning";
  // docs/learning.md, "Learning from the production moves").
  bool from_commanded_motion = true;
  // θ changes the learner does not make by adaptation (a reset, a restore, the watchdog's
  // restore) ramp the applied θ over this time [s]; unset: default_handover_s.
  std::optional<double> handover_s;
  // --- Added by the learning layer (docs/learning.md); defaults need no YAML. ---
  // A learned parameter whose window regressor energy Σφᵢ² is below this fraction of the
  // largest learned one is unexcited in that window (φ are all in metres, IV-scaled).
  double unexcited_ratio = 1e-12;
  // Window estimator: an eigen-direction whose estimate is below this many standard errors
  // (from the window's own residual) gets no update; 0 disables (docs/learning.md, 4.2).
  double significance = 10.0;
  // Bound on each estimate |θᵢ^δ| = |θ̃ᵢ/θᵢ^IV| (0: none). The linear error model holds for
  // small |θ − θ*| and θ^IV is chosen larger than the expected mismatch (van Keulen et al.,
  // eq. (29)), so a window claiming |θ − θ*| ≫ |θ^IV| is outside the model; the bound also
  // caps the adaptation speed at ω_F·limit·|θ^IV|, keeping the time-scale separation.
  double estimate_limit = 1.0;
  // Watchdog: consecutive evaluation blocks that must all look divergent before freezing,
  // the fraction of the block's error energy that θ's movement since the last good θ must
  // have added, and the longest block [s] (a block is one excitation episode: a move plus
  // one horizon of tail).
  int divergence_blocks = 3;
  double divergence_explained = 0.5;
  double divergence_block_s = 0.25;
};

struct LearningSample {
  SetpointSample reference;  // the set-point the feedforward used (time-advanced)
  double error = 0.0;        // measured e = r − y
  Theta theta_applied{};     // θ the loop applied in this sample
  bool moving = false;       // the set-point is inside a move
  // The loop is ramping a handover in (docs/learning.md, "Bumpless θ changes"): θ_applied is
  // not the learner's θ of a publication ago but on its way from the θ being replaced.
  bool in_handover = false;
};

enum class LearnerEvent : std::uint8_t {
  kNone = 0,
  kFrozenDivergence,  // error grew while θ moved: last good θ restored
  kFrozenNumeric,     // non-finite sum or ill-conditioned window: last good θ kept
  kFrozenExternal,    // frozen by the caller (safety trip)
  kWindowRestarted,   // a gap in the samples: the window restarted cleanly
};

// Stable names of the events, as the JSON outputs of `stagectl sim` and `stagectld` report them.
std::string_view learner_event_name(LearnerEvent event);

struct LearnerStatus {
  bool frozen = false;
  LearnerEvent last_event = LearnerEvent::kNone;
  std::uint64_t samples = 0;
  std::uint64_t updates = 0;        // samples in which some direction was updated
  std::uint64_t gated_samples = 0;  // samples in which every direction was gated
  std::uint64_t window_restarts = 0;
  double frozen_at_s = -1.0;
  // --- Added by the learning layer. ---
  std::uint64_t divergence_events = 0;
  std::uint64_t numeric_events = 0;
  std::uint64_t blocks = 0;             // watchdog evaluation blocks completed
  double last_rho = 0.0;                // Σe²/Σ‖φ‖² of the last block (scale-free)
  double best_rho = 0.0;                // best block so far (0: none yet)
  std::uint64_t holdoff_remaining = 0;  // samples still gated after a restart
  // The excitation rule (docs/learning.md, 4.2 "Excitation"), window estimator: samples whose
  // window was excited and solved, and per basis the ones among them in which the parameter
  // was held (its θ kept: the window did not excite it against the noise), and whether it was
  // held in the last solved window.
  std::uint64_t excited_samples = 0;
  BasisVector<std::uint64_t> held_samples{};
  BasisVector<bool> held_now{};
  double noise_variance = 0.0;  // the residual-variance floor the rule uses [m²]
};

// The learned parameters the excitation rule held in every solved window (they never learned),
// in basis order; empty when no window was solved.
std::vector<std::size_t> held_throughout(const LearnerStatus& status,
                                         const BasisVector<bool>& learned);

class LearnerImpl;

class Learner {
 public:
  // nominal: the profile whose excitation sets the default low-pass gain C (may be null for
  // the window estimator). Throws std::invalid_argument with a clear message on bad input.
  Learner(const LearningParams& params, const FeedbackParams& feedback,
          const FeedforwardParams& feedforward, double sample_time,
          const SetpointSchedule* nominal = nullptr);
  ~Learner();
  Learner(Learner&&) noexcept;
  Learner& operator=(Learner&&) noexcept;

  void step(const LearningSample& sample);  // real-time safe: no allocation, no throw
  const Theta& theta() const;
  const Theta& estimate() const;  // θ̃ = θ^IV θ^δ, the current estimated parameter error
  const LearnerStatus& status() const;
  void restart_window();
  void freeze(LearnerEvent reason);
  void unfreeze();
  // Regressors φᵢ of the last sample (for traces and tests).
  BasisVector<double> regressors() const;

  // --- Added by the learning layer. ---
  // Learned bases in packed order (index into Theta).
  const std::vector<std::size_t>& learned() const;
  double sample_time() const;
  // Samples gated after restart_window(): the model loops' transient after a gap decays to
  // 1e-6 in this many samples (from the slowest model-loop pole), at least one horizon.
  std::uint64_t restart_holdoff_samples() const;
  // Fault injection for tests of the divergence watchdog only: negates the adaptation input
  // (d(θ − θ*)/dt = +ω_F (θ − θ*)), the sign error a copied paper convention can cause.
  void inject_adaptation_sign_fault_for_test();

 private:
  LearnerImpl* impl_;
};

// Validates learning parameters against the rules of docs/learning.md: every field against
// its documented range (learning_schema.hpp) and the rules below; throws
// std::invalid_argument naming the offending field. The loader runs the same rules and
// blames the key they concern.
void validate_learning_params(const LearningParams& params);

// Time-scale separation (van Keulen, Kleefstra, Beerens, section III-C; van Keulen et al.,
// section 3.4): every adaptation rate ω_F ≤ time_scale_ratio · ω_T, ω_T = 1/horizon.
double adaptation_rate_limit(const LearningParams& params);
// What is wrong with one learned parameter's adaptation rate (nullopt: nothing).
std::optional<std::string> adaptation_rate_problem(double rate, const LearningParams& params);
struct AdaptationSystemProblem {
  enum class Kind { kShape, kNonFinite, kFastPole, kNotHurwitz, kBandwidth };
  Kind kind;
  std::string message;
};
// An adaptation system must be n×n/n×1/1×n, finite, slow (|λ(A)| and the bandwidth of
// F(s) = −C (sI − A)⁻¹ B within the time-scale bound) and its learning loop A − B C Hurwitz.
std::optional<AdaptationSystemProblem> adaptation_system_problem(const AdaptationSystem& system,
                                                                 const LearningParams& params);
// The lowpass gain C (row-major k×k in basis order) must have k² finite entries and be
// invertible (smallest singular value > 1e-12 × largest).
std::optional<std::string> lowpass_gain_problem(const std::vector<double>& gain, std::size_t k);

// The handover's default [s]: 1/ω of the slowest learned adaptation (ω_F of an integrator, the
// bandwidth of F(s) for an adaptation system), so that a ramp moves θ no faster than the
// adaptation moves it from the same mismatch (docs/learning.md, "Bumpless θ changes"); 0 when
// nothing is learned (θ never changes).
double default_handover_s(const LearningParams& params);
// learning.handover_s, or its default.
double handover_s(const LearningParams& params);

// --- Added by the learning layer. ---
// The first four rows of the basis table by name; nullopt for another name.
std::optional<Basis> basis_from_name(std::string_view name);

// The default lowpass gain C = (mean of φ φᵀ over the excited samples of a nominal profile)⁻¹,
// row-major k×k over the learned parameters. nominal: the time-advanced set-point samples and
// moving flags (error and theta_applied ignored). Throws std::invalid_argument when the
// nominal profile does not excite every learned direction.
std::vector<double> nominal_lowpass_gain(const LearningParams& params,
                                         const FeedbackParams& feedback,
                                         const FeedforwardParams& feedforward, double sample_time,
                                         const std::vector<LearningSample>& nominal);
// The same over a schedule, sampled at t_k + time_advance_samples·Ts plus a tail of one
// restart hold-off after its end.
std::vector<double> nominal_lowpass_gain(const LearningParams& params,
                                         const FeedbackParams& feedback,
                                         const FeedforwardParams& feedforward, double sample_time,
                                         const SetpointSchedule& nominal);

}  // namespace stagectl
