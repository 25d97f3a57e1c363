// Physics of the emulator plant against analytic results (docs/plant.md).

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <stdexcept>
#include <unsupported/Eigen/MatrixFunctions>
#include <vector>

#include "stagectl/control/feedforward.hpp"  // Theta: velocity, acceleration, jerk, snap
#include "stagectl/plant/chain_plant.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

constexpr double kTs = 1e-4;
constexpr double kK = 4.0e7;

// The learning paper's case study (van Keulen et al., Section 4): masses 1, 2, 1 kg,
// k = 4e7 N/m, d = 20 N s/m, force and measurement on body 0.
PlantParams three_body() {
  PlantParams p;
  p.masses = {1.0, 2.0, 1.0};
  p.springs = {kK, kK};
  p.dampers = {20.0, 20.0};
  p.force_body = 0;
  p.measured_body = 0;
  return p;
}

PlantParams single(double mass) {
  PlantParams p;
  p.masses = {mass};
  return p;
}

std::complex<double> response(const StateSpace& ss, std::complex<double> point) {
  const auto n = ss.A.rows();
  const Eigen::MatrixXcd m =
      point * Eigen::MatrixXcd::Identity(n, n) - ss.A.cast<std::complex<double>>();
  const Eigen::VectorXcd x = m.partialPivLu().solve(ss.B.cast<std::complex<double>>());
  return (ss.C.cast<std::complex<double>>() * x)(0, 0) + ss.D(0, 0);
}

Eigen::VectorXd plant_state(const ChainPlant& plant) {
  const int n = static_cast<int>(plant.params().masses.size());
  Eigen::VectorXd x(2 * n);
  for (int i = 0; i < n; ++i) {
    x(i) = plant.position_of(i);
    x(n + i) = plant.velocity_of(i);
  }
  return x;
}

double centre_of_mass_velocity(const ChainPlant& plant) {
  double momentum = 0.0;
  const auto& m = plant.params().masses;
  for (std::size_t i = 0; i < m.size(); ++i)
    momentum += m[i] * plant.velocity_of(static_cast<int>(i));
  double nominal = 0.0;
  for (double mi : m) nominal += mi;
  return momentum / nominal;  // a common mass scale cancels
}

// Deterministic, non-smooth test input.
double test_force(int k) {
  return 3.0 * std::sin(0.37 * k) + ((k / 17) % 2 == 0 ? 1.0 : -2.0);
}

TEST(ChainPlant, ZohMatchesFineRk4OfTheContinuousModel) {
  PlantParams p = three_body();
  p.viscous_friction = 15.0;
  p.force_body = 1;
  p.measured_body = 2;
  ChainPlant plant(p, kTs);
  const StateSpace c = plant.continuous_state_space();
  Eigen::VectorXd x = Eigen::VectorXd::Zero(6);
  const int fine = 400;  // ω h ≈ 9e3 · 2.5e-7 ≈ 2e-3: RK4 error ~ (ωh)⁵ per step, negligible
  const double h = kTs / fine;
  double max_abs = 0.0, max_err = 0.0;
  for (int k = 0; k < 300; ++k) {
    const double u = test_force(k);
    for (int j = 0; j < fine; ++j) {
      auto f = [&](const Eigen::VectorXd& s) -> Eigen::VectorXd {
        return c.A * s + c.B.col(0) * u;
      };
      const Eigen::VectorXd k1 = f(x), k2 = f(x + 0.5 * h * k1), k3 = f(x + 0.5 * h * k2),
                            k4 = f(x + h * k3);
      x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    plant.step(u);
    const Eigen::VectorXd z = plant_state(plant);
    for (int i = 0; i < 3; ++i) {
      max_abs = std::max(max_abs, std::abs(x(i)));
      max_err = std::max(max_err, std::abs(x(i) - z(i)));
    }
    EXPECT_NEAR(plant.true_position(), x(2), 1e-9 * max_abs + 1e-18);
  }
  EXPECT_GT(max_abs, 1e-6);
  EXPECT_LT(max_err, 1e-9 * max_abs);
}

TEST(ChainPlant, DiscretisationEqualsEigenMatrixExponential) {
  PlantParams p = three_body();
  p.viscous_friction = 5.0;
  ChainPlant plant(p, kTs);
  const StateSpace c = plant.continuous_state_space();
  const StateSpace d = plant.discrete_state_space();
  Eigen::MatrixXd aug = Eigen::MatrixXd::Zero(7, 7);
  aug.topLeftCorner(6, 6) = c.A * kTs;
  aug.topRightCorner(6, 1) = c.B * kTs;
  const Eigen::MatrixXd e = aug.exp();
  // Entry-wise relative to each block's scale (positions and velocities differ by ~1e4).
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) {
      EXPECT_NEAR(d.A(i, j), e(i, j), 1e-10 * e.row(i).head(6).cwiseAbs().maxCoeff())
          << i << "," << j;
    }
    EXPECT_NEAR(d.B(i, 0), e(i, 6), 1e-10 * std::abs(e(i, 6)) + 1e-20) << i;
  }
  EXPECT_DOUBLE_EQ(d.C(0, 0), 1.0);
  EXPECT_EQ(d.D(0, 0), 0.0);
}

