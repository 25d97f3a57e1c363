// The learner: regressors → estimator → adaptation, with gating, trust region and the
// divergence watchdog. Derivation and conventions: docs/learning.md.
#include "stagectl/learning/learner.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "stagectl/learning/adaptation.hpp"
#include "stagectl/learning/estimator.hpp"
#include "stagectl/learning/learning_schema.hpp"
#include "stagectl/learning/regressor.hpp"
#include "stagectl/schema/check.hpp"

namespace stagectl {

// Every basis can be learned at once: the packed estimators hold up to θ's capacity.
static_assert(kMaxLearned >= static_cast<int>(kMaxBases));

namespace {

std::string field(const char* name, std::size_t basis) {
  return std::string("learning.") + name + "." + std::string(kBasisNames[basis]);
}

std::string num(double x) {
  std::ostringstream os;
  os.precision(6);
  os << x;
  return os.str();
}

std::vector<std::size_t> learned_bases(const LearningParams& p) {
  std::vector<std::size_t> out;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (p.learn[i]) out.push_back(i);
  }
  return out;
}

AdaptationSystem integrator(double rate) {
  AdaptationSystem s;
  s.A = Eigen::MatrixXd::Zero(1, 1);
  s.B = Eigen::MatrixXd::Constant(1, 1, rate);
  s.C = Eigen::MatrixXd::Constant(1, 1, 1.0);
  return s;
}

bool trust_bounded(const LearningParams& p, std::size_t i) {
  return !(p.theta_min[i] == 0.0 && p.theta_max[i] == 0.0);
}

RegressorModel build_model(const LearningParams& params, const FeedbackParams& feedback,
                           const FeedforwardParams& feedforward) {
  FeedbackParams fb = feedback;
  if (params.model.pid) fb.pid = *params.model.pid;
  if (params.model.lowpass) fb.lowpass = *params.model.lowpass;
  RegressorModel model = resolve_regressor_model(params.model.mass.value_or(feedforward.mass),
                                                 params.model.damping.value_or(feedforward.damping),
                                                 fb, params.model.include_notches);
  model.feedforward = feedforward;
  return model;
}

std::size_t window_samples(const LearningParams& params, double sample_time) {
  if (!(std::isfinite(sample_time) && sample_time > 0.0)) {
    throw std::invalid_argument("learning: the loop sample time must be finite and > 0");
  }
  // The loader's rule (learning_schema.hpp), for a learner built without the loader.
  const HorizonCheck check = check_horizon(params.horizon, 1.0 / sample_time);
  if (!check.error.empty()) throw std::invalid_argument("learning.horizon " + check.error);
  return static_cast<std::size_t>(std::round(params.horizon / sample_time));
}

std::uint64_t holdoff_samples(double spectral_radius, std::size_t window, double sample_time) {
  // Samples for the slowest model-loop mode to decay by 1e-6, at least one horizon, at most
  // 2 s.
  double n = static_cast<double>(window);
  if (spectral_radius > 0.0 && spectral_radius < 1.0) {
    n = std::max(n, std::ceil(std::log(1e-6) / std::log(spectral_radius)));
  }
  n = std::min(n, std::round(2.0 / sample_time));
  return static_cast<std::uint64_t>(std::max(n, 1.0));
}

// Mean φφᵀ over the excited samples of a nominal run → C = mean⁻¹ on the learned subspace.
std::vector<double> gain_from_samples(const LearningParams& params, const FeedbackParams& feedback,
                                      const FeedforwardParams& feedforward, double sample_time,
                                      const std::vector<LearningSample>& nominal) {
  const std::vector<std::size_t> learned = learned_bases(params);
  const int k = static_cast<int>(learned.size());
  if (k == 0) throw std::invalid_argument("learning.parameters: nothing to learn");
  const std::size_t N = window_samples(params, sample_time);
  RegressorBank bank(build_model(params, feedback, feedforward), params.learn, params.instruments,
                     sample_time);
  PackedMatrix sum = PackedMatrix::Zero();
  std::uint64_t count = 0;
  std::uint64_t since_moving = std::numeric_limits<std::uint64_t>::max() / 2;
  for (const LearningSample& s : nominal) {
    const auto& phi = bank.noalloc_step(s.reference);
    since_moving = s.moving ? 0 : since_moving + 1;
    if (since_moving >= N) continue;  // the same gate as the learner
    PackedVector p = PackedVector::Zero();
    for (int a = 0; a < k; ++a) p(a) = phi[learned[static_cast<std::size_t>(a)]];
    sum += p * p.transpose();
    ++count;
  }
  if (count == 0) {
    throw std::invalid_argument(
        "learning: the nominal profile never moves, so it cannot set the lowpass gain C; "
        "give learning.lowpass_gain or a profile with moves");
  }
  const PackedMatrix mean = sum / static_cast<double>(count);
  for (int a = 0; a < k; ++a) {
    if (!(std::isfinite(mean(a, a)) && mean(a, a) > 0.0)) {
      throw std::invalid_argument("learning: the nominal profile does not excite " +
                                  std::string(kBasisNames[learned[static_cast<std::size_t>(a)]]) +
                                  "; the default lowpass gain C is undefined");
    }
  }
  // Invert in normalised coordinates (scale-free conditioning check).
  PackedVector d = PackedVector::Zero();
  for (int a = 0; a < k; ++a) d(a) = 1.0 / std::sqrt(mean(a, a));
  PackedMatrix Rn = PackedMatrix::Zero();
  for (int a = 0; a < k; ++a) {
    for (int b = 0; b < k; ++b) Rn(a, b) = mean(a, b) * d(a) * d(b);
  }
  PackedVector lambda;
  PackedMatrix V;
  if (!jacobi_eigen(Rn, k, lambda, V)) {
    throw std::invalid_argument("learning: the nominal excitation matrix is not finite");
  }
  const double lmax = lambda.head(k).maxCoeff();
  const double lmin = lambda.head(k).minCoeff();
  if (!(lmin >= params.collinearity_tolerance * lmax && lmin > 0.0)) {
    throw std::invalid_argument(
        "learning: the nominal profile excites the learned parameters collinearly (normalised "
        "eigenvalue ratio " +
        num(lmin / lmax) + " < collinearity_tolerance " + num(params.collinearity_tolerance) +
        "): the default lowpass gain C = (mean φφᵀ)⁻¹ is singular; give learning.lowpass_gain "
        "or learn fewer parameters");
  }
  std::vector<double> out(static_cast<std::size_t>(k * k), 0.0);
  for (int a = 0; a < k; ++a) {
    for (int b = 0; b < k; ++b) {
      double c = 0.0;
      for (int j = 0; j < k; ++j) c += V(a, j) * V(b, j) / lambda(j);
      out[static_cast<std::size_t>(a * k + b)] = d(a) * c * d(b);
    }
  }
  return out;
}

}  // namespace

