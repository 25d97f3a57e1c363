#pragma once
// Regressors φᵢ = −θᵢ^IV Ŝp ψᵢ r of the learning framework, discretised the way the
// feedforward force actually enters the sampled loop (docs/learning.md, "Regressors").
// van Keulen, Kleefstra, Beerens, eqs. (9), (10), (14); van Keulen et al., eq. (29).
//
// Ŝp(z) = P̂_zoh(z) / (1 + P̂_zoh(z) C(z)) is realised as one model loop per learned
// parameter: the exact ZOH rigid body 1/(m̂ s² + ζ̂ s) in closed loop with the same discrete
// FeedbackController the servo runs (force limit removed). The model loop is driven by the
// extra force fᵢ,k = ψᵢ(r_k) (the basis table's signal), with r taken from the time-advanced
// set-point sample the feedforward used; its error e_model = −y_model is the error response of the
// loop to that force, so φᵢ = θᵢ^IV e_model,ᵢ. Construction allocates; noalloc_step() allocates
// nothing and never throws.

#include <array>
#include <cstddef>

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/feedforward.hpp"

namespace stagectl {

// Exact ZOH discretisation of the rigid body 1/(m s² + ζ s) with state (position, velocity):
// x⁺ = A x + B u, y = position. Closed form (no matrix exponential), valid for ζ ≥ 0.
struct RigidBodyZoh {
  double a01 = 0.0, a11 = 1.0;  // A = [[1, a01], [0, a11]]
  double b0 = 0.0, b1 = 0.0;    // B = [b0, b1]
  static RigidBodyZoh make(double mass, double damping, double sample_time);
};

// The resolved model the regressors are built from.
struct RegressorModel {
  double mass = 0.0;
  double damping = 0.0;
  FeedbackParams feedback;  // force_limit forced to 0 (unlimited)
  bool include_notches = false;
  // The feedforward whose bases are learned: F_nom = ζ̂ v + m̂ a and the bases' constants for
  // the signals ψᵢ (not the model loop's mass, which learning.model may override).
  FeedforwardParams feedforward{};
};

// Resolves LearningModelParams-style overrides against the feedforward and feedback.
RegressorModel resolve_regressor_model(double mass, double damping, const FeedbackParams& feedback,
                                       bool include_notches);

class RegressorBank {
 public:
  RegressorBank() = default;
  // learn[i]: whether basis i is learned; instruments[i]: θᵢ^IV. Throws std::invalid_argument
  // when the model is not physical (m̂ ≤ 0, ζ̂ < 0) or the model loop is unstable
  // (van Keulen et al., Assumption 2).
  RegressorBank(const RegressorModel& model, const BasisVector<bool>& learn,
                const Theta& instruments, double sample_time);

  // One sample with the time-advanced set-point r: returns φ (0 for unlearned bases).
  // Real-time safe.
  const BasisVector<double>& noalloc_step(const SetpointSample& r);
  void reset();
  const BasisVector<double>& regressors() const { return phi_; }
  // Spectral radius of the discrete model loop (its slowest pole), for the restart hold-off.
  double spectral_radius() const { return spectral_radius_; }

 private:
  struct Loop {
    FeedbackController controller;
    double position = 0.0;
    double velocity = 0.0;
  };
  FeedforwardParams feedforward_{};
  BasisVector<bool> learn_{};
  Theta instruments_{};
  RigidBodyZoh plant_{};
  std::array<Loop, kBasisCount> loops_{};
  BasisVector<double> phi_{};
  double spectral_radius_ = 0.0;
};

}  // namespace stagectl