TEST(ChainPlant, UndampedFreeResponseConservesMomentumAndEnergy) {
  PlantParams p = three_body();
  p.dampers = {0.0, 0.0};
  ChainPlant plant(p, kTs);
  Eigen::VectorXd x0(3), v0(3);
  x0 << 1e-6, -2e-6, 0.5e-6;
  v0 << 0.3, -0.1, 0.05;
  plant.set_state(x0, v0);
  auto momentum = [&] {
    double s = 0.0;
    for (int i = 0; i < 3; ++i) s += p.masses[static_cast<std::size_t>(i)] * plant.velocity_of(i);
    return s;
  };
  auto energy = [&] {
    double e = 0.0;
    for (int i = 0; i < 3; ++i)
      e += 0.5 * p.masses[static_cast<std::size_t>(i)] * std::pow(plant.velocity_of(i), 2);
    for (int i = 0; i < 2; ++i)
      e += 0.5 * kK * std::pow(plant.position_of(i + 1) - plant.position_of(i), 2);
    return e;
  };
  const double p0 = momentum(), e0 = energy();
  ASSERT_NEAR(p0, 0.3 - 0.2 + 0.05, 1e-15);
  for (int k = 0; k < 10000; ++k) {
    plant.step(0.0);
    // Round-off only: Σᵢ mᵢ Ad(vᵢ, xⱼ) is zero up to eps·k Ts/m ≈ 1e-12, so the drifting
    // centre of mass (x_cm ≈ 0.04 m after 1 s) leaks ~1e-10 into the momentum.
    ASSERT_NEAR(momentum(), p0, 5e-9 * std::abs(p0));
  }
  EXPECT_NEAR(energy(), e0, 1e-9 * e0);
  // The centre of mass moves uniformly: x_cm = x_cm(0) + p0/m · t.
  double xcm = 0.0, xcm0 = 0.0;
  for (int i = 0; i < 3; ++i) {
    xcm += p.masses[static_cast<std::size_t>(i)] * plant.position_of(i) / 4.0;
    xcm0 += p.masses[static_cast<std::size_t>(i)] * x0(i) / 4.0;
  }
  EXPECT_NEAR(xcm, xcm0 + p0 / 4.0 * plant.time(), 2e-9 * std::abs(xcm));
}

TEST(ChainPlant, ZeroMomentumVibrationKeepsTheCentreOfMassAtRest) {
  PlantParams p = three_body();
  p.dampers = {0.0, 0.0};
  ChainPlant plant(p, kTs);
  Eigen::VectorXd x0(3), v0(3);
  x0 << 2e-6, -1e-6, 0.0;  // x_cm = 0
  v0 << 0.3, -0.1, -0.1;   // Σ m v = 0
  plant.set_state(x0, v0);
  for (int k = 0; k < 10000; ++k) {
    plant.step(0.0);
    ASSERT_NEAR(centre_of_mass_velocity(plant), 0.0, 1e-15);
  }
  double xcm = 0.0;
  for (int i = 0; i < 3; ++i)
    xcm += p.masses[static_cast<std::size_t>(i)] * plant.position_of(i) / 4.0;
  EXPECT_NEAR(xcm, 0.0, 1e-14);                     // vs. vibration amplitude ~2e-6
  EXPECT_GT(std::abs(plant.position_of(0)), 1e-9);  // still vibrating (no damping)
}

TEST(ChainPlant, ConstantForceMovesTheCentreOfMassAsARigidBody) {
  PlantParams p = three_body();
  p.force_body = 2;
  ChainPlant plant(p, kTs);
  const double force = 10.0;
  for (int k = 0; k < 2000; ++k) plant.step(force);
  double xcm = 0.0;
  for (int i = 0; i < 3; ++i)
    xcm += p.masses[static_cast<std::size_t>(i)] * plant.position_of(i) / 4.0;
  const double t = plant.time();
  EXPECT_NEAR(t, 0.2, 1e-15);
  // Round-off of ~1e-14 per sample in Bd accumulates over 2000 samples.
  EXPECT_NEAR(xcm, force * t * t / (2.0 * 4.0), 1e-10 * force * t * t / 8.0);
  EXPECT_NEAR(centre_of_mass_velocity(plant), force * t / 4.0, 1e-10 * force * t / 4.0);
  // The measured body vibrates about the centre of mass by O(F/k) only.
  EXPECT_LT(std::abs(plant.position_of(0) - xcm), 10.0 * force / kK);
}

// 1-2-1 chain with equal springs: the antisymmetric mode (x0 = −x2, x1 = 0) has ω² = k/m1,
// the symmetric flexible mode (x0 = x2 = −x1, from 1ᵀM x = 0) has ω² = k(1/m1 + 2/m2).
TEST(ChainPlant, NaturalFrequenciesMatchTheAnalyticModes) {
  PlantParams p = three_body();
  p.dampers = {0.0, 0.0};
  ChainPlant plant(p, kTs);
  const Eigen::VectorXcd lambda = plant.continuous_state_space().A.eigenvalues();
  std::vector<double> omegas;
  for (auto l : lambda) {
    EXPECT_NEAR(l.real(), 0.0, 1e-6);
    if (l.imag() > 1.0) omegas.push_back(l.imag());
  }
  std::sort(omegas.begin(), omegas.end());
  ASSERT_EQ(omegas.size(), 2U);
  EXPECT_NEAR(omegas[0], std::sqrt(kK / 1.0), 1e-9 * omegas[0]);
  EXPECT_NEAR(omegas[1], std::sqrt(kK * (1.0 / 1.0 + 2.0 / 2.0)), 1e-9 * omegas[1]);
  EXPECT_NEAR(omegas[0] / (2 * std::numbers::pi), 1006.6, 0.1);  // the 1000 Hz notch
  EXPECT_NEAR(omegas[1] / (2 * std::numbers::pi), 1423.5, 0.1);  // the 1420 Hz notch

  // Discrete poles are exp(λ Ts): angles ω Ts.
  const Eigen::VectorXcd z = plant.discrete_state_space().A.eigenvalues();
  std::vector<double> angles;
  for (auto zi : z) {
    EXPECT_NEAR(std::abs(zi), 1.0, 1e-9);
    if (std::arg(zi) > 1e-3) angles.push_back(std::arg(zi));
  }
  std::sort(angles.begin(), angles.end());
  ASSERT_EQ(angles.size(), 2U);
  EXPECT_NEAR(angles[0], omegas[0] * kTs, 1e-9);
  EXPECT_NEAR(angles[1], omegas[1] * kTs, 1e-9);

  // Two bodies: ω² = k (1/m1 + 1/m2).
  PlantParams two;
  two.masses = {1.5, 0.5};
  two.springs = {1e6};
  two.dampers = {0.0};
  const Eigen::VectorXcd l2 = ChainPlant(two, kTs).continuous_state_space().A.eigenvalues();
  double omega = 0.0;
  for (auto l : l2) omega = std::max(omega, l.imag());
  EXPECT_NEAR(omega, std::sqrt(1e6 * (1 / 1.5 + 1 / 0.5)), 1e-9 * omega);
}