std::optional<Basis> basis_from_name(std::string_view name) {
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (kBasisNames[i] == name) return static_cast<Basis>(i);
  }
  return std::nullopt;
}

double adaptation_rate_limit(const LearningParams& p) {
  return p.time_scale_ratio / p.horizon;
}

double default_handover_s(const LearningParams& p) {
  // The adaptation moves θ from a mismatch Δθ at most at ω|Δθ| (dθ/dt = −ω_F (θ − θ*)); a
  // linear ramp over 1/ω is no faster, so the loop sees it as quasi-static as it sees the
  // learning itself (time-scale separation, van Keulen et al., section 3.4). The slowest
  // adaptation sets it, so that no parameter ramps faster than its own adaptation would.
  double slowest = 0.0;
  for (std::size_t i : learned_bases(p)) {
    const double rate = p.adaptation_system
                            ? adaptation_bandwidth((*p.adaptation_system)[i], 1e3 / p.horizon)
                            : p.adaptation_rate[i];
    if (std::isfinite(rate) && rate > 0.0) slowest = std::max(slowest, 1.0 / rate);
  }
  return slowest;
}

double handover_s(const LearningParams& p) {
  return p.handover_s.value_or(default_handover_s(p));
}

std::string time_scale_text(const LearningParams& p) {
  const double omega_t = 1.0 / p.horizon;
  return "omega_T = 1/horizon = " + schema::approx(omega_t) +
         " rad/s and time_scale_ratio = " + schema::num(p.time_scale_ratio) +
         " allow at most ratio * omega_T = " + schema::approx(adaptation_rate_limit(p)) + " rad/s";
}

std::optional<std::string> adaptation_rate_problem(double rate, const LearningParams& p) {
  if (!(std::isfinite(rate) && rate > 0.0)) {
    return "must be a finite number > 0 (got " + schema::num(rate) + ")";
  }
  if (rate <= adaptation_rate_limit(p)) return std::nullopt;
  return "violates time-scale separation: omega_F = " + schema::num(rate) + " rad/s, but " +
         time_scale_text(p) +
         "; adaptation must be slower than estimation (lower adaptation_rate, shorten horizon "
         "or raise time_scale_ratio)";
}

