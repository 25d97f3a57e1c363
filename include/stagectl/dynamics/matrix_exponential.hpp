#pragma once
// The matrix exponential of the project, in two forms:
//  - matrix_exponential / zoh_discretise: Eigen's scaling-and-squaring Padé exponential
//    (unsupported/Eigen/MatrixFunctions). Allocates; for discretisation at construction (the
//    learner's adaptation systems, the plant's analysis models).
//  - FixedSizeExponential: an exponential that allocates nothing, in a workspace allocated once,
//    for the per-sample path that needs one: ChainPlant re-discretises inside step() under mass
//    drift (and computes its first piece matrices with it too, docs/plant.md). Tested against
//    Eigen's in tests/core/test_dynamics.cpp.

#include <Eigen/Dense>

namespace stagectl {

// exp(m) for a square m. Allocates.
Eigen::MatrixXd matrix_exponential(const Eigen::MatrixXd& m);

// Exact zero-order-hold discretisation of ẋ = A x + B u over sample_time:
// exp([[A, B], [0, 0]] Ts) = [[Ad, Bd], [0, I]]. Allocates.
void zoh_discretise(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, double sample_time,
                    Eigen::MatrixXd& Ad, Eigen::MatrixXd& Bd);

// exp(x) for square matrices of one size, fixed at construction, by scaling and squaring with a
// Taylor series: x is scaled by 2⁻ˢ to ‖x‖₁ ≤ ½, where the degree-18 series is exact to below
// 0.5¹⁹/19! ≈ 1.6e-23 relative, then squared s times. Thread contract: one thread owns an
// instance; compute() allocates nothing, locks nothing and throws nothing.
class FixedSizeExponential {
 public:
  // Allocates the workspace for size × size matrices.
  explicit FixedSizeExponential(Eigen::Index size = 0);

  Eigen::Index size() const noexcept { return result_.rows(); }
  // exp(x), valid until the next call; x must be size() × size().
  const Eigen::MatrixXd& compute(const Eigen::MatrixXd& x) noexcept;

 private:
  Eigen::MatrixXd x_, term_, tmp_, result_;
};

}  // namespace stagectl