// The ZOH equivalent equals the continuous response times the half-sample delay e^{-jωTs/2},
// up to O((ωTs)²) (for 1/(ms²) exactly θ²cos(θ/2)/(4 sin²(θ/2)) = 1 − θ²/24 + …).
TEST(ChainPlant, DiscreteFrequencyResponseMatchesContinuousAtLowFrequency) {
  ChainPlant plant(three_body(), kTs);
  const StateSpace c = plant.continuous_state_space();
  const StateSpace d = plant.discrete_state_space();
  for (double hz : {1.0, 5.0, 20.0, 50.0, 100.0, 200.0}) {
    const double w = 2 * std::numbers::pi * hz;
    const double theta = w * kTs;
    const std::complex<double> pc = response(c, {0.0, w}) * std::polar(1.0, -theta / 2);
    const std::complex<double> pd = response(d, std::polar(1.0, theta));
    EXPECT_LT(std::abs(pd / pc - 1.0), theta * theta / 10.0) << hz;
    EXPECT_NEAR(std::abs(pd / pc), 1.0 - theta * theta / 24.0, theta * theta / 100.0) << hz;
  }
}

// Hand derivation (docs/plant.md): load b − M1/m = [3/4, −1/2, −1/4]; equilibrium gives
// y1 − y0 = −3/(4k), y2 − y1 = −1/(4k); 1ᵀM y = 0 gives y0 = 5/(8k). Modal check: φ₁ = [1,0,−1]/√2
// (ω² = k), φ₂ = [1,−1,1]/2 (ω² = 2k): ½/k + ¼/(2k) = 5/(8k).
TEST(ThetaOptimal, ThreeBodyCompliance) {
  const PlantParams p = three_body();
  EXPECT_NEAR(flexible_compliance(p), 5.0 / (8.0 * kK), 1e-12 * 5.0 / (8.0 * kK));
  const auto t = theta_optimal(p, 1.02 * 4.0, 0.0, kTs);
  EXPECT_NEAR(t[1], -0.08, 1e-12);
  EXPECT_NEAR(t[3], -10.0 / kK, 1e-12 * 10.0 / kK);  // −m² 5/(8k) = −2.5e-7
  EXPECT_EQ(t[0], 0.0);
  EXPECT_EQ(t[2], 0.0);
  // Measured on the far end (non-collocated): y2 = y0 − 1/k = −3/(8k).
  PlantParams far = p;
  far.measured_body = 2;
  EXPECT_NEAR(flexible_compliance(far), -3.0 / (8.0 * kK), 1e-12 / kK);
  PlantParams middle = p;
  middle.measured_body = 1;  // y1 = y0 − 3/(4k) = −1/(8k)
  EXPECT_NEAR(flexible_compliance(middle), -1.0 / (8.0 * kK), 1e-12 / kK);
  EXPECT_EQ(flexible_compliance(single(3.0)), 0.0);
}

// Independent check on an asymmetric chain: the modal sum G_flex(0) = Σᵢ φᵢ(out) φᵢ(in) / ωᵢ²
// over the flexible modes (mass-normalised; van Keulen et al., eq. (2) at s = 0).
TEST(ThetaOptimal, ComplianceEqualsTheModalSum) {
  PlantParams p;
  p.masses = {0.7, 1.3, 0.4, 2.1};
  p.springs = {2e6, 5e6, 1e6};
  p.dampers = {0.0, 0.0, 0.0};
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(4, 4), m = Eigen::MatrixXd::Zero(4, 4);
  for (int i = 0; i < 4; ++i) m(i, i) = p.masses[static_cast<std::size_t>(i)];
  for (int i = 0; i < 3; ++i) {
    const double s = p.springs[static_cast<std::size_t>(i)];
    k(i, i) += s;
    k(i + 1, i + 1) += s;
    k(i, i + 1) -= s;
    k(i + 1, i) -= s;
  }
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> modes(k, m);
  const Eigen::VectorXd w2 = modes.eigenvalues();
  const Eigen::MatrixXd phi = modes.eigenvectors();  // φᵀ M φ = I
  ASSERT_LT(std::abs(w2(0)), 1e-6 * w2(1));          // the rigid mode first
  for (int f = 0; f < 4; ++f) {
    for (int o = 0; o < 4; ++o) {
      p.force_body = f;
      p.measured_body = o;
      double modal = 0.0;
      for (int i = 1; i < 4; ++i) modal += phi(o, i) * phi(f, i) / w2(i);
      EXPECT_NEAR(flexible_compliance(p), modal, 1e-9 * std::abs(modal) + 1e-16) << f << o;
      // Reciprocity (Maxwell–Betti): the compliance is symmetric in force and measured body.
      PlantParams swapped = p;
      std::swap(swapped.force_body, swapped.measured_body);
      EXPECT_NEAR(flexible_compliance(p), flexible_compliance(swapped), 1e-18);
      // And the low-frequency limit of the state-space response, P(jω) + 1/(mω²), at
      // ω = 30 rad/s (round-off dominates below that; the O(ω²/ωᵢ²) term is ~1e-3 relative).
      const double w = 30.0;
      const double limit = response(ChainPlant(p, kTs).continuous_state_space(), {0.0, w}).real() +
                           1.0 / (4.5 * w * w);
      EXPECT_NEAR(flexible_compliance(p), limit, 1e-2 * std::abs(modal)) << f << o;
    }
  }
}