std::optional<AdaptationSystemProblem> adaptation_system_problem(const AdaptationSystem& s,
                                                                 const LearningParams& p) {
  using Kind = AdaptationSystemProblem::Kind;
  const Eigen::Index n = s.A.rows();
  if (n < 1 || n > 8 || s.A.cols() != n || s.B.rows() != n || s.B.cols() != 1 || s.C.rows() != 1 ||
      s.C.cols() != n) {
    return AdaptationSystemProblem{
        Kind::kShape, "A must be n×n (1 <= n <= 8), B n×1 and C 1×n; got A " +
                          std::to_string(s.A.rows()) + "×" + std::to_string(s.A.cols()) + ", B " +
                          std::to_string(s.B.rows()) + "×" + std::to_string(s.B.cols()) + ", C " +
                          std::to_string(s.C.rows()) + "×" + std::to_string(s.C.cols())};
  }
  if (!(s.A.allFinite() && s.B.allFinite() && s.C.allFinite())) {
    return AdaptationSystemProblem{Kind::kNonFinite, "non-finite entry"};
  }
  const double limit = adaptation_rate_limit(p);
  const double fastest = adaptation_max_eigenvalue(s);
  if (!(fastest <= limit)) {
    return AdaptationSystemProblem{
        Kind::kFastPole, "violates time-scale separation: its fastest pole has |lambda| = " +
                             schema::approx(fastest) + " rad/s, but " + time_scale_text(p) +
                             "; adaptation must be slower than estimation"};
  }
  // Quasi-static learning loop (estimator ≈ θ − θ*): ẋ = (A − B C) x + ..., must be Hurwitz,
  // or θ runs away from θ*.
  Eigen::EigenSolver<Eigen::MatrixXd> es(s.A - s.B * s.C, false);
  const double re = es.eigenvalues().real().maxCoeff();
  if (!(re < 0.0)) {
    return AdaptationSystemProblem{
        Kind::kNotHurwitz,
        "the learning loop A - B C must be Hurwitz (every eigenvalue with real part < 0) or "
        "theta would not converge to theta*, but it has an eigenvalue with real part " +
            schema::approx(re) +
            " (sign convention: x' = A x - B theta~, theta = theta0 + C x; docs/learning.md)"};
  }
  const double bw = adaptation_bandwidth(s, 1e3 / p.horizon);
  if (!(bw <= limit)) {
    return AdaptationSystemProblem{
        Kind::kBandwidth, "the bandwidth of F(s) = -C (sI - A)^-1 B (|F(jw)| = 1 at " +
                              schema::approx(bw) +
                              " rad/s) violates time-scale separation: " + time_scale_text(p)};
  }
  return std::nullopt;
}

std::optional<std::string> lowpass_gain_problem(const std::vector<double>& gain, std::size_t k) {
  const auto n = static_cast<Eigen::Index>(k);
  if (gain.size() != k * k) {
    return "must have k×k = " + std::to_string(k * k) +
           " entries for the k = " + std::to_string(k) + " learned parameters, got " +
           std::to_string(gain.size());
  }
  if (k == 0) return std::nullopt;
  Eigen::MatrixXd C(n, n);
  for (Eigen::Index a = 0; a < n; ++a) {
    for (Eigen::Index b = 0; b < n; ++b) C(a, b) = gain[static_cast<std::size_t>(a * n + b)];
  }
  if (!C.allFinite()) return "has a non-finite entry";
  const Eigen::VectorXd sv = Eigen::JacobiSVD<Eigen::MatrixXd>(C).singularValues();
  // Inverting C with a condition number beyond 1e12 loses all but ~4 significant digits of the
  // estimate in double precision; treat that as singular.
  if (!(sv(n - 1) > 1e-12 * sv(0))) {
    return "is singular (singular values from " + schema::approx(sv(0)) + " down to " +
           schema::approx(sv(n - 1)) +
           "): it must be invertible so every learned direction is updated; the lowpass "
           "estimator inverts C";
  }
  return std::nullopt;
}

void validate_learning_params(const LearningParams& p) {
  auto fail = [](const std::string& m) { throw std::invalid_argument(m); };
  // Every field against its documented range (learning_schema.hpp), as the loader checks it.
  schema::check_fields(p, "", "learning");
  const std::vector<std::size_t> learned = learned_bases(p);
  if (p.enabled && learned.empty()) {
    fail("learning.parameters is empty while learning.enabled is true");
  }
  for (std::size_t i : learned) {
    const double iv = p.instruments[i];
    if (!(std::isfinite(iv) && iv != 0.0)) {
      fail(field("instruments", i) + " must be finite and non-zero, got " + num(iv));
    }
    const double lo = p.theta_min[i];
    const double hi = p.theta_max[i];
    if (!(std::isfinite(lo) && std::isfinite(hi))) {
      fail("learning trust region for " + std::string(kBasisNames[i]) + " must be finite");
    }
    if (trust_bounded(p, i) && !(lo < hi)) {
      fail("learning trust region for " + std::string(kBasisNames[i]) + ": theta_min (" + num(lo) +
           ") must be < theta_max (" + num(hi) + ")");
    }
    if (p.adaptation_system) {
      if (const auto problem = adaptation_system_problem((*p.adaptation_system)[i], p)) {
        fail(field("adaptation_system", i) + ": " + problem->message);
      }
    } else if (const auto problem = adaptation_rate_problem(p.adaptation_rate[i], p)) {
      fail(field("adaptation_rate", i) + ": " + *problem);
    }
  }
  if (!p.lowpass_gain.empty()) {
    if (const auto problem = lowpass_gain_problem(p.lowpass_gain, learned.size())) {
      fail("learning.lowpass_gain " + *problem);
    }
  }
}

std::vector<double> nominal_lowpass_gain(const LearningParams& params,
                                         const FeedbackParams& feedback,
                                         const FeedforwardParams& feedforward, double sample_time,
                                         const std::vector<LearningSample>& nominal) {
  return gain_from_samples(params, feedback, feedforward, sample_time, nominal);
}

