// A resumed θ stays where it was (docs/learning.md, "A resumed θ stays where it was"): the
// three-body case (config/three-body.yaml, the demo's learning) learns θ from 0, then a second
// run starts from the learned θ, as the daemon does from theta.json. Before the estimator was
// held until warm, the window estimator's first windows of the resumed run (a few samples at
// the very start of the first move) put θa at its estimate bound: −0.08002 → −0.0861 within
// 1 ms, about 2 s to come back, and the first 10 moves' RMS error 4.7e-8 m against 2.7e-9 m
// with θ* held fixed.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/sim/simulator.hpp"

namespace stagectl {
namespace {

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);

std::string repo(const std::string& rel) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + rel;
}

std::string sci(double x) {
  std::ostringstream os;
  os << x;
  return os.str();
}

// The largest |θa − θa_ref| over the θ history between t0 and t1.
double excursion(const SimResult& r, double t0, double t1, double reference) {
  double out = 0.0;
  for (const ThetaEvent& e : r.theta_history) {
    if (e.t >= t0 && e.t <= t1) out = std::max(out, std::fabs(e.theta[kA] - reference));
  }
  return out;
}

class ResumedTheta : public ::testing::TestWithParam<EstimatorKind> {};

TEST_P(ResumedTheta, StaysWhereItWasAndTracksLikeThetaStar) {
  ControllerConfig config = load_controller_config(repo("config/three-body.yaml"));
  config.learning.estimator = GetParam();
  const PlantParams plant = load_plant_config(repo("config/plant/three-body.yaml"));
  const ProfileSpec profile = load_profile(repo("config/profiles/three-body.yaml"));

  const SimResult learned = simulate(config, plant, profile);
  ASSERT_GE(learned.moves.size(), 20u);
  // The noise of a converged θa: how far it wanders from its final value over the last 10
  // moves (the per-move least-squares optimum varies from move to move).
  const double wander = excursion(learned, learned.moves[learned.moves.size() - 10].start_time,
                                  learned.simulated_s, learned.theta_final[kA]);

  ControllerConfig resumed_config = config;
  resumed_config.feedforward.theta = learned.theta_final;
  const SimResult resumed = simulate(resumed_config, plant, profile);
  SimOptions at_optimum;
  at_optimum.fixed_theta = learned.theta_optimal;
  const SimResult floor = simulate(config, plant, profile, at_optimum);

  const double first10_end = resumed.moves[9].end_time;
  const double moved = excursion(resumed, 0.0, first10_end, learned.theta_final[kA]);
  RecordProperty("wander", sci(wander));
  RecordProperty("excursion", sci(moved));
  RecordProperty("first10_rms", sci(resumed.metrics.first10.rms));
  RecordProperty("first10_rms_theta_star", sci(floor.metrics.first10.rms));
  // Over its first 10 moves the resumed θa moves no farther than a converged θa wanders.
  EXPECT_LE(moved, 2.0 * wander) << "θa " << learned.theta_final[kA] << " wanders by " << wander;
  EXPECT_LE(resumed.metrics.first10.rms, 1.5 * floor.metrics.first10.rms)
      << "resumed " << resumed.metrics.first10.rms << " θ* " << floor.metrics.first10.rms;
}

INSTANTIATE_TEST_SUITE_P(Estimators, ResumedTheta,
                         ::testing::Values(EstimatorKind::kWindow, EstimatorKind::kLowpass),
                         [](const auto& param_info) {
                           return param_info.param == EstimatorKind::kWindow ? "window" : "lowpass";
                         });

}  // namespace
}  // namespace stagectl
