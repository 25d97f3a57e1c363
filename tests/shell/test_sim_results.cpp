// The learning results of the README, asserted on the repository's own configuration files:
// learning reduces the three-body error by ≥ 100×, converges to θ*, is unbiased under
// measurement noise, tracks mass drift, and cuts the wafer stage's settling error.
#include <gtest/gtest.h>

#include <cmath>
#include <numeric>

#include "stagectl/config/derived.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/sim/simulator.hpp"

namespace stagectl {
namespace {

std::string repo(const std::string& rel) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + rel;
}

struct Case {
  ControllerConfig config;
  PlantParams plant;
  ProfileSpec profile;
};

Case three_body() {
  return {load_controller_config(repo("config/three-body.yaml")),
          load_plant_config(repo("config/plant/three-body.yaml")),
          load_profile(repo("config/profiles/three-body.yaml"))};
}

double relative(double value, double reference) {
  return std::abs(value - reference) / std::abs(reference);
}

class ThreeBody : public ::testing::TestWithParam<EstimatorKind> {};

TEST_P(ThreeBody, LearningBeatsFixedFeedforwardAndReachesTheFloor) {
  Case c = three_body();
  c.config.learning.estimator = GetParam();
  SimOptions fixed;
  fixed.learning_enabled = false;
  const SimResult baseline = simulate(c.config, c.plant, c.profile, fixed);
  const SimResult learned = simulate(c.config, c.plant, c.profile);
  SimOptions at_optimum;
  at_optimum.fixed_theta = baseline.theta_optimal;
  const SimResult floor = simulate(c.config, c.plant, c.profile, at_optimum);

  ASSERT_GE(learned.metrics.moves, 60);
  const double reduction = baseline.metrics.last10.rms / learned.metrics.last10.rms;
  RecordProperty("reduction", std::to_string(reduction));
  EXPECT_GE(reduction, 100.0) << "fixed " << baseline.metrics.last10.rms << " learned "
                              << learned.metrics.last10.rms;
  const Theta opt = learned.theta_optimal;
  EXPECT_LT(relative(learned.theta_final[1], opt[1]), 0.01)
      << "θa " << learned.theta_final[1] << " vs θa* " << opt[1];
  EXPECT_LT(relative(learned.theta_final[3], opt[3]), 0.05)
      << "θd " << learned.theta_final[3] << " vs θd* " << opt[3];
  EXPECT_LE(learned.metrics.last10.rms, 1.5 * floor.metrics.last10.rms)
      << "learned " << learned.metrics.last10.rms << " floor " << floor.metrics.last10.rms;
  EXPECT_TRUE(learned.learning_events.empty() ||
              learned.learning_events.back().event == LearnerEvent::kWindowRestarted);
}

INSTANTIATE_TEST_SUITE_P(Estimators, ThreeBody,
                         ::testing::Values(EstimatorKind::kWindow, EstimatorKind::kLowpass),
                         [](const auto& param_info) {
                           return param_info.param == EstimatorKind::kWindow ? "window" : "lowpass";
                         });

TEST(ThreeBodyNoise, AccelerationEstimateIsUnbiasedUnderMeasurementNoise) {
  Case c = three_body();
  const SimResult clean = simulate(c.config, c.plant, c.profile);
  double sum = 0.0;
  const int seeds = 5;
  for (int seed = 1; seed <= seeds; ++seed) {
    PlantParams noisy = c.plant;
    noisy.noise_rms = 1e-9;  // 1 nm RMS white
    noisy.seed = static_cast<std::uint64_t>(seed);
    sum += simulate(c.config, noisy, c.profile).theta_final[1];
  }
  const double mean = sum / seeds;
  EXPECT_LT(relative(mean, clean.theta_final[1]), 0.01)
      << "mean θa " << mean << " noise-free " << clean.theta_final[1];
}

TEST(ThreeBodyDrift, AccelerationTracksAMassDriftWithTheAdaptationLag) {
  Case c = three_body();
  // Start at θ* so that only the drift moves θa.
  const SimResult reference = simulate(c.config, c.plant, c.profile);
  c.config.feedforward.theta = reference.theta_optimal;
  const double duration = reference.simulated_s;
  PlantParams drifting = c.plant;
  drifting.mass_drift_per_s = 0.02 / duration;  // +2 % over the run
  const SimResult r = simulate(c.config, drifting, c.profile);
  const double mass = 4.0;
  const double drift_rate = mass * drifting.mass_drift_per_s;  // dθa*/dt [kg/s]
  const double theta_star_end = reference.theta_optimal[1] + mass * 0.02;
  const double change = r.theta_final[1] - c.config.feedforward.theta[1];
  // It moved in the right direction by most of the drift ...
  EXPECT_GT(change, 0.5 * mass * 0.02);
  EXPECT_LT(r.theta_final[1], theta_star_end + 1e-3);
  // ... and lags θa*(t) by no more than a first-order tracker with rate ω_F would, allowing for
  // the fraction of time without excitation (learning gates off at standstill).
  const double omega_f = c.config.learning.adaptation_rate[1];
  const double lag = theta_star_end - r.theta_final[1];
  EXPECT_GT(lag, 0.0);
  EXPECT_LT(lag, 4.0 * drift_rate / omega_f) << "lag " << lag;
}

// On a real bus the force of cycle k reaches the drive τ after sample k (transport_delay_s):
// the simulator adds τ to the plant's actuator delay. To first order a delay τ on the force m·a
// is −m τ · jerk, so θ_j* = m τ, and the jerk parameter, learned with regressors that ignore
// the delay (as the papers' do), takes it up; the shipped [acceleration, snap] cannot.
TEST(TransportDelay, TheJerkParameterTakesUpTheBusDelay) {
  Case c = three_body();
  ASSERT_EQ(transport_delay_s(c.config), 0.0);  // vcan0 and vcan1: frames take no time
  const SimResult on_vcan = simulate(c.config, c.plant, c.profile);
  EXPECT_EQ(on_vcan.transport_delay_s, 0.0);

  c.config.can.interface = "can0";  // and the actuator frames on can1
  c.config.can.tx_interface = "can1";
  const double tau = transport_delay_s(c.config);
  ASSERT_GT(tau, 0.5 * c.config.loop.sample_time());
  SimOptions without;
  without.transport_delay = false;
  const SimResult left_out = simulate(c.config, c.plant, c.profile, without);
  EXPECT_EQ(left_out.theta_final, on_vcan.theta_final);  // the papers' loop, bit for bit
  EXPECT_EQ(left_out.metrics.last10.rms, on_vcan.metrics.last10.rms);

  const SimResult shipped = simulate(c.config, c.plant, c.profile);
  EXPECT_NEAR(shipped.transport_delay_s, tau, 1e-12);
  const double mass = 4.0;  // config/plant/three-body.yaml: 1 + 2 + 1 kg
  EXPECT_NEAR(shipped.theta_optimal[2], mass * tau, 1e-3 * mass * tau);
  // Without a jerk parameter the delay costs the settled error more than a factor 10.
  EXPECT_GT(shipped.metrics.last10.rms, 10.0 * on_vcan.metrics.last10.rms);

  c.config.learning.learn[2] = true;
  c.config.learning.instruments[2] = 1.5 * mass * tau;  // θ^IV ≈ 1.5 θ*, as for acceleration
  c.config.learning.adaptation_rate[2] = c.config.learning.adaptation_rate[1];
  const SimResult with_jerk = simulate(c.config, c.plant, c.profile);
  EXPECT_NEAR(with_jerk.theta_final[2], with_jerk.theta_optimal[2],
              0.05 * with_jerk.theta_optimal[2]);
  SimOptions at_optimum;
  at_optimum.fixed_theta = with_jerk.theta_optimal;
  const SimResult floor = simulate(c.config, c.plant, c.profile, at_optimum);
  EXPECT_LT(with_jerk.metrics.last10.rms, 1.5 * floor.metrics.last10.rms);
  EXPECT_LT(with_jerk.metrics.last10.rms, 0.1 * shipped.metrics.last10.rms);
}

// The wafer stage learns with the low-pass estimator of eq. (16), as the experimental paper
// implemented it (config/wafer-stage.yaml).
TEST(WaferStage, LearningCutsTheSettlingPeakToPeakByAtLeast45Percent) {
  const ControllerConfig config = load_controller_config(repo("config/wafer-stage.yaml"));
  const PlantParams plant = load_plant_config(repo("config/plant/wafer-stage.yaml"));
  const ProfileSpec profile = load_profile(repo("config/profiles/wafer-stage.yaml"));
  SimOptions fixed;
  fixed.learning_enabled = false;
  const SimResult baseline = simulate(config, plant, profile, fixed);
  const SimResult learned = simulate(config, plant, profile);
  ASSERT_GE(learned.metrics.settle_windows, 90);
  const double reduction =
      1.0 - learned.metrics.settle_p2p_last100 / baseline.metrics.settle_p2p_last100;
  RecordProperty("p2p_reduction", std::to_string(reduction));
  EXPECT_GE(reduction, 0.45) << "default " << baseline.metrics.settle_p2p_last100 << " learned "
                             << learned.metrics.settle_p2p_last100;
  EXPECT_LT(learned.metrics.settle_ma5ms_last100, baseline.metrics.settle_ma5ms_last100);
}

}  // namespace
}  // namespace stagectl