std::vector<double> nominal_lowpass_gain(const LearningParams& params,
                                         const FeedbackParams& feedback,
                                         const FeedforwardParams& feedforward, double sample_time,
                                         const SetpointSchedule& nominal) {
  const std::size_t N = window_samples(params, sample_time);
  RegressorBank bank(build_model(params, feedback, feedforward), params.learn, params.instruments,
                     sample_time);
  const std::uint64_t tail = holdoff_samples(bank.spectral_radius(), N, sample_time);
  const auto total = static_cast<std::uint64_t>(std::ceil(nominal.duration() / sample_time)) + tail;
  std::vector<LearningSample> samples;
  samples.reserve(static_cast<std::size_t>(total));
  const double advance = feedforward.time_advance_samples;
  for (std::uint64_t k = 0; k < total; ++k) {
    const double t = static_cast<double>(k) * sample_time;
    LearningSample s;
    s.reference = nominal.sample(t + advance * sample_time);
    s.moving = nominal.moving_at(t) || nominal.moving_at(t + advance * sample_time);
    samples.push_back(s);
  }
  return gain_from_samples(params, feedback, feedforward, sample_time, samples);
}

class LearnerImpl {
 public:
  LearnerImpl(const LearningParams& params, const FeedbackParams& feedback,
              const FeedforwardParams& feedforward, double sample_time,
              const SetpointSchedule* nominal)
      : p_(params), ts_(sample_time) {
    validate_learning_params(params);
    learned_ = learned_bases(params);
    k_ = static_cast<int>(learned_.size());
    N_ = window_samples(params, sample_time);
    bank_ = RegressorBank(build_model(params, feedback, feedforward), params.learn,
                          params.instruments, sample_time);
    holdoff_ = holdoff_samples(bank_.spectral_radius(), N_, sample_time);
    // The residual floor's time constant: θ moves no faster than time_scale_ratio · ω_T.
    noise_alpha_ = std::min(1.0, sample_time * params.time_scale_ratio / params.horizon);
    // The window Gram's mean follows the excitation time_scale_ratio times slower than the
    // slowest adaptation moves θ (its time constant 1/ω_F, default_handover_s).
    const double adaptation_time = default_handover_s(params);
    // ... and averages 1/ω_F of updating windows before it is used, at most the restart's
    // hold-off (at most 2 s: a very slow adaptation would otherwise never start).
    gram_warm_ = std::max<std::uint64_t>(
        N_, std::min<std::uint64_t>(
                holdoff_, static_cast<std::uint64_t>(std::llround(adaptation_time / sample_time))));
    gram_alpha_ = adaptation_time > 0.0
                      ? std::min(1.0, sample_time * params.time_scale_ratio / adaptation_time)
                      : 1.0;
    max_block_ = static_cast<std::uint64_t>(
        std::max(1.0, std::round(params.divergence_block_s / sample_time)));
    theta_ = feedforward.theta;
    for (std::size_t i : learned_) {
      if (!std::isfinite(theta_[i])) {
        throw std::invalid_argument("feedforward.theta." + std::string(kBasisNames[i]) +
                                    " must be finite");
      }
      if (trust_bounded(p_, i) && (theta_[i] < p_.theta_min[i] || theta_[i] > p_.theta_max[i])) {
        throw std::invalid_argument("feedforward.theta." + std::string(kBasisNames[i]) + " = " +
                                    num(theta_[i]) + " lies outside the learning trust region [" +
                                    num(p_.theta_min[i]) + ", " + num(p_.theta_max[i]) + "]");
      }
      const AdaptationSystem sys =
          p_.adaptation_system ? (*p_.adaptation_system)[i] : integrator(p_.adaptation_rate[i]);
      adapt_[i] = Adaptation(sys, theta_[i], sample_time);
    }
    theta_good_ = theta_;
    if (k_ == 0) return;
    if (p_.estimator == EstimatorKind::kWindow) {
      window_ = WindowEstimator(k_, N_);
    } else {
      std::vector<double> gain = p_.lowpass_gain;
      if (gain.empty()) {
        if (nominal == nullptr) {
          throw std::invalid_argument(
              "learning.estimator lowpass needs learning.lowpass_gain or a nominal profile to "
              "derive the gain C from");
        }
        gain = nominal_lowpass_gain(p_, feedback, feedforward, sample_time, *nominal);
      }
      gain_ = gain;
      PackedMatrix C = PackedMatrix::Zero();
      for (int a = 0; a < k_; ++a) {
        for (int b = 0; b < k_; ++b) C(a, b) = gain[static_cast<std::size_t>(a * k_ + b)];
      }
      lowpass_ = LowpassEstimator(k_, C, p_.horizon, sample_time);
    }
  }

