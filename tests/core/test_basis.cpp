// The basis table (control/basis.hpp): its rows, θ's fixed-capacity vector, the signals of the
// Coulomb, ripple and cogging bases, a row reading another axis's set-point, and θ* of the
// periodic bases against the plant effect it cancels (docs/plant.md, "Theoretical optimum").
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <set>
#include <string>
#include <type_traits>

#include "stagectl/control/basis.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/session/theta_optimal.hpp"

namespace stagectl {
namespace {

constexpr double kPi = std::numbers::pi;

std::size_t index_of(std::string_view name) {
  const auto i = basis_index(name);
  EXPECT_TRUE(i.has_value()) << name;
  return i.value_or(0);
}

TEST(BasisTable, RowsAreCompleteAndNamedOnce) {
  std::set<std::string_view> names;
  for (const BasisRow& row : kBasisTable) {
    EXPECT_FALSE(row.name.empty());
    EXPECT_TRUE(names.insert(row.name).second) << "duplicate " << row.name;
    EXPECT_NE(row.signal, nullptr) << row.name;
    EXPECT_NE(row.theta_star, nullptr) << row.name;
    EXPECT_FALSE(row.theta_star_doc.empty()) << row.name;
    EXPECT_FALSE(row.doc.empty()) << row.name;
    EXPECT_GE(row.instrument, 0.0) << row.name;
    EXPECT_GE(row.bound, 0.0) << row.name;
  }
  EXPECT_LE(kBasisCount, kMaxBases);
  // The papers' four first, in their order (Basis, van Keulen, Kleefstra, Beerens, eq. (7)).
  EXPECT_EQ(kBasisNames[static_cast<std::size_t>(Basis::kVelocity)], "velocity");
  EXPECT_EQ(kBasisNames[static_cast<std::size_t>(Basis::kAcceleration)], "acceleration");
  EXPECT_EQ(kBasisNames[static_cast<std::size_t>(Basis::kJerk)], "jerk");
  EXPECT_EQ(kBasisNames[static_cast<std::size_t>(Basis::kSnap)], "snap");
  for (std::size_t i = 0; i < kBasisCount; ++i)
    EXPECT_EQ(basis_index(kBasisNames[i]).value_or(99), i);
  EXPECT_FALSE(basis_index("ripple_sin9").has_value());
}

TEST(BasisTable, ThetaIsAFixedCapacityVectorWithoutHeap) {
  // Trivially copyable: no owned memory, so copying θ on the real-time thread cannot allocate.
  static_assert(std::is_trivially_copyable_v<Theta>);
  static_assert(Theta::capacity() == 16);
  Theta theta{1.0, 2.0, 3.0};
  EXPECT_EQ(theta.size(), kBasisCount);
  double sum = 0.0;
  std::size_t count = 0;
  for (const double v : theta) {
    sum += v;
    ++count;
  }
  EXPECT_EQ(count, kBasisCount);
  EXPECT_EQ(sum, 6.0);
  EXPECT_EQ(theta[3], 0.0);
  Theta copy = theta;
  EXPECT_EQ(copy, theta);
  copy[kBasisCount - 1] = 1e-9;
  EXPECT_FALSE(copy == theta);
  copy.fill(0.5);
  for (const double v : copy) EXPECT_EQ(v, 0.5);
}

SetpointSample sample(double x, double v, double a) {
  SetpointSample r;
  r.position = x;
  r.velocity = v;
  r.acceleration = a;
  r.jerk = 7.0;
  r.snap = -11.0;
  return r;
}

TEST(BasisTable, KinematicSignalsAreTheSetpointDerivatives) {
  FeedforwardParams ff;
  const SetpointSample r = sample(0.1, 0.2, 3.0);
  const BasisVector<double> psi = basis_signals(basis_input(ff, r));
  EXPECT_EQ(psi[0], 0.2);
  EXPECT_EQ(psi[1], 3.0);
  EXPECT_EQ(psi[2], 7.0);
  EXPECT_EQ(psi[3], -11.0);
}

TEST(BasisTable, CoulombIsTanhOverTheVelocityBand) {
  FeedforwardParams ff;
  ff.bases.coulomb_band = 1e-3;
  const std::size_t c = index_of("coulomb");
  for (const double v : {-0.5, -1e-3, -2e-4, 0.0, 3e-4, 1e-3, 0.2}) {
    const SetpointSample r = sample(0.0, v, 0.0);
    EXPECT_DOUBLE_EQ(kBasisTable[c].signal(basis_input(ff, r)), std::tanh(v / 1e-3)) << v;
  }
  // Without its band the basis is off (the loader refuses to use it so).
  ff.bases.coulomb_band = 0.0;
  EXPECT_EQ(kBasisTable[c].signal(basis_input(ff, sample(0.0, 0.1, 0.0))), 0.0);
}

TEST(BasisTable, RippleModulatesTheNominalForceAndCoggingDoesNot) {
  FeedforwardParams ff;
  ff.mass = 20.0;
  ff.damping = 5.0;
  ff.bases.ripple_period = 0.05;
  ff.bases.cogging_period = 0.032;
  for (const double x : {-0.13, 0.0, 0.011, 0.2}) {
    const SetpointSample r = sample(x, 0.3, -4.0);
    const BasisInput in = basis_input(ff, r);
    const double f_nom = 5.0 * 0.3 + 20.0 * -4.0;
    EXPECT_EQ(in.nominal_force, f_nom);
    for (int k = 1; k <= 3; ++k) {
      const double angle = 2.0 * kPi * k * x / 0.05;
      const std::string n = std::to_string(k);
      EXPECT_NEAR(kBasisTable[index_of("ripple_sin" + n)].signal(in), f_nom * std::sin(angle),
                  1e-12 * std::fabs(f_nom));
      EXPECT_NEAR(kBasisTable[index_of("ripple_cos" + n)].signal(in), f_nom * std::cos(angle),
                  1e-12 * std::fabs(f_nom));
    }
    for (int k = 1; k <= 2; ++k) {
      const double angle = 2.0 * kPi * k * x / 0.032;
      const std::string n = std::to_string(k);
      EXPECT_NEAR(kBasisTable[index_of("cogging_sin" + n)].signal(in), std::sin(angle), 1e-12);
      EXPECT_NEAR(kBasisTable[index_of("cogging_cos" + n)].signal(in), std::cos(angle), 1e-12);
    }
  }
}

// A row is a name, a unit and a function of every axis's set-point: a coupling basis of axis
// 1's acceleration times axis 0's position (the moment of one axis's inertial force about the
// other's position) needs nothing the table does not have.
TEST(BasisTable, ARowCanReadAnotherAxissSetpoint) {
  const BasisRow coupling{
      "coupling_a1_x0",
      "N s^2/m^2",
      [](const BasisInput& in) {
        return in.axes.size() > 1 ? in.axes[1].acceleration * in.axes[0].position : 0.0;
      },
      0.0,
      0.0,
      [](const BasisPlantFacts&, const BasisConstants&) { return 0.0; },
      "none",
      "ψ = a₁ x₀"};
  const BasisConstants constants{};
  const std::array<SetpointSample, 2> axes = {sample(0.25, 0.0, 1.0), sample(-0.1, 0.4, -6.0)};
  const BasisInput in{std::span<const SetpointSample>(axes), 0.0, &constants};
  EXPECT_EQ(coupling.signal(in), -6.0 * 0.25);
  // One axis (today's daemon): the other axis's motion is absent.
  const BasisInput one{std::span<const SetpointSample>(axes.data(), 1), 0.0, &constants};
  EXPECT_EQ(coupling.signal(one), 0.0);
}

TEST(BasisTable, FeedforwardIsNominalPlusEveryRowTimesTheta) {
  FeedforwardParams ff;
  ff.mass = 4.08;
  ff.damping = 2.0;
  ff.bases = {1e-3, 0.05, 0.02};
  Theta theta;
  for (std::size_t i = 0; i < kBasisCount; ++i) theta[i] = 0.01 * static_cast<double>(i + 1);
  const SetpointSample r = sample(0.0123, 0.05, 2.5);
  const BasisInput in = basis_input(ff, r);
  double expected = 2.0 * 0.05 + 4.08 * 2.5;
  for (std::size_t i = 0; i < kBasisCount; ++i) expected += theta[i] * kBasisTable[i].signal(in);
  EXPECT_DOUBLE_EQ(feedforward_force(ff, theta, r), expected);
  // The papers' four alone give the written-out sum to the bit (the three-body results rest on
  // it).
  const Theta four{0.3, -0.08, 1e-4, -2.5e-7};
  const double written = 2.0 * r.velocity + 4.08 * r.acceleration + 0.3 * r.velocity +
                         -0.08 * r.acceleration + 1e-4 * r.jerk + -2.5e-7 * r.snap;
  EXPECT_EQ(feedforward_force(ff, four, r), written);
}

// θ* of the ripple rows: the plant's force constant is 1 + ρ(x), ρ = Σ a_k sin(2πk x/P + φ_k);
// the feedforward's (1 + σ(r)) F_nom with σ = Σ θ_k ψ_k/F_nom delivers (1 + ρ)(1 + σ) F_nom,
// which θ* makes F_nom up to O(a²) (docs/plant.md).
TEST(BasisTable, RippleThetaStarCancelsTheForceConstantToFirstOrder) {
  BasisPlantFacts plant;
  plant.ripple.period = 0.05;
  plant.ripple.harmonics[0] = {0.01, 0.7};
  plant.ripple.harmonics[1] = {0.003, -2.1};
  plant.ripple.harmonics[2] = {0.001, 3.0};
  FeedforwardParams ff;
  ff.mass = 1.0;
  ff.bases.ripple_period = 0.05;
  const Theta star = basis_theta_star(plant, ff.bases);
  EXPECT_DOUBLE_EQ(star[index_of("ripple_sin1")], -0.01 * std::cos(0.7));
  EXPECT_DOUBLE_EQ(star[index_of("ripple_cos1")], -0.01 * std::sin(0.7));
  double worst = 0.0;
  for (int n = 0; n < 200; ++n) {
    const double x = -0.1 + 0.001 * n;
    double rho = 0.0;
    for (int k = 1; k <= 3; ++k) {
      const BasisHarmonic& h = plant.ripple.harmonics[static_cast<std::size_t>(k - 1)];
      rho += h.amplitude * std::sin(2.0 * kPi * k * x / 0.05 + h.phase);
    }
    const SetpointSample r = sample(x, 0.0, 1.0);  // F_nom = 1 N
    Theta ripple_only;
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      if (kBasisNames[i].starts_with("ripple_")) ripple_only[i] = star[i];
    }
    const double delivered = (1.0 + rho) * feedforward_force(ff, ripple_only, r);
    worst = std::fmax(worst, std::fabs(delivered - 1.0));
    EXPECT_LT(std::fabs(delivered - 1.0), rho * rho + 1e-15) << x;  // |(1+ρ)(1−ρ) − 1| = ρ²
  }
  EXPECT_GT(worst, 1e-5);  // the neglected term is there: ρ² up to (0.014)²
  // Another period than the plant's: no order of the plant's ripple has it, θ* is 0.
  BasisConstants other = ff.bases;
  other.ripple_period = 0.04;
  EXPECT_EQ(basis_theta_star(plant, other)[index_of("ripple_sin1")], 0.0);
}

TEST(BasisTable, CoggingThetaStarCancelsTheCoggingForceExactly) {
  BasisPlantFacts plant;
  plant.cogging.period = 0.032;
  plant.cogging.harmonics[0] = {0.8, -0.4};
  plant.cogging.harmonics[1] = {0.25, 1.9};
  plant.coulomb_force = 1.5;
  FeedforwardParams ff;
  ff.bases.cogging_period = 0.032;
  const Theta star = basis_theta_star(plant, ff.bases);
  EXPECT_EQ(star[index_of("coulomb")], 1.5);
  for (int n = 0; n < 100; ++n) {
    const double x = 0.0037 * n;
    double cogging = 0.0;
    for (int k = 1; k <= 2; ++k) {
      const BasisHarmonic& h = plant.cogging.harmonics[static_cast<std::size_t>(k - 1)];
      cogging += h.amplitude * std::sin(2.0 * kPi * k * x / 0.032 + h.phase);
    }
    Theta cogging_only;
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      if (kBasisNames[i].starts_with("cogging_")) cogging_only[i] = star[i];
    }
    EXPECT_NEAR(feedforward_force(ff, cogging_only, sample(x, 0.0, 0.0)) + cogging, 0.0, 1e-14)
        << x;
  }
}

