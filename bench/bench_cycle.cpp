// One controller cycle (set-point sample + feedback + feedforward), the daemon's hot path.
// Target: < 1 µs per cycle, i.e. < 1 % of the 100 µs period at 10 kHz. With 9 bases in the
// feedforward (the four, Coulomb friction, ripple and cogging of order 1) the cycle must stay
// within 1 µs of the four bases' (BM_ControllerCycleNineBasesOverFour: both timed alternately in
// the same run, nine_minus_four_ns < 1000).
// Each run also measures a baseline in the same process — one biquad step, the smallest unit of
// the feedback path — and reports the cycle as a ratio of it, so the figure is comparable
// across machines. Per-cycle median and p99 come from timing each cycle individually; the
// cost of the clock pair itself (measured in the same run) is subtracted. BM_MachineCycle times
// the machine's whole cycle (every axis's session and the maps) for 1, 2, 4 and 6 axes against
// one SessionLoop in the same run (docs/machine.md).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "bench_timing.hpp"
#include "stagectl/control/servo.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/protocol/messages.hpp"
#include "stagectl/session/machine_session.hpp"

namespace {

using namespace stagectl;
using bench::Clock;
using bench::clock_overhead_ns;
using bench::elapsed_ns;
using bench::percentile;

const ControllerConfig& config() {
  static const ControllerConfig c =
      load_controller_config(std::string(STAGECTL_SOURCE_DIR) + "/config/three-body.yaml");
  return c;
}
const ProfileSpec& profile() {
  static const ProfileSpec p =
      load_profile(std::string(STAGECTL_SOURCE_DIR) + "/config/profiles/three-body.yaml");
  return p;
}

void BM_Biquad(benchmark::State& state) {
  Biquad section{0.1, 0.2, 0.1, -1.6, 0.64};  // a stable low-pass section
  double x = 1e-6;
  for (auto _ : state) {
    x = section.rt_step(x) * 0.5 + 1e-9;
    benchmark::DoNotOptimize(x);
  }
}
BENCHMARK(BM_Biquad);

void BM_ControllerCycle(benchmark::State& state) {
  const SetpointSchedule schedule(profile(), config().trajectory);
  ServoController servo(config().feedback, config().feedforward, schedule,
                        config().loop.sample_time());
  const Theta theta{0.0, -0.08, 0.0, -1e-7};
  const auto period = static_cast<std::int64_t>(schedule.duration() / config().loop.sample_time());
  std::int64_t k = 0;
  double y = 0.0;
  for (auto _ : state) {
    const ServoCycle c = servo.rt_cycle(k, y, theta);
    y = c.reference.position - 1e-7;  // a plausible servo error
    benchmark::DoNotOptimize(c);
    k = (k + 1) % period;
  }
}
BENCHMARK(BM_ControllerCycle);

// Per-cycle distribution: median and p99 over individually timed cycles, and the ratio to a
// biquad step timed the same way in the same run.
void BM_ControllerCycleDistribution(benchmark::State& state) {
  const SetpointSchedule schedule(profile(), config().trajectory);
  ServoController servo(config().feedback, config().feedforward, schedule,
                        config().loop.sample_time());
  Biquad section{0.1, 0.2, 0.1, -1.6, 0.64};
  const Theta theta{0.0, -0.08, 0.0, -1e-7};
  const auto period = static_cast<std::int64_t>(schedule.duration() / config().loop.sample_time());
  const double overhead = clock_overhead_ns();
  std::vector<double> cycle_ns, biquad_ns;
  cycle_ns.reserve(1 << 20);
  biquad_ns.reserve(1 << 20);
  std::int64_t k = 0;
  double y = 0.0, x = 1e-6;
  for (auto _ : state) {
    const auto t0 = Clock::now();
    const ServoCycle c = servo.rt_cycle(k, y, theta);
    const auto t1 = Clock::now();
    x = section.rt_step(x) * 0.5 + 1e-9;
    const auto t2 = Clock::now();
    benchmark::DoNotOptimize(c);
    benchmark::DoNotOptimize(x);
    y = c.reference.position - 1e-7;
    k = (k + 1) % period;
    if (cycle_ns.size() < cycle_ns.capacity()) {
      cycle_ns.push_back(elapsed_ns(t0, t1) - overhead);
      biquad_ns.push_back(elapsed_ns(t1, t2) - overhead);
    }
  }
  const double median = percentile(cycle_ns, 0.5);
  const double p99 = percentile(cycle_ns, 0.99);
  const double biquad_median = std::max(1.0, percentile(biquad_ns, 0.5));
  state.counters["cycle_median_ns"] = median;
  state.counters["cycle_p99_ns"] = p99;
  state.counters["biquad_median_ns"] = biquad_median;
  state.counters["cycle_over_biquad"] = median / biquad_median;
  state.counters["period_fraction_p99"] = p99 * 1e-9 / config().loop.sample_time();
}
BENCHMARK(BM_ControllerCycleDistribution)->Iterations(200000);

// The same cycle with 9 non-zero bases against the papers' four, alternately in one loop so that
// both see the same machine load: the medians, their difference and ratio.
void BM_ControllerCycleNineBasesOverFour(benchmark::State& state) {
  const SetpointSchedule schedule(profile(), config().trajectory);
  FeedforwardParams nine_ff = config().feedforward;
  nine_ff.bases.coulomb_band = 1e-3;
  nine_ff.bases.ripple_period = 0.05;
  nine_ff.bases.cogging_period = 0.05;
  ServoController four(config().feedback, config().feedforward, schedule,
                       config().loop.sample_time());
  ServoController nine(config().feedback, nine_ff, schedule, config().loop.sample_time());
  const Theta four_theta{0.0, -0.08, 0.0, -1e-7};
  Theta nine_theta = four_theta;
  for (const char* name :
       {"coulomb", "ripple_sin1", "ripple_cos1", "cogging_sin1", "cogging_cos1"}) {
    nine_theta[*basis_index(name)] = 1e-3;
  }
  const auto period = static_cast<std::int64_t>(schedule.duration() / config().loop.sample_time());
  const double overhead = clock_overhead_ns();
  std::vector<double> four_ns, nine_ns;
  four_ns.reserve(1 << 20);
  nine_ns.reserve(1 << 20);
  std::int64_t k = 0;
  double y4 = 0.0, y9 = 0.0;
  for (auto _ : state) {
    const auto t0 = Clock::now();
    const ServoCycle c4 = four.rt_cycle(k, y4, four_theta);
    const auto t1 = Clock::now();
    const ServoCycle c9 = nine.rt_cycle(k, y9, nine_theta);
    const auto t2 = Clock::now();
    benchmark::DoNotOptimize(c4);
    benchmark::DoNotOptimize(c9);
    y4 = c4.reference.position - 1e-7;
    y9 = c9.reference.position - 1e-7;
    k = (k + 1) % period;
    if (four_ns.size() < four_ns.capacity()) {
      four_ns.push_back(elapsed_ns(t0, t1) - overhead);
      nine_ns.push_back(elapsed_ns(t1, t2) - overhead);
    }
  }
  const double four_median = std::max(1.0, percentile(four_ns, 0.5));
  const double nine_median = percentile(nine_ns, 0.5);
  state.counters["four_median_ns"] = four_median;
  state.counters["nine_median_ns"] = nine_median;
  state.counters["nine_minus_four_ns"] = nine_median - four_median;
  state.counters["nine_over_four"] = nine_median / four_median;
  state.counters["nine_p99_ns"] = percentile(nine_ns, 0.99);
}
BENCHMARK(BM_ControllerCycleNineBasesOverFour)->Iterations(200000);

// The machine's cycle (MachineLoop::rt_step: every axis's SessionLoop::rt_step with the maps
// around them) for 1, 2, 4 and 6 axes of the three-body axis, and the single-axis SessionLoop
// alone as the baseline, all timed alternately in one loop so that they see the same load: the
// medians, the cost per axis, and machine / (axes × single) (1: the machine adds nothing per
// axis). Each loop is enabled and plays the three-body profile (then holds at its end).
struct MachineRig {
  std::vector<SetpointSchedule> schedules;
  std::unique_ptr<MachineLoop> loop;
  MachineInput input;