  void step(const LearningSample& s) {
    ++status_.samples;
    if (k_ == 0) return;
    const SetpointSample& r = s.reference;
    if (!(std::isfinite(r.velocity) && std::isfinite(r.acceleration) && std::isfinite(r.jerk) &&
          std::isfinite(r.snap) && std::isfinite(s.error))) {
      numeric_failure();
      return;
    }
    const auto& phi_full = bank_.noalloc_step(r);
    PackedVector phi = PackedVector::Zero();
    for (int a = 0; a < k_; ++a) phi(a) = phi_full[learned_[static_cast<std::size_t>(a)]];
    if (!phi.allFinite()) {
      numeric_failure();
      return;
    }
    since_moving_ = s.moving ? 0 : std::min<std::uint64_t>(since_moving_ + 1, kNever);
    bool excited = since_moving_ < N_;
    const double error =
        s.in_handover ? s.error + applied_theta_error(phi, s.theta_applied) : s.error;
    excited_run_ = excited ? std::min<std::uint64_t>(excited_run_ + 1, N_) : 0;
    estimate_.fill(0.0);
    if (status_.holdoff_remaining > 0) {
      // After a gap the model loops are out of step with the real loop until their
      // transient has decayed: learn nothing, keep the window empty.
      --status_.holdoff_remaining;
      ++status_.gated_samples;
      return;
    }
    if (status_.frozen) return;  // the model loops keep running, in step with the loop

    PackedVector delta = PackedVector::Zero();
    bool updated = false;
    if (p_.estimator == EstimatorKind::kWindow) {
      window_.noalloc_push(phi, error);
      if (!window_.sums_finite()) {
        numeric_failure();
        return;
      }
      if (excited && window_.size() >= N_) {
        const GatedSolve sol = solve_window();
        if (!sol.finite) {
          numeric_failure();
          return;
        }
        if (sol.rank > 0) {
          if (!average_window_gram()) {
            numeric_failure();
            return;
          }
          updated = estimator_warm();
          if (updated) delta = averaged_estimate(sol);
        }
      }
    } else if (excited) {
      lowpass_.noalloc_push(phi, error);
      delta = lowpass_.state();
      if (!delta.allFinite()) {
        numeric_failure();
        return;
      }
      updated = hold_unexcited_lowpass(delta);
    } else {
      note_rest_error(s.error);
    }
    if (updated) {
      ++status_.updates;
    } else {
      ++status_.gated_samples;
    }
    for (int a = 0; a < k_; ++a) {
      const std::size_t i = learned_[static_cast<std::size_t>(a)];
      double d = delta(a);
      if (p_.estimate_limit > 0.0) d = std::clamp(d, -p_.estimate_limit, p_.estimate_limit);
      estimate_[i] = p_.instruments[i] * d;  // θ̃ = θ^IV θ^δ
    }

    watchdog(phi, error, excited);
    if (status_.frozen) return;

    for (std::size_t i : learned_) {
      Adaptation& ad = adapt_[i];
      const double input = sign_ * estimate_[i];
      if (trust_bounded(p_, i)) {
        // Anti-windup: the state is reset onto the bound, so θ leaves the bound as soon as
        // the estimate points back inside.
        const double next = ad.noalloc_step(input);
        theta_[i] = std::clamp(next, p_.theta_min[i], p_.theta_max[i]);
        if (theta_[i] != next) ad.set_output(theta_[i]);
      } else {
        theta_[i] = ad.noalloc_step(input);
      }
    }
  }

  // The error this sample would have had with the learner's θ in place of the one the loop
  // applied: by docs/learning.md (1), e ≈ Σ φᵢ (θᵢ − θᵢ*)/θᵢ^IV, so the difference is
  // Σ φᵢ (θᵢ − θᵢ,applied)/θᵢ^IV. Added while the loop ramps a handover in (docs/learning.md,
  // "Bumpless θ changes"): the estimator then estimates θ − θ* (the quantity the adaptation
  // integrates), where the adaptation would otherwise integrate the ramp's offset and pull θ
  // towards the θ being replaced. Outside a ramp the applied θ is the learner's of a
  // publication ago, the error is the papers' (van Keulen, Kleefstra, Beerens, eq. (13): the
  // error of the applied parameters), and the learner's results are those from before the ramp.
  double applied_theta_error(const PackedVector& phi, const Theta& applied) const {
    double extra = 0.0;
    for (int a = 0; a < k_; ++a) {
      const std::size_t i = learned_[static_cast<std::size_t>(a)];
      extra += phi(a) * (theta_[i] - applied[i]) / p_.instruments[i];
    }
    return extra;
  }

  // The window has seen one full horizon since it was cleared (construction, a restart): a
  // window holding fewer samples fits the few samples it has; at the start of a move those are
  // the first samples, where the error floor (not θ − θ*) dominates the tiny regressors, and
  // the estimate sits at its bound (docs/learning.md, "A resumed θ stays where it was"). Its
  // normalisation (R̄, 4.1 "The normalisation") counts too: a mean of a few windows of one
  // move's start would scale θ^δ by their excitation; it has averaged the adaptation's own time
  // scale 1/ω_F of updating windows (at most the restart hold-off) before the adaptation takes
  // its estimate. The low-pass filter needs no such hold: it starts from zero, so its cold
  // estimate leans towards no update, not towards the bound.
  bool estimator_warm() const { return window_.size() >= N_ && gram_count_ >= gram_warm_; }

