// `stagectl sim` speed (target: the three-body case at ≥ 100× real time). The counter
// realtime_factor is simulated time over wall time — a ratio against real time itself; the
// controller-only cycle of bench_cycle is the in-run baseline for what the plant and learner add.
#include <benchmark/benchmark.h>

#include <chrono>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/sim/simulator.hpp"

namespace {

using namespace stagectl;

std::string repo(const char* rel) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + rel;
}

void run_case(benchmark::State& state, const char* config_file, const char* plant_file,
              const char* profile_file, bool learning) {
  const ControllerConfig config = load_controller_config(repo(config_file));
  const PlantParams plant = load_plant_config(repo(plant_file));
  const ProfileSpec profile = load_profile(repo(profile_file));
  SimOptions options;
  options.learning_enabled = learning;
  double simulated = 0.0, wall = 0.0, samples = 0.0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    const SimResult r = simulate(config, plant, profile, options);
    wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    simulated += r.simulated_s;
    samples += r.samples;
    benchmark::DoNotOptimize(r.theta_final);
  }
  state.counters["realtime_factor"] = simulated / wall;
  state.counters["ns_per_sample"] = wall / samples * 1e9;
}

void BM_SimThreeBodyLearning(benchmark::State& state) {
  run_case(state, "config/three-body.yaml", "config/plant/three-body.yaml",
           "config/profiles/three-body.yaml", true);
}
BENCHMARK(BM_SimThreeBodyLearning)->Unit(benchmark::kMillisecond)->Iterations(5);

void BM_SimThreeBodyFixedFeedforward(benchmark::State& state) {
  run_case(state, "config/three-body.yaml", "config/plant/three-body.yaml",
           "config/profiles/three-body.yaml", false);
}
BENCHMARK(BM_SimThreeBodyFixedFeedforward)->Unit(benchmark::kMillisecond)->Iterations(5);

void BM_SimWaferStageLearning(benchmark::State& state) {
  run_case(state, "config/wafer-stage.yaml", "config/plant/wafer-stage.yaml",
           "config/profiles/wafer-stage.yaml", true);
}
BENCHMARK(BM_SimWaferStageLearning)->Unit(benchmark::kMillisecond)->Iterations(2);

}  // namespace

BENCHMARK_MAIN();
