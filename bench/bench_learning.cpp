// Learning step per sample (regressors, estimator, adaptation) for 4 parameters, next to one
// FeedbackController::rt_step as the baseline measured in the same run. Target:
// < 2 µs median, i.e. < 2 % of a core at 10 kHz. With 9 bases (the four, Coulomb friction,
// ripple and cogging of order 1) the target is < 5 % of a core at 10 kHz, asserted by
// BM_LearnerShareNineOverFour: the window estimator's 9-parameter step and its 4-parameter
// step alternate in blocks in the same run, each timed by the thread's CPU time;
// nine_cpu_share_at_10khz (the median block's) must stay below 0.05, else the benchmark
// reports an error and bench_learning exits with status 1; nine_over_four is the ratio to
// the 4-parameter step.
// Run with
//   bench_learning --benchmark_repetitions=10 --benchmark_report_aggregates_only=true
// BM_LearnerStepDistribution times each step alone: median and p99, and the median over the
// feedback step's, timed the same way in the same run; its core_fraction_at_10khz is the mean
// step by the wall clock, which on a loaded machine also counts the time other processes held
// the core.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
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

// The target for the learning thread with nine bases at 10 kHz: below 5 % of a core.
constexpr double kNineBasesShareTarget = 0.05;
bool g_missed_target = false;  // set by a benchmark that missed its target: exit status 1

// The window estimator's step with 9 parameters against the same step with 4 (the papers'
// bases), alternating in blocks of 128 steps so that both see the same machine load; each
// block is timed by the thread's CPU time. The share of a core is the CPU time per step over
// the 100 µs period. Its estimate is the median over the blocks: every block runs the same
// work (128 is a multiple of the warm start's re-orthonormalisation period, 32), so the
// blocks differ only by what other processes did to the caches and the core meanwhile, and
// the median leaves out those bursts where the mean (also reported) keeps them.
// Counters: the CPU time per step of each, the 9-parameter step's share of a core at 10 kHz,
// and nine_over_four, the ratio of the two (machine-independent).
void BM_LearnerShareNineOverFour(benchmark::State& state) {
  FeedforwardParams four_ff;
  four_ff.mass = 4.08;
  Learner four(four_parameters(EstimatorKind::kWindow), three_body_feedback(), four_ff, kTs);
  Learner nine(nine_parameters(EstimatorKind::kWindow), three_body_feedback(), wafer_feedforward(),
               kTs);
  std::vector<LearningSample> samples;
  for (std::int64_t k = 0; k < 4096; ++k) samples.push_back(sample_at(k));
  constexpr std::size_t kBlock = 128;
  std::size_t i4 = 0, i9 = 0;
  std::vector<double> four_ns, nine_ns;  // per step, one entry per block
  four_ns.reserve(static_cast<std::size_t>(state.max_iterations));
  nine_ns.reserve(static_cast<std::size_t>(state.max_iterations));
  for (auto _ : state) {
    const double t0 = bench::thread_cpu_ns();
    for (std::size_t n = 0; n < kBlock; ++n) {
      four.step(samples[i4]);
      i4 = (i4 + 1) & 4095u;
    }
    const double t1 = bench::thread_cpu_ns();
    for (std::size_t n = 0; n < kBlock; ++n) {
      nine.step(samples[i9]);
      i9 = (i9 + 1) & 4095u;
    }
    const double t2 = bench::thread_cpu_ns();
    benchmark::DoNotOptimize(four.theta().data());
    benchmark::DoNotOptimize(nine.theta().data());
    four_ns.push_back((t1 - t0) / static_cast<double>(kBlock));
    nine_ns.push_back((t2 - t1) / static_cast<double>(kBlock));
  }
  if (four.status().frozen || nine.status().frozen) {
    state.SkipWithError("learner froze during the benchmark");
    return;
  }
  double nine_sum = 0.0;
  for (double v : nine_ns) nine_sum += v;
  const double nine_mean = nine_sum / static_cast<double>(nine_ns.size());
  const double per_four = bench::percentile(four_ns, 0.5);
  const double per_nine = bench::percentile(nine_ns, 0.5);
  const double share_nine = per_nine * 1e-9 / kTs;
  state.counters["four_step_cpu_ns"] = per_four;
  state.counters["nine_step_cpu_ns"] = per_nine;
  state.counters["nine_cpu_share_at_10khz"] = share_nine;
  state.counters["nine_cpu_share_mean_at_10khz"] = nine_mean * 1e-9 / kTs;
  state.counters["nine_over_four"] = per_nine / per_four;
  // Every sample of the synthetic motion is excited and solved (as in the other benchmarks).
  state.counters["nine_updates_per_step"] =
      static_cast<double>(nine.status().updates) / static_cast<double>(nine.status().samples);
  if (!(share_nine < kNineBasesShareTarget)) {
    g_missed_target = true;
    const std::string message = "the 9-basis window step takes " +
                                std::to_string(100.0 * share_nine) +
                                " % of a core at 10 kHz (target: below 5 %)";
    state.SkipWithError(message.c_str());
  }
}
BENCHMARK(BM_LearnerShareNineOverFour)->Iterations(2000);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return g_missed_target ? 1 : 0;
}