  // The window's gated solve with the excitation rule (docs/learning.md, 4.2 "Excitation"):
  // the degrees of freedom are the window's excited samples only (standstill samples before a
  // move carry no information and would shrink σ̂), and the residual variance has a floor, the
  // running mean of σ̂² over full excited windows: a window of a few samples fits its few
  // samples exactly (σ̂ ≈ 0) and would otherwise claim any estimate. Records which parameters
  // were held. Real-time safe.
  GatedSolve solve_window() {
    const std::size_t samples = excited_samples();
    ExcitationRule rule;
    if (p_.significance > 0.0 && p_.estimate_limit > 0.0) {
      // Excited: an estimate at the bound would be significant, |limit| / se ≥ significance.
      rule.max_standard_error = p_.estimate_limit / p_.significance;
      // Before the first full window that excites something there is no floor: a shorter
      // window's own σ̂ is not trusted (a fit of a few samples is exact, σ̂ ≈ 0), and every
      // parameter is held until one horizon of excitation has been seen.
      rule.noise_variance = have_noise_variance_ ? noise_variance_
                            : samples < N_       ? std::numeric_limits<double>::infinity()
                                                 : 0.0;
    }
    const GatedSolve sol = gated_solve(
        window_.gram(), window_.moment(), k_, p_.collinearity_tolerance, p_.unexcited_ratio,
        window_.error_energy(), samples, p_.significance, rule, &eigen_warm_start_);
    if (!sol.finite) return sol;
    bool informative = false;
    for (int a = 0; a < k_; ++a)
      informative = informative || !sol.held[static_cast<std::size_t>(a)];
    // Only windows that excite some parameter set the floor: a window of constant velocity (all
    // regressors ≈ 0, the error too) fits nothing and would pull the floor towards 0, and the
    // first windows of the next acceleration would then look precise again.
    if (informative && samples == N_ && sol.residual_variance >= 0.0 &&
        std::isfinite(sol.residual_variance)) {
      // The floor follows θ no faster than θ can move: the time-scale bound ratio · ω_T.
      noise_variance_ =
          have_noise_variance_
              ? noise_variance_ + noise_alpha_ * (sol.residual_variance - noise_variance_)
              : sol.residual_variance;
      have_noise_variance_ = true;
      status_.noise_variance = noise_variance_;
    }
    ++status_.excited_samples;
    for (int a = 0; a < k_; ++a) {
      const std::size_t i = learned_[static_cast<std::size_t>(a)];
      const bool held = sol.held[static_cast<std::size_t>(a)];
      status_.held_now[i] = held;
      if (held) ++status_.held_samples[i];
    }
    return sol;
  }

  // The lowpass estimator's excitation rule (docs/learning.md, 4.3 "Excitation"): a parameter
  // the horizon does not resolve against the noise is held (δᵢ = 0, its θ kept); the others keep
  // their estimate. Inactive until the noise at rest has been measured (note_rest_error).
  // Returns whether any parameter learns. Real-time safe.
  bool hold_unexcited_lowpass(PackedVector& delta) {
    if (!have_rest_noise_ || !(p_.significance > 0.0 && p_.estimate_limit > 0.0)) return true;
    ExcitationRule rule;
    rule.max_standard_error = p_.estimate_limit / p_.significance;
    rule.noise_variance = rest_noise_;
    std::array<bool, kMaxLearned> held{};
    const int count =
        lowpass_.noalloc_held(rule, p_.collinearity_tolerance, p_.unexcited_ratio, held);
    ++status_.excited_samples;
    for (int a = 0; a < k_; ++a) {
      const std::size_t i = learned_[static_cast<std::size_t>(a)];
      const bool h = held[static_cast<std::size_t>(a)];
      status_.held_now[i] = h;
      if (h) {
        ++status_.held_samples[i];
        delta(a) = 0.0;
      }
    }
    return count < k_;
  }

  // σ² of the lowpass estimator's excitation rule: the error's mean square at rest, once the
  // loop's response to the last move has decayed as far as the model loops' (the restart
  // hold-off, at least one horizon): what is left is the measurement noise and the disturbances
  // no basis represents, which drive θ^δ during a move as well. The running mean follows the
  // residual floor's time constant (horizon/time_scale_ratio), a plain mean until it has that
  // many samples.
  void note_rest_error(double error) {
    if (p_.estimator != EstimatorKind::kLowpass || since_moving_ < holdoff_) return;
    ++rest_samples_;
    const double alpha = std::max(noise_alpha_, 1.0 / static_cast<double>(rest_samples_));
    rest_noise_ += alpha * (error * error - rest_noise_);
    have_rest_noise_ = rest_noise_ > 0.0;
    status_.noise_variance = rest_noise_;
  }

  // The window estimate's normalisation, averaged over the adaptation's time scale
  // (docs/learning.md, 4.1 "The normalisation"): the adaptation integrates θ^δ = R̄⁺ g_w, with
  // g_w = Σ_window φ e the window's own moment (van Keulen, Kleefstra, Beerens, eq. (15)) and
  // R̄ the running mean of the window's Gram R_w = Σ_window φ φᵀ, so that at the fixed point
  // Σ_t g_w = 0: the stationarity of the servo error's square integral, eq. (11) there (van
  // Keulen et al., eq. (24)), whatever the bases leave unmodelled. With each window's own
  // R_w⁺ instead, a window that barely excites a parameter (its regressor's tail at constant
  // velocity, a ripple basis over a fraction of its period) scales whatever unmodelled error
  // lies along it by 1/R_w and pulls θ as hard as a well-excited one. The mean is over the
  // windows that update (those the adaptation integrates, so that its gain is ω_F on average),
  // cumulative over the first 1/α of them, then exponential with time constant
  // (1/ω_F)/time_scale_ratio: quasi-static for the adaptation as the adaptation is for the
  // window. Its pseudo-inverse is
  // refreshed once a horizon (every solved sample within the first horizon), so the per-sample
  // cost is one k×k product. Real-time safe.
  bool average_window_gram() {
    const PackedMatrix R = window_.gram();
    ++gram_count_;
    const double w = std::max(gram_alpha_, 1.0 / static_cast<double>(gram_count_));
    for (int a = 0; a < k_; ++a) {
      for (int b = 0; b < k_; ++b) average_gram_(a, b) += w * (R(a, b) - average_gram_(a, b));
    }
    if (gram_count_ > N_ && gram_count_ % N_ != 0) return true;
    return gated_pseudo_inverse(average_gram_, k_, p_.collinearity_tolerance, p_.unexcited_ratio,
                                average_inverse_);
  }

