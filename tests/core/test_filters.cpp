// Tustin discretisation, biquads and cascades against the analytic continuous responses.
// Three-body values (config/three-body.yaml, van Keulen et al., Sec. 5): Ts = 1e-4 s,
// low-pass 250 Hz / β 0.5, notches 1000 and 1420 Hz with β_z 0.005, β_p 0.1.

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <numbers>
#include <stdexcept>
#include <vector>

#include "stagectl/control/filters.hpp"
#include "stagectl/dynamics/state_space.hpp"

namespace stagectl {
namespace {

using cd = std::complex<double>;
constexpr double kPi = std::numbers::pi;
constexpr double kTs = 1e-4;
const cd kJ{0.0, 1.0};

ContinuousSection lowpass(double hz, double beta) {
  const double w = 2.0 * kPi * hz;
  return {{w * w, 0.0, 0.0}, {w * w, 2.0 * beta * w, 1.0}};
}

ContinuousSection notch(double hz, double beta_z, double beta_p) {
  const double w = 2.0 * kPi * hz;
  return {{w * w, 2.0 * beta_z * w, 1.0}, {w * w, 2.0 * beta_p * w, 1.0}};
}

cd zof(double hz) {
  return std::polar(1.0, 2.0 * kPi * hz * kTs);
}

double warp_k(double prewarp_hz) {
  if (prewarp_hz == 0.0) return 2.0 / kTs;
  const double w0 = 2.0 * kPi * prewarp_hz;
  return w0 / std::tan(0.5 * w0 * kTs);
}

// d ln H / d ln s = s (N'/N − D'/D): first-order sensitivity of H to a relative change of
// frequency. Used to derive the expected warping error below.
double log_slope(const ContinuousSection& c, cd s) {
  const cd n = c.num[0] + s * (c.num[1] + s * c.num[2]);
  const cd dn = c.num[1] + 2.0 * s * c.num[2];
  const cd d = c.den[0] + s * (c.den[1] + s * c.den[2]);
  const cd dd = c.den[1] + 2.0 * s * c.den[2];
  return std::abs(s * (dn / n - dd / d));
}

struct Case {
  const char* name;
  ContinuousSection section;
  double prewarp_hz;
};

std::vector<Case> cases() {
  return {
      {"lowpass250_prewarped", lowpass(250.0, 0.5), 250.0},
      {"lowpass250_plain", lowpass(250.0, 0.5), 0.0},
      {"notch1000", notch(1000.0, 0.005, 0.1), 1000.0},
      {"notch1420", notch(1420.0, 0.005, 0.1), 1420.0},
      {"first_order_lead", {{2.0 * kPi * 50.0, 1.0, 0.0}, {2.0 * kPi * 500.0, 1.0, 0.0}}, 100.0},
  };
}

TEST(Tustin, ExactAtPrewarpFrequency) {
  for (const auto& c : cases()) {
    if (c.prewarp_hz == 0.0) continue;
    const Biquad b = tustin(c.section, kTs, c.prewarp_hz);
    const cd hd = b.response_at(zof(c.prewarp_hz));
    const cd hc = c.section.response_at(kJ * 2.0 * kPi * c.prewarp_hz);
    EXPECT_LT(std::abs(hd / hc - 1.0), 1e-9) << c.name;
  }
}

// Bilinear identity: H_d(e^{jωTs}) = H_c(j K tan(ωTs/2)) at every frequency below Nyquist.
TEST(Tustin, WarpedFrequencyIdentity) {
  for (const auto& c : cases()) {
    const Biquad b = tustin(c.section, kTs, c.prewarp_hz);
    const double k = warp_k(c.prewarp_hz);
    for (double hz = 1.0; hz < 4999.0; hz *= 1.07) {
      const double wc = k * std::tan(kPi * hz * kTs);
      const cd hd = b.response_at(zof(hz));
      const cd hc = c.section.response_at(kJ * wc);
      EXPECT_LT(std::abs(hd - hc), 1e-9 * std::abs(hc) + 1e-12) << c.name << " at " << hz;
    }
  }
}

// Below Nyquist/10 the discrete response follows the continuous one at the same frequency,
// to within the warping error: H_d(ω) = H_c(ω (1+δ)) with δ = K tan(ωTs/2)/ω − 1, so to
// first order |H_d/H_c − 1| ≈ |d ln H/d ln s| |δ|. Plain Tustin gives δ ≈ (ωTs)²/12.
TEST(Tustin, CloseBelowTenthOfNyquist) {
  for (const auto& c : cases()) {
    const Biquad b = tustin(c.section, kTs, c.prewarp_hz);
    const double k = warp_k(c.prewarp_hz);
    for (double hz = 1.0; hz <= 500.0; hz *= 1.05) {
      const double w = 2.0 * kPi * hz;
      const double delta = k * std::tan(0.5 * w * kTs) / w - 1.0;
      if (c.prewarp_hz == 0.0) {
        EXPECT_LT(std::abs(delta), 1.01 * (w * kTs) * (w * kTs) / 12.0);
      }
      const cd s = kJ * w;
      const double expected = log_slope(c.section, s) * std::abs(delta);
      const double err = std::abs(b.response_at(zof(hz)) / c.section.response_at(s) - 1.0);
      // 1.5×: room for the second-order term.
      EXPECT_LE(err, 1.5 * expected + 1e-12) << c.name << " at " << hz;
      if (c.prewarp_hz > 0.0 && hz <= c.prewarp_hz) {
        // Below ω0, pre-warping compresses frequency by at most tan(x0)/x0, x0 = ω0 Ts/2.
        const double x0 = kPi * c.prewarp_hz * kTs;
        EXPECT_LE(std::abs(delta), std::tan(x0) / x0 - 1.0 + 1e-12) << c.name << " at " << hz;
      }
    }
  }
}

TEST(Tustin, NotchDepthAtCentreIsDampingRatio) {
  for (const double hz : {1000.0, 1420.0}) {
    const Biquad b = tustin(notch(hz, 0.005, 0.1), kTs, hz);
    EXPECT_NEAR(std::abs(b.response_at(zof(hz))), 0.005 / 0.1, 1e-9 * 0.05);
    // Unit gain at DC (z = 1 maps to s = 0 exactly) and at Nyquist (s → ∞).
    EXPECT_NEAR(std::abs(b.response_at(cd{1.0, 0.0})), 1.0, 1e-12);
    EXPECT_NEAR(std::abs(b.response_at(cd{-1.0, 0.0})), 1.0, 1e-12);
  }
}

TEST(Tustin, LowpassHasDoubleZeroAtNyquistAndUnitDcGain) {
  const Biquad b = tustin(lowpass(250.0, 0.5), kTs, 250.0);
  EXPECT_NEAR(b.b0 + b.b1 + b.b2, 1.0 + b.a1 + b.a2, 1e-15);  // H(1) = 1
  EXPECT_NEAR(b.b0 - b.b1 + b.b2, 0.0, 1e-15);                // H(-1) = 0
  EXPECT_NEAR(b.b1, 2.0 * b.b0, 1e-15);                       // (1 + z^-1)^2 numerator
}

TEST(Tustin, FirstOrderSectionHasNoSecondPole) {
  const Biquad b = tustin({{1.0, 0.0, 0.0}, {10.0, 1.0, 0.0}}, kTs);
  EXPECT_EQ(b.a2, 0.0);
  EXPECT_EQ(b.b2, 0.0);
  // 1/(s + 10): pole at z = (K − 10)/(K + 10).
  const double k = 2.0 / kTs;
  EXPECT_NEAR(-b.a1, (k - 10.0) / (k + 10.0), 1e-15);
}

TEST(Tustin, RejectsBadArguments) {
  const ContinuousSection lp = lowpass(250.0, 0.5);
  EXPECT_THROW(tustin(lp, 0.0), std::invalid_argument);
  EXPECT_THROW(tustin(lp, -1e-4), std::invalid_argument);
  EXPECT_THROW(tustin(lp, kTs, 5000.0), std::invalid_argument);  // at Nyquist
  EXPECT_THROW(tustin(lp, kTs, -1.0), std::invalid_argument);
  EXPECT_THROW(tustin({{0.0, 0.0, 1.0}, {1.0, 1.0, 0.0}}, kTs), std::invalid_argument);
  EXPECT_THROW(tustin({{1.0, 0.0, 0.0}, {0.0, 0.0, 0.0}}, kTs), std::invalid_argument);
}

TEST(Biquad, StateSpaceMatchesResponse) {
  for (const auto& c : cases()) {
    const Biquad b = tustin(c.section, kTs, c.prewarp_hz);
    const StateSpace ss = b.state_space();
    for (const double hz : {0.0, 10.0, 250.0, 1000.0, 1420.0, 4000.0}) {
      const cd h = b.response_at(zof(hz));
      EXPECT_LT(std::abs(ss.response_at(zof(hz)) - h), 1e-10 * std::abs(h)) << c.name;
    }
  }
}

TEST(Biquad, ImpulseResponseMatchesStateSpaceSimulation) {
  Biquad b = tustin(notch(1000.0, 0.005, 0.1), kTs, 1000.0);
  const StateSpace ss = b.state_space();
  Eigen::VectorXd x = Eigen::VectorXd::Zero(2);
  for (int k = 0; k < 200; ++k) {
    const double u = (k == 0) ? 1.0 : 0.0;
    const double y_ss = (ss.C * x)(0, 0) + ss.D(0, 0) * u;
    x = ss.A * x + ss.B * u;
    EXPECT_NEAR(b.rt_step(u), y_ss, 1e-13) << k;
  }
  // The impulse response's first sample is b0.
  b.reset();
  EXPECT_EQ(b.rt_step(1.0), b.b0);
}

TEST(SosCascade, ResponseIsProductAndStateSpaceAgrees) {
  std::vector<Biquad> sections{tustin(lowpass(250.0, 0.5), kTs, 250.0),
                               tustin(notch(1000.0, 0.005, 0.1), kTs, 1000.0),
                               tustin(notch(1420.0, 0.005, 0.1), kTs, 1420.0)};
  SosCascade cascade(sections);
  const StateSpace ss = cascade.state_space();
  EXPECT_EQ(ss.order(), 6);
  for (double hz = 1.0; hz < 4999.0; hz *= 1.3) {
    cd product = 1.0;
    for (const auto& s : sections) product *= s.response_at(zof(hz));
    EXPECT_LT(std::abs(cascade.response_at(zof(hz)) - product), 1e-14 * std::abs(product));
    EXPECT_LT(std::abs(ss.response_at(zof(hz)) - product), 1e-9 * std::abs(product) + 1e-15);
  }
  // Time domain: a chirp through the cascade equals the state-space simulation.
  Eigen::VectorXd x = Eigen::VectorXd::Zero(ss.order());
  double max_err = 0.0;
  for (int k = 0; k < 5000; ++k) {
    const double t = k * kTs;
    const double u = std::sin(2.0 * kPi * (10.0 + 300.0 * t) * t);
    const double y_ss = (ss.C * x)(0, 0) + ss.D(0, 0) * u;
    x = ss.A * x + ss.B * u;
    max_err = std::max(max_err, std::abs(cascade.rt_step(u) - y_ss));
  }
  EXPECT_LT(max_err, 1e-10);
}

TEST(SosCascade, EmptyCascadeIsIdentity) {
  SosCascade empty;
  EXPECT_EQ(empty.rt_step(3.5), 3.5);
  EXPECT_EQ(empty.response_at(zof(100.0)), cd(1.0, 0.0));
  const StateSpace ss = empty.state_space();
  EXPECT_EQ(ss.order(), 0);
  EXPECT_EQ(ss.response_at(zof(100.0)), cd(1.0, 0.0));
}

TEST(StateSpace, SeriesAndParallelCompose) {
  const StateSpace a = tustin(lowpass(250.0, 0.5), kTs, 250.0).state_space();
  const StateSpace b = tustin(notch(1000.0, 0.005, 0.1), kTs, 1000.0).state_space();
  for (const double hz : {5.0, 300.0, 1000.0, 3000.0}) {
    const cd ha = a.response_at(zof(hz));
    const cd hb = b.response_at(zof(hz));
    EXPECT_LT(std::abs(series(a, b).response_at(zof(hz)) - ha * hb), 1e-10 * std::abs(ha * hb));
    EXPECT_LT(std::abs(parallel(a, b).response_at(zof(hz)) - (ha + hb)), 1e-10 * std::abs(ha + hb));
  }
  EXPECT_EQ(series(static_gain(2.0), static_gain(3.0)).D(0, 0), 6.0);
  EXPECT_EQ(parallel(static_gain(2.0), static_gain(3.0)).D(0, 0), 5.0);
  StateSpace bad = a;
  bad.B = Eigen::MatrixXd::Zero(3, 1);
  EXPECT_THROW(series(bad, b), std::invalid_argument);
}

}  // namespace
}  // namespace stagectl
