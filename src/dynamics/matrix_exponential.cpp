// The matrix exponential: Eigen's where allocation is allowed, a fixed-size allocation-free one
// for the per-sample path (include/stagectl/dynamics/matrix_exponential.hpp).

#include "stagectl/dynamics/matrix_exponential.hpp"

#include <algorithm>
#include <cmath>
#include <unsupported/Eigen/MatrixFunctions>

namespace stagectl {
namespace {

// Taylor degree after scaling to ‖X‖₁ ≤ 1/2: the truncation error is below
// 0.5¹⁹/19! ≈ 1.6e-23, far under double precision.
constexpr int kTaylorDegree = 18;
// At most this many squarings (‖x‖₁ up to 2⁵⁹); beyond, exp(x) is not representable anyway.
constexpr int kMaxSquarings = 60;

// out = a * b with plain loops: allocation-free by construction (small matrices only).
void multiply_into(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b,
                   Eigen::MatrixXd& out) noexcept {
  const Eigen::Index rows = a.rows(), cols = b.cols(), inner = a.cols();
  for (Eigen::Index j = 0; j < cols; ++j) {
    for (Eigen::Index i = 0; i < rows; ++i) {
      double sum = 0.0;
      for (Eigen::Index k = 0; k < inner; ++k) sum += a(i, k) * b(k, j);
      out(i, j) = sum;
    }
  }
}

}  // namespace

Eigen::MatrixXd matrix_exponential(const Eigen::MatrixXd& m) {
  return m.exp();
}

void zoh_discretise(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, double sample_time,
                    Eigen::MatrixXd& Ad, Eigen::MatrixXd& Bd) {
  const Eigen::Index n = A.rows();
  const Eigen::Index m = B.cols();
  Eigen::MatrixXd M = Eigen::MatrixXd::Zero(n + m, n + m);
  M.topLeftCorner(n, n) = A * sample_time;
  M.topRightCorner(n, m) = B * sample_time;
  const Eigen::MatrixXd E = matrix_exponential(M);
  Ad = E.topLeftCorner(n, n);
  Bd = E.topRightCorner(n, m);
}

FixedSizeExponential::FixedSizeExponential(Eigen::Index size)
    : x_(Eigen::MatrixXd::Zero(size, size)), term_(x_), tmp_(x_), result_(x_) {}

const Eigen::MatrixXd& FixedSizeExponential::compute(const Eigen::MatrixXd& x) noexcept {
  const Eigen::Index n = size();
  double norm = 0.0;
  for (Eigen::Index j = 0; j < n; ++j) {
    double column = 0.0;
    for (Eigen::Index i = 0; i < n; ++i) column += std::abs(x(i, j));
    norm = std::max(norm, column);
  }
  int squarings = 0;
  while (norm > 0.5 && squarings < kMaxSquarings) {
    norm *= 0.5;
    ++squarings;
  }
  const double scale = std::ldexp(1.0, -squarings);
  for (Eigen::Index j = 0; j < n; ++j)
    for (Eigen::Index i = 0; i < n; ++i) x_(i, j) = x(i, j) * scale;
  result_.setIdentity();
  term_.setIdentity();
  for (int k = 1; k <= kTaylorDegree; ++k) {
    multiply_into(term_, x_, tmp_);
    term_.swap(tmp_);
    term_ /= static_cast<double>(k);
    result_ += term_;
  }
  for (int i = 0; i < squarings; ++i) {
    multiply_into(result_, result_, tmp_);
    result_.swap(tmp_);
  }
  return result_;
}

}  // namespace stagectl
