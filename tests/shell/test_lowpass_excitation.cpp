// The lowpass estimator's excitation rule (docs/learning.md, 4.3 "Excitation"), on the
// repository's wafer stage with every effect its plant has (Coulomb friction, 1 % force-constant
// ripple, delay, 1 nm noise), learning the six bases of config/wafer-stage-bases.yaml with the
// gain C of the wafer-stage profile (the production machine's nominal moves):
//  - on moves much shorter than the ripple period the ripple parameters are held at their θ,
//    while without the rule the noise and the other regressors drive them through the gain;
//  - Coulomb friction on moves that stay inside its velocity band (ψ = tanh(v/v_b) ≈ v/v_b, the
//    velocity basis's signal) is held, while without the rule it moves.
// The rule is off (learning.significance = 0) in each test's counterpart, so that each test
// fails without it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/summary_json.hpp"
#include "stagectl/sim/simulator.hpp"

namespace stagectl {
namespace {

using Json = nlohmann::json;

std::string repo(const std::string& rel) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + rel;
}

std::size_t basis(std::string_view name) {
  for (std::size_t i = 0; i < kBasisCount; ++i)
    if (kBasisNames[i] == name) return i;
  ADD_FAILURE() << "no basis " << name;
  return 0;
}

struct Case {
  ControllerConfig config;
  PlantParams plant;
};

// The wafer stage learning its six bases from θ*, with C from the wafer-stage profile.
Case wafer_stage_from_theta_star() {
  Case c{load_controller_config(repo("config/wafer-stage-bases.yaml")),
         load_plant_config(repo("config/plant/wafer-stage.yaml"))};
  const ProfileSpec nominal = load_profile(repo("config/profiles/wafer-stage.yaml"));
  c.config.learning.lowpass_gain = nominal_lowpass_gain(
      c.config.learning, c.config.feedback, c.config.feedforward, c.config.loop.sample_time(),
      SetpointSchedule(nominal, c.config.trajectory));
  SimOptions probe;
  probe.duration = 0.01;
  probe.learning_enabled = false;
  const Theta star = simulate(c.config, c.plant, nominal, probe).theta_optimal;
  for (std::size_t i = 0; i < kBasisCount; ++i)
    if (c.config.learning.learn[i]) c.config.feedforward.theta[i] = star[i];
  return c;
}

// Moves of ±distance about the start, a rest first (where the rule measures the noise).
ProfileSpec back_and_forth(double distance, int count, double dwell) {
  ProfileSpec p;
  p.initial_dwell = 0.5;
  for (int n = 0; n < count; ++n) {
    MoveCommand m;
    m.target = (n % 2 == 0) ? distance : 0.0;
    m.dwell = dwell;
    p.moves.push_back(m);
  }
  return p;
}

Json excitation(const SimResult& r, const ControllerConfig& config) {
  return Json::parse(sim_summary_json(r, config, 0.0)).at("learning").at("excitation");
}

// 40 moves of 20 µm (ripple period 50 mm: the ripple's phase changes by 2.5e-3 rad in a move),
// from θ* with the ripple parameters at 0: what tells the ripple from the acceleration and
// velocity bases (F_nom sin ≈ F_nom × const) is a part in 1e5 of its energy, far below the noise.
TEST(LowpassExcitation, RippleIsHeldOnMovesMuchShorterThanItsPeriod) {
  Case c = wafer_stage_from_theta_star();
  const std::size_t sin1 = basis("ripple_sin1");
  const std::size_t cos1 = basis("ripple_cos1");
  c.config.feedforward.theta[sin1] = 0.0;
  c.config.feedforward.theta[cos1] = 0.0;
  const ProfileSpec moves = back_and_forth(2.0e-5, 40, 0.03);
  const SimResult r = simulate(c.config, c.plant, moves);
  const Json ex = excitation(r, c.config);
  std::printf("rule: ripple_sin1 %.3g, ripple_cos1 %.3g, %s\n", r.theta_final[sin1],
              r.theta_final[cos1], ex.dump().c_str());
  EXPECT_GT(r.learner_status.noise_variance, 0.0);  // measured at the rest before the moves
  EXPECT_EQ(r.theta_final[sin1], 0.0);
  EXPECT_EQ(r.theta_final[cos1], 0.0);
  EXPECT_EQ(ex.at("held"), Json::array({"ripple_sin1", "ripple_cos1"}));
  // The parameters these moves do excite are not held throughout.
  EXPECT_LT(ex.at("held_share").at("acceleration").get<double>(), 0.5);

  Case off = c;
  off.config.learning.significance = 0.0;
  const SimResult o = simulate(off.config, off.plant, moves);
  std::printf("no rule: ripple_sin1 %.3g, ripple_cos1 %.3g\n", o.theta_final[sin1],
              o.theta_final[cos1]);
  // Measured: ripple_cos1 1.9e-5 after the 40 moves (θ* 0 on this plant, whose ripple phase is 0).
  EXPECT_GT(std::fabs(o.theta_final[sin1]) + std::fabs(o.theta_final[cos1]), 5.0e-6);
  EXPECT_EQ(excitation(o, off.config).at("held"), Json::array());
}

// 20 moves at 2e-5 m/s, a fifth of the Coulomb band v_b = 1e-4 m/s: tanh(v/v_b) differs from
// v/v_b by ~1 %, so Coulomb friction is all but the velocity basis. From θ* with θ_coulomb
// 0.5 N: it must stay there (without the rule it went to 0.75 N).
TEST(LowpassExcitation, CoulombIsHeldOnMovesInsideItsVelocityBand) {
  Case c = wafer_stage_from_theta_star();
  const std::size_t coulomb = basis("coulomb");
  c.config.feedforward.theta[coulomb] = 0.5;
  c.config.trajectory.velocity = 2.0e-5;
  const ProfileSpec moves = back_and_forth(1.0e-6, 20, 0.03);
  const SimResult r = simulate(c.config, c.plant, moves);
  const Json ex = excitation(r, c.config);
  std::printf("rule: coulomb %.6g, %s\n", r.theta_final[coulomb], ex.dump().c_str());
  EXPECT_EQ(r.theta_final[coulomb], 0.5);
  bool named = false;
  for (const auto& name : ex.at("held")) named = named || name == "coulomb";
  EXPECT_TRUE(named);

  Case off = c;
  off.config.learning.significance = 0.0;
  const SimResult o = simulate(off.config, off.plant, moves);
  std::printf("no rule: coulomb %.6g\n", o.theta_final[coulomb]);
  EXPECT_GT(std::fabs(o.theta_final[coulomb] - 0.5), 0.05);
}

// Until the loop has rested for a hold-off there is no noise measurement and nothing is held:
// the estimator is eq. (16) as printed, which is what keeps the papers' three-body results
// (short dwells only) as they were (results_three_body_unchanged).
TEST(LowpassExcitation, NothingIsHeldBeforeTheNoiseIsMeasured) {
  Case c = wafer_stage_from_theta_star();
  ProfileSpec moves = back_and_forth(2.0e-5, 10, 0.03);
  moves.initial_dwell = 0.0;
  const SimResult r = simulate(c.config, c.plant, moves);
  EXPECT_EQ(r.learner_status.excited_samples, 0u);
  EXPECT_EQ(excitation(r, c.config).at("held"), Json::array());
}

}  // namespace
}  // namespace stagectl
