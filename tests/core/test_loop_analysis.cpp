// Loop analysis against analytic loops, against the poles (gain margin), and against time
// simulations of the closed loop (docs/plant.md, "Loop analysis").

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <numbers>
#include <stdexcept>
#include <unsupported/Eigen/MatrixFunctions>

#include "stagectl/config/derived.hpp"
#include "stagectl/control/feedback.hpp"
#include "stagectl/control/loop_analysis.hpp"
#include "stagectl/plant/chain_plant.hpp"

namespace stagectl {
namespace {

constexpr double kTs = 1e-4;

PlantParams three_body_plant() {
  PlantParams p;
  p.masses = {1.0, 2.0, 1.0};
  p.springs = {4.0e7, 4.0e7};
  p.dampers = {20.0, 20.0};
  return p;
}

// The learning paper's feedback (van Keulen et al., Section 4; config/three-body.yaml).
FeedbackParams three_body_feedback(double gain_scale = 1.0) {
  FeedbackParams f;
  f.pid.kp = 5.9218e5 * gain_scale;
  f.pid.ki = 3.10e7 * gain_scale;
  f.pid.kd = 1.5708e3 * gain_scale;
  f.lowpass = {250.0, 0.5};
  f.notches = {{1000.0, 0.005, 0.1}, {1420.0, 0.005, 0.1}};
  f.force_limit = 0.0;  // unlimited: the analysis is of the linear loop
  return f;
}

// Closed loop in the time domain with the real controller and plant code: a unit force impulse
// at sample 0, zero reference. Returns |y| envelopes (max over each block of `block` samples).
std::vector<double> impulse_envelopes(const FeedbackParams& fb, const PlantParams& pp, int blocks,
                                      int block) {
  ChainPlant plant(pp, kTs);
  FeedbackController controller(fb, kTs);
  std::vector<double> envelopes;
  for (int b = 0; b < blocks; ++b) {
    double peak = 0.0;
    for (int k = 0; k < block; ++k) {
      const double y = plant.true_position();
      peak = std::max(peak, std::abs(y));
      const FeedbackOutput out = controller.rt_step(-y, 0.0);
      plant.step(out.force + (b == 0 && k == 0 ? 1.0 : 0.0));
    }
    envelopes.push_back(peak);
    if (!std::isfinite(peak) || peak > 1e100) break;
  }
  return envelopes;
}

TEST(RigidBodyPlant, EqualsTheMatrixExponential) {
  for (double damping : {0.0, 1e-9, 3.0, 2e4, 1e6}) {
    const double m = 4.08;
    const StateSpace s = rigid_body_plant(m, damping, kTs);
    Eigen::Matrix3d aug = Eigen::Matrix3d::Zero();
    aug(0, 1) = kTs;
    aug(1, 1) = -damping / m * kTs;
    aug(1, 2) = kTs / m;
    const Eigen::Matrix3d e = aug.exp();
    for (int i = 0; i < 2; ++i) {
      for (int j = 0; j < 2; ++j) EXPECT_NEAR(s.A(i, j), e(i, j), 1e-15) << damping;
      EXPECT_NEAR(s.B(i, 0), e(i, 2), 1e-14 * std::abs(e(i, 2))) << damping;
    }
    EXPECT_EQ(s.C(0, 0), 1.0);
    EXPECT_EQ(s.C(0, 1), 0.0);
    EXPECT_EQ(s.D(0, 0), 0.0);
  }
  // ζ = 0: the double integrator Ts²(z + 1) / (2m (z − 1)²).
  const StateSpace s = rigid_body_plant(2.0, 0.0, kTs);
  const std::complex<double> z = std::polar(1.0, 0.3);
  EXPECT_NEAR(std::abs(s.response_at(z) - kTs * kTs * (z + 1.0) / (4.0 * (z - 1.0) * (z - 1.0))),
              0.0, 1e-12 * std::abs(s.response_at(z)));
  // The plant's own rigid-body discretisation agrees.
  PlantParams single;
  single.masses = {2.0};
  single.viscous_friction = 7.0;
  const StateSpace chain = ChainPlant(single, kTs).discrete_state_space();
  const StateSpace rigid = rigid_body_plant(2.0, 7.0, kTs);
  EXPECT_NEAR((chain.A - rigid.A).cwiseAbs().maxCoeff(), 0.0, 1e-14);
  EXPECT_NEAR((chain.B - rigid.B).cwiseAbs().maxCoeff(), 0.0, 1e-20);
  EXPECT_THROW(rigid_body_plant(0.0, 0.0, kTs), std::invalid_argument);
  EXPECT_THROW(rigid_body_plant(1.0, -1.0, kTs), std::invalid_argument);
}

// First-order loop L(z) = kp b / (z − a) with a = 0.5, b = 0.1, kp = 8: everything is analytic.
// Closed-loop pole a − kp b = −0.3. |L| = 1 where |e^{jθ} − a| = kp b: cos θ = (1 + a² − 0.64)/(2a)
// = 0.61. L is real only at z = ±1; at z = −1, L = −0.8/1.5, so GM = 20 log10(1.5/0.8).
// |1 + L| = |z + 0.3| / |z − 0.5| is smallest at z = −1: 0.7/1.5.
TEST(AnalyzeLoop, FirstOrderLoopIsAnalytic) {
  FeedbackParams p;
  p.pid.kp = 8.0;
  FeedbackController c(p, kTs);
  StateSpace plant;
  plant.A = Eigen::MatrixXd::Constant(1, 1, 0.5);
  plant.B = Eigen::MatrixXd::Constant(1, 1, 0.1);
  plant.C = Eigen::MatrixXd::Constant(1, 1, 1.0);
  plant.D = Eigen::MatrixXd::Zero(1, 1);
  const LoopAnalysis a = analyze_loop(c, plant);
  EXPECT_TRUE(a.stable);
  ASSERT_EQ(a.poles.size(), 1U);
  EXPECT_NEAR(a.poles[0].real(), -0.3, 1e-12);
  EXPECT_NEAR(a.max_pole_magnitude, 0.3, 1e-12);
  const double theta = std::acos(0.61);
  EXPECT_NEAR(a.bandwidth_hz, theta / (2 * std::numbers::pi * kTs), 1e-6);
  EXPECT_NEAR(a.gain_crossover_hz, a.bandwidth_hz, 1e-9);
  const std::complex<double> at = std::polar(1.0, theta) - 0.5;
  EXPECT_NEAR(a.phase_margin_deg, 180.0 - std::arg(at) * 180.0 / std::numbers::pi, 1e-6);
  EXPECT_NEAR(a.gain_margin_db, 20.0 * std::log10(1.5 / 0.8), 1e-9);
  EXPECT_NEAR(a.phase_crossover_hz, 0.5 / kTs, 1e-9);
  EXPECT_EQ(a.lower_gain_margin_db, -std::numeric_limits<double>::infinity());
  EXPECT_NEAR(a.modulus_margin, 0.7 / 1.5, 1e-9);

  // With one sample of delay: L = 0.8 / (z (z − 0.5)); poles of z² − 0.5 z + 0.8: |z| = √0.8.
  const LoopAnalysis d = analyze_loop(c, plant, 1);
  EXPECT_TRUE(d.stable);
  EXPECT_NEAR(d.max_pole_magnitude, std::sqrt(0.8), 1e-12);
  EXPECT_NEAR(d.bandwidth_hz, a.bandwidth_hz, 1e-6);  // |z⁻¹| = 1
  EXPECT_NEAR(d.phase_margin_deg, a.phase_margin_deg - theta * 180.0 / std::numbers::pi, 1e-6);

  // kp = 20: pole at −1.5.
  p.pid.kp = 20.0;
  const LoopAnalysis u = analyze_loop(FeedbackController(p, kTs), plant);
  EXPECT_FALSE(u.stable);
  EXPECT_NEAR(u.max_pole_magnitude, 1.5, 1e-12);
  EXPECT_THROW(analyze_loop(c, plant, -1), std::invalid_argument);
}

TEST(AnalyzeLoop, ThreeBodyCaseStudy) {
  const FeedbackController c(three_body_feedback(), kTs);
  const StateSpace plant = ChainPlant(three_body_plant(), kTs).discrete_state_space();
  const LoopAnalysis a = analyze_loop(c, plant);
  std::printf(
      "three-body: stable %d, max|pole| %.6f, bandwidth %.2f Hz, modulus margin %.3f (at %.1f Hz), "
      "GM %.2f dB (at %.1f Hz), lower GM %.2f dB, PM %.2f deg (at %.2f Hz)\n",
      a.stable, a.max_pole_magnitude, a.bandwidth_hz, a.modulus_margin, a.modulus_margin_hz,
      a.gain_margin_db, a.phase_crossover_hz, a.lower_gain_margin_db, a.phase_margin_deg,
      a.gain_crossover_hz);
  EXPECT_TRUE(a.stable);
  EXPECT_LT(a.max_pole_magnitude, 1.0);
  // "Leading to a control bandwidth of ca. 100 Hz" (van Keulen et al., Section 4).
  // These gains give 77 Hz (the continuous loop: |C G| = 1 at ≈ 78 Hz, checked below), which
  // we take as the paper's rounded "ca. 100 Hz".
  EXPECT_GT(a.bandwidth_hz, 70.0);
  EXPECT_LT(a.bandwidth_hz, 110.0);
  const std::complex<double> s(0.0, 2 * std::numbers::pi * a.bandwidth_hz);
  const std::complex<double> continuous =
      feedback_continuous_response(three_body_feedback(), s) / (4.0 * s * s);
  EXPECT_NEAR(std::abs(continuous), 1.0, 0.05);
  // Sensible margins for a motion loop: |S| ≤ 6 dB-ish, PM ≥ 25°, GM ≥ 4 dB.
  EXPECT_GT(a.modulus_margin, 0.4);
  EXPECT_LT(a.modulus_margin, 1.0);
  EXPECT_GT(a.phase_margin_deg, 25.0);
  EXPECT_LT(a.phase_margin_deg, 90.0);
  EXPECT_GT(a.gain_margin_db, 4.0);
  EXPECT_TRUE(std::isfinite(a.gain_margin_db));
  // PID on a double integrator is conditionally stable: phase −270° at low frequency.
  EXPECT_LT(a.lower_gain_margin_db, 0.0);
  EXPECT_TRUE(std::isfinite(a.lower_gain_margin_db));
  // |L(j·2π·f_b)| = 1 on the exact response, and L at the phase crossover is on the negative
  // real axis with the reported magnitude.
  const auto loop = [&](double hz) {
    const std::complex<double> z = std::polar(1.0, 2 * std::numbers::pi * hz * kTs);
    return c.response_at(z) * plant.response_at(z);
  };
  EXPECT_NEAR(std::abs(loop(a.bandwidth_hz)), 1.0, 1e-9);
  const std::complex<double> lp = loop(a.phase_crossover_hz);
  EXPECT_NEAR(std::arg(lp) * 180 / std::numbers::pi, 180.0, 1e-6);
  EXPECT_NEAR(-20 * std::log10(std::abs(lp)), a.gain_margin_db, 1e-6);
  // Against the rigid-body model (the learning's plant model, m̂ = 4.08) the loop is stable too.
  const LoopAnalysis r = analyze_loop(c, rigid_body_plant(4.08, 0.0, kTs));
  EXPECT_TRUE(r.stable);
  EXPECT_NEAR(r.bandwidth_hz, a.bandwidth_hz, 0.1 * a.bandwidth_hz);
}

// The transport delay of the bus (config/derived.hpp), added to the plant's actuator delay
// as `stagectl analyze` does: a delay τ leaves |L| and so the crossover where it is and takes
// ω_c τ of phase there. The fractional delay's sampled model is e^{-jωτ} P only up to the
// aliasing of the ZOH, negligible at ω_c far below Nyquist: hence the tolerances.
TEST(AnalyzeLoop, TransportDelayCostsOmegaTauOfPhase) {
  ControllerConfig config;
  config.loop.rate_hz = 1.0 / kTs;
  config.loop.clock = LoopParams::Clock::kTimer;
  config.can.interface = "can0";  // a real bus at the CAN defaults: τ = 116.25 µs
  config.feedback = three_body_feedback();
  const double tau = transport_delay_s(config);
  ASSERT_GT(tau, kTs);
  const FeedbackController c(config.feedback, kTs);
  const PlantParams p = three_body_plant();
  const LoopAnalysis a = analyze_loop(c, ChainPlant(p, kTs).delayed_discrete_state_space(), 0);
  const PlantParams delayed = with_transport_delay(p, config);
  EXPECT_NEAR(delayed.delay_samples, tau / kTs, 1e-12);
  const LoopAnalysis b =
      analyze_loop(c, ChainPlant(delayed, kTs).delayed_discrete_state_space(), 0);
  const double expected_deg = 360.0 * a.gain_crossover_hz * tau;
  std::printf(
      "transport delay %.3f us: PM %.3f -> %.3f deg (expected -%.3f), crossover %.3f -> "
      "%.3f Hz, modulus margin %.4f -> %.4f, GM %.3f -> %.3f dB\n",
      tau * 1e6, a.phase_margin_deg, b.phase_margin_deg, expected_deg, a.gain_crossover_hz,
      b.gain_crossover_hz, a.modulus_margin, b.modulus_margin, a.gain_margin_db, b.gain_margin_db);
  EXPECT_TRUE(b.stable);
  EXPECT_NEAR(b.gain_crossover_hz, a.gain_crossover_hz, 1e-3 * a.gain_crossover_hz);
  EXPECT_NEAR(a.phase_margin_deg - b.phase_margin_deg, expected_deg, 0.02 * expected_deg);
  EXPECT_LT(b.modulus_margin, a.modulus_margin);
  EXPECT_LT(b.gain_margin_db, a.gain_margin_db);
  // Twice the delay costs twice the phase: the margin is not a fixed offset.
  PlantParams twice = p;
  twice.delay_samples = 2.0 * tau / kTs;
  const LoopAnalysis d = analyze_loop(c, ChainPlant(twice, kTs).delayed_discrete_state_space(), 0);
  EXPECT_NEAR(a.phase_margin_deg - d.phase_margin_deg, 2.0 * expected_deg, 0.04 * expected_deg);
}

// The gain margins from the frequency sweep agree with the poles: scaling the PID gains (C is
// linear in them) just inside the margin is stable, just outside is unstable.
TEST(AnalyzeLoop, GainMarginsAgreeWithThePoles) {
  const StateSpace plant = ChainPlant(three_body_plant(), kTs).discrete_state_space();
  const LoopAnalysis a = analyze_loop(FeedbackController(three_body_feedback(), kTs), plant);
  const double upper = std::pow(10.0, a.gain_margin_db / 20.0);
  const double lower = std::pow(10.0, a.lower_gain_margin_db / 20.0);
  auto stable_at = [&](double scale) {
    return analyze_loop(FeedbackController(three_body_feedback(scale), kTs), plant).stable;
  };
  EXPECT_TRUE(stable_at(upper * 0.99));
  EXPECT_FALSE(stable_at(upper * 1.01));
  EXPECT_TRUE(stable_at(lower * 1.01));
  EXPECT_FALSE(stable_at(lower * 0.99));
  // The exact fractional-delay model at a whole delay equals the delay chain of the analysis.
  PlantParams delayed = three_body_plant();
  delayed.delay_samples = 2.0;
  const LoopAnalysis via_model =
      analyze_loop(FeedbackController(three_body_feedback(), kTs),
                   ChainPlant(delayed, kTs).delayed_discrete_state_space(), 0);
  const LoopAnalysis via_chain =
      analyze_loop(FeedbackController(three_body_feedback(), kTs), plant, 2);
  EXPECT_NEAR(via_model.max_pole_magnitude, via_chain.max_pole_magnitude, 1e-9);
  EXPECT_NEAR(via_model.phase_margin_deg, via_chain.phase_margin_deg, 1e-6);
  EXPECT_NEAR(via_model.gain_margin_db, via_chain.gain_margin_db, 1e-6);
  // A fractional delay lies in between.
  delayed.delay_samples = 1.5;
  const LoopAnalysis half = analyze_loop(FeedbackController(three_body_feedback(), kTs),
                                         ChainPlant(delayed, kTs).delayed_discrete_state_space());
  EXPECT_TRUE(half.stable);
  EXPECT_LT(
      half.phase_margin_deg,
      analyze_loop(FeedbackController(three_body_feedback(), kTs), plant, 1).phase_margin_deg);
  EXPECT_GT(half.phase_margin_deg, via_chain.phase_margin_deg);
  std::printf("delay 1.5 samples (exact model): PM %.2f deg, GM %.2f dB, MM %.3f\n",
              half.phase_margin_deg, half.gain_margin_db, half.modulus_margin);
  // A delay costs exactly ω_c Ts of phase at an unchanged crossover.
  const LoopAnalysis d = analyze_loop(FeedbackController(three_body_feedback(), kTs), plant, 1);
  EXPECT_NEAR(d.bandwidth_hz, a.bandwidth_hz, 1e-6);
  EXPECT_NEAR(d.phase_margin_deg, a.phase_margin_deg - 360.0 * a.gain_crossover_hz * kTs, 1e-4);
}

TEST(AnalyzeLoop, UnstableConfigurationsAreReported) {
  const StateSpace plant = ChainPlant(three_body_plant(), kTs).discrete_state_space();
  const LoopAnalysis high =
      analyze_loop(FeedbackController(three_body_feedback(100.0), kTs), plant);
  EXPECT_FALSE(high.stable);
  EXPECT_GT(high.max_pole_magnitude, 1.0);
  // Zero and pole damping swapped: the "notches" become peaks at the resonances.
  FeedbackParams swapped = three_body_feedback();
  for (auto& n : swapped.notches) std::swap(n.zero_damping, n.pole_damping);
  const LoopAnalysis peaks = analyze_loop(FeedbackController(swapped, kTs), plant);
  EXPECT_FALSE(peaks.stable);
  std::printf("unstable: kp x100 max|pole| %.4f; swapped notch dampings max|pole| %.4f\n",
              high.max_pole_magnitude, peaks.max_pole_magnitude);
  // Without notches the resonances alone destabilise the loop? Report either way, and the
  // time simulation below checks the verdict.
  FeedbackParams none = three_body_feedback();
  none.notches.clear();
  const LoopAnalysis bare = analyze_loop(FeedbackController(none, kTs), plant);
  std::printf("no notches: stable %d max|pole| %.4f\n", bare.stable, bare.max_pole_magnitude);
}

// The pole verdict against the time domain: the impulse response envelope decays or grows at
// the rate of the largest pole, max|p|^k.
TEST(AnalyzeLoop, PolesPredictTheTimeSimulation) {
  const PlantParams pp = three_body_plant();
  const StateSpace plant = ChainPlant(pp, kTs).discrete_state_space();
  FeedbackParams swapped = three_body_feedback();
  for (auto& n : swapped.notches) std::swap(n.zero_damping, n.pole_damping);
  FeedbackParams none = three_body_feedback();
  none.notches.clear();
  for (const FeedbackParams& fb : {three_body_feedback(), three_body_feedback(100.0), swapped, none,
                                   three_body_feedback(0.05)}) {
    const LoopAnalysis a = analyze_loop(FeedbackController(fb, kTs), plant);
    // Envelope blocks of 1.5 periods of the dominant pole, so each block holds a peak.
    std::complex<double> dominant = 0.0;
    for (auto z : a.poles)
      if (std::abs(z) > std::abs(dominant)) dominant = z;
    const double period = 2 * std::numbers::pi / std::max(std::abs(std::arg(dominant)), 1e-6);
    const int block = static_cast<int>(std::clamp(1.5 * period, 100.0, 5000.0));
    const std::vector<double> env = impulse_envelopes(fb, pp, 40000 / block, block);
    ASSERT_GE(env.size(), 6U);
    // Asymptotic rate per sample from late blocks.
    const std::size_t i2 = env.size() - 1, i1 = i2 - 3;
    const double rate = std::log(env[i2] / env[i1]) / (static_cast<double>(i2 - i1) * block);
    const double predicted = std::log(a.max_pole_magnitude);
    std::printf("kp %.3g: stable %d, max|pole| %.6f, measured rate %.3e/sample, predicted %.3e\n",
                fb.pid.kp, a.stable, a.max_pole_magnitude, rate, predicted);
    if (a.stable) {
      EXPECT_LT(env.back(), 1e-3 * env.front());
    } else {
      EXPECT_GT(env.back(), 1e3 * env.front());
    }
    // Sub-dominant poles within ~1e-4 of the dominant one converge slowly: 10 %.
    EXPECT_NEAR(rate, predicted, 0.1 * std::abs(predicted) + 2e-5);
  }
}

}  // namespace
}  // namespace stagectl