// θ* is the optimum of the open-loop feedforward on the true plant: applying
// (ζ̂+θv) ṙ + (m̂+θa) r̈ + θj r⃛ + θd r⁗ (at the sample midpoint, as the controller's half-sample
// advance does) to a plant with viscous friction and a 1.5-sample actuator delay tracks a smooth
// move better with θ* than with any parameter moved by ±10 %.
TEST(ThetaOptimal, MinimisesTheOpenLoopTrackingErrorWithDelayAndViscousFriction) {
  PlantParams p = three_body();
  p.viscous_friction = 30.0;
  p.delay_samples = 1.5;
  const double m_hat = 4.08, zeta_hat = 10.0;
  const std::array<double, 4> kinematic = theta_optimal(p, m_hat, zeta_hat, kTs);
  const Theta star{kinematic[0], kinematic[1], kinematic[2], kinematic[3]};
  EXPECT_NEAR(star[2], 4.0 * 1.5e-4 + 30.0 * 1.5e-4 * 1.5e-4 / 2, 1e-15);

  // Degree-9 rest-to-rest polynomial: derivatives 1..4 vanish at both ends.
  const double duration = 0.02, amplitude = 1e-3;
  auto derivative = [&](double t, int order) {
    const double c[10] = {0, 0, 0, 0, 0, 126, -420, 540, -315, 70};
    if (t <= 0.0) return 0.0;
    if (t >= duration) return order == 0 ? amplitude : 0.0;
    const double tau = t / duration;
    double sum = 0.0;
    for (int i = order; i < 10; ++i) {
      double coef = c[i];
      for (int j = 0; j < order; ++j) coef *= static_cast<double>(i - j);
      sum += coef * std::pow(tau, i - order);
    }
    return amplitude * sum / std::pow(duration, order);
  };
  auto cost = [&](const Theta& th) {
    ChainPlant plant(p, kTs);
    double sum = 0.0;
    for (int k = 0; k < 300; ++k) {
      const double tm = (k + 0.5) * kTs;
      const double force = (zeta_hat + th[0]) * derivative(tm, 1) +
                           (m_hat + th[1]) * derivative(tm, 2) + th[2] * derivative(tm, 3) +
                           th[3] * derivative(tm, 4);
      plant.step(force);
      const double e = derivative(plant.time(), 0) - plant.true_position();
      sum += e * e;
    }
    return std::sqrt(sum / 300.0);
  };
  const double best = cost(star);
  for (double factor : {0.9, 1.1}) {
    Theta t = star;
    t[3] *= factor;
    EXPECT_GT(cost(t), best) << "snap " << factor;
    t = star;
    t[2] *= factor;
    EXPECT_GT(cost(t), best) << "jerk " << factor;
    t = star;
    t[0] = star[0] + (factor - 1.0) * 30.0;
    EXPECT_GT(cost(t), best) << "velocity " << factor;
    t = star;
    t[1] = star[1] + (factor - 1.0) * 0.001;
    EXPECT_GT(cost(t), best) << "acceleration " << factor;
  }
  // Without the delay terms the error is much larger.
  Theta no_delay = star;
  no_delay[2] = 0.0;
  EXPECT_GT(cost(no_delay), 20.0 * best);
  // The second-order delay term m τ²/2 of θd* (22 % of it here) matters too.
  Theta first_order = star;
  first_order[3] = -16.0 * flexible_compliance(p);
  EXPECT_GT(cost(first_order), 1.2 * best);
  std::printf("open-loop rms error: theta* %.3e, without jerk %.3e, first-order snap %.3e\n", best,
              cost(no_delay), cost(first_order));
}

// A delay of D = n + f samples shifts the applied ZOH force by D·Ts exactly: the delayed plant at
// sample k equals an undelayed plant, run on a grid of Ts/r with each command held for r
// sub-samples, at the time (k − D)·Ts.
void expect_exact_delay(double delay, int ratio, int substeps) {
  PlantParams p = three_body();
  p.delay_samples = delay;
  p.substeps = substeps;
  ChainPlant delayed(p, kTs);
  PlantParams q = three_body();
  ChainPlant reference(q, kTs / ratio);
  const int shift = static_cast<int>(std::lround(delay * ratio));
  ASSERT_NEAR(shift, delay * ratio, 1e-12);
  std::vector<double> ref_positions{0.0};
  const int samples = 200;
  for (int j = 0; j < samples * ratio; ++j) {
    reference.step(test_force(j / ratio));
    ref_positions.push_back(reference.true_position());
  }
  double scale = 0.0;
  for (double v : ref_positions) scale = std::max(scale, std::abs(v));
  for (int k = 1; k <= samples; ++k) {
    delayed.step(test_force(k - 1));
    const int index = k * ratio - shift;
    const double expected = index <= 0 ? 0.0 : ref_positions[static_cast<std::size_t>(index)];
    ASSERT_NEAR(delayed.true_position(), expected, 1e-9 * scale) << "k=" << k << " D=" << delay;
  }
}

TEST(ChainPlant, FractionalDelayIsAnExactShift) {
  expect_exact_delay(1.5, 2, 0);
  expect_exact_delay(0.25, 4, 0);
  expect_exact_delay(2.0, 1, 0);
  expect_exact_delay(2.25, 4, 2);  // switch strictly inside the first of two sub-steps
  expect_exact_delay(1.5, 2, 4);   // switch on a sub-step boundary
}

