// The matrix exponentials of the dynamics layer (include/stagectl/dynamics/matrix_exponential.hpp):
// the allocation-free FixedSizeExponential against Eigen's Padé exponential and closed forms,
// including stiff and strongly non-normal matrices; zoh_discretise against closed forms.

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "stagectl/dynamics/matrix_exponential.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

// ‖a − b‖₁ / ‖b‖₁ (induced 1-norm: largest column sum).
double relative_difference(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  const double scale = b.cwiseAbs().colwise().sum().maxCoeff();
  return (a - b).cwiseAbs().colwise().sum().maxCoeff() / scale;
}

// h·[T A T⁻¹, T B; 0, 0] of the learning paper's three-body chain (van Keulen et al., Section 4:
// masses 1, 2, 1 kg, k = 4e7 N/m, d = 20 N s/m, force on body 0), T = diag(scale·I, I). With
// scale = 1e4 = max(√(k/m), 1/Ts) it is the balanced matrix ChainPlant exponentiates (‖·‖₁ ≈ 1.2
// at h = Ts = 1e-4); with scale = 1, ‖·‖₁ ≈ 1.2e4.
Eigen::MatrixXd three_body_augmented(double h, double scale) {
  const double k = 4e7, d = 20.0;
  const double m[3] = {1.0, 2.0, 1.0};
  Eigen::Matrix3d stiffness, damping;
  stiffness << k, -k, 0, -k, 2 * k, -k, 0, -k, k;
  damping << d, -d, 0, -d, 2 * d, -d, 0, -d, d;
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(7, 7);
  x.block(0, 3, 3, 3) = scale * Eigen::Matrix3d::Identity();
  for (int i = 0; i < 3; ++i) {
    x.block(3 + i, 0, 1, 3) = -stiffness.row(i) / (m[i] * scale);
    x.block(3 + i, 3, 1, 3) = -damping.row(i) / m[i];
  }
  x(3, 6) = 1.0 / m[0];
  return h * x;
}

// V diag(λ) V⁻¹ with a fixed, moderately conditioned V: eigenvalues spread over decades.
Eigen::MatrixXd with_eigenvalues(const std::vector<double>& lambda) {
  const auto n = static_cast<Eigen::Index>(lambda.size());
  Eigen::MatrixXd v(n, n);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j)
      v(i, j) = (i == j ? 2.0 : 0.0) + std::sin(1.0 + static_cast<double>(3 * i + j));
  Eigen::VectorXd l(n);
  for (Eigen::Index i = 0; i < n; ++i) l(i) = lambda[static_cast<std::size_t>(i)];
  return v * l.asDiagonal() * v.inverse();
}

// Both exponentials lose accuracy as ‖x‖₁ grows (each squaring adds rounding; the Taylor form,
// scaled to ‖x‖₁ ≤ ½ against Padé's 5.4, squares about 3.4 times more): against a long-double
// reference, the Taylor form is within 1e-15 up to ‖x‖₁ ≈ 2, 1e-13 at 2e2, 7e-13 at 1e4 and 5e-10
// at 2e6 (Eigen's about 7 times closer). Hence the balancing in ChainPlant, and matrices up to
// ‖x‖₁ ≈ 1e3 here.
std::vector<std::pair<std::string, Eigen::MatrixXd>> test_matrices() {
  std::vector<std::pair<std::string, Eigen::MatrixXd>> cases;
  cases.emplace_back("zero", Eigen::MatrixXd::Zero(4, 4));
  Eigen::MatrixXd general(5, 5);
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j) general(i, j) = std::cos(0.7 * i + 1.3 * j * j) * 0.8;
  cases.emplace_back("general 5x5, norm ~3", general);
  cases.emplace_back("stiff, eigenvalues -1e-3 .. -10",
                     with_eigenvalues({-1.0, -10.0, -1e3, -1e4}) * 1e-3);
  cases.emplace_back("stiff, eigenvalues -1e-2 .. -100",
                     with_eigenvalues({-1.0, -10.0, -1e3, -1e4}) * 1e-2);
  cases.emplace_back("three-body chain, balanced, h = Ts", three_body_augmented(1e-4, 1e4));
  cases.emplace_back("three-body chain, balanced, h = Ts/3", three_body_augmented(1e-4 / 3, 1e4));
  Eigen::MatrixXd jordan = Eigen::MatrixXd::Zero(3, 3);
  jordan << -2.0, 1e3, 0.0, 0.0, -2.0, 1e3, 0.0, 0.0, -2.0;  // non-normal: ‖x‖ ≫ |λ|
  cases.emplace_back("Jordan block, off-diagonal 1e3", jordan);
  return cases;
}

