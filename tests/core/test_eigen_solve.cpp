// Tests of the window solve's eigen-decomposition (src/learning/estimator.cpp): the
// warm-started Jacobi (jacobi_eigen_from) against the cold one (jacobi_eigen) along a sliding
// window of nine ill-conditioned regressors, its refusals, and gated_solve with and without
// the warm start (EigenWarmStart), including the fallback when the excited set changes.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "stagectl/learning/estimator.hpp"

namespace stagectl {
namespace {

constexpr int kNine = 9;
constexpr double kTs = 1e-4;

// Nine regressors of a smooth two-tone motion r(t), built like the basis table's (the
// kinematic four and snap, a friction tanh, a ripple pair scaled by the acceleration and a
// cogging sine): strongly correlated, with eigenvalues of the normalised Gram matrix spread
// over many decades, as the learner's are.
PackedVector regressors_at(double t) {
  const double w = 2.0 * M_PI * 5.0;
  const double r = 0.1 * std::sin(w * t) + 0.02 * std::sin(2.7 * w * t);
  const double v = 0.1 * w * std::cos(w * t) + 0.054 * w * std::cos(2.7 * w * t);
  const double a = -0.1 * w * w * std::sin(w * t) - 0.1458 * w * w * std::sin(2.7 * w * t);
  const double j = -0.1 * w * w * w * std::cos(w * t) - 0.39366 * w * w * w * std::cos(2.7 * w * t);
  const double s =
      0.1 * std::pow(w, 4) * std::sin(w * t) + 1.062882 * std::pow(w, 4) * std::sin(2.7 * w * t);
  const double phase = 2.0 * M_PI * r / 0.05;
  PackedVector phi = PackedVector::Zero();
  phi(0) = 1e-3 * v;
  phi(1) = 1e-4 * a;
  phi(2) = 1e-7 * j;
  phi(3) = 1e-10 * s;
  phi(4) = 1e-6 * std::tanh(v / 1e-3);
  phi(5) = 1e-4 * a * std::sin(phase);
  phi(6) = 1e-4 * a * std::cos(phase);
  phi(7) = 1e-6 * std::sin(phase);
  phi(8) = 1e-6 * std::cos(phase);
  return phi;
}

// D R D with D = diag(R)^(-1/2): the unit-diagonal matrix gated_solve decomposes.
PackedMatrix normalised(const PackedMatrix& R, int k) {
  PackedMatrix Rn = PackedMatrix::Zero();
  for (int i = 0; i < k; ++i) {
    for (int j = 0; j < k; ++j) Rn(i, j) = R(i, j) / std::sqrt(R(i, i) * R(j, j));
    Rn(i, i) = 1.0;
  }
  return Rn;
}

std::vector<double> sorted_head(const PackedVector& v, int k) {
  std::vector<double> out(v.data(), v.data() + k);
  std::sort(out.begin(), out.end());
  return out;
}

// max |A − V Λ Vᵀ| and max |VᵀV − I| over the leading k×k block.
double reconstruction_error(const PackedMatrix& A, const PackedVector& lambda,
                            const PackedMatrix& V, int k) {
  const auto n = static_cast<Eigen::Index>(k);
  const Eigen::MatrixXd Vk = V.topLeftCorner(n, n);
  const Eigen::MatrixXd back = Vk * lambda.head(n).asDiagonal() * Vk.transpose();
  return (back - A.topLeftCorner(n, n)).cwiseAbs().maxCoeff();
}
double orthogonality_error(const PackedMatrix& V, int k) {
  const auto n = static_cast<Eigen::Index>(k);
  const Eigen::MatrixXd Vk = V.topLeftCorner(n, n);
  return (Vk.transpose() * Vk - Eigen::MatrixXd::Identity(n, n)).cwiseAbs().maxCoeff();
}

TEST(JacobiWarmStart, AgreesWithTheColdStartAlongASlidingWindow) {
  // Each sample's decomposition starts from the previous sample's warm result (a chain of
  // 4000 warm starts, as in the learner), and must give the cold start's eigenvalues and a
  // decomposition of the same matrix, to working precision.
  WindowEstimator window(kNine, 300);
  PackedMatrix previous;
  bool have_previous = false;
  int compared = 0;
  double worst_eigenvalue = 0.0, worst_reconstruction = 0.0, worst_orthogonality = 0.0;
  double smallest_ratio = 1.0;
  for (int n = 0; n < 4300; ++n) {
    window.noalloc_push(regressors_at(n * kTs), 0.0);
    if (window.size() < window.capacity()) continue;
    const PackedMatrix Rn = normalised(window.gram(), kNine);
    PackedVector cold_lambda, warm_lambda;
    PackedMatrix cold_V, warm_V;
    ASSERT_TRUE(jacobi_eigen(Rn, kNine, cold_lambda, cold_V));
    if (have_previous) {
      ASSERT_TRUE(jacobi_eigen_from(Rn, kNine, previous, warm_lambda, warm_V)) << "sample " << n;
      const std::vector<double> cold = sorted_head(cold_lambda, kNine);
      const std::vector<double> warm = sorted_head(warm_lambda, kNine);
      const double largest = cold.back();
      for (int i = 0; i < kNine; ++i) {
        const auto si = static_cast<std::size_t>(i);
        worst_eigenvalue = std::max(worst_eigenvalue, std::fabs(warm[si] - cold[si]) / largest);
      }
      smallest_ratio = std::min(smallest_ratio, cold.front() / largest);
      worst_reconstruction =
          std::max(worst_reconstruction, reconstruction_error(Rn, warm_lambda, warm_V, kNine));
      worst_orthogonality = std::max(worst_orthogonality, orthogonality_error(warm_V, kNine));
      ++compared;
    } else {
      warm_V = cold_V;
    }
    previous = warm_V;
    have_previous = true;
  }
  EXPECT_GT(compared, 3900);
  // Eigenvalues to 1e-12 of the largest (the cold start's own accuracy is ~1e-15 of it).
  EXPECT_LT(worst_eigenvalue, 1e-12);
  EXPECT_LT(worst_reconstruction, 1e-12);  // Rn = V Λ Vᵀ (Rn's entries are at most 1)
  EXPECT_LT(worst_orthogonality, 1e-12);   // no drift of V over the chain
  // The case is the hard one: eigenvalues over many decades (the small ones clustered).
  EXPECT_LT(smallest_ratio, 1e-8);
}

TEST(JacobiWarmStart, ConvergesFromAnyBasisAndRefusesWhatIsNone) {
  // A start unrelated to the matrix (another matrix's eigenvectors) is only slower: the
  // result is still the decomposition. A start that is not a basis, and non-finite or zero
  // input, are refused, so that the caller decomposes from the identity.
  WindowEstimator window(kNine, 300);
  for (int n = 0; n < 300; ++n) window.noalloc_push(regressors_at(n * kTs), 0.0);
  const PackedMatrix Rn = normalised(window.gram(), kNine);
  PackedMatrix other = PackedMatrix::Zero();
  for (int i = 0; i < kNine; ++i) {
    for (int j = 0; j < kNine; ++j) other(i, j) = std::cos(1.0 + i * j + i + j);
  }
  PackedVector lambda, cold_lambda;
  PackedMatrix start, V, cold_V;
  ASSERT_TRUE(jacobi_eigen(other, kNine, lambda, start));
  ASSERT_TRUE(jacobi_eigen(Rn, kNine, cold_lambda, cold_V));
  ASSERT_TRUE(jacobi_eigen_from(Rn, kNine, start, lambda, V));
  const std::vector<double> cold = sorted_head(cold_lambda, kNine);
  const std::vector<double> warm = sorted_head(lambda, kNine);
  for (int i = 0; i < kNine; ++i) {
    const auto si = static_cast<std::size_t>(i);
    EXPECT_NEAR(warm[si], cold[si], 1e-12 * cold.back());
  }
  EXPECT_LT(reconstruction_error(Rn, lambda, V, kNine), 1e-12);

  PackedMatrix degenerate = start;
  degenerate.col(3) = degenerate.col(2);  // two equal columns: not a basis
  EXPECT_FALSE(jacobi_eigen_from(Rn, kNine, degenerate, lambda, V));
  EXPECT_FALSE(jacobi_eigen_from(Rn, kNine, PackedMatrix::Zero(), lambda, V));
  PackedMatrix bad = Rn;
  bad(1, 2) = bad(2, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(jacobi_eigen_from(bad, kNine, start, lambda, V));
  EXPECT_FALSE(jacobi_eigen_from(PackedMatrix::Zero(), kNine, start, lambda, V));
}

// The cold solve of the same window with the parameters in reverse order: the same problem in
// other rounding, whose spread is what working precision means for θ^δ on this case.
GatedSolve reversed_solve(const WindowEstimator& window, const ExcitationRule& rule) {
  const PackedMatrix R = window.gram();
  const PackedVector g = window.moment();
  PackedMatrix Rr = PackedMatrix::Zero();
  PackedVector gr = PackedVector::Zero();
  for (int i = 0; i < kNine; ++i) {
    gr(i) = g(kNine - 1 - i);
    for (int j = 0; j < kNine; ++j) Rr(i, j) = R(kNine - 1 - i, kNine - 1 - j);
  }
  GatedSolve out =
      gated_solve(Rr, gr, kNine, 1e-6, 1e-12, window.error_energy(), window.size(), 3.0, rule);
  out.delta.head(kNine).reverseInPlace();
  std::reverse(out.held.begin(), out.held.begin() + kNine);
  return out;
}

bool same_decisions(const GatedSolve& x, const GatedSolve& y) {
  return x.rank == y.rank && x.held == y.held;
}

TEST(GatedSolveWarmStart, SolvesAsTheColdStartAndRestartsWhenTheExcitedSetChanges) {
  // The window's solve with the warm start gives the cold start's rank, held set and θ^δ, to
  // the spread that rounding alone gives on this ill-conditioned case: that of the cold solve
  // with the parameters in reverse order. (A decision whose statistic lies within that spread
  // of its threshold can go either way, so a few samples may decide differently, as they do
  // for the reversed order.) While the cogging regressors are switched off (unexcited, so the
  // solve is over 7 parameters instead of 9) the warm start of the other size is not used.
  WindowEstimator window(kNine, 300);
  EigenWarmStart warm;
  const ExcitationRule rule{1e-20, 0.5};
  int solves = 0, warm_differs = 0, reversed_differs = 0;
  double worst_warm = 0.0, worst_reversed = 0.0, worst_orthogonality = 0.0;
  std::array<int, kNine + 1> ranks{};
  for (int n = 0; n < 6000; ++n) {
    PackedVector phi = regressors_at(n * kTs);
    if (n >= 2000 && n < 3000) phi(7) = phi(8) = 0.0;
    // A known θ^δ, plus an unexplained part that leaves the residual variance σ̂² well
    // determined (it is a difference of two nearly equal sums when the fit is nearly exact).
    double e = 0.0;
    for (int i = 0; i < kNine; ++i) e += 0.1 * (i + 1) * phi(i);
    e += 1e-8 * std::sin(0.37 * n);
    window.noalloc_push(phi, e);
    if (window.size() < window.capacity()) continue;
    const GatedSolve cold = gated_solve(window.gram(), window.moment(), kNine, 1e-6, 1e-12,
                                        window.error_energy(), window.size(), 3.0, rule);
    const GatedSolve hot = gated_solve(window.gram(), window.moment(), kNine, 1e-6, 1e-12,
                                       window.error_energy(), window.size(), 3.0, rule, &warm);
    const GatedSolve other = reversed_solve(window, rule);
    ASSERT_TRUE(cold.finite && hot.finite && other.finite);
    ++solves;
    ++ranks[static_cast<std::size_t>(cold.rank)];
    worst_orthogonality =
        std::max(worst_orthogonality, orthogonality_error(warm.vectors, warm.size));
    double scale = 0.0;
    for (int i = 0; i < kNine; ++i) scale = std::max(scale, std::fabs(cold.delta(i)));
    if (same_decisions(hot, cold)) {
      for (int i = 0; i < kNine; ++i)
        worst_warm = std::max(worst_warm, std::fabs(hot.delta(i) - cold.delta(i)) / scale);
    } else {
      ++warm_differs;
    }
    if (same_decisions(other, cold)) {
      for (int i = 0; i < kNine; ++i) {
        worst_reversed =
            std::max(worst_reversed, std::fabs(other.delta(i) - cold.delta(i)) / scale);
      }
    } else {
      ++reversed_differs;
    }
  }
  // The case exercises the gates: several ranks occur, and the solution is well determined.
  EXPECT_GT(std::count_if(ranks.begin(), ranks.end(), [](int c) { return c > 100; }), 2);
  EXPECT_LT(worst_reversed, 1e-5);
  EXPECT_LT(worst_warm, 2.0 * worst_reversed);
  EXPECT_LE(warm_differs, 2 + 2 * reversed_differs) << "of " << solves;
  // The warm start's vectors stay orthonormal along the chain of solves.
  EXPECT_LT(worst_orthogonality, 1e-13);
  EXPECT_EQ(warm.warm_solves + warm.cold_solves, static_cast<std::uint64_t>(solves));
  // Cold: the first solve, the first without the cogging pair (each leaves the excited set
  // once its energy in the window falls below unexcited_ratio of the largest: up to two
  // changes) and the first with it again (up to two); warm otherwise.
  EXPECT_GE(warm.cold_solves, 3u);
  EXPECT_LE(warm.cold_solves, 5u);
}

}  // namespace
}  // namespace stagectl