// The delayed state space reproduces the delayed plant at the samples.
TEST(ChainPlant, DelayedStateSpaceMatchesTheSimulation) {
  for (double delay : {0.0, 0.4, 1.0, 2.75}) {
    PlantParams p = three_body();
    p.delay_samples = delay;
    ChainPlant plant(p, kTs);
    const StateSpace ss = plant.delayed_discrete_state_space();
    ASSERT_EQ(ss.order(), 6 + static_cast<Eigen::Index>(std::floor(delay)) + 1);
    Eigen::VectorXd x = Eigen::VectorXd::Zero(ss.order());
    double scale = 0.0;
    for (int k = 0; k < 300; ++k) {
      const double u = test_force(k);
      const double y_model = (ss.C * x)(0, 0);
      ASSERT_NEAR(plant.true_position(), y_model, 1e-9 * scale + 1e-20) << delay << " " << k;
      x = (ss.A * x + ss.B * u).eval();
      plant.step(u);
      scale = std::max(scale, std::abs(plant.true_position()));
    }
    EXPECT_GT(scale, 1e-7);
  }
}

TEST(ChainPlant, DelayedStepOfARigidMass) {
  PlantParams p = single(2.0);
  p.delay_samples = 1.5;
  ChainPlant plant(p, kTs);
  for (int k = 1; k <= 50; ++k) {
    plant.step(4.0);
    const double t = std::max(0.0, (k - 1.5) * kTs);
    ASSERT_NEAR(plant.true_position(), 4.0 * t * t / (2.0 * 2.0), 1e-18) << k;
  }
}

TEST(ChainPlant, MeasurementNoiseIsWhiteGaussianAndSeeded) {
  PlantParams p = single(1.0);
  p.noise_rms = 2e-9;
  ChainPlant a(p, kTs), b(p, kTs);
  p.seed = 2;
  ChainPlant c(p, kTs);
  const int n = 200000;
  double sum = 0.0, sum2 = 0.0, lag = 0.0, previous = 0.0;
  int within = 0, differs = 0;
  for (int k = 0; k < n; ++k) {
    a.step(0.0);
    b.step(0.0);
    c.step(0.0);
    const double y = a.measured_position();
    ASSERT_EQ(y, b.measured_position());
    if (y != c.measured_position()) ++differs;
    EXPECT_EQ(a.true_position(), 0.0);
    sum += y;
    sum2 += y * y;
    lag += y * previous;
    previous = y;
    if (std::abs(y) < 2e-9) ++within;
  }
  const double rms = std::sqrt(sum2 / n);
  EXPECT_NEAR(rms, 2e-9, 2e-9 * 5.0 / std::sqrt(2.0 * n));  // 5σ of the RMS estimate
  EXPECT_NEAR(sum / n, 0.0, 2e-9 * 5.0 / std::sqrt(n));
  EXPECT_NEAR(lag / sum2, 0.0, 5.0 / std::sqrt(n));               // white: no lag-1 correlation
  EXPECT_NEAR(static_cast<double>(within) / n, 0.682689, 0.005);  // Gaussian: P(|z| < 1)
  EXPECT_GT(differs, n - 10);
}

TEST(ChainPlant, EncoderQuantisationRoundsToTheNearestCount) {
  PlantParams p = single(1.0);
  p.quantization = 1e-9;
  ChainPlant plant(p, kTs);
  Eigen::VectorXd x(1), v(1);
  v << 0.0;
  x << 3.4e-9;
  plant.set_state(x, v);
  EXPECT_DOUBLE_EQ(plant.measured_position(), 3e-9);
  x << 3.6e-9;
  plant.set_state(x, v);
  EXPECT_DOUBLE_EQ(plant.measured_position(), 4e-9);
  x << -3.6e-9;
  plant.set_state(x, v);
  EXPECT_DOUBLE_EQ(plant.measured_position(), -4e-9);
  EXPECT_DOUBLE_EQ(plant.true_position(), -3.6e-9);
  // A slow ramp: the reading is always within half a count and an integer number of counts.
  v << 1e-6;
  plant.set_state(x, v);
  for (int k = 0; k < 1000; ++k) {
    plant.step(0.0);
    const double counts = plant.measured_position() / 1e-9;
    EXPECT_NEAR(counts, std::round(counts), 1e-6);
    EXPECT_LE(std::abs(plant.measured_position() - plant.true_position()), 0.5e-9 * (1 + 1e-9));
  }
}

TEST(ChainPlant, ViscousFrictionDecaysVelocityExponentially) {
  PlantParams p = single(2.0);
  p.viscous_friction = 3.0;
  ChainPlant plant(p, kTs);
  Eigen::VectorXd x(1), v(1);
  x << 0.0;
  v << 0.1;
  plant.set_state(x, v);
  for (int k = 0; k < 5000; ++k) plant.step(0.0);
  const double t = plant.time();
  EXPECT_NEAR(plant.velocity_of(0), 0.1 * std::exp(-3.0 * t / 2.0), 1e-13);
  EXPECT_NEAR(plant.position_of(0), 0.1 * 2.0 / 3.0 * (1 - std::exp(-3.0 * t / 2.0)), 1e-13);
}

