#pragma once
// Parameter adaptation, van Keulen et al., eqs. (33)-(35), in this project's sign convention
// (docs/learning.md, "Adaptation"): ẋ = A x − B θ̃, θ = θ₀ + C x, with θ̃ = θ − θ* as
// estimated. The integrator A = 0, B = ω_F, C = 1 gives d(θ − θ*)/dt = −ω_F (θ − θ*)
// (van Keulen, Kleefstra, Beerens, eq. (17)). Discretised exactly (ZOH) at Ts.

#include <Eigen/Dense>
#include <vector>

#include "stagectl/dynamics/matrix_exponential.hpp"  // zoh_discretise

namespace stagectl {

struct AdaptationSystem;

// Bandwidth of F(s) = −C (sI − A)⁻¹ B: the highest frequency [rad/s] at which |F(jω)| ≥ 1,
// searched on a logarithmic grid up to max_frequency; and the largest |eig(A)|.
double adaptation_bandwidth(const AdaptationSystem& system, double max_frequency);
double adaptation_max_eigenvalue(const AdaptationSystem& system);

// One parameter's discretised adaptation system. noalloc_step allocates nothing.
class Adaptation {
 public:
  Adaptation() = default;
  Adaptation(const AdaptationSystem& system, double theta0, double sample_time);

  // x ← Ad x − Bd θ̃; returns θ₀ + C x. Allocates nothing (learning thread).
  double noalloc_step(double theta_error);
  double output() const;
  // Sets the state to the least-norm x with θ₀ + C x = theta.
  void set_output(double theta);

 private:
  int n_ = 0;
  double theta0_ = 0.0;
  std::vector<double> ad_, bd_, c_, x_, scratch_;
};

}  // namespace stagectl
