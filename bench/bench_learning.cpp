// Learning step per sample (regressors, estimator, adaptation) for 4 parameters, next to one
// FeedbackController::rt_step as the baseline measured in the same run. Target:
// < 2 µs median, i.e. < 2 % of a core at 10 kHz. With 9 bases (the four, Coulomb friction,
// ripple and cogging of order 1: BM_LearnerStepDistribution9, window, and
// BM_LearnerStepDistribution9Lowpass) the target is < 5 % of a core at 10 kHz
// (core_fraction_at_10khz < 0.05). Run with
//   bench_learning --benchmark_repetitions=10 --benchmark_report_aggregates_only=true
// BM_LearnerStepDistribution times each step alone: median and p99, and the median over the
// feedback step's, timed the same way in the same run.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "bench_timing.hpp"
#include "stagectl/control/feedback.hpp"
#include "stagectl/learning/learner.hpp"

namespace {

using namespace stagectl;

constexpr double kTs = 1e-4;

FeedbackParams three_body_feedback() {
  // The learning paper's case study (van Keulen et al., section 4).
  FeedbackParams fb;
  fb.pid.kp = 5.9218e5;
  fb.pid.ki = 3.10e7;
  fb.pid.kd = 1.5708e3;
  fb.lowpass.frequency_hz = 250.0;
  fb.lowpass.damping = 0.5;
  fb.notches = {{1000.0, 0.005, 0.1}, {1420.0, 0.005, 0.1}};
  return fb;
}

LearningParams four_parameters(EstimatorKind kind) {
  LearningParams p;
  p.enabled = true;
  p.estimator = kind;
  p.learn = {true, true, true, true};
  p.adaptation_rate = {2.0, 2.0, 2.0, 2.0};
  p.instruments = {150.0, 6.12, 4e-4, -4.217e-7};
  p.model.include_notches = true;  // the most expensive model loop
  if (kind == EstimatorKind::kLowpass) {
    p.lowpass_gain = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  }
  return p;
}

// The four, Coulomb friction and order 1 of the ripple and the cogging: the bases a wafer stage
// with friction, force ripple and cogging learns. The ripple's θ^IV is the table's default.
LearningParams nine_parameters(EstimatorKind kind) {
  LearningParams p = four_parameters(kind);
  const char* extra[] = {"coulomb", "ripple_sin1", "ripple_cos1", "cogging_sin1", "cogging_cos1"};
  const double ripple = kBasisTable[*basis_index("ripple_sin1")].instrument;
  const double instrument[] = {2.0, ripple, ripple, 1.0, 1.0};
  for (std::size_t n = 0; n < 5; ++n) {
    const std::size_t i = *basis_index(extra[n]);
    p.learn[i] = true;
    p.adaptation_rate[i] = 2.0;
    p.instruments[i] = instrument[n];
  }
  if (kind == EstimatorKind::kLowpass) {
    p.lowpass_gain.assign(81, 0.0);
    for (std::size_t i = 0; i < 9; ++i) p.lowpass_gain[i * 9 + i] = 1.0;
  }
  return p;
}

FeedforwardParams wafer_feedforward() {
  FeedforwardParams ff;
  ff.mass = 4.08;
  ff.bases.coulomb_band = 1e-3;
  ff.bases.ripple_period = 0.05;
  ff.bases.cogging_period = 0.05;
  return ff;
}

// A continuously moving synthetic set-point so that every sample is excited and solved.
LearningSample sample_at(std::int64_t k) {
  const double t = static_cast<double>(k) * kTs;
  const double w = 2.0 * M_PI * 5.0;
  LearningSample s;
  s.reference.position = 0.1 * std::sin(w * t);
  s.reference.velocity = 0.1 * w * std::cos(w * t);
  s.reference.acceleration = -0.1 * w * w * std::sin(w * t);
  s.reference.jerk = -0.1 * w * w * w * std::cos(w * t);
  s.reference.snap = 0.1 * w * w * w * w * std::sin(w * t);
  s.error = 1e-6 * std::sin(w * t + 0.3) + 1e-8 * std::sin(97.0 * t);
  s.moving = true;
  return s;
}

void BM_FeedbackRtStep(benchmark::State& state) {
  FeedbackParams fb = three_body_feedback();
  fb.force_limit = 500.0;
  FeedbackController c(fb, kTs);
  std::int64_t k = 0;
  for (auto _ : state) {
    const double e = 1e-6 * std::sin(1e-3 * static_cast<double>(k++));
    benchmark::DoNotOptimize(c.rt_step(e, 1.0));
  }
}
BENCHMARK(BM_FeedbackRtStep);

void run_learner(benchmark::State& state, EstimatorKind kind) {
  FeedforwardParams ff;
  ff.mass = 4.08;
  Learner learner(four_parameters(kind), three_body_feedback(), ff, kTs);
  // Precompute inputs so the benchmark times the learner only.
  std::vector<LearningSample> samples;
  for (std::int64_t k = 0; k < 4096; ++k) samples.push_back(sample_at(k));
  std::size_t i = 0;
  for (auto _ : state) {
    learner.step(samples[i]);
    i = (i + 1) & 4095u;
    benchmark::DoNotOptimize(learner.theta().data());
  }
  if (learner.status().frozen) state.SkipWithError("learner froze during the benchmark");
  state.counters["updates_per_step"] =
      static_cast<double>(learner.status().updates) / static_cast<double>(learner.status().samples);
}

void BM_LearnerStepWindow4(benchmark::State& state) {
  run_learner(state, EstimatorKind::kWindow);
}
void BM_LearnerStepLowpass4(benchmark::State& state) {
  run_learner(state, EstimatorKind::kLowpass);
}
BENCHMARK(BM_LearnerStepWindow4);
BENCHMARK(BM_LearnerStepLowpass4);

void BM_LearnerStepWindow9(benchmark::State& state) {
  Learner learner(nine_parameters(EstimatorKind::kWindow), three_body_feedback(),
                  wafer_feedforward(), kTs);
  std::vector<LearningSample> samples;
  for (std::int64_t k = 0; k < 4096; ++k) samples.push_back(sample_at(k));
  std::size_t i = 0;
  for (auto _ : state) {
    learner.step(samples[i]);
    i = (i + 1) & 4095u;
    benchmark::DoNotOptimize(learner.theta().data());
  }
  if (learner.status().frozen) state.SkipWithError("learner froze during the benchmark");
}
BENCHMARK(BM_LearnerStepWindow9);

// The window estimator's step (the configured default) timed one by one: the solve every
// horizon makes the tail, which the mean of BM_LearnerStepWindow4 hides.
void learner_step_distribution(benchmark::State& state, const LearningParams& params,
                               const FeedforwardParams& ff) {
  Learner learner(params, three_body_feedback(), ff, kTs);
  FeedbackParams fb = three_body_feedback();
  fb.force_limit = 500.0;
  FeedbackController feedback(fb, kTs);
  std::vector<LearningSample> samples;
  for (std::int64_t k = 0; k < 4096; ++k) samples.push_back(sample_at(k));
  const double overhead = bench::clock_overhead_ns();
  std::vector<double> step_ns, feedback_ns;
  step_ns.reserve(1 << 20);
  feedback_ns.reserve(1 << 20);
  std::size_t i = 0;
  for (auto _ : state) {
    const auto t0 = bench::Clock::now();
    learner.step(samples[i]);
    const auto t1 = bench::Clock::now();
    const FeedbackOutput u = feedback.rt_step(samples[i].error, 1.0);
    const auto t2 = bench::Clock::now();
    benchmark::DoNotOptimize(learner.theta().data());
    benchmark::DoNotOptimize(u);
    i = (i + 1) & 4095u;
    if (step_ns.size() < step_ns.capacity()) {
      step_ns.push_back(bench::elapsed_ns(t0, t1) - overhead);
      feedback_ns.push_back(bench::elapsed_ns(t1, t2) - overhead);
    }
  }
  if (learner.status().frozen) state.SkipWithError("learner froze during the benchmark");
  const double median = bench::percentile(step_ns, 0.5);
  const double feedback_median = std::max(1.0, bench::percentile(feedback_ns, 0.5));
  state.counters["step_median_ns"] = median;
  state.counters["step_p99_ns"] = bench::percentile(step_ns, 0.99);
  state.counters["feedback_median_ns"] = feedback_median;
  state.counters["step_over_feedback"] = median / feedback_median;
  // Of one core at 10 kHz: the mean step over the 100 µs period.
  double sum = 0.0;
  for (double v : step_ns) sum += v;
  state.counters["core_fraction_at_10khz"] = sum / static_cast<double>(step_ns.size()) * 1e-9 / kTs;
}

void BM_LearnerStepDistribution(benchmark::State& state) {
  FeedforwardParams ff;
  ff.mass = 4.08;
  learner_step_distribution(state, four_parameters(EstimatorKind::kWindow), ff);
}
BENCHMARK(BM_LearnerStepDistribution)->Iterations(200000);

void BM_LearnerStepDistribution9(benchmark::State& state) {
  learner_step_distribution(state, nine_parameters(EstimatorKind::kWindow), wafer_feedforward());
}
BENCHMARK(BM_LearnerStepDistribution9)->Iterations(200000);

// The low-pass estimator of eq. (16) (the wafer-stage configuration's): no solve per sample.
void BM_LearnerStepDistribution9Lowpass(benchmark::State& state) {
  learner_step_distribution(state, nine_parameters(EstimatorKind::kLowpass), wafer_feedforward());
}
BENCHMARK(BM_LearnerStepDistribution9Lowpass)->Iterations(200000);

}  // namespace

BENCHMARK_MAIN();
