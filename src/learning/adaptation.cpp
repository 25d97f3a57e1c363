// Adaptation systems: docs/learning.md, "Adaptation".
#include "stagectl/learning/adaptation.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <complex>
#include <stdexcept>

#include "stagectl/learning/learner.hpp"

namespace stagectl {

namespace {
std::complex<double> adaptation_response(const AdaptationSystem& system, double omega) {
  // F(jω) = −C (jωI − A)⁻¹ B (van Keulen et al., eq. (35)).
  const Eigen::Index n = system.A.rows();
  const Eigen::MatrixXcd M = std::complex<double>(0.0, omega) * Eigen::MatrixXcd::Identity(n, n) -
                             system.A.cast<std::complex<double>>();
  const Eigen::VectorXcd x = M.partialPivLu().solve(system.B.cast<std::complex<double>>());
  return -(system.C.cast<std::complex<double>>() * x)(0, 0);
}
}  // namespace

double adaptation_bandwidth(const AdaptationSystem& system, double max_frequency) {
  // Logarithmic grid over 12 decades below max_frequency, 50 points per decade; the
  // highest frequency where |F| ≥ 1. (An integrator ω_F/s crosses exactly at ω_F.)
  const int points = 12 * 50;
  double bandwidth = 0.0;
  for (int i = 0; i <= points; ++i) {
    const double omega = max_frequency * std::pow(10.0, -12.0 + 12.0 * i / points);
    if (std::abs(adaptation_response(system, omega)) >= 1.0) bandwidth = omega;
  }
  // Refine the last crossing by bisection on log ω.
  if (bandwidth > 0.0 && bandwidth < max_frequency) {
    double lo = bandwidth;
    double hi = bandwidth * std::pow(10.0, 12.0 / points);
    for (int it = 0; it < 60; ++it) {
      const double mid = std::sqrt(lo * hi);
      if (std::abs(adaptation_response(system, mid)) >= 1.0) {
        lo = mid;
      } else {
        hi = mid;
      }
    }
    bandwidth = lo;
  }
  return bandwidth;
}

double adaptation_max_eigenvalue(const AdaptationSystem& system) {
  if (system.A.rows() == 0) return 0.0;
  Eigen::EigenSolver<Eigen::MatrixXd> es(system.A, false);
  return es.eigenvalues().cwiseAbs().maxCoeff();
}

Adaptation::Adaptation(const AdaptationSystem& system, double theta0, double sample_time)
    : theta0_(theta0) {
  Eigen::MatrixXd Ad;
  Eigen::MatrixXd Bd;
  zoh_discretise(system.A, system.B, sample_time, Ad, Bd);
  n_ = static_cast<int>(system.A.rows());
  const auto n = static_cast<std::size_t>(n_);
  ad_.resize(n * n);
  bd_.resize(n);
  c_.resize(n);
  x_.assign(n, 0.0);
  scratch_.assign(n, 0.0);
  for (int i = 0; i < n_; ++i) {
    bd_[static_cast<std::size_t>(i)] = Bd(i, 0);
    c_[static_cast<std::size_t>(i)] = system.C(0, i);
    for (int j = 0; j < n_; ++j) ad_[static_cast<std::size_t>(i * n_ + j)] = Ad(i, j);
  }
}

double Adaptation::output() const {
  double y = theta0_;
  for (std::size_t i = 0; i < c_.size(); ++i) y += c_[i] * x_[i];
  return y;
}

double Adaptation::noalloc_step(double theta_error) {
  const auto n = static_cast<std::size_t>(n_);
  for (std::size_t i = 0; i < n; ++i) {
    double xi = -bd_[i] * theta_error;
    for (std::size_t j = 0; j < n; ++j) xi += ad_[i * n + j] * x_[j];
    scratch_[i] = xi;
  }
  for (std::size_t i = 0; i < n; ++i) x_[i] = scratch_[i];
  return output();
}

void Adaptation::set_output(double theta) {
  double cc = 0.0;
  for (double c : c_) cc += c * c;
  if (!(cc > 0.0)) return;
  const double scale = (theta - theta0_) / cc;
  for (std::size_t i = 0; i < c_.size(); ++i) x_[i] = c_[i] * scale;
}

}  // namespace stagectl
