// θ changes the adaptation does not make are bumpless (docs/learning.md, "Bumpless θ changes"):
// a reset, a restore and the divergence watchdog's restore ramp the applied θ over
// learning.handover_s, and a loaded θ applies from the first cycle. On a 4 kg rigid body with
// the learning paper's PID and low-pass (van Keulen, Oomen, Heemels, eq. (11)), m̂ = 1.02 m,
// learning θa (θa* = m − m̂ = −0.08 kg).
//
// The force step a θ change causes in sample k is s_k = Σᵢ (θᵢ,k − θᵢ,k−1) ψᵢ(r_k), with θ the
// applied θ and r_k the feedforward's set-point. A ramp of Δθ over N cycles bounds the
// handover's share by Σᵢ |Δθᵢ| max|ψᵢ| / N (N = handover_s · rate); the adaptation's own
// publications add their share, measured from the target the loop follows. Without the ramp
// the whole |Δθ ψ(r)| falls into one sample.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>

#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/session/servo_session.hpp"
#include "support/rigid_body.hpp"

namespace stagectl {
namespace {

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);
constexpr double kMass = test::kRigidBodyMass;

ControllerConfig rigid_body_config() {
  return test::rigid_body_learning_config();
}

// Moves of 0.1 m back and forth, long enough (0.27 s at the bounds) that an event placed in an
// acceleration phase is one with |ψ_a| near its maximum.
ProfileSpec back_and_forth(int moves) {
  ProfileSpec p;
  for (int i = 0; i < moves; ++i) {
    p.moves.push_back(MoveCommand{i % 2 == 0 ? 0.1 : 0.0, 0.05, std::nullopt});
  }
  return p;
}

PlantParams rigid_body() {
  PlantParams p;
  p.masses = {kMass};
  return p;
}

struct Sample {
  Theta applied{};
  Theta target{};
  SetpointSample reference{};
};

// Runs the session sample by sample as `stagectl sim` does (θ published after sample k applies
// from cycle k + 1); event(k, session) may act on the learning side before sample k is
// consumed, and when it returns true its θ is published at once (as the daemon's learning
// thread publishes after a reset or restore).
std::vector<Sample> run(ServoSession& session,
                        const std::function<bool(std::int64_t, ServoSession&)>& event) {
  SessionLoop& loop = session.loop();
  SessionLearning& learning = session.learning();
  ChainPlant plant(rigid_body(), 1e-4);
  const auto n = static_cast<std::int64_t>(std::ceil(session.schedule().duration() / 1e-4));
  std::vector<Sample> out;
  out.reserve(static_cast<std::size_t>(n));
  for (std::int64_t k = 0; k < n; ++k) {
    const ServoCycle cycle = loop.rt_cycle(k, plant.measured_position());
    const RtSample sample = loop.rt_sample(k, cycle);
    out.push_back({loop.theta(), loop.theta_target().theta, cycle.ff_reference});
    if (event(k, session)) loop.rt_apply(learning.target());
    if (learning.consume(sample, cycle.error)) loop.rt_apply(learning.target());
    plant.step(cycle.force);
  }
  return out;
}

// ψ of every basis at a sample, with the test's feedforward (m̂ = 1.02 m, no basis constants).
Theta psi_at(const SetpointSample& r) {
  static const FeedforwardParams ff = rigid_body_config().feedforward;
  return basis_signals(basis_input(ff, r));
}

double theta_force_step(const std::vector<Sample>& s, std::size_t k, bool target) {
  const Theta psi = psi_at(s[k].reference);
  double step = 0.0;
  for (std::size_t i = 0; i < psi.size(); ++i) {
    const double d =
        target ? s[k].target[i] - s[k - 1].target[i] : s[k].applied[i] - s[k - 1].applied[i];
    step += d * psi[i];
  }
  return std::fabs(step);
}

// The first cycle at or after `from` whose feedforward acceleration is above 90 % of the bound.
std::int64_t in_acceleration_phase(const ServoSession& session, std::int64_t from) {
  for (std::int64_t k = from;; ++k) {
    const SetpointSample r = session.schedule().sample(static_cast<double>(k) * 1e-4);
    if (std::fabs(r.acceleration) > 0.9 * 20.0) return k;
  }
}

struct StepCheck {
  double largest = 0.0;        // max s_k over the ramp
  double bound = 0.0;          // the ramp's analytic bound plus the adaptation's own steps
  double largest_theta = 0.0;  // max |θ_k − θ_{k−1}| (acceleration)
  double theta_bound = 0.0;
};

// From the first sample whose target the event changed, over the ramp and 10 ms beyond.
StepCheck check_ramp(const std::vector<Sample>& s, std::size_t first, const Theta& jump,
                     std::int64_t handover_cycles) {
  const std::size_t end =
      std::min(s.size(), first + static_cast<std::size_t>(handover_cycles) + 100);
  Theta psi_max{};
  double adaptation = 0.0;
  double adaptation_theta = 0.0;
  StepCheck c;
  for (std::size_t k = first; k < end; ++k) {
    const Theta psi = psi_at(s[k].reference);
    for (std::size_t i = 0; i < psi.size(); ++i)
      psi_max[i] = std::max(psi_max[i], std::fabs(psi[i]));
    c.largest = std::max(c.largest, theta_force_step(s, k, false));
    c.largest_theta = std::max(c.largest_theta, std::fabs(s[k].applied[kA] - s[k - 1].applied[kA]));
    if (k == first) continue;  // the target's jump there is the handover, not adaptation
    adaptation = std::max(adaptation, theta_force_step(s, k, true));
    adaptation_theta = std::max(adaptation_theta, std::fabs(s[k].target[kA] - s[k - 1].target[kA]));
  }
  const auto n = static_cast<double>(handover_cycles);
  for (std::size_t i = 0; i < jump.size(); ++i) c.bound += std::fabs(jump[i]) * psi_max[i] / n;
  c.bound = c.bound * (1.0 + 1e-9) + adaptation;
  c.theta_bound = std::fabs(jump[kA]) / n * (1.0 + 1e-9) + adaptation_theta;
  return c;
}

TEST(BumplessHandover, DefaultIsOneOverTheSlowestAdaptationRate) {
  ControllerConfig c = rigid_body_config();
  EXPECT_DOUBLE_EQ(default_handover_s(c.learning), 0.5);  // 1/ω_F, ω_F = 2 rad/s
  c.learning.learn[static_cast<std::size_t>(Basis::kSnap)] = true;
  c.learning.adaptation_rate[static_cast<std::size_t>(Basis::kSnap)] = 0.5;
  EXPECT_DOUBLE_EQ(default_handover_s(c.learning), 2.0);  // the slowest rate sets it
  c.learning.handover_s = 0.1;
  EXPECT_DOUBLE_EQ(handover_s(c.learning), 0.1);
  EXPECT_EQ(session_plan(c).handover_cycles, 1000);
}

// reset-learning (back to feedforward.theta) and restore-learning (a kept θ) both replace the
// learner (SessionLearning::replace_learner); the daemon's handlers do exactly this.
TEST(BumplessHandover, ResetAndRestoreRampTheForceWithinTheAnalyticBound) {
  for (bool reset : {true, false}) {
    ControllerConfig c = rigid_body_config();
    c.feedforward.theta[kA] = -0.08;  // the learned θa* the reset drops
    ServoSession session(c, back_and_forth(12));
    const std::int64_t N = session.plan().handover_cycles;
    ASSERT_EQ(N, 5000);  // 0.5 s at 10 kHz
    const std::int64_t k_event = in_acceleration_phase(session, 8000);
    Theta to{};                  // reset: the configuration's θ (here 0)
    if (!reset) to[kA] = -0.04;  // restore: a θ kept earlier
    const std::vector<Sample> s = run(session, [&](std::int64_t k, ServoSession& ss) {
      if (k != k_event) return false;
      ss.learning().replace_learner(ss.learning().make_learner(to));
      return true;
    });
    // The θ the loop applied at the event and the one it was handed.
    const auto first = static_cast<std::size_t>(k_event + 1);
    Theta jump{};
    for (std::size_t i = 0; i < jump.size(); ++i) jump[i] = to[i] - s[first - 1].applied[i];
    ASSERT_GT(std::fabs(jump[kA]), 0.03);
    ASSERT_GT(std::fabs(s[first].reference.acceleration), 0.9 * 20.0);
    const StepCheck check = check_ramp(s, first, jump, N);
    const double unramped = std::fabs(jump[kA] * s[first].reference.acceleration);
    EXPECT_LE(check.largest, check.bound) << (reset ? "reset" : "restore");
    EXPECT_LE(check.largest_theta, check.theta_bound) << (reset ? "reset" : "restore");
    // The bound is far below the step without the ramp (here 0.3 to 1.6 N).
    EXPECT_LT(check.bound, 0.05 * unramped);
    // After the ramp the loop applies the learner's θ again.
    ASSERT_LT(first + static_cast<std::size_t>(N), s.size());
    EXPECT_EQ(s[first + static_cast<std::size_t>(N)].applied,
              s[first + static_cast<std::size_t>(N)].target);
  }
}

// The watchdog's restore of the last good θ after a divergence freeze: the adaptation sign is
// flipped (the test-only fault injection), θa runs away, the watchdog freezes and restores.
TEST(BumplessHandover, DivergenceRestoreRampsTheForceWithinTheAnalyticBound) {
  ControllerConfig c = rigid_body_config();
  ServoSession session(c, back_and_forth(30));
  const std::int64_t N = session.plan().handover_cycles;
  std::int64_t k_freeze = -1;
  const std::vector<Sample> s = run(session, [&](std::int64_t k, ServoSession& ss) {
    if (k == 0) {
      std::unique_ptr<Learner> faulty = ss.learning().make_learner(c.feedforward.theta);
      faulty->inject_adaptation_sign_fault_for_test();
      ss.learning().replace_learner(std::move(faulty));
    }
    if (k_freeze < 0 && ss.learning().learner_status().divergence_events > 0) k_freeze = k;
    return k == 0;
  });
  ASSERT_GE(k_freeze, 0) << "the watchdog never froze";
  // The restored θ reaches the loop with the next publication after the freeze: the first
  // sample whose target differs from the one before.
  std::size_t first = static_cast<std::size_t>(k_freeze);
  while (first < s.size() && s[first].target == s[first - 1].target) ++first;
  ASSERT_LT(first, s.size());
  Theta jump{};
  for (std::size_t i = 0; i < jump.size(); ++i) {
    jump[i] = s[first].target[i] - s[first - 1].applied[i];
  }
  ASSERT_GT(std::fabs(jump[kA]), 0.01) << "the runaway was too small to test the ramp";
  const StepCheck check = check_ramp(s, first, jump, N);
  EXPECT_LE(check.largest, check.bound);
  EXPECT_LE(check.largest_theta, check.theta_bound);
  EXPECT_LT(check.theta_bound, 0.01 * std::fabs(jump[kA]));
}

// A θ loaded at start-up (the daemon's theta.json) is the session's initial θ: the loop
// applies it from cycle 0, before the stage moves, and no handover is in progress.
TEST(BumplessHandover, LoadedThetaAppliesFromTheFirstCycle) {
  ControllerConfig c = rigid_body_config();
  c.feedforward.theta[kA] = -0.08;  // as DaemonState::load hands it to the session
  ServoSession session(c, back_and_forth(2));
  const std::vector<Sample> s = run(session, [](std::int64_t, ServoSession&) { return false; });
  EXPECT_EQ(s[0].applied[kA], -0.08);
  EXPECT_EQ(session.loop().handover_remaining(), 0);
  // Every θ step in the first move is the adaptation's own: none comes from a handover.
  for (std::size_t k = 1; k < 3000; ++k) {
    ASSERT_EQ(s[k].applied, s[k].target) << k;
  }
}

}  // namespace
}  // namespace stagectl