  // θ^δ = R̄⁺ g_w over the parameters the window's gated solve did not hold (a held parameter
  // keeps its θ, as there). Real-time safe.
  PackedVector averaged_estimate(const GatedSolve& sol) const {
    const PackedVector g = window_.moment();
    PackedVector delta = PackedVector::Zero();
    for (int a = 0; a < k_; ++a) {
      if (sol.held[static_cast<std::size_t>(a)]) continue;
      for (int b = 0; b < k_; ++b) delta(a) += average_inverse_(a, b) * g(b);
    }
    return delta;
  }

  std::size_t excited_samples() const {
    return std::min<std::size_t>(window_.size(), static_cast<std::size_t>(excited_run_));
  }

  void watchdog(const PackedVector& phi, double error, bool excited) {
    if (excited) {
      if (block_len_ == 0) block_start_theta_ = theta_;
      block_R_ += phi * phi.transpose();
      block_g_ += phi * error;
      block_E_ += error * error;
      ++block_len_;
    }
    const bool end = block_len_ > 0 && (!excited || block_len_ >= max_block_);
    if (!end) return;
    const double tr = block_R_.trace();
    if (std::isfinite(tr) && tr > 0.0 && std::isfinite(block_E_)) {
      const double rho = block_E_ / tr;
      ++status_.blocks;
      status_.last_rho = rho;
      if (!have_best_ || rho < status_.best_rho) {
        status_.best_rho = rho;
        theta_good_ = block_start_theta_;
        have_best_ = true;
        bad_blocks_ = 0;
        last_block_distance_ = 0.0;
      } else {
        // Fraction of this block's error energy that θ having moved away from the last
        // good θ added: e ≈ Σ φᵢ (θᵢ − θᵢ*)/θᵢ^IV, so had θ stayed at θ_good the error would
        // have been e − Φ Δ′ with Δ′ᵢ = (θᵢ − θ_goodᵢ)/θᵢ^IV, and
        //   w = (‖e‖² − ‖e − Φ Δ′‖²)/‖e‖² = (2 Δ′ᵀ g − Δ′ᵀ R Δ′)/‖e‖².
        // w > 0 only when the movement made the error worse; convergence gives w < 0.
        PackedVector d = PackedVector::Zero();
        for (int a = 0; a < k_; ++a) {
          const std::size_t i = learned_[static_cast<std::size_t>(a)];
          d(a) = (theta_[i] - theta_good_[i]) / p_.instruments[i];
        }
        const double explained =
            block_E_ > 0.0 ? (2.0 * d.dot(block_g_) - d.dot(block_R_ * d)) / block_E_ : 0.0;
        // Divergence is sustained growth caused by θ: the error energy is far above the
        // best, the movement since the last good θ added most of it, and both the error and
        // the distance from the last good θ grew since the previous block. Bounded wander of
        // θ around θ* (the per-move optimum varies) fails the last two.
        const double distance = d.norm();
        const bool divergent = rho > p_.divergence_factor * status_.best_rho &&
                               explained > p_.divergence_explained && rho > last_block_rho_ &&
                               distance > last_block_distance_;
        bad_blocks_ = divergent ? bad_blocks_ + 1 : 0;
        last_block_distance_ = distance;
        if (bad_blocks_ >= p_.divergence_blocks) {
          for (std::size_t i : learned_) {
            theta_[i] = theta_good_[i];
            adapt_[i].set_output(theta_good_[i]);
          }
          ++status_.divergence_events;
          freeze(LearnerEvent::kFrozenDivergence);
        }
      }
      last_block_rho_ = rho;
    }
    block_R_.setZero();
    block_g_.setZero();
    block_E_ = 0.0;
    block_len_ = 0;
  }

  void numeric_failure() {
    // Keep the last good θ (θ is only ever written from finite values), report, and clear
    // every state a non-finite value may have reached.
    ++status_.numeric_events;
    freeze(LearnerEvent::kFrozenNumeric);
    bank_.reset();
    clear_estimators();
    average_gram_.setZero();
    average_inverse_.setZero();
    gram_count_ = 0;
    estimate_.fill(0.0);
  }

  void clear_estimators() {
    if (k_ == 0) return;
    if (p_.estimator == EstimatorKind::kWindow) {
      window_.reset();
      eigen_warm_start_.reset();
    } else {
      lowpass_.reset();
    }
    block_R_.setZero();
    block_g_.setZero();
    block_E_ = 0.0;
    block_len_ = 0;
    bad_blocks_ = 0;
  }

  void restart_window() {
    clear_estimators();
    status_.holdoff_remaining = holdoff_;
    ++status_.window_restarts;
    status_.last_event = LearnerEvent::kWindowRestarted;
  }

