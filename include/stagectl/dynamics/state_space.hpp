#pragma once
// Discrete or continuous linear state-space model x+ = A x + B u, y = C x + D u (SISO here).

#include <Eigen/Dense>
#include <complex>

namespace stagectl {

struct StateSpace {
  Eigen::MatrixXd A;
  Eigen::MatrixXd B;
  Eigen::MatrixXd C;
  Eigen::MatrixXd D;

  Eigen::Index order() const { return A.rows(); }
  // Frequency response C (zI - A)^-1 B + D at the complex point z (or s for continuous).
  std::complex<double> response_at(std::complex<double> point) const;
};

// Series connection: u -> first -> second -> y.
StateSpace series(const StateSpace& first, const StateSpace& second);

// Parallel connection: y = first(u) + second(u).
StateSpace parallel(const StateSpace& first, const StateSpace& second);

// A static gain as a zero-order system (D = gain).
StateSpace static_gain(double gain);

}  // namespace stagectl