TEST(ChainPlant, CoulombFrictionDeceleratesAtFcOverM) {
  PlantParams p = single(2.0);
  p.coulomb_friction = 1.0;
  ChainPlant plant(p, kTs);
  EXPECT_GE(plant.substeps(), 3);  // h ≤ 0.2 m v_c / F_c = 4e-5 s
  Eigen::VectorXd x(1), v(1);
  x << 0.0;
  v << 0.1;
  plant.set_state(x, v);
  for (int k = 0; k < 1000; ++k) plant.step(0.0);
  EXPECT_NEAR(plant.velocity_of(0), 0.1 - 0.5 * 0.1, 1e-9);
  EXPECT_NEAR(plant.position_of(0), 0.1 * 0.1 - 0.5 * 0.5 * 0.01, 1e-9);
  // It stops (within the smoothing width) and stays stopped.
  for (int k = 0; k < 2000; ++k) plant.step(0.0);
  EXPECT_LT(std::abs(plant.velocity_of(0)), p.coulomb_velocity);
  // A push below F_c barely moves it: the smoothed law acts like a stiff viscous damper.
  for (int k = 0; k < 1000; ++k) plant.step(0.5);
  EXPECT_NEAR(plant.velocity_of(0), p.coulomb_velocity * std::atanh(0.5), 1e-7);

  // On the chain: the friction on the force body decelerates the whole chain at F_c / Σm.
  PlantParams chain = three_body();
  chain.coulomb_friction = 2.0;
  ChainPlant moving(chain, kTs);
  Eigen::VectorXd xs = Eigen::VectorXd::Zero(3), vs = Eigen::VectorXd::Constant(3, 0.2);
  moving.set_state(xs, vs);
  for (int k = 0; k < 1000; ++k) moving.step(0.0);
  EXPECT_NEAR(centre_of_mass_velocity(moving), 0.2 - 2.0 / 4.0 * 0.1, 1e-8);
}

TEST(ChainPlant, ForceRippleScalesTheForceWithPosition) {
  PlantParams p = single(1.0);
  p.force_ripple = {0.1, 0.01};
  Eigen::VectorXd x(1), v(1);
  v << 0.0;
  for (double phase : {0.0, 0.25, 0.75}) {
    ChainPlant plant(p, kTs);
    x << phase * 0.01;
    plant.set_state(x, v);
    plant.step(2.0);
    const double factor = 1.0 + 0.1 * std::sin(2 * std::numbers::pi * phase);
    EXPECT_NEAR(plant.velocity_of(0), 2.0 * factor * kTs, 1e-12) << phase;
  }
  // Work–energy over many ripple periods: ½ m v² = F (x + a p/(2π) (1 − cos(2π x/p))).
  p.substeps = 10;
  ChainPlant plant(p, kTs);
  for (int k = 0; k < 5000; ++k) plant.step(2.0);
  const double xe = plant.position_of(0), ve = plant.velocity_of(0);
  ASSERT_GT(xe, 5 * 0.01);
  const double work = 2.0 * (xe + 0.1 * 0.01 / (2 * std::numbers::pi) *
                                      (1 - std::cos(2 * std::numbers::pi * xe / 0.01)));
  // The ripple factor is held over each sub-step: a first-order error that averages out.
  EXPECT_NEAR(0.5 * ve * ve, work, 1e-5 * work);
  EXPECT_GT(std::abs(0.5 * ve * ve - 2.0 * xe), 1e-4 * work);  // the ripple is visible
}

// A free body at rest gains F·K(x)·Ts/m in one sample (one sub-step, K held at the start), so
// the velocity reads the force constant at x: here with a phase and two harmonics.
TEST(ChainPlant, RipplePhaseAndHarmonicsScaleTheStaticForce) {
  PlantParams p = single(2.0);
  const double period = 0.02;
  p.force_ripple.amplitude = 0.05;
  p.force_ripple.period = period;
  p.force_ripple.phase = 0.7;
  p.force_ripple.harmonics = {{0.02, -1.1}, {0.01, 2.0}};  // orders 2 and 3
  const double force = 3.0;
  Eigen::VectorXd x(1), v = Eigen::VectorXd::Zero(1);
  for (double at : {0.0, 0.0031, 0.0077, 0.0142, -0.0093}) {
    ChainPlant plant(p, kTs);
    ASSERT_EQ(plant.substeps(), 1);
    x << at;
    plant.set_state(x, v);
    plant.step(force);
    const double theta = 2.0 * std::numbers::pi * at / period;
    const double constant = 1.0 + 0.05 * std::sin(theta + 0.7) + 0.02 * std::sin(2 * theta - 1.1) +
                            0.01 * std::sin(3 * theta + 2.0);
    EXPECT_NEAR(plant.velocity_of(0), force * constant * kTs / 2.0, 1e-15) << at;
    EXPECT_NEAR(ripple_deviation(p.force_ripple, at), constant - 1.0, 1e-15) << at;
  }
  // At x = 0 the first order alone gives 1 + a sin φ: the phase moves the ripple, by a·sin(0.7).
  ForceRipple first = p.force_ripple;
  first.harmonics.clear();
  EXPECT_NEAR(ripple_deviation(first, 0.0), 0.05 * std::sin(0.7), 1e-17);
  EXPECT_GT(ripple_deviation(first, 0.0), 0.03);
  // The defaults keep the force constant at 1 everywhere.
  EXPECT_EQ(ripple_deviation(ForceRipple{}, 0.0123), 0.0);
}

// Cogging is a force without current: a body at rest accelerates by F_cog(x)/m with no command,
// the command adds to it (not scaled by it), and with damping the body settles in a detent, a
// zero of F_cog with negative slope.
TEST(ChainPlant, CoggingPushesTheBodyAtRestByItsPosition) {
  PlantParams p = single(2.0);
  const double period = 0.016;
  p.cogging.amplitude = 0.5;
  p.cogging.period = period;
  p.cogging.phase = 0.3;
  p.cogging.harmonics = {{0.2, 1.0}};  // order 2
  const auto expected_force = [&](double at) {
    const double theta = 2.0 * std::numbers::pi * at / period;
    return 0.5 * std::sin(theta + 0.3) + 0.2 * std::sin(2 * theta + 1.0);
  };
  Eigen::VectorXd x(1), v = Eigen::VectorXd::Zero(1);
  for (double at : {0.0, 0.002, 0.0051, 0.0113, -0.004}) {
    for (double command : {0.0, 1.0}) {
      ChainPlant plant(p, kTs);
      x << at;
      plant.set_state(x, v);
      plant.step(command);
      EXPECT_NEAR(plant.velocity_of(0), (command + expected_force(at)) * kTs / 2.0, 1e-15)
          << at << " " << command;
    }
    EXPECT_NEAR(cogging_force(p.cogging, at), expected_force(at), 1e-15);
  }
  // First order only: F = A sin(2πx/P + φ) has its stable zero at 2πx*/P + φ = π.
  p.cogging.harmonics.clear();
  p.viscous_friction = 20.0;
  const double detent = (std::numbers::pi - 0.3) * period / (2.0 * std::numbers::pi);
  ChainPlant plant(p, kTs);
  x << detent + 0.3 * period;  // inside the detent's basin, (detent − P/2, detent + P/2)
  plant.set_state(x, v);
  for (int k = 0; k < 100000; ++k) plant.step(0.0);
  EXPECT_NEAR(plant.position_of(0), detent, 1e-9);
  EXPECT_NEAR(plant.velocity_of(0), 0.0, 1e-9);
}