  void freeze(LearnerEvent reason) {
    if (!status_.frozen) {
      status_.frozen = true;
      status_.frozen_at_s = static_cast<double>(status_.samples) * ts_;
    }
    status_.last_event = reason;
  }

  void unfreeze() {
    if (!status_.frozen) return;
    status_.frozen = false;
    clear_estimators();
    status_.holdoff_remaining = holdoff_;
    have_best_ = false;
    status_.best_rho = 0.0;
    last_block_rho_ = 0.0;
    last_block_distance_ = 0.0;
  }

  static constexpr std::uint64_t kNever = std::numeric_limits<std::uint64_t>::max() / 2;

  LearningParams p_;
  double ts_;
  std::vector<std::size_t> learned_;
  int k_ = 0;
  std::size_t N_ = 1;
  RegressorBank bank_;
  WindowEstimator window_;
  EigenWarmStart eigen_warm_start_;  // the last window solve's eigenvectors, for the next
  LowpassEstimator lowpass_;
  std::vector<double> gain_;
  std::array<Adaptation, kBasisCount> adapt_{};
  Theta theta_{};
  Theta estimate_{};
  Theta theta_good_{};
  Theta block_start_theta_{};
  LearnerStatus status_{};
  std::uint64_t since_moving_ = kNever;
  std::uint64_t excited_run_ = 0;  // consecutive excited samples, at most one window
  double noise_variance_ = 0.0;
  bool have_noise_variance_ = false;
  double rest_noise_ = 0.0;  // lowpass: σ², the error's mean square at rest [m²]
  bool have_rest_noise_ = false;
  std::uint64_t rest_samples_ = 0;
  double noise_alpha_ = 0.0;
  PackedMatrix average_gram_ = PackedMatrix::Zero();     // R̄, the mean window Gram
  PackedMatrix average_inverse_ = PackedMatrix::Zero();  // its gated pseudo-inverse
  std::uint64_t gram_count_ = 0;                         // windows averaged into R̄
  double gram_alpha_ = 1.0;
  std::uint64_t gram_warm_ = 1;  // updating windows R̄ averages before it is used
  std::uint64_t holdoff_ = 1;
  std::uint64_t max_block_ = 1;
  PackedMatrix block_R_ = PackedMatrix::Zero();
  PackedVector block_g_ = PackedVector::Zero();
  double block_E_ = 0.0;
  std::uint64_t block_len_ = 0;
  bool have_best_ = false;
  double last_block_rho_ = 0.0;
  double last_block_distance_ = 0.0;
  int bad_blocks_ = 0;
  double sign_ = 1.0;
};

Learner::Learner(const LearningParams& params, const FeedbackParams& feedback,
                 const FeedforwardParams& feedforward, double sample_time,
                 const SetpointSchedule* nominal)
    : impl_(new LearnerImpl(params, feedback, feedforward, sample_time, nominal)) {}

Learner::~Learner() {
  delete impl_;
}
Learner::Learner(Learner&& other) noexcept : impl_(other.impl_) {
  other.impl_ = nullptr;
}
Learner& Learner::operator=(Learner&& other) noexcept {
  if (this != &other) {
    delete impl_;
    impl_ = other.impl_;
    other.impl_ = nullptr;
  }
  return *this;
}

void Learner::step(const LearningSample& sample) {
  impl_->step(sample);
}
const Theta& Learner::theta() const {
  return impl_->theta_;
}
const Theta& Learner::estimate() const {
  return impl_->estimate_;
}
const LearnerStatus& Learner::status() const {
  return impl_->status_;
}
void Learner::restart_window() {
  impl_->restart_window();
}
void Learner::freeze(LearnerEvent reason) {
  impl_->freeze(reason);
}
void Learner::unfreeze() {
  impl_->unfreeze();
}
BasisVector<double> Learner::regressors() const {
  return impl_->bank_.regressors();
}
const std::vector<std::size_t>& Learner::learned() const {
  return impl_->learned_;
}
double Learner::sample_time() const {
  return impl_->ts_;
}
std::uint64_t Learner::restart_holdoff_samples() const {
  return impl_->holdoff_;
}
void Learner::inject_adaptation_sign_fault_for_test() {
  impl_->sign_ = -1.0;
}

std::vector<std::size_t> held_throughout(const LearnerStatus& status,
                                         const BasisVector<bool>& learned) {
  std::vector<std::size_t> out;
  if (status.excited_samples == 0) return out;
  for (std::size_t i = 0; i < learned.size(); ++i) {
    if (learned[i] && status.held_samples[i] == status.excited_samples) out.push_back(i);
  }
  return out;
}

std::string_view learner_event_name(LearnerEvent event) {
  switch (event) {
    case LearnerEvent::kNone:
      return "none";
    case LearnerEvent::kFrozenDivergence:
      return "frozen_divergence";
    case LearnerEvent::kFrozenNumeric:
      return "frozen_numeric";
    case LearnerEvent::kFrozenExternal:
      return "frozen_external";
    case LearnerEvent::kWindowRestarted:
      return "window_restarted";
  }
  return "unknown";
}

}  // namespace stagectl