TEST(FixedSizeExponential, EqualsEigensExponential) {
  for (const auto& [name, x] : test_matrices()) {
    FixedSizeExponential exponential(x.rows());
    const Eigen::MatrixXd reference = matrix_exponential(x);
    EXPECT_LT(relative_difference(exponential.compute(x), reference), 1e-12) << name;
  }
}

TEST(FixedSizeExponential, EqualsClosedForms) {
  // Rotation generator: exp([0, −ω; ω, 0]) = [cos ω, −sin ω; sin ω, cos ω].
  const double omega = 2.5;
  Eigen::MatrixXd rotation(2, 2);
  rotation << 0.0, -omega, omega, 0.0;
  Eigen::MatrixXd expected(2, 2);
  expected << std::cos(omega), -std::sin(omega), std::sin(omega), std::cos(omega);
  FixedSizeExponential two(2);
  EXPECT_LT(relative_difference(two.compute(rotation), expected), 1e-14);
  // Jordan block: exp([a, b; 0, a]) = eᵃ [1, b; 0, 1].
  Eigen::MatrixXd jordan(2, 2);
  jordan << -3.0, 500.0, 0.0, -3.0;
  expected << 1.0, 500.0, 0.0, 1.0;
  expected *= std::exp(-3.0);
  EXPECT_LT(relative_difference(two.compute(jordan), expected), 1e-13);
}

TEST(FixedSizeExponential, ComputeAllocatesNothing) {
  const Eigen::MatrixXd x = three_body_augmented(1e-4, 1e4);
  FixedSizeExponential exponential(x.rows());
  double trace = 0.0;
  test_support::AllocGuard guard;
  for (int i = 0; i < 100; ++i) trace += exponential.compute(x).trace();
  EXPECT_EQ(guard.stop(), 0u);
  EXPECT_TRUE(std::isfinite(trace));
  // Control: Eigen's exponential of the same matrix does allocate.
  test_support::AllocGuard control;
  const Eigen::MatrixXd e = matrix_exponential(x);
  EXPECT_GT(control.stop(), 0u);
  EXPECT_TRUE(std::isfinite(e.trace()));
}

TEST(ZohDiscretise, DoubleIntegratorAndFirstOrderLag) {
  const double ts = 1e-4;
  Eigen::MatrixXd a(2, 2), b(2, 1), ad, bd;
  a << 0.0, 1.0, 0.0, 0.0;
  b << 0.0, 1.0;
  zoh_discretise(a, b, ts, ad, bd);
  EXPECT_NEAR(ad(0, 0), 1.0, 1e-15);
  EXPECT_NEAR(ad(0, 1), ts, 1e-19);
  EXPECT_NEAR(ad(1, 0), 0.0, 1e-19);
  EXPECT_NEAR(ad(1, 1), 1.0, 1e-15);
  EXPECT_NEAR(bd(0, 0), ts * ts / 2.0, 1e-23);
  EXPECT_NEAR(bd(1, 0), ts, 1e-19);
  // ẋ = −x/τ + u: Ad = e^{−Ts/τ}, Bd = τ (1 − e^{−Ts/τ}).
  const double tau = 3e-4;
  Eigen::MatrixXd lag(1, 1), one(1, 1);
  lag << -1.0 / tau;
  one << 1.0;
  zoh_discretise(lag, one, ts, ad, bd);
  EXPECT_NEAR(ad(0, 0), std::exp(-ts / tau), 1e-15);
  EXPECT_NEAR(bd(0, 0), -tau * std::expm1(-ts / tau), 1e-19);
}

}  // namespace
}  // namespace stagectl