TEST(ChainPlant, MassDriftScalesTheAccelerationResponse) {
  PlantParams p = three_body();
  p.mass_drift_per_s = 0.1;
  ChainPlant plant(p, kTs);
  const double force = 1.0;
  for (int k = 0; k < 10000; ++k) plant.step(force);
  // m(t) = m (1 + δt): v_cm(t) = F/(m δ) ln(1 + δ t).
  const double t = plant.time();
  EXPECT_NEAR(t, 1.0, 1e-12);
  const double v_expected = force / (4.0 * 0.1) * std::log1p(0.1 * t);
  EXPECT_NEAR(centre_of_mass_velocity(plant), v_expected, 1e-6 * v_expected);
  EXPECT_NEAR(plant.mass_scale(), 1.0 + 0.1 * 0.995, 1e-12);  // midpoint of the last block
  // Acceleration over the next block [1, 1.01] s: F / (m (1 + δ·1.005)), 9 % below F/m.
  const double v0 = centre_of_mass_velocity(plant);
  for (int k = 0; k < 100; ++k) plant.step(force);
  EXPECT_NEAR(plant.mass_scale(), 1.0 + 0.1 * 1.005, 1e-12);
  const double a = (centre_of_mass_velocity(plant) - v0) / (100 * kTs);
  EXPECT_NEAR(a / (force / 4.0), 1.0 / (1.0 + 0.1 * 1.005), 1e-7);
  const std::array<double, 4> now = plant.theta_optimal_now(4.08, 0.0);
  EXPECT_NEAR(now[1], 4.0 * plant.mass_scale() - 4.08, 1e-12);
  EXPECT_NEAR(now[3], -std::pow(4.0 * plant.mass_scale(), 2) * 5.0 / (8.0 * kK), 1e-18);
}

// The emulator thread and the simulator step the plant every sample: step() allocates nothing,
// mass-drift re-discretisations included (tests/support/alloc_guard.hpp sees malloc, so Eigen
// temporaries would count; its control tests are in tests/shell/test_no_alloc.cpp).
TEST(ChainPlant, StepAllocatesNothingWithEveryEffectOn) {
  PlantParams p = three_body();
  p.viscous_friction = 2.0;
  p.coulomb_friction = 1.0;
  p.force_ripple = {0.01, 0.01};
  p.force_ripple.harmonics = {{0.002, 0.5}};
  p.cogging = {.amplitude = 0.1, .period = 0.02, .phase = 0.4, .harmonics = {{0.05, 1.0}}};
  p.mass_drift_per_s = 1e-3;
  p.delay_samples = 1.3;
  p.noise_rms = 1e-9;
  p.quantization = 1e-10;
  p.travel_min = -1e-4;  // reached under the test forces: the end-stop path runs too
  p.travel_max = 1e-4;
  ChainPlant plant(p, kTs);
  plant.step(1.0);
  {
    // Positive control: an Eigen temporary inside the guarded region is seen.
    test_support::AllocGuard guard;
    const Eigen::VectorXd probe = Eigen::VectorXd::Constant(32, plant.measured_position());
    const double sum = probe.sum();
    EXPECT_GE(guard.stop(), 1U);
    EXPECT_TRUE(std::isfinite(sum));
  }
  const double scale_before = plant.mass_scale();
  test_support::AllocGuard guard;
  for (int k = 0; k < 1000; ++k) plant.step(test_force(k));  // includes 10 re-discretisations
  EXPECT_EQ(guard.stop(), 0U);
  EXPECT_GT(plant.mass_scale(), scale_before);  // the re-discretisations did happen
  EXPECT_TRUE(std::isfinite(plant.measured_position()));
}