  explicit MachineRig(std::size_t axes) {
    MachineConfig machine = machine_of_one(config());
    for (std::size_t i = 1; i < axes; ++i) {
      // Appended: "d" + std::to_string(i) trips GCC 12's bogus -Wrestrict at -O3.
      const std::string number = std::to_string(i);
      machine.drives.push_back(DriveConfig{std::string("d").append(number), config()});
      machine.axes.push_back(AxisConfig{std::string("a").append(number), config()});
    }
    for (std::size_t i = 0; i < axes; ++i) schedules.emplace_back(profile(), config().trajectory);
    loop = std::make_unique<MachineLoop>(machine, schedules,
                                         std::vector<SessionOptions>(axes, SessionOptions{}));
    for (std::size_t j = 0; j < axes; ++j) input.drives[j].fresh = true;
    input.command = LoopCommand::kEnable;
  }
  void step(std::int64_t k) {
    input.cycle = k;
    const MachineOutput& out = loop->rt_step(input);
    input.command = LoopCommand::kNone;
    for (std::size_t j = 0; j < loop->size(); ++j) {
      input.drives[j].status = out.drives[j].enable ? EncoderStatus::kDriveEnabled : 0;
      input.drives[j].position = out.axes[j].cycle.reference.position - 1e-7;
    }
    benchmark::DoNotOptimize(out);
  }
};

void BM_MachineCycle(benchmark::State& state) {
  const SetpointSchedule schedule(profile(), config().trajectory);
  const ControllerConfig& c = config();
  SessionLoop single(c, schedule, c.feedforward.theta,
                     session_machine_settings(c, schedule, SessionOptions{}));
  LoopInput single_in;
  single_in.fresh = true;
  single_in.command = LoopCommand::kEnable;
  constexpr std::array<std::size_t, 4> kAxes = {1, 2, 4, 6};
  std::vector<std::unique_ptr<MachineRig>> rigs;
  for (const std::size_t n : kAxes) rigs.push_back(std::make_unique<MachineRig>(n));
  const double overhead = clock_overhead_ns();
  std::vector<double> single_ns;
  std::array<std::vector<double>, kAxes.size()> machine_ns;
  single_ns.reserve(1 << 18);
  for (auto& v : machine_ns) v.reserve(1 << 18);
  std::int64_t k = 0;
  for (auto _ : state) {
    single_in.cycle = k;
    const auto t0 = Clock::now();
    const LoopOutput out = single.rt_step(single_in);
    const auto t1 = Clock::now();
    benchmark::DoNotOptimize(out);
    single_in.command = LoopCommand::kNone;
    single_in.status = out.enable ? EncoderStatus::kDriveEnabled : 0;
    single_in.measured_position = out.cycle.reference.position - 1e-7;
    if (single_ns.size() < single_ns.capacity()) single_ns.push_back(elapsed_ns(t0, t1) - overhead);
    for (std::size_t r = 0; r < rigs.size(); ++r) {
      const auto a = Clock::now();
      rigs[r]->step(k);
      const auto b = Clock::now();
      if (machine_ns[r].size() < machine_ns[r].capacity()) {
        machine_ns[r].push_back(elapsed_ns(a, b) - overhead);
      }
    }
    ++k;
  }
  const double single_median = std::max(1.0, percentile(single_ns, 0.5));
  state.counters["single_median_ns"] = single_median;
  for (std::size_t r = 0; r < rigs.size(); ++r) {
    const double median = percentile(machine_ns[r], 0.5);
    const auto n = static_cast<double>(kAxes[r]);
    const std::string axes = std::to_string(kAxes[r]);
    state.counters["axes" + axes + "_median_ns"] = median;
    state.counters["axes" + axes + "_per_axis_ns"] = median / n;
    state.counters["axes" + axes + "_over_single"] = median / (n * single_median);
  }
}
BENCHMARK(BM_MachineCycle)->Iterations(200000);

}  // namespace

BENCHMARK_MAIN();
