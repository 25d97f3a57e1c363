// Tests of the learning layer (docs/learning.md): regressor sign and scale, the window
// estimator against batch least squares, excitation gating, numeric robustness, the lowpass
// estimator, the adaptation rate, validation, the correlated acceleration/snap pair and the
// divergence watchdog. The closed loops here are built from public pieces: an exact ZOH rigid
// body (written out independently below), the FeedbackController, the feedforward and a
// smooth synthetic set-point with analytic derivatives.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <vector>

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/learning/adaptation.hpp"
#include "stagectl/learning/estimator.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/learning/regressor.hpp"

namespace stagectl {
namespace {

constexpr double kTs = 1e-4;
constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);
constexpr std::size_t kD = static_cast<std::size_t>(Basis::kSnap);
constexpr std::size_t kV = static_cast<std::size_t>(Basis::kVelocity);

// Rest-to-rest polynomial move s(τ) = τ⁵(126 − 420τ + 540τ² − 315τ³ + 70τ⁴), τ = t/T_m:
// the degree-9 polynomial with velocity, acceleration, jerk and snap zero at both ends.
struct PolyMove {
  double start_time, start, distance, duration;
  SetpointSample at(double t) const {
    static const double c[10] = {0, 0, 0, 0, 0, 126, -420, 540, -315, 70};
    SetpointSample s;
    const double tau = std::clamp((t - start_time) / duration, 0.0, 1.0);
    double d[5] = {0, 0, 0, 0, 0};
    for (int n = 0; n < 5; ++n) {
      // n-th derivative of the polynomial in τ.
      for (int p = n; p < 10; ++p) {
        double f = c[p];
        for (int q = 0; q < n; ++q) f *= static_cast<double>(p - q);
        d[n] += f * std::pow(tau, p - n);
      }
    }
    const bool inside = t > start_time && t < start_time + duration;
    s.position = start + distance * d[0];
    if (inside) {
      s.velocity = distance * d[1] / duration;
      s.acceleration = distance * d[2] / std::pow(duration, 2);
      s.jerk = distance * d[3] / std::pow(duration, 3);
      s.snap = distance * d[4] / std::pow(duration, 4);
    }
    return s;
  }
};

struct Profile {
  std::vector<PolyMove> moves;
  double end = 0.0;
  void add(double distance, double duration, double dwell) {
    if (duration <= 0.0) {  // a pure dwell
      end += dwell;
      return;
    }
    const double start = moves.empty() ? 0.0 : moves.back().start + moves.back().distance;
    moves.push_back({end, start, distance, duration});
    end += duration + dwell;
  }
  const PolyMove* find(double t) const {
    const PolyMove* m = nullptr;
    for (const auto& mv : moves) {
      if (mv.start_time <= t) m = &mv;
    }
    return m;
  }
  SetpointSample at(double t) const {
    const PolyMove* m = find(t);
    if (m == nullptr) return {};
    return m->at(t);
  }
  bool moving(double t) const {
    const PolyMove* m = find(t);
    return m != nullptr && t > m->start_time && t < m->start_time + m->duration;
  }
};

// The learning paper's feedback (eq. (11) with the case-study gains) without notches.
FeedbackParams paper_feedback() {
  FeedbackParams fb;
  fb.pid.kp = 5.9218e5;
  fb.pid.ki = 3.10e7;
  fb.pid.kd = 1.5708e3;
  fb.lowpass.frequency_hz = 250.0;
  fb.lowpass.damping = 0.5;
  return fb;
}

// A rigid body that needs u = m a + c_snap·snap (c_snap plays the compliance θd*), written
// out independently of the learner's model: m ÿ = u − c_snap·snap_ff, exact ZOH, ζ = 0.
struct TestLoop {
  double m;
  double c_snap = 0.0;
  double coulomb = 0.0;  // F_c tanh(v / 1e-4) opposing the motion; no basis learns it here
  FeedbackController fb;
  FeedforwardParams ff;
  double y = 0.0, v = 0.0;
  TestLoop(double mass, const FeedforwardParams& f) : m(mass), fb(paper_feedback(), kTs), ff(f) {}
  // One sample; returns the LearningSample the learner gets.
  LearningSample step(const Profile& p, std::int64_t k, const Theta& theta) {
    const double t = static_cast<double>(k) * kTs;
    const SetpointSample r = p.at(t);
    const SetpointSample r_ff = p.at(t + ff.time_advance_samples * kTs);
    const double e = r.position - y;
    const double u_ff = feedforward_force(ff, theta, r_ff);
    const double u = fb.rt_step(e, u_ff).force - c_snap * r_ff.snap - coulomb * std::tanh(v / 1e-4);
    y += kTs * v + 0.5 * kTs * kTs / m * u;
    v += kTs / m * u;
    LearningSample s;
    s.reference = r_ff;
    s.error = e;
    s.theta_applied = theta;
    s.moving = p.moving(t);
    return s;
  }
};

LearningParams base_params(std::initializer_list<std::size_t> learn, double rate = 2.0) {
  LearningParams p;
  p.enabled = true;
  for (std::size_t i : learn) {
    p.learn[i] = true;
    p.adaptation_rate[i] = rate;
  }
  p.instruments[kV] = 1.5 * 100.0;
  p.instruments[kA] = 1.5 * 4.08;
  p.instruments[static_cast<std::size_t>(Basis::kJerk)] = 4.08 * 1e-4;
  p.instruments[kD] = -4.08 * 4.08 / std::pow(2.0 * M_PI * 1000.0, 2);
  p.horizon = 0.01;
  return p;
}

FeedforwardParams base_ff() {
  FeedforwardParams ff;
  ff.mass = 4.08;
  return ff;
}

Profile varied_profile(int count, double dwell = 0.03) {
  Profile p;
  p.add(0.0, 0.0, 0.01);
  const double distances[] = {0.1, -0.05, 0.002, -0.03, 0.15, -0.001, 0.07, -0.2};
  const double durations[] = {0.12, 0.09, 0.03, 0.07, 0.15, 0.025, 0.1, 0.18};
  for (int i = 0; i < count; ++i) {
    p.add(distances[i % 8], durations[i % 8], dwell);
  }
  return p;
}

// --- Regressors --------------------------------------------------------------------------

TEST(LearningRegressor, RigidBodyZohMatchesMatrixExponential) {
  for (double damping : {0.0, 1e-6, 3.0, 300.0}) {
    const double mass = 4.08;
    Eigen::MatrixXd A(2, 2), B(2, 1), Ad, Bd;
    A << 0, 1, 0, -damping / mass;
    B << 0, 1 / mass;
    zoh_discretise(A, B, kTs, Ad, Bd);
    const RigidBodyZoh z = RigidBodyZoh::make(mass, damping, kTs);
    EXPECT_NEAR(z.a01, Ad(0, 1), 1e-15 * kTs);
    EXPECT_NEAR(z.a11, Ad(1, 1), 1e-15);
    EXPECT_NEAR(z.b0, Bd(0, 0), 1e-12 * Bd(0, 0));
    EXPECT_NEAR(z.b1, Bd(1, 0), 1e-12 * Bd(1, 0));
  }
}

// e = Σ Ŝp ψᵢ r (θᵢ* − θᵢ) = Σ φᵢ (θᵢ − θᵢ*)/θᵢ^IV: with the model equal to the true plant
// (learning.model.mass = m), the measured error must equal φ_a (θa − θa*)/θa^IV up to the
// set-point discretisation; with the default model m̂ = 1.02 m up to O(|m − m̂|/m).
TEST(LearningRegressor, SignAndScaleAgainstTrueLoop) {
  const double m = 4.0;
  for (bool exact_model : {true, false}) {
    LearningParams p = base_params({kA}, 1e-9);  // θ stays put
    if (exact_model) p.model.mass = m;
    FeedforwardParams ff = base_ff();
    Learner learner(p, paper_feedback(), ff, kTs);
    TestLoop loop(m, ff);
    const Profile prof = varied_profile(4);
    const double theta_star = m - ff.mass;  // θa* = m − m̂ = −0.08 kg
    double num = 0.0, den = 0.0;
    const auto n = static_cast<std::int64_t>(prof.end / kTs);
    for (std::int64_t k = 0; k < n; ++k) {
      const LearningSample s = loop.step(prof, k, learner.theta());
      learner.step(s);
      const double predicted =
          learner.regressors()[kA] * (learner.theta()[kA] - theta_star) / p.instruments[kA];
      num += (s.error - predicted) * (s.error - predicted);
      den += s.error * s.error;
    }
    const double rel = std::sqrt(num / den);
    if (exact_model) {
      EXPECT_LT(rel, 2e-3) << "error not explained by φ (θ − θ*)/θ^IV";
    } else {
      EXPECT_LT(rel, 0.05);
      EXPECT_GT(rel, 1e-3);  // the 2 % model mismatch is visible
    }
  }
}

// --- Window estimator ----------------------------------------------------------------------

TEST(LearningWindow, RunningSumsEqualBatchLeastSquares) {
  // Regressors and error from a real model loop over a 200 mm move followed by a 1 µm move
  // (energy ratio ~1e-11), plus a standstill; at many points the running-sum solution must
  // equal a batch LS recomputed from scratch over the same N samples.
  LearningParams p = base_params({kA, kD});
  RegressorBank bank(resolve_regressor_model(4.08, 0.0, paper_feedback(), false), p.learn,
                     p.instruments, kTs);
  Profile prof;
  prof.add(0.2, 0.2, 0.05);
  prof.add(1e-6, 0.012, 0.05);
  const std::size_t N = 100;
  WindowEstimator w(2, N);
  std::vector<PackedVector> hist_phi;
  std::vector<double> hist_e;
  const auto n = static_cast<std::int64_t>(prof.end / kTs);
  int compared = 0;
  for (std::int64_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * kTs;
    const auto& phi = bank.noalloc_step(prof.at(t + 0.5 * kTs));
    PackedVector v = PackedVector::Zero();
    v(0) = phi[kA];
    v(1) = phi[kD];
    // A synthetic error with known θ^δ = (0.3, −0.7) plus a small unexplained part.
    const double e = 0.3 * v(0) - 0.7 * v(1) + 1e-3 * v(0) * std::sin(1e3 * t);
    w.noalloc_push(v, e);
    hist_phi.push_back(v);
    hist_e.push_back(e);
    if (k % 97 != 0 || hist_phi.size() < N) continue;
    // Batch sums from scratch in extended precision.
    long double Rl[2][2] = {{0, 0}, {0, 0}}, gl[2] = {0, 0};
    for (std::size_t j = hist_phi.size() - N; j < hist_phi.size(); ++j) {
      for (int a = 0; a < 2; ++a) {
        gl[a] += static_cast<long double>(hist_phi[j](a)) * hist_e[j];
        for (int b = 0; b < 2; ++b) {
          Rl[a][b] += static_cast<long double>(hist_phi[j](a)) * hist_phi[j](b);
        }
      }
    }
    PackedMatrix R = PackedMatrix::Zero();
    PackedVector g = PackedVector::Zero();
    for (int a = 0; a < 2; ++a) {
      g(a) = static_cast<double>(gl[a]);
      for (int b = 0; b < 2; ++b) R(a, b) = static_cast<double>(Rl[a][b]);
    }
    // The running sums themselves agree entry by entry (relative to √(R_aa R_bb)).
    const PackedMatrix Rw = w.gram();
    for (int a = 0; a < 2; ++a) {
      for (int b = 0; b < 2; ++b) {
        EXPECT_NEAR(Rw(a, b), R(a, b), 1e-13 * std::sqrt(R(a, a) * R(b, b)) + 1e-300);
      }
    }
    const GatedSolve batch = gated_solve(R, g, 2, 1e-6, 1e-12);
    const GatedSolve running = gated_solve(w.gram(), w.moment(), 2, 1e-6, 1e-12);
    ASSERT_EQ(batch.rank, running.rank) << "t = " << t;
    for (int i = 0; i < 2; ++i) {
      const double scale = std::max(std::fabs(batch.delta(i)), 1e-300);
      EXPECT_NEAR(running.delta(i), batch.delta(i), 1e-9 * scale + 1e-300) << "t = " << t;
    }
    if (R.trace() > 0.0) {
      EXPECT_NEAR(w.gram()(0, 0), R(0, 0), 1e-9 * R(0, 0));
    }
    ++compared;
  }
  EXPECT_GT(compared, 25);
}

TEST(LearningWindow, SubtractionResidueAfterLargeMove) {
  // After the window has seen large values and they left, a window of small values must be
  // reproduced to 1e-9 relative (plain summation would leave ~N·eps·big residue).
  // Scales 0.2 and 1e-6 (a 200 mm move, then a 1 µm one: energy ratio 2.5e-11).
  WindowEstimator w(1, 50);
  PackedVector v = PackedVector::Zero();
  for (int i = 0; i < 1000; ++i) {
    v(0) = 0.2 * (1.0 + 0.37 * std::sin(i));
    w.noalloc_push(v, v(0));
  }
  double exact = 0.0;
  for (int i = 0; i < 50; ++i) {
    v(0) = 1e-6 * (1.0 + 0.5 * std::cos(i));
    exact += v(0) * v(0);
    w.noalloc_push(v, v(0));
  }
  EXPECT_NEAR(w.gram()(0, 0), exact, 1e-9 * exact);
}

TEST(LearningGating, CollinearDirectionGetsNoUpdate) {
  // φ₂ = 2 φ₁ exactly, φ₃ independent: the solve updates the identifiable combination and φ₃,
  // and gives the minimum-norm (normalised) answer in the collinear pair.
  PackedMatrix R = PackedMatrix::Zero();
  PackedVector g = PackedVector::Zero();
  for (int i = 0; i < 200; ++i) {
    PackedVector v = PackedVector::Zero();
    v(0) = std::sin(0.1 * i);
    v(1) = 2.0 * v(0);
    v(2) = std::cos(0.37 * i) * 1e-3;
    const double e = 0.5 * v(0) + 0.25 * v(1) + 3.0 * v(2);  // = 1.0 φ₁ + 3 φ₃
    R += v * v.transpose();
    g += v * e;
  }
  const GatedSolve s = gated_solve(R, g, 3, 1e-6, 1e-12);
  ASSERT_TRUE(s.finite);
  EXPECT_EQ(s.rank, 2);
  EXPECT_NEAR(s.delta(2), 3.0, 1e-9);
  // Identifiable combination δ₁ + 2δ₂ = 1; normalised min-norm: D⁻¹δ ∥ (1, 1) ⇒ ‖φ₁‖δ₁ =
  // ‖φ₂‖δ₂ ⇒ δ₁ = 2δ₂ ⇒ δ₂ = 0.25, δ₁ = 0.5.
  EXPECT_NEAR(s.delta(0) + 2.0 * s.delta(1), 1.0, 1e-9);
  EXPECT_NEAR(s.delta(0), 0.5, 1e-9);
  // An unexcited parameter gets exactly zero.
  PackedMatrix R2 = R;
  R2.row(2).setZero();
  R2.col(2).setZero();
  PackedVector g2 = g;
  g2(2) = 0.0;
  const GatedSolve s2 = gated_solve(R2, g2, 3, 1e-6, 1e-12);
  EXPECT_EQ(s2.delta(2), 0.0);
  EXPECT_EQ(s2.rank, 1);
  // Zero window: nothing.
  const GatedSolve s3 = gated_solve(PackedMatrix::Zero(), PackedVector::Zero(), 3, 1e-6, 1e-12);
  EXPECT_EQ(s3.rank, 0);
  EXPECT_TRUE(s3.finite);
}

TEST(LearningGating, InsignificantDirectionGetsNoUpdate) {
  // e is pure noise, uncorrelated with φ: with the significance gate nothing is updated;
  // e = φ·δ exactly: everything is (σ̂ = 0).
  PackedMatrix R = PackedMatrix::Zero();
  PackedVector g = PackedVector::Zero(), g_exact = PackedVector::Zero();
  double ee = 0.0, ee_exact = 0.0;
  std::uint64_t seed = 3;
  const std::size_t n = 100;
  for (std::size_t i = 0; i < n; ++i) {
    PackedVector v = PackedVector::Zero();
    v(0) = std::sin(0.05 * static_cast<double>(i));
    v(1) = std::cos(0.11 * static_cast<double>(i));
    seed = seed * 6364136223846793005ULL + 1442695040888963407ULL;
    const double noise = (static_cast<double>(seed >> 11) / 9007199254740992.0 - 0.5);
    R += v * v.transpose();
    g += v * noise;
    ee += noise * noise;
    const double e = 0.2 * v(0) - 0.1 * v(1);
    g_exact += v * e;
    ee_exact += e * e;
  }
  EXPECT_EQ(gated_solve(R, g, 2, 1e-6, 1e-12, ee, n, 10.0).rank, 0);
  EXPECT_EQ(gated_solve(R, g, 2, 1e-6, 1e-12, ee, n, 0.0).rank, 2);  // gate off
  const GatedSolve exact = gated_solve(R, g_exact, 2, 1e-6, 1e-12, ee_exact, n, 10.0);
  EXPECT_EQ(exact.rank, 2);
  EXPECT_NEAR(exact.delta(0), 0.2, 1e-9);
  EXPECT_NEAR(exact.delta(1), -0.1, 1e-9);
}

TEST(LearningGating, StandstillGivesNoUpdate) {
  LearningParams p = base_params({kA, kD});
  Learner learner(p, paper_feedback(), base_ff(), kTs);
  const Theta before = learner.theta();
  LearningSample s;  // at rest, error from noise only
  for (int k = 0; k < 20000; ++k) {
    s.error = 1e-9 * std::sin(0.3 * k);
    learner.step(s);
  }
  EXPECT_EQ(learner.theta(), before);
  EXPECT_EQ(learner.status().updates, 0u);
  EXPECT_EQ(learner.status().gated_samples, 20000u);
  EXPECT_EQ(learner.estimate()[kA], 0.0);
}

// A 1 µm move and a 200 mm move of the same shape learn alike: the gating is scale-free (every
// φ in metres, the excitation rule's floor from the run's own residual) and so is the estimate
// R̄⁺ g_w, whose normalisation is the mean Gram of the same moves; the running sums keep the
// small move's products to the last digits. Both update, with θ̃ of the sign of θ − θ*.
TEST(LearningGating, MicrometreAndLongMovesBothLearn) {
  const double m = 4.0;
  std::vector<double> ratios[2];
  int run = 0;
  for (double distance : {1e-6, 0.2}) {
    LearningParams p = base_params({kA}, 1e-9);
    p.model.mass = m;
    FeedforwardParams ff = base_ff();
    Learner learner(p, paper_feedback(), ff, kTs);
    TestLoop loop(m, ff);
    Profile prof;
    prof.add(0.0, 0.0, 0.01);
    // Back and forth, 30 ms a move: a fresh learner holds every parameter until its window has
    // seen one horizon of excitation (the noise floor of the excitation rule, docs/learning.md
    // 4.2 item 5) and its normalisation has averaged the restart hold-off's worth of windows
    // (4.1, "The normalisation"); the check is on the last move's second half.
    for (int i = 0; i < 24; ++i) prof.add(i % 2 == 0 ? distance : -distance, 0.03, 0.005);
    const PolyMove& last = prof.moves.back();
    const auto n = static_cast<std::int64_t>(prof.end / kTs);
    for (std::int64_t k = 0; k < n; ++k) {
      learner.step(loop.step(prof, k, learner.theta()));
      const double t = static_cast<double>(k) * kTs;
      if (prof.moving(t) && t > last.start_time + 0.5 * last.duration) {
        ratios[run].push_back(learner.estimate()[kA] / (ff.theta[kA] - (m - ff.mass)));
      }
    }
    EXPECT_GT(learner.status().updates, 30u) << "distance " << distance;
    ++run;
  }
  ASSERT_EQ(ratios[0].size(), ratios[1].size());
  ASSERT_GT(ratios[0].size(), 20u);
  double mean = 0.0;
  for (std::size_t i = 0; i < ratios[0].size(); ++i) {
    EXPECT_NEAR(ratios[0][i], ratios[1][i], 1e-6 * std::max(1.0, std::fabs(ratios[1][i])))
        << "sample " << i;
    EXPECT_GE(ratios[1][i], 0.0) << "sample " << i;
    mean += ratios[1][i] / static_cast<double>(ratios[1].size());
  }
  EXPECT_GT(mean, 0.1);
}

// --- Numeric robustness ----------------------------------------------------------------------

TEST(LearningNumeric, ZerosHugeAndInfiniteInputsFreezeWithoutNaN) {
  LearningParams p = base_params({kA, kD});
  FeedforwardParams ff = base_ff();
  ff.theta[kA] = 0.01;
  Learner learner(p, paper_feedback(), ff, kTs);
  LearningSample zero;
  zero.moving = true;
  for (int k = 0; k < 500; ++k) learner.step(zero);  // moving flag but zero everything
  EXPECT_FALSE(learner.status().frozen);
  EXPECT_DOUBLE_EQ(learner.theta()[kA], 0.01);

  LearningSample huge = zero;
  huge.reference.acceleration = 1e300;
  huge.reference.snap = 1e300;
  huge.error = 1e300;
  for (int k = 0; k < 50; ++k) learner.step(huge);
  EXPECT_TRUE(learner.status().frozen);
  EXPECT_EQ(learner.status().last_event, LearnerEvent::kFrozenNumeric);
  for (double th : learner.theta()) EXPECT_TRUE(std::isfinite(th));
  EXPECT_DOUBLE_EQ(learner.theta()[kA], 0.01);

  learner.unfreeze();
  LearningSample inf = zero;
  inf.error = std::numeric_limits<double>::infinity();
  learner.step(inf);
  EXPECT_TRUE(learner.status().frozen);
  LearningSample nan = zero;
  nan.reference.jerk = std::numeric_limits<double>::quiet_NaN();
  learner.unfreeze();
  learner.step(nan);
  EXPECT_TRUE(learner.status().frozen);
  EXPECT_GE(learner.status().numeric_events, 3u);
  for (double th : learner.theta()) EXPECT_TRUE(std::isfinite(th));
  for (double ph : learner.regressors()) EXPECT_TRUE(std::isfinite(ph));
  for (double es : learner.estimate()) EXPECT_TRUE(std::isfinite(es));
  EXPECT_DOUBLE_EQ(learner.theta()[kA], 0.01);

  // It recovers: after unfreeze and the hold-off it learns again from finite data.
  learner.unfreeze();
  const double m = 4.0;
  TestLoop loop(m, ff);
  const Profile prof = varied_profile(16, 0.005);
  const auto n = static_cast<std::int64_t>(prof.end / kTs);
  for (std::int64_t k = 0; k < n; ++k) learner.step(loop.step(prof, k, learner.theta()));
  EXPECT_FALSE(learner.status().frozen);
  EXPECT_LT(learner.theta()[kA], 0.0);  // moved from +0.01 towards θa* = −0.08
}

// --- Closed-loop convergence -----------------------------------------------------------------

struct RunResult {
  Theta theta;
  LearnerStatus status;
  double rms_first = 0.0, rms_last = 0.0;
};

RunResult run_closed_loop(Learner& learner, TestLoop& loop, const Profile& prof) {
  RunResult out;
  const auto n = static_cast<std::int64_t>(prof.end / kTs);
  const std::int64_t quarter = n / 4;
  double e1 = 0.0, e2 = 0.0;
  std::int64_t c1 = 0, c2 = 0;
  for (std::int64_t k = 0; k < n; ++k) {
    const LearningSample s = loop.step(prof, k, learner.theta());
    learner.step(s);
    if (!s.moving) continue;
    if (k < quarter) {
      e1 += s.error * s.error;
      ++c1;
    } else if (k > n - quarter) {
      e2 += s.error * s.error;
      ++c2;
    }
  }
  out.theta = learner.theta();
  out.status = learner.status();
  out.rms_first = std::sqrt(e1 / static_cast<double>(std::max<std::int64_t>(c1, 1)));
  out.rms_last = std::sqrt(e2 / static_cast<double>(std::max<std::int64_t>(c2, 1)));
  return out;
}

std::vector<LearningSample> nominal_samples(const Profile& prof) {
  std::vector<LearningSample> out;
  const auto n = static_cast<std::int64_t>(prof.end / kTs);
  for (std::int64_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * kTs;
    LearningSample s;
    s.reference = prof.at(t + 0.5 * kTs);
    s.moving = prof.moving(t);
    out.push_back(s);
  }
  return out;
}

// Acceleration and snap (the learning paper's pair) on a plant that needs both; the vector
// form of both estimators converges to the exact θ* = (m − m̂, c_snap).
TEST(LearningConvergence, WindowAndLowpassConvergeToSameOptimum) {
  const double m = 4.0;
  const double c_snap = -2.5e-7;
  const Profile prof = varied_profile(64, 0.02);
  Theta results[2];
  for (EstimatorKind kind : {EstimatorKind::kWindow, EstimatorKind::kLowpass}) {
    LearningParams p = base_params({kA, kD}, 4.0);
    p.estimator = kind;
    p.adaptation_rate[kD] = 4.0;
    p.model.mass = m;
    FeedforwardParams ff = base_ff();
    if (kind == EstimatorKind::kLowpass) {
      p.lowpass_gain = nominal_lowpass_gain(p, paper_feedback(), ff, kTs, nominal_samples(prof));
      ASSERT_EQ(p.lowpass_gain.size(), 4u);
    }
    Learner learner(p, paper_feedback(), ff, kTs);
    TestLoop loop(m, ff);
    loop.c_snap = c_snap;
    const RunResult r = run_closed_loop(learner, loop, prof);
    results[kind == EstimatorKind::kWindow ? 0 : 1] = r.theta;
    EXPECT_NEAR(r.theta[kA], m - ff.mass, 0.005 * std::fabs(m - ff.mass))
        << (kind == EstimatorKind::kWindow ? "window" : "lowpass");
    EXPECT_NEAR(r.theta[kD], c_snap, 0.03 * std::fabs(c_snap))
        << (kind == EstimatorKind::kWindow ? "window" : "lowpass");
    EXPECT_LT(r.rms_last, r.rms_first / 100.0);
    EXPECT_EQ(r.status.divergence_events, 0u);
    EXPECT_FALSE(r.status.frozen);
  }
  EXPECT_NEAR(results[0][kA], results[1][kA], 0.005 * 0.08);
}

// The window estimator's fixed point under a force no basis represents (Coulomb friction, with
// acceleration the only learned basis): the stationarity of the squared error's integral,
// Σ φ e = 0 over the excited samples (van Keulen, Kleefstra, Beerens, eq. (11)), which the
// low-pass estimator of eq. (16) reaches by construction (C constant). Normalised by each
// window's own Gram, as eq. (15) prints, every window pulls θ as hard as any other: the tails
// of the short moves, where the friction's step dominates a small acceleration regressor,
// weigh as much as the large moves, and θa settles elsewhere (docs/learning.md, 4.1 "The
// normalisation").
TEST(LearningWindow, FixedPointUnderAnUnmodelledForceIsTheLeastSquaresOptimum) {
  const double m = 4.0;
  const Profile prof = varied_profile(96, 0.02);
  Theta results[2];
  for (EstimatorKind kind : {EstimatorKind::kWindow, EstimatorKind::kLowpass}) {
    LearningParams p = base_params({kA}, 4.0);
    p.estimator = kind;
    p.model.mass = m;
    FeedforwardParams ff = base_ff();
    if (kind == EstimatorKind::kLowpass) {
      p.lowpass_gain = nominal_lowpass_gain(p, paper_feedback(), ff, kTs, nominal_samples(prof));
    }
    Learner learner(p, paper_feedback(), ff, kTs);
    TestLoop loop(m, ff);
    loop.coulomb = 2.0;
    const RunResult r = run_closed_loop(learner, loop, prof);
    results[kind == EstimatorKind::kWindow ? 0 : 1] = r.theta;
    EXPECT_FALSE(r.status.frozen);
  }
  std::printf("theta_a: window %.6g, lowpass %.6g, theta_a* of the inertia %.6g\n", results[0][kA],
              results[1][kA], m - base_ff().mass);
  EXPECT_NEAR(results[0][kA], results[1][kA], 0.008 * std::fabs(m - base_ff().mass));
}

// d(θ − θ*)/dt = −ω_F (θ − θ*) while excited: fit the exponent of |θ − θ*|.
TEST(LearningAdaptation, ParameterErrorDecaysAtAdaptationRate) {
  const double m = 4.0;
  const double omega_f = 4.0;
  for (bool general : {false, true}) {
    LearningParams p = base_params({kA}, omega_f);
    p.model.mass = m;
    if (general) {
      // The same integrator through the general system of eqs. (33)-(35), 2 states:
      // a fast-decaying spare state that the output ignores.
      std::array<AdaptationSystem, kBasisCount> sys{};
      for (auto& s : sys) {
        s.A = Eigen::MatrixXd::Zero(1, 1);
        s.B = Eigen::MatrixXd::Constant(1, 1, 1.0);
        s.C = Eigen::MatrixXd::Constant(1, 1, 1.0);
      }
      sys[kA].A = Eigen::MatrixXd::Zero(2, 2);
      sys[kA].A(1, 1) = -1.0;
      sys[kA].B = Eigen::MatrixXd::Zero(2, 1);
      sys[kA].B(0, 0) = omega_f;
      sys[kA].B(1, 0) = 1.0;
      sys[kA].C = Eigen::MatrixXd::Zero(1, 2);
      sys[kA].C(0, 0) = 1.0;
      p.adaptation_system = sys;
    }
    FeedforwardParams ff = base_ff();
    Learner learner(p, paper_feedback(), ff, kTs);
    TestLoop loop(m, ff);
    // Back-and-forth moves with dwell shorter than the horizon: always excited.
    Profile prof;
    for (int i = 0; i < 12; ++i) prof.add(i % 2 == 0 ? 0.05 : -0.05, 0.08, 0.005);
    const double theta_star = m - ff.mass;
    std::vector<double> ts, logs;
    const auto n = static_cast<std::int64_t>(prof.end / kTs);
    for (std::int64_t k = 0; k < n; ++k) {
      learner.step(loop.step(prof, k, learner.theta()));
      if (k > 200 && k % 50 == 0) {
        ts.push_back(static_cast<double>(k) * kTs);
        logs.push_back(std::log(std::fabs(learner.theta()[kA] - theta_star)));
      }
    }
    const double tm = std::accumulate(ts.begin(), ts.end(), 0.0) / static_cast<double>(ts.size());
    const double lm =
        std::accumulate(logs.begin(), logs.end(), 0.0) / static_cast<double>(logs.size());
    double sxy = 0.0, sxx = 0.0;
    for (std::size_t i = 0; i < ts.size(); ++i) {
      sxy += (ts[i] - tm) * (logs[i] - lm);
      sxx += (ts[i] - tm) * (ts[i] - tm);
    }
    const double rate = -sxy / sxx;
    // The window's update is R̄⁺ g_w: its gain R_w/R̄ is 1 on average over the updating windows,
    // not in each (docs/learning.md, 4.1 "The normalisation"), so the rate is ω_F to within the
    // spread of the excitation over a move (measured 4.37 for ω_F = 4; 10 %).
    EXPECT_NEAR(rate, omega_f, 0.1 * omega_f) << (general ? "general system" : "integrator");
  }
}

TEST(LearningAdaptation, TrustRegionClamps) {
  const double m = 4.0;
  LearningParams p = base_params({kA}, 4.0);
  p.theta_min[kA] = -0.05;  // θa* = −0.08 lies outside
  p.theta_max[kA] = 0.05;
  FeedforwardParams ff = base_ff();
  Learner learner(p, paper_feedback(), ff, kTs);
  TestLoop loop(m, ff);
  const Profile prof = varied_profile(24, 0.01);
  const RunResult r = run_closed_loop(learner, loop, prof);
  EXPECT_GE(r.theta[kA], -0.05);
  EXPECT_NEAR(r.theta[kA], -0.05, 1e-12);
}

// --- The correlated acceleration/snap pair (Remark 4 does not hold) --------------------------

TEST(LearningCorrelation, AccelerationSnapCorrelatedVectorFormExactScalarBiased) {
  // ∫ a·snap dt = −∫ jerk² dt over a rest-to-rest move (integration by parts).
  Profile one;
  one.add(0.1, 0.1, 0.0);
  double as = 0.0, jj = 0.0;
  for (int k = 0; k < 100000; ++k) {
    const SetpointSample s = one.at((k + 0.5) * 1e-6);
    as += s.acceleration * s.snap * 1e-6;
    jj += s.jerk * s.jerk * 1e-6;
  }
  EXPECT_NEAR(as, -jj, 1e-4 * jj);

  // With θ held off-optimum in both parameters, the vector estimate is θ − θ* for both; the
  // per-parameter scalar form of eq. (32) as printed, g_i / R_ii, is biased by R_ij/R_ii.
  const double m = 4.0, c_snap = -2.5e-7;
  LearningParams p = base_params({kA, kD}, 1e-9);
  p.model.mass = m;
  FeedforwardParams ff = base_ff();
  ff.theta[kD] = -5e-7;
  Learner learner(p, paper_feedback(), ff, kTs);
  TestLoop loop(m, ff);
  loop.c_snap = c_snap;
  Profile prof;
  prof.add(0.0, 0.0, 0.01);
  prof.add(0.1, 0.1, 0.05);
  WindowEstimator scalar(2, 100);
  double worst_vec = 0.0, worst_scalar_a = 0.0, worst_scalar_d = 0.0;
  const auto n = static_cast<std::int64_t>(prof.end / kTs);
  for (std::int64_t k = 0; k < n; ++k) {
    const LearningSample s = loop.step(prof, k, learner.theta());
    learner.step(s);
    PackedVector v = PackedVector::Zero();
    v(0) = learner.regressors()[kA];
    v(1) = learner.regressors()[kD];
    scalar.noalloc_push(v, s.error);
    const double t = static_cast<double>(k) * kTs;
    if (!(t > 0.03 && t < 0.1)) continue;  // inside the move, window full
    const double da = ff.theta[kA] - (m - ff.mass);
    const double dd = ff.theta[kD] - c_snap;
    // The window's own vector solve (eq. (15); the learner normalises its update by the mean
    // Gram instead, docs/learning.md 4.1, but gates on this one).
    const PackedMatrix R = scalar.gram();
    const PackedVector g = scalar.moment();
    const GatedSolve vec = gated_solve(R, g, 2, p.collinearity_tolerance, p.unexcited_ratio);
    worst_vec = std::max({worst_vec, std::fabs(p.instruments[kA] * vec.delta(0) / da - 1.0),
                          std::fabs(p.instruments[kD] * vec.delta(1) / dd - 1.0)});
    worst_scalar_a =
        std::max(worst_scalar_a, std::fabs(p.instruments[kA] * g(0) / R(0, 0) / da - 1.0));
    worst_scalar_d =
        std::max(worst_scalar_d, std::fabs(p.instruments[kD] * g(1) / R(1, 1) / dd - 1.0));
  }
  EXPECT_LT(worst_vec, 0.02);
  EXPECT_GT(std::max(worst_scalar_a, worst_scalar_d), 0.2);  // the scalar form is biased
}

// --- Validation ------------------------------------------------------------------------------

void expect_refused(const LearningParams& p, const std::string& needle) {
  try {
    validate_learning_params(p);
    ADD_FAILURE() << "accepted; expected a refusal mentioning '" << needle << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(LearningValidation, RefusesBadConfigurations) {
  EXPECT_NO_THROW(validate_learning_params(base_params({kA, kD})));
  {
    LearningParams p = base_params({kA}, 10.0);  // limit 0.05 × 100 = 5 rad/s
    expect_refused(p, "time-scale separation");
    p.time_scale_ratio = 0.2;
    EXPECT_NO_THROW(validate_learning_params(p));
  }
  {
    LearningParams p = base_params({kA});
    p.instruments[kA] = 0.0;
    expect_refused(p, "learning.instruments.acceleration");
    p.instruments[kA] = std::numeric_limits<double>::infinity();
    expect_refused(p, "learning.instruments.acceleration");
  }
  {
    LearningParams p = base_params({kA});
    p.horizon = 0.0;
    expect_refused(p, "learning.horizon");
  }
  {
    LearningParams p = base_params({kA});
    p.theta_min[kA] = 1.0;
    p.theta_max[kA] = 1.0;
    expect_refused(p, "theta_min");
  }
  {
    LearningParams p = base_params({});
    expect_refused(p, "learning.parameters is empty");
  }
  {
    LearningParams p = base_params({kA, kD});
    p.lowpass_gain = {1.0, 2.0, 2.0, 4.0};
    expect_refused(p, "singular");
    p.lowpass_gain = {1.0, 2.0, 3.0};
    expect_refused(p, "k×k");
  }
  {
    LearningParams p = base_params({kA});
    std::array<AdaptationSystem, kBasisCount> sys{};
    sys[kA].A = Eigen::MatrixXd::Zero(1, 1);
    sys[kA].B = Eigen::MatrixXd::Constant(1, 1, -2.0);  // sign copied wrongly
    sys[kA].C = Eigen::MatrixXd::Constant(1, 1, 1.0);
    p.adaptation_system = sys;
    expect_refused(p, "would not converge");
    sys[kA].B = Eigen::MatrixXd::Constant(1, 1, 50.0);  // fast
    p.adaptation_system = sys;
    expect_refused(p, "bandwidth");
    sys[kA].B = Eigen::MatrixXd::Zero(2, 1);
    p.adaptation_system = sys;
    expect_refused(p, "n×n");
  }
  EXPECT_EQ(basis_from_name("snap"), Basis::kSnap);
  EXPECT_FALSE(basis_from_name("jounce").has_value());
  // Lowpass without a gain or a nominal profile.
  LearningParams p = base_params({kA});
  p.estimator = EstimatorKind::kLowpass;
  EXPECT_THROW(Learner(p, paper_feedback(), base_ff(), kTs), std::invalid_argument);
  // Unstable model loop (kp far too high for the model mass): Assumption 2.
  LearningParams q = base_params({kA});
  q.model.mass = 1e-4;
  EXPECT_THROW(Learner(q, paper_feedback(), base_ff(), kTs), std::invalid_argument);
}

TEST(LearningValidation, AdaptationBandwidthOfIntegratorIsItsRate) {
  AdaptationSystem s;
  s.A = Eigen::MatrixXd::Zero(1, 1);
  s.B = Eigen::MatrixXd::Constant(1, 1, 3.0);
  s.C = Eigen::MatrixXd::Constant(1, 1, 1.0);
  EXPECT_NEAR(adaptation_bandwidth(s, 1e5), 3.0, 1e-6);
}

// --- Watchdog and restarts -------------------------------------------------------------------

TEST(LearningWatchdog, FlippedAdaptationSignFreezesAndRestores) {
  const double m = 4.0;
  LearningParams p = base_params({kA, kD}, 4.0);
  FeedforwardParams ff = base_ff();
  Learner learner(p, paper_feedback(), ff, kTs);
  learner.inject_adaptation_sign_fault_for_test();
  TestLoop loop(m, ff);
  loop.c_snap = -2.5e-7;
  const Profile prof = varied_profile(64, 0.02);
  const auto n = static_cast<std::int64_t>(prof.end / kTs);
  double worst_theta = 0.0;
  for (std::int64_t k = 0; k < n; ++k) {
    learner.step(loop.step(prof, k, learner.theta()));
    worst_theta = std::max(worst_theta, std::fabs(learner.theta()[kA]));
  }
  const LearnerStatus& st = learner.status();
  EXPECT_TRUE(st.frozen);
  EXPECT_EQ(st.last_event, LearnerEvent::kFrozenDivergence);
  EXPECT_EQ(st.divergence_events, 1u);
  EXPECT_GT(st.frozen_at_s, 0.0);
  // θ restored to the last good value: the start of the best block, near the initial θ = 0,
  // far closer than the divergent excursion.
  EXPECT_LT(std::fabs(learner.theta()[kA]), 0.25 * worst_theta);
}

TEST(LearningWatchdog, NoFalseTriggerWithNoiseAndVariedMoves) {
  const double m = 4.0;
  LearningParams p = base_params({kA, kD}, 2.0);
  FeedforwardParams ff = base_ff();
  Learner learner(p, paper_feedback(), ff, kTs);
  TestLoop loop(m, ff);
  loop.c_snap = -2.5e-7;
  Profile prof = varied_profile(96, 0.02);
  std::uint64_t seed = 7;
  const auto n = static_cast<std::int64_t>(prof.end / kTs);
  for (std::int64_t k = 0; k < n; ++k) {
    LearningSample s = loop.step(prof, k, learner.theta());
    // 1 nm white measurement noise (a cheap deterministic LCG + Box–Muller).
    seed = seed * 6364136223846793005ULL + 1442695040888963407ULL;
    const double u1 = (static_cast<double>(seed >> 11) + 0.5) / 9007199254740992.0;
    seed = seed * 6364136223846793005ULL + 1442695040888963407ULL;
    const double u2 = (static_cast<double>(seed >> 11) + 0.5) / 9007199254740992.0;
    s.error += 1e-9 * std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
    learner.step(s);
  }
  EXPECT_EQ(learner.status().divergence_events, 0u);
  EXPECT_FALSE(learner.status().frozen);
  EXPECT_GT(learner.status().blocks, 50u);
  EXPECT_NEAR(learner.theta()[kA], m - ff.mass, 0.02 * 0.08);
}

TEST(LearningRestart, RestartWindowHoldsOffThenLearns) {
  LearningParams p = base_params({kA});
  Learner learner(p, paper_feedback(), base_ff(), kTs);
  EXPECT_GE(learner.restart_holdoff_samples(), 100u);
  learner.restart_window();
  EXPECT_EQ(learner.status().window_restarts, 1u);
  EXPECT_EQ(learner.status().last_event, LearnerEvent::kWindowRestarted);
  EXPECT_EQ(learner.status().holdoff_remaining, learner.restart_holdoff_samples());
  LearningSample s;
  s.moving = true;
  s.reference.acceleration = 1.0;
  s.error = 1e-6;
  for (std::uint64_t k = 0; k < learner.restart_holdoff_samples(); ++k) learner.step(s);
  EXPECT_EQ(learner.status().updates, 0u);
  // The fresh window has no noise floor yet: the excitation rule holds every parameter until
  // the window holds one horizon of excited samples (docs/learning.md, 4.2 item 5).
  // An error the regressor explains (a mismatch of 0.1 θ^IV), so that the full window learns.
  // Then the window's normalisation averages 1/ω_F of updating windows, at most the hold-off,
  // before the adaptation takes it (docs/learning.md, 4.1 "The normalisation"; 13).
  const auto window = static_cast<std::uint64_t>(std::lround(p.horizon / kTs));
  const auto warm = std::max<std::uint64_t>(
      window, std::min<std::uint64_t>(
                  learner.restart_holdoff_samples(),
                  static_cast<std::uint64_t>(std::lround(1.0 / (p.adaptation_rate[kA] * kTs)))));
  std::uint64_t first_update = 0;
  for (std::uint64_t k = 1; k <= window + 2 * warm && first_update == 0; ++k) {
    s.error = 0.1 * learner.regressors()[kA];
    learner.step(s);
    if (learner.status().updates > 0) first_update = k;
  }
  EXPECT_GE(first_update, window + warm - 1);
  EXPECT_LE(first_update, window + warm + 1);
  learner.freeze(LearnerEvent::kFrozenExternal);
  const Theta th = learner.theta();
  for (int k = 0; k < 100; ++k) learner.step(s);
  EXPECT_EQ(learner.theta(), th);
  EXPECT_EQ(learner.status().last_event, LearnerEvent::kFrozenExternal);
}

}  // namespace
}  // namespace stagectl