TEST(ChainPlant, RejectsBadParameters) {
  auto expect_bad = [](PlantParams p, const char* what) {
    try {
      ChainPlant plant(p, kTs);
      ADD_FAILURE() << "accepted " << what;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  PlantParams p = three_body();
  p.masses[1] = -1.0;
  expect_bad(p, "masses[1]");
  p = three_body();
  p.springs = {1.0};
  expect_bad(p, "springs");
  p = three_body();
  p.measured_body = 3;
  expect_bad(p, "measured_body");
  p = three_body();
  p.delay_samples = std::nan("");
  expect_bad(p, "delay_samples");
  p = three_body();
  p.force_ripple.amplitude = 1.0;
  expect_bad(p, "force_ripple.amplitude");
  p = three_body();
  p.force_ripple.amplitude = 0.6;
  p.force_ripple.harmonics = {{0.3, 0.0}, {-0.2, 1.0}};  // 0.6 + 0.3 + 0.2: K can reach 0
  expect_bad(p, "force_ripple: |amplitude| + Σ |harmonics[i].amplitude| must be < 1");
  p = three_body();
  p.force_ripple.harmonics = {{0.5, std::nan("")}};
  expect_bad(p, "force_ripple.harmonics[0].phase");
  p = three_body();
  p.cogging.period = 0.0;
  expect_bad(p, "cogging.period");
  p = three_body();
  p.masses.clear();
  p.springs.clear();
  p.dampers.clear();
  expect_bad(p, "masses");
  p = three_body();
  p.travel_min = 0.1;
  p.travel_max = 0.1;
  expect_bad(p, "travel");
  p = three_body();
  p.travel_max = std::nan("");
  expect_bad(p, "travel");
  p = three_body();
  p.travel_min = INFINITY;
  expect_bad(p, "travel");
  EXPECT_THROW(ChainPlant(three_body(), 0.0), std::invalid_argument);
}

// ---- End stops (docs/plant.md, "End stops") -------------------------------------------------

// A rigid 2 kg body pushed by 10 N from rest reaches the stop at 1 mm after
// t = sqrt(2 m x / F) = 20 ms (200 samples); it stays on it, counts one hit, and leaves it as
// x = x_max − F t² / (2 m) when the force reverses (the ZOH of a double integrator is exact).
TEST(EndStops, ABodyPushedIntoAStopStaysThereAndLeavesWhenTheForceReverses) {
  PlantParams p = single(2.0);
  p.travel_min = -1e-3;
  p.travel_max = 1e-3;
  ChainPlant plant(p, kTs);
  EXPECT_FALSE(plant.at_end_stop());
  int k = 0;
  for (; k < 199; ++k) plant.step(10.0);
  EXPECT_FALSE(plant.at_end_stop());  // not yet: x(199 Ts) = 0.990 mm
  EXPECT_NEAR(plant.position_of(0), 10.0 * std::pow(199 * kTs, 2) / (2 * 2.0), 1e-15);
  EXPECT_EQ(plant.end_stop_hits(), 0u);
  for (; k < 1000; ++k) {
    plant.step(10.0);
    if (k >= 200) {
      ASSERT_NEAR(plant.position_of(0), p.travel_max, 1e-12) << k;
      ASSERT_EQ(plant.velocity_of(0), 0.0) << k;
      ASSERT_TRUE(plant.at_end_stop()) << k;
    }
  }
  EXPECT_EQ(plant.end_stop_hits(), 1u);
  EXPECT_EQ(plant.measured_position(), p.travel_max);
  // Reverse: off the stop in the first sample, then the free motion from rest at the stop.
  for (int j = 1; j <= 100; ++j) {
    plant.step(-10.0);
    ASSERT_FALSE(plant.at_end_stop()) << j;
    ASSERT_NEAR(plant.position_of(0), p.travel_max - 10.0 * std::pow(j * kTs, 2) / (2 * 2.0), 1e-15)
        << j;
  }
  EXPECT_LT(plant.velocity_of(0), 0.0);
  // On to the lower stop: a second hit.
  for (int j = 0; j < 1000; ++j) plant.step(-10.0);
  EXPECT_TRUE(plant.at_end_stop());
  EXPECT_NEAR(plant.position_of(0), p.travel_min, 1e-12);
  EXPECT_EQ(plant.end_stop_hits(), 2u);
}

// Only the force body is stopped: in the three-body chain the other bodies run on into the
// springs when it hits the stop (their momentum is not absorbed by it). They bounce the force
// body off the stop a few times; the dampers and the inelastic impacts settle the chain
// against the stop, pressed by the force.
TEST(EndStops, OnlyTheForceBodyIsStopped) {
  PlantParams p = three_body();
  p.travel_max = 1e-5;
  ChainPlant plant(p, kTs);
  double farthest = -INFINITY;
  double body2_at_first_hit = 0.0;
  for (int k = 0; k < 20000; ++k) {
    plant.step(40.0);  // 10 m/s² on 4 kg: the stop is reached after about 1.4 ms
    farthest = std::max(farthest, plant.position_of(0));
    if (plant.end_stop_hits() == 1 && body2_at_first_hit == 0.0) {
      body2_at_first_hit = plant.velocity_of(2);
      EXPECT_EQ(plant.velocity_of(0), 0.0);
    }
  }
  EXPECT_LE(farthest, p.travel_max);
  EXPECT_GE(plant.end_stop_hits(), 1u);
  // About a t = 10 m/s² · 1.4 ms = 0.014 m/s when the force body stops.
  EXPECT_GT(body2_at_first_hit, 0.005);
  EXPECT_TRUE(plant.at_end_stop());
  EXPECT_NEAR(plant.position_of(0), p.travel_max, 1e-12);
  EXPECT_LT(std::abs(plant.velocity_of(2)), 1e-6);
}

// End stops that are never reached change nothing, bit for bit (also with the nonlinear
// sub-stepping and the fractional delay): a trajectory without travel equals one with ±1e9 m.
TEST(EndStops, UnreachedStopsAreBitIdenticalToNone) {
  PlantParams p = three_body();
  p.coulomb_friction = 1.0;
  p.viscous_friction = 2.0;
  p.force_ripple = {0.01, 0.01};
  p.delay_samples = 1.3;
  p.noise_rms = 1e-9;
  PlantParams q = p;
  q.travel_min = -1e9;
  q.travel_max = 1e9;
  ChainPlant a(p, kTs), b(q, kTs);
  ASSERT_EQ(a.substeps(), b.substeps());
  for (int k = 0; k < 3000; ++k) {
    const double f = test_force(k);
    a.step(f);
    b.step(f);
    ASSERT_EQ(a.measured_position(), b.measured_position()) << k;
    ASSERT_EQ(a.position_of(0), b.position_of(0)) << k;
    ASSERT_EQ(a.velocity_of(2), b.velocity_of(2)) << k;
  }
  EXPECT_NE(a.position_of(0), 0.0);  // it did move
  EXPECT_EQ(b.end_stop_hits(), 0u);
}

}  // namespace
}  // namespace stagectl
