#pragma once
// Feedforward ζ̂ s + m̂ s² + Σ θᵢ ψᵢ(s), the bases ψ of the basis table (control/basis.hpp)
// on the planner's analytic derivatives. van Keulen, Kleefstra, Beerens, eqs. (5)-(7).

#include <array>
#include <cstddef>
#include <string_view>

#include "stagectl/control/basis.hpp"
#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

// Indices of the four bases of the papers, ψ = s, s², s³, s⁴ (rows 0-3 of kBasisTable).
enum class Basis : std::size_t { kVelocity = 0, kAcceleration = 1, kJerk = 2, kSnap = 3 };

struct FeedforwardParams {
  double mass = 0.0;     // m̂ [kg]
  double damping = 0.0;  // ζ̂ [N s/m]
  Theta theta{};         // initial θ
  // The zero-order hold applies the force computed at t_k over [t_k, t_k + Ts): on average
  // half a sample late. The feedforward samples the set-point this many samples ahead of t_k
  // to compensate (0.5 by default; see docs/learning.md, "half-sample delay").
  double time_advance_samples = 0.5;
  BasisConstants bases{};  // the bases' constants
};

// The nominal (model) part ζ̂ v + m̂ a.
inline double nominal_force(const FeedforwardParams& params, const SetpointSample& r) {
  return params.damping * r.velocity + params.mass * r.acceleration;
}

// What the basis signals of this axis see at set-point r.
inline BasisInput basis_input(const FeedforwardParams& params, const SetpointSample& r) {
  return {std::span<const SetpointSample>(&r, 1), nominal_force(params, r), &params.bases};
}

// ζ̂ v + m̂ a + Σ θᵢ ψᵢ. A basis with θᵢ = 0 adds nothing and is not evaluated. Real-time safe.
inline double feedforward_force(const FeedforwardParams& params, const Theta& theta,
                                const SetpointSample& r) {
  const BasisInput in = basis_input(params, r);
  double force = in.nominal_force;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (theta[i] != 0.0) force += theta[i] * kBasisTable[i].signal(in);
  }
  return force;
}

}  // namespace stagectl
