// FeedbackController: PID · low-pass · notches against the analytic continuous controller,
// time-domain behaviour (integrator, saturation, anti-windup) and the closed loop.
// Three-body values from config/three-body.yaml (van Keulen et al., Sec. 5): kd = 1.5708e3,
// kp = 5.9218e5, ki = 3.10e7, low-pass 250 Hz / β 0.5, notches 1000 and 1420 Hz
// (β_z 0.005, β_p 0.1), force limit 500 N, Ts = 1e-4 s; masses 1, 2, 1 kg, k = 4e7 N/m,
// d = 20 Ns/m.

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <complex>
#include <numbers>
#include <random>
#include <stdexcept>
#include <unsupported/Eigen/MatrixFunctions>
#include <vector>

#include "stagectl/control/feedback.hpp"

namespace stagectl {
namespace {

using cd = std::complex<double>;
constexpr double kPi = std::numbers::pi;
constexpr double kTs = 1e-4;
const cd kJ{0.0, 1.0};

constexpr double kKp = 5.9218e5, kKi = 3.10e7, kKd = 1.5708e3;
constexpr double kLpHz = 250.0, kLpBeta = 0.5;

FeedbackParams three_body() {
  FeedbackParams p;
  p.pid.form = PidParams::Form::kGains;
  p.pid.kp = kKp;
  p.pid.ki = kKi;
  p.pid.kd = kKd;
  p.lowpass = {kLpHz, kLpBeta};
  p.notches = {{1000.0, 0.005, 0.1}, {1420.0, 0.005, 0.1}};
  p.force_limit = 500.0;
  return p;
}

// The same controller in the experimental paper's form kp(1 + s/ωd + ωi/s).
FeedbackParams three_body_frequencies() {
  FeedbackParams p = three_body();
  p.pid.form = PidParams::Form::kFrequencies;
  p.pid.ki = p.pid.kd = -1.0;  // must be ignored in this form
  p.pid.wd_hz = kKp / (2.0 * kPi * kKd);
  p.pid.wi_hz = kKi / (2.0 * kPi * kKp);
  return p;
}

cd zof(double hz) {
  return std::polar(1.0, 2.0 * kPi * hz * kTs);
}
double k_warp(double hz) {
  const double w = 2.0 * kPi * hz;
  return w / std::tan(0.5 * w * kTs);
}

// Continuous pieces written out from the equations (independent of the library).
cd pid_lowpass_c(cd s) {  // van Keulen et al., eq. (11)
  const double w = 2.0 * kPi * kLpHz;
  return (kKd * s * s + kKp * s + kKi) / s * (w * w) / (s * s + 2.0 * kLpBeta * w * s + w * w);
}
cd notch_c(const NotchParams& n, cd s) {  // van Keulen et al., eq. (12)
  const double w = 2.0 * kPi * n.frequency_hz;
  return (s * s + 2.0 * n.zero_damping * w * s + w * w) /
         (s * s + 2.0 * n.pole_damping * w * s + w * w);
}
// |d ln H/d ln s| of the rational pieces, for the warping-error tolerance.
double slope_pid_lowpass(cd s) {
  const double w = 2.0 * kPi * kLpHz;
  const cd n = kKd * s * s + kKp * s + kKi, dn = 2.0 * kKd * s + kKp;
  const cd q = s * s + 2.0 * kLpBeta * w * s + w * w, dq = 2.0 * s + 2.0 * kLpBeta * w;
  return std::abs(s * (dn / n - 1.0 / s - dq / q));
}
double slope_notch(const NotchParams& p, cd s) {
  const double w = 2.0 * kPi * p.frequency_hz;
  const cd n = s * s + 2.0 * p.zero_damping * w * s + w * w,
           dn = 2.0 * s + 2.0 * p.zero_damping * w;
  const cd d = s * s + 2.0 * p.pole_damping * w * s + w * w,
           dd = 2.0 * s + 2.0 * p.pole_damping * w;
  return std::abs(s * (dn / n - dd / d));
}

TEST(PidParams, FormsConvertToTheSameGains) {
  const PidParams g = three_body().pid;
  const PidParams f = three_body_frequencies().pid;
  EXPECT_EQ(g.gain_kp(), kKp);
  EXPECT_EQ(g.gain_ki(), kKi);
  EXPECT_EQ(g.gain_kd(), kKd);
  EXPECT_NEAR(f.gain_kp(), kKp, 1e-12 * kKp);
  EXPECT_NEAR(f.gain_ki(), kKi, 1e-12 * kKi);  // kp ωi
  EXPECT_NEAR(f.gain_kd(), kKd, 1e-12 * kKd);  // kp / ωd
  PidParams no_d = f;
  no_d.wd_hz = 0.0;  // 0 means no derivative action
  EXPECT_EQ(no_d.gain_kd(), 0.0);
}

TEST(FeedbackContinuous, MatchesEquations11And12) {
  const FeedbackParams p = three_body();
  const FeedbackParams pf = three_body_frequencies();
  for (const double hz : {0.3, 10.0, 100.0, 250.0, 1000.0, 1420.0, 3000.0}) {
    const cd s = kJ * 2.0 * kPi * hz;
    const cd expected = pid_lowpass_c(s) * notch_c(p.notches[0], s) * notch_c(p.notches[1], s);
    EXPECT_LT(std::abs(feedback_continuous_response(p, s) - expected), 1e-12 * std::abs(expected));
    EXPECT_LT(std::abs(feedback_continuous_response(p, s, false) - pid_lowpass_c(s)),
              1e-12 * std::abs(pid_lowpass_c(s)));
    // Experimental paper, eq. (2): kp (1 + s/ωd + ωi/s) · LP.
    const double wd = 2.0 * kPi * pf.pid.wd_hz, wi = 2.0 * kPi * pf.pid.wi_hz;
    const double w = 2.0 * kPi * kLpHz;
    const cd eq2 =
        kKp * (1.0 + s / wd + wi / s) * (w * w) / (s * s + 2.0 * kLpBeta * w * s + w * w);
    EXPECT_LT(std::abs(feedback_continuous_response(pf, s, false) - eq2), 1e-12 * std::abs(eq2));
  }
}

TEST(FeedbackController, BothFormsGiveTheSameDiscreteController) {
  const FeedbackController a(three_body(), kTs);
  const FeedbackController b(three_body_frequencies(), kTs);
  for (double hz = 0.5; hz < 4999.0; hz *= 1.1) {
    const cd ha = a.frequency_response(hz);
    EXPECT_LT(std::abs(b.frequency_response(hz) - ha), 1e-10 * std::abs(ha)) << hz;
  }
}

// The realisation: C_d(z) = (ki Ts/2)(z+1)/(z-1) + Tustin_{K_lp}[PID·LP − ki/s]. By the bilinear
// identity, at every frequency: C_d(e^{jωTs}) = ki/(j (2/Ts) tan(ωTs/2)) + R(j K_lp tan(ωTs/2)).
TEST(FeedbackController, PidLowpassObeysTheBilinearIdentity) {
  for (const auto& params : {three_body(), three_body_frequencies()}) {
    const FeedbackController c(params, kTs, /*include_notches=*/false);
    const double k_lp = k_warp(kLpHz);
    for (double hz = 0.5; hz < 4999.0; hz *= 1.05) {
      const double t = std::tan(kPi * hz * kTs);
      const cd s_lp = kJ * k_lp * t;
      const cd expected = kKi / (kJ * (2.0 / kTs) * t) + (pid_lowpass_c(s_lp) - kKi / s_lp);
      const cd got = c.frequency_response(hz);
      EXPECT_LT(std::abs(got - expected), 1e-9 * std::abs(expected)) << hz;
    }
    // At the cut-off the non-integral part is exact, and the integral part is the plain
    // Tustin integrator: the deviation from C(jω_lp) is exactly ki/(jω)·((ωTs/2)/tan − 1).
    const double w = 2.0 * kPi * kLpHz;
    const double x = 0.5 * w * kTs;
    const cd deviation = kKi / (kJ * w) * (x / std::tan(x) - 1.0);
    const cd c_lp = pid_lowpass_c(kJ * w);
    EXPECT_LT(std::abs(c.frequency_response(kLpHz) - (c_lp + deviation)), 1e-9 * std::abs(c_lp));
    EXPECT_LT(std::abs(deviation), 2e-5 * std::abs(c_lp));  // (x²/3)·ki/ω ≪ |C|
  }
}

// Up to 1 kHz the discrete controller follows C(jω) to within the derived warping error:
// each piece H is evaluated at ω(1+δ), δ = K tan(ωTs/2)/ω − 1, so
// |C_d/C − 1| ≲ Σ |d ln H/d ln s| |δ_H| (first order).
TEST(FeedbackController, CloseToContinuousUpTo1kHz) {
  const FeedbackParams p = three_body();
  const FeedbackController c(p, kTs);
  double worst_ratio = 0.0;
  for (double hz = 1.0; hz <= 1000.0; hz *= 1.03) {
    const double w = 2.0 * kPi * hz;
    const cd s = kJ * w;
    const double t = std::tan(0.5 * w * kTs);
    const double delta_i = (2.0 / kTs) * t / w - 1.0;
    const double delta_lp = k_warp(kLpHz) * t / w - 1.0;
    double tol = slope_pid_lowpass(s) * std::max(std::abs(delta_i), std::abs(delta_lp));
    for (const auto& n : p.notches) {
      tol += slope_notch(n, s) * std::abs(k_warp(n.frequency_hz) * t / w - 1.0);
    }
    const cd cc = feedback_continuous_response(p, s);
    const double err = std::abs(c.frequency_response(hz) / cc - 1.0);
    EXPECT_LE(err, 1.5 * tol + 1e-9) << hz;
    worst_ratio = std::max(worst_ratio, err / tol);
    // Around the ~100 Hz crossover the discrete controller is within 0.5 % (gain and phase).
    if (hz <= 200.0) {
      EXPECT_LT(err, 5e-3) << hz;
    }
  }
  EXPECT_GT(worst_ratio, 0.1);  // the tolerance is the right order, not vacuous
}

TEST(FeedbackController, NotchesAreExactAtTheirCentres) {
  const FeedbackParams p = three_body();
  const FeedbackController c(p, kTs);
  const auto& sections = c.notch_filters().sections();
  ASSERT_EQ(sections.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    const double hz = p.notches[i].frequency_hz;
    const cd expected = notch_c(p.notches[i], kJ * 2.0 * kPi * hz);
    EXPECT_LT(std::abs(sections[i].response_at(zof(hz)) - expected), 1e-9 * std::abs(expected));
    // Depth at the centre: β_z / β_p.
    EXPECT_NEAR(std::abs(sections[i].response_at(zof(hz))), 0.005 / 0.1, 1e-9 * 0.05);
  }
  const FeedbackController without(p, kTs, false);
  EXPECT_TRUE(without.notch_filters().sections().empty());
  const cd ratio = c.frequency_response(1000.0) / without.frequency_response(1000.0);
  EXPECT_LT(
      std::abs(ratio - sections[0].response_at(zof(1000.0)) * sections[1].response_at(zof(1000.0))),
      1e-12);
}

std::vector<FeedbackParams> variants() {
  std::vector<FeedbackParams> v{three_body(), three_body_frequencies()};
  FeedbackParams no_lp = three_body();
  no_lp.lowpass.frequency_hz = 0.0;  // backward-difference derivative
  v.push_back(no_lp);
  FeedbackParams pi_only = no_lp;
  pi_only.pid.kd = 0.0;
  v.push_back(pi_only);
  FeedbackParams pd_lp = three_body();
  pd_lp.pid.ki = 0.0;
  v.push_back(pd_lp);
  return v;
}

TEST(FeedbackController, StateSpaceEqualsResponse) {
  for (const auto& params : variants()) {
    for (const bool notches : {false, true}) {
      const FeedbackController c(params, kTs, notches);
      const StateSpace ss = c.state_space();
      for (double hz = 0.5; hz < 4999.0; hz *= 1.2) {
        const cd h = c.frequency_response(hz);
        EXPECT_LT(std::abs(ss.response_at(zof(hz)) - h), 1e-9 * std::abs(h)) << hz;
      }
    }
  }
}

TEST(FeedbackController, WithoutLowpassUsesBackwardDifferenceDerivative) {
  FeedbackParams p = three_body();
  p.lowpass.frequency_hz = 0.0;
  const FeedbackController c(p, kTs, false);
  for (const double hz : {1.0, 100.0, 2000.0}) {
    const cd z = zof(hz);
    const cd expected = kKp + 0.5 * kKi * kTs * (z + 1.0) / (z - 1.0) + kKd * (1.0 - 1.0 / z) / kTs;
    EXPECT_LT(std::abs(c.response_at(z) - expected), 1e-12 * std::abs(expected));
  }
}

TEST(FeedbackController, RtStepMatchesStateSpaceSimulation) {
  for (const auto& base : variants()) {
    FeedbackParams params = base;
    params.force_limit = 0.0;  // linear
    FeedbackController c(params, kTs);
    const StateSpace ss = c.state_space();
    Eigen::VectorXd x = Eigen::VectorXd::Zero(ss.order());
    std::mt19937 rng(7);
    std::normal_distribution<double> noise(0.0, 1e-6);
    double max_u = 0.0, max_err = 0.0;
    for (int k = 0; k < 20000; ++k) {
      const double e = 1e-5 * std::sin(2.0 * kPi * 37.0 * k * kTs) + noise(rng);
      const double ff = 3.0 * std::cos(2.0 * kPi * 11.0 * k * kTs);
      const double y = (ss.C * x)(0, 0) + ss.D(0, 0) * e;
      x = ss.A * x + ss.B * e;
      const FeedbackOutput out = c.rt_step(e, ff);
      EXPECT_FALSE(out.saturated);
      EXPECT_DOUBLE_EQ(out.force, out.feedback + ff);
      max_err = std::max(max_err, std::abs(out.feedback - y));
      max_u = std::max(max_u, std::abs(y));
    }
    EXPECT_LT(max_err, 1e-9 * max_u);
  }
}

TEST(FeedbackController, IntegratesConstantErrorAtRateKi) {
  const double e0 = 1e-6;
  const int n = 3000;  // 0.3 s, far beyond the ~1.6 ms filter transients
  for (const bool notches : {false, true}) {
    FeedbackController c(three_body(), kTs, notches);
    double previous_integrator = 0.0, u = 0.0, previous_u = 0.0;
    for (int k = 0; k < n; ++k) {
      previous_u = u;
      u = c.rt_step(e0, 0.0).feedback;
      const double increment = c.integrator() - previous_integrator;
      previous_integrator = c.integrator();
      // Trapezoid: the first sample integrates half an interval, then exactly ki e0 Ts each.
      const double expected = (k == 0 ? 0.5 : 1.0) * kKi * e0 * kTs;
      EXPECT_NEAR(increment, expected, 1e-9 * expected) << k;
    }
    EXPECT_NEAR(c.integrator(), kKi * e0 * kTs * (n - 0.5), 1e-9 * c.integrator());
    // The output ramps at ki e0. Its offset from the integral: R(0) e0 = (kp − 2β ki/ω_lp) e0
    // from the non-integral part (Tustin is exact at DC), plus the notches' ramp lag: a ramp
    // of slope a through N gives a·N'(0) with N'(0) = 2(β_z − β_p)/ω, and the pre-warped
    // Tustin notch behaves near DC as N(s·K Ts/2), K Ts/2 = x0/tan(x0), x0 = ω Ts/2.
    EXPECT_NEAR((u - previous_u) / kTs, kKi * e0, 1e-6 * kKi * e0);
    double offset = (kKp - 2.0 * kLpBeta * kKi / (2.0 * kPi * kLpHz)) * e0;
    if (notches) {
      for (const auto& p : three_body().notches) {
        const double w = 2.0 * kPi * p.frequency_hz;
        const double x0 = 0.5 * w * kTs;
        offset += kKi * e0 * 2.0 * (p.zero_damping - p.pole_damping) / w * (x0 / std::tan(x0));
      }
    }
    EXPECT_NEAR(u - c.integrator(), offset, 1e-6 * std::abs(offset)) << notches;
  }
}

TEST(FeedbackController, ImpulseLeavesItsAreaTimesKiInTheIntegrator) {
  FeedbackController c(three_body(), kTs);
  const double area = 2e-9;  // m·s
  c.rt_step(area / kTs, 0.0);
  for (int k = 0; k < 5000; ++k) c.rt_step(0.0, 0.0);
  EXPECT_NEAR(c.integrator(), kKi * area, 1e-12 * kKi * area);
  // And the output settles to that integral force (everything else decays).
  EXPECT_NEAR(c.rt_step(0.0, 0.0).feedback, kKi * area, 1e-6 * kKi * area);
}

TEST(FeedbackController, UnlimitedWhenForceLimitNotPositive) {
  FeedbackParams p = three_body();
  p.force_limit = 0.0;
  FeedbackController c(p, kTs);
  FeedbackOutput out;
  for (int k = 0; k < 100; ++k) out = c.rt_step(1e-2, 1e4);
  EXPECT_FALSE(out.saturated);
  EXPECT_GT(out.force, 1e4);
  EXPECT_DOUBLE_EQ(out.force, out.feedback + 1e4);
}

struct SaturationRun {
  std::vector<double> force, integrator;
  std::vector<bool> saturated;
};

SaturationRun run_step(FeedbackController& c, double e0, int on_samples, int off_samples) {
  SaturationRun r;
  for (int k = 0; k < on_samples + off_samples; ++k) {
    const FeedbackOutput out = c.rt_step(k < on_samples ? e0 : 0.0, 0.0);
    r.force.push_back(out.force);
    r.integrator.push_back(c.integrator());
    r.saturated.push_back(out.saturated);
  }
  return r;
}

TEST(FeedbackController, AntiWindupHoldsIntegratorAndRecoversQuickly) {
  const double e0 = 1e-3;          // kp e0 = 592 N > 500 N
  const int on = 500, off = 1000;  // 50 ms saturated, then the error vanishes
  FeedbackController limited(three_body(), kTs);
  const SaturationRun r = run_step(limited, e0, on, off);

  int onset = -1;
  for (int k = 0; k < on; ++k) {
    if (r.saturated[static_cast<std::size_t>(k)]) {
      onset = k;
      break;
    }
  }
  ASSERT_GE(onset, 0);
  ASSERT_LT(onset, 50);
  double max_integrator = 0.0;
  for (int k = onset; k < on; ++k) {
    const auto i = static_cast<std::size_t>(k);
    if (r.saturated[i]) {
      EXPECT_EQ(r.force[i], 500.0);
      // While saturated the integrator does not move further towards the limit.
      EXPECT_LE(r.integrator[i], r.integrator[i - 1]) << k;
    } else {
      EXPECT_LE(r.force[i], 500.0);
    }
    max_integrator = std::max(max_integrator, r.integrator[i]);
  }
  // The filtered step response dips briefly below the limit; only then does it integrate.
  // Integral force stays a small fraction of the ≈1549 N it would wind up to.
  EXPECT_LT(max_integrator, 200.0);
  EXPECT_TRUE(r.saturated[on - 1]);
  const double held = r.integrator[on - 1];
  EXPECT_GT(held, 0.0);

  // Without anti-windup the integral would have reached ki e0 (on − ½) Ts ≈ 1549 N and kept
  // the output at the limit long after the error vanished.
  FeedbackParams unlimited_params = three_body();
  unlimited_params.force_limit = 0.0;
  FeedbackController unlimited(unlimited_params, kTs);
  const SaturationRun u = run_step(unlimited, e0, on, off);
  EXPECT_NEAR(u.integrator[on - 1], kKi * e0 * kTs * (on - 0.5), 1e-9 * u.integrator[on - 1]);
  EXPECT_GT(u.force.back(), 1000.0);  // a naively clamped controller stays saturated

  // Recovery: out of saturation within 2 ms of the error vanishing.
  int recovered = -1;
  for (int k = on; k < on + off; ++k) {
    if (!r.saturated[static_cast<std::size_t>(k)]) {
      recovered = k - on;
      break;
    }
  }
  ASSERT_GE(recovered, 0);
  EXPECT_LT(recovered, 20);
  EXPECT_FALSE(r.saturated.back());
  // Once out of saturation the trapezoid finishes the last half interval of e0, and the
  // output settles on the integral force.
  const double final_integral = held + 0.5 * kKi * e0 * kTs;
  EXPECT_NEAR(r.integrator.back(), final_integral, 1e-9 * final_integral);
  EXPECT_NEAR(r.force.back(), final_integral, 1e-6 * final_integral);

  // Symmetric in the other direction.
  FeedbackController negative(three_body(), kTs);
  const SaturationRun n = run_step(negative, -e0, on, off);
  for (std::size_t i = 0; i < n.force.size(); ++i) {
    EXPECT_EQ(n.force[i], -r.force[i]);
    EXPECT_EQ(n.integrator[i], -r.integrator[i]);
  }
}

TEST(FeedbackController, IntegrationOutOfSaturationContinues) {
  // Saturated by the feedforward: an error pushing further in is not integrated, an error
  // pulling out is.
  FeedbackController c(three_body(), kTs);
  for (int k = 0; k < 10; ++k) {
    const FeedbackOutput out = c.rt_step(1e-7, 600.0);
    EXPECT_TRUE(out.saturated);
    EXPECT_EQ(out.force, 500.0);
  }
  EXPECT_EQ(c.integrator(), 0.0);
  double before = c.integrator();
  c.rt_step(-1e-7, 600.0);  // trapezoid increment c(e + e_prev) = 0: still nothing
  c.rt_step(-1e-7, 600.0);
  EXPECT_LT(c.integrator(), before);
  // Saturated at the negative limit: a negative error is held, a positive one integrated.
  before = c.integrator();
  c.rt_step(-1e-7, -600.0);
  c.rt_step(-1e-7, -600.0);
  EXPECT_EQ(c.integrator(), before);
  c.rt_step(1e-7, -600.0);
  c.rt_step(1e-7, -600.0);
  EXPECT_GT(c.integrator(), before);
}

TEST(FeedbackController, ResetRestoresInitialState) {
  FeedbackController c(three_body(), kTs);
  std::vector<double> first;
  for (int k = 0; k < 300; ++k) first.push_back(c.rt_step(1e-4 * std::sin(0.01 * k), 5.0).force);
  c.reset();
  EXPECT_EQ(c.integrator(), 0.0);
  for (int k = 0; k < 300; ++k) {
    EXPECT_EQ(c.rt_step(1e-4 * std::sin(0.01 * k), 5.0).force, first[static_cast<std::size_t>(k)]);
  }
}

TEST(FeedbackController, RejectsBadParameters) {
  EXPECT_THROW(FeedbackController(three_body(), 0.0), std::invalid_argument);
  EXPECT_THROW(FeedbackController(three_body(), -kTs), std::invalid_argument);
  FeedbackParams p = three_body();
  p.lowpass.frequency_hz = 5000.0;
  EXPECT_THROW(FeedbackController(p, kTs), std::invalid_argument);
  p = three_body();
  p.lowpass.damping = 0.0;
  EXPECT_THROW(FeedbackController(p, kTs), std::invalid_argument);
  p = three_body();
  p.notches[1].frequency_hz = 0.0;
  EXPECT_THROW(FeedbackController(p, kTs), std::invalid_argument);
  p = three_body();
  p.notches[0].pole_damping = 0.0;
  EXPECT_THROW(FeedbackController(p, kTs), std::invalid_argument);
  p = three_body();
  p.force_limit = std::nan("");
  EXPECT_THROW(FeedbackController(p, kTs), std::invalid_argument);
  p = three_body();
  p.pid.kp = -1.0;
  EXPECT_THROW(FeedbackController(p, kTs), std::invalid_argument);
  p = three_body_frequencies();
  p.pid.wi_hz = -1.0;
  EXPECT_THROW(FeedbackController(p, kTs), std::invalid_argument);
  // Notches excluded: their parameters are still validated (the config is wrong either way).
  p = three_body();
  p.notches[0].frequency_hz = 6000.0;
  EXPECT_THROW(FeedbackController(p, kTs, false), std::invalid_argument);
}

// ZOH discretisation of a continuous SISO model by the augmented matrix exponential.
StateSpace zoh(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& c) {
  const Eigen::Index n = a.rows();
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(n + 1, n + 1);
  m.topLeftCorner(n, n) = a * kTs;
  m.topRightCorner(n, 1) = b * kTs;
  const Eigen::MatrixXd e = m.exp();
  return StateSpace{e.topLeftCorner(n, n), e.topRightCorner(n, 1), c, Eigen::MatrixXd::Zero(1, 1)};
}

StateSpace rigid_body(double mass) {
  Eigen::MatrixXd a(2, 2), b(2, 1), c(1, 2);
  a << 0.0, 1.0, 0.0, 0.0;
  b << 0.0, 1.0 / mass;
  c << 1.0, 0.0;
  return zoh(a, b, c);
}

// Three-body chain 1-2-1 kg, k = 4e7 N/m, d = 20 Ns/m, force and measurement on body 0.
StateSpace three_body_plant() {
  const double m[3] = {1.0, 2.0, 1.0};
  const double k = 4e7, d = 20.0;
  Eigen::Matrix3d kmat, dmat;
  kmat << k, -k, 0.0, -k, 2.0 * k, -k, 0.0, -k, k;
  dmat << d, -d, 0.0, -d, 2.0 * d, -d, 0.0, -d, d;
  const Eigen::Matrix3d minv = Eigen::Vector3d(1.0 / m[0], 1.0 / m[1], 1.0 / m[2]).asDiagonal();
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(6, 6), b = Eigen::MatrixXd::Zero(6, 1);
  Eigen::MatrixXd c = Eigen::MatrixXd::Zero(1, 6);
  a.topRightCorner(3, 3) = Eigen::Matrix3d::Identity();
  a.bottomLeftCorner(3, 3) = -minv * kmat;
  a.bottomRightCorner(3, 3) = -minv * dmat;
  b(3, 0) = 1.0 / m[0];
  c(0, 0) = 1.0;
  return zoh(a, b, c);
}

double max_closed_loop_pole(const StateSpace& loop) {
  // Unity negative feedback e = −y around L (strictly proper plant: D = 0).
  const Eigen::MatrixXd acl = loop.A - loop.B * loop.C / (1.0 + loop.D(0, 0));
  const Eigen::EigenSolver<Eigen::MatrixXd> es(acl);
  return es.eigenvalues().cwiseAbs().maxCoeff();
}

TEST(FeedbackClosedLoop, StabilisesFourKilogramRigidBodyAndThreeBodyPlant) {
  const FeedbackController c(three_body(), kTs);
  const StateSpace loop = series(c.state_space(), rigid_body(4.0));
  EXPECT_LT(max_closed_loop_pole(loop), 1.0);
  // Bandwidth: first crossing of |L| = 1, "ca. 100 Hz" in van Keulen et al., Sec. 5.
  double bandwidth = 0.0;
  for (double hz = 1.0; hz < 1000.0; hz *= 1.002) {
    if (std::abs(loop.response_at(zof(hz))) < 1.0) {
      bandwidth = hz;
      break;
    }
  }
  EXPECT_GT(bandwidth, 60.0);
  EXPECT_LT(bandwidth, 150.0);
  EXPECT_LT(max_closed_loop_pole(series(c.state_space(), three_body_plant())), 1.0);
}

TEST(FeedbackClosedLoop, RejectsConstantForceDisturbanceInTimeDomain) {
  // rt_step in the loop with the ZOH rigid body: a 10 N step disturbance gives a transient
  // error of about F/(kp + ...) and the integral action brings it back to zero.
  FeedbackController c(three_body(), kTs);
  const StateSpace plant = rigid_body(4.0);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(2);
  double peak = 0.0, y = 0.0;
  const double disturbance = 10.0;
  for (int k = 0; k < 5000; ++k) {  // 0.5 s
    y = (plant.C * x)(0, 0);
    const FeedbackOutput out = c.rt_step(-y, 0.0);
    EXPECT_FALSE(out.saturated);
    x = plant.A * x + plant.B * (out.force + disturbance);
    peak = std::max(peak, std::abs(y));
  }
  EXPECT_GT(peak, 0.1 * disturbance / kKp);
  EXPECT_LT(std::abs(y), 1e-3 * peak);
  // The integrator carries the disturbance: ki∫e = −F at steady state.
  EXPECT_NEAR(c.integrator(), -disturbance, 1e-3 * disturbance);
}

}  // namespace
}  // namespace stagectl
