// Linear SISO state-space models: frequency response and interconnections.
// Pure: no I/O. Not real-time (allocates); used for analysis and tests.

#include "stagectl/dynamics/state_space.hpp"

#include <stdexcept>
#include <string>

namespace stagectl {

namespace {

void check_siso(const StateSpace& sys, const char* who) {
  const Eigen::Index n = sys.A.rows();
  if (sys.A.cols() != n || sys.B.rows() != n || sys.B.cols() != 1 || sys.C.rows() != 1 ||
      sys.C.cols() != n || sys.D.rows() != 1 || sys.D.cols() != 1) {
    throw std::invalid_argument(std::string(who) +
                                ": state space must be SISO with consistent dimensions");
  }
}

}  // namespace

std::complex<double> StateSpace::response_at(std::complex<double> point) const {
  check_siso(*this, "StateSpace::response_at");
  const Eigen::Index n = order();
  const std::complex<double> d = D(0, 0);
  if (n == 0) return d;
  // Solve (zI - A) x = B rather than inverting: better conditioned for stiff filters.
  const Eigen::MatrixXcd resolvent =
      point * Eigen::MatrixXcd::Identity(n, n) - A.cast<std::complex<double>>();
  const Eigen::VectorXcd x = resolvent.partialPivLu().solve(B.cast<std::complex<double>>());
  return (C.cast<std::complex<double>>() * x)(0, 0) + d;
}

StateSpace series(const StateSpace& first, const StateSpace& second) {
  check_siso(first, "series");
  check_siso(second, "series");
  const Eigen::Index n1 = first.order();
  const Eigen::Index n2 = second.order();
  StateSpace out;
  // x = [x1; x2]; x1+ = A1 x1 + B1 u; y1 = C1 x1 + D1 u;
  // x2+ = A2 x2 + B2 y1; y = C2 x2 + D2 y1.
  out.A = Eigen::MatrixXd::Zero(n1 + n2, n1 + n2);
  out.A.topLeftCorner(n1, n1) = first.A;
  out.A.bottomLeftCorner(n2, n1) = second.B * first.C;
  out.A.bottomRightCorner(n2, n2) = second.A;
  out.B = Eigen::MatrixXd::Zero(n1 + n2, 1);
  out.B.topRows(n1) = first.B;
  out.B.bottomRows(n2) = second.B * first.D;
  out.C = Eigen::MatrixXd::Zero(1, n1 + n2);
  out.C.leftCols(n1) = second.D * first.C;
  out.C.rightCols(n2) = second.C;
  out.D = second.D * first.D;
  return out;
}

StateSpace parallel(const StateSpace& first, const StateSpace& second) {
  check_siso(first, "parallel");
  check_siso(second, "parallel");
  const Eigen::Index n1 = first.order();
  const Eigen::Index n2 = second.order();
  StateSpace out;
  out.A = Eigen::MatrixXd::Zero(n1 + n2, n1 + n2);
  out.A.topLeftCorner(n1, n1) = first.A;
  out.A.bottomRightCorner(n2, n2) = second.A;
  out.B = Eigen::MatrixXd::Zero(n1 + n2, 1);
  out.B.topRows(n1) = first.B;
  out.B.bottomRows(n2) = second.B;
  out.C = Eigen::MatrixXd::Zero(1, n1 + n2);
  out.C.leftCols(n1) = first.C;
  out.C.rightCols(n2) = second.C;
  out.D = first.D + second.D;
  return out;
}

StateSpace static_gain(double gain) {
  StateSpace out;
  out.A = Eigen::MatrixXd::Zero(0, 0);
  out.B = Eigen::MatrixXd::Zero(0, 1);
  out.C = Eigen::MatrixXd::Zero(1, 0);
  out.D = Eigen::MatrixXd::Constant(1, 1, gain);
  return out;
}

}  // namespace stagectl