// θ* from a plant file's fields, against the plant's own force laws (plant/chain_plant.hpp):
// the cogging force cancelled exactly and the force constant to O(a²), at every position.
TEST(BasisTable, ThetaOptimalOfAPlantCancelsItsRippleAndCogging) {
  PlantParams plant;
  plant.masses = {15.0};
  plant.coulomb_friction = 1.2;
  plant.force_ripple = {0.01, 0.05, 0.3, {{0.002, -1.0}, {0.001, 2.5}}};
  plant.cogging = {0.5, 0.032, 1.0, {{0.2, -0.7}}};
  FeedforwardParams ff;
  ff.mass = 15.0;
  ff.bases = {1e-4, 0.05, 0.032};
  const Theta star = basis_theta_optimal(plant, ff, 1e-4);
  EXPECT_EQ(star[index_of("coulomb")], 1.2);
  EXPECT_DOUBLE_EQ(star[index_of("ripple_sin1")], -0.01 * std::cos(0.3));
  EXPECT_DOUBLE_EQ(star[index_of("ripple_cos2")], -0.002 * std::sin(-1.0));
  EXPECT_DOUBLE_EQ(star[index_of("cogging_sin2")], -0.2 * std::cos(-0.7));
  Theta periodic;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (kBasisNames[i].starts_with("ripple_") || kBasisNames[i].starts_with("cogging_")) {
      periodic[i] = star[i];
    }
  }
  double worst_ripple = 0.0;
  for (int n = 0; n < 300; ++n) {
    const double x = -0.15 + 0.001 * n;
    // Standstill: F_nom = 0, only the cogging rows act, and they cancel the cogging force.
    EXPECT_NEAR(
        feedforward_force(ff, periodic, sample(x, 0.0, 0.0)) + cogging_force(plant.cogging, x), 0.0,
        1e-14)
        << x;
    // Accelerating at 1 m/s²: the plant delivers (1 + ρ) u + cogging; θ* leaves ρ² F_nom.
    const double f_nom = 15.0;
    const double rho = ripple_deviation(plant.force_ripple, x);
    const double delivered = (1.0 + rho) * feedforward_force(ff, periodic, sample(x, 0.0, 1.0)) +
                             cogging_force(plant.cogging, x);
    const double residual = delivered - f_nom;
    // The cogging rows' force is modulated by the ripple too: (1 + ρ)(−cogging) + cogging.
    EXPECT_NEAR(residual, -rho * rho * f_nom - rho * cogging_force(plant.cogging, x), 1e-12) << x;
    worst_ripple = std::fmax(worst_ripple, std::fabs(rho * rho * f_nom));
  }
  EXPECT_GT(worst_ripple, 1e-4);
}

}  // namespace
}  // namespace stagectl
