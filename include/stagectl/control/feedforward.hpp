#pragma once
// Feedforward ζ̂ s + m̂ s² + Σ θᵢ ψᵢ(s), ψ = s, s², s³, s⁴ on the planner's analytic derivatives.
// van Keulen, Kleefstra, Beerens, eqs. (5)-(7).

#include <array>
#include <cstddef>
#include <string_view>

#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

// Indices of the four basis functions ψ = s, s², s³, s⁴.
enum class Basis : std::size_t { kVelocity = 0, kAcceleration = 1, kJerk = 2, kSnap = 3 };
inline constexpr std::size_t kBasisCount = 4;
inline constexpr std::array<std::string_view, kBasisCount> kBasisNames = {
    "velocity", "acceleration", "jerk", "snap"};

using Theta = std::array<double, kBasisCount>;

// ψᵢ(s) r: the set-point derivative that basis i multiplies.
inline std::array<double, kBasisCount> basis_signals(const SetpointSample& r) {
  return {r.velocity, r.acceleration, r.jerk, r.snap};
}

struct FeedforwardParams {
  double mass = 0.0;     // m̂ [kg]
  double damping = 0.0;  // ζ̂ [N s/m]
  Theta theta{};         // initial θ
  // The zero-order hold applies the force computed at t_k over [t_k, t_k + Ts): on average
  // half a sample late. The feedforward samples the set-point this many samples ahead of t_k
  // to compensate (0.5 by default; see docs/learning.md, "half-sample delay").
  double time_advance_samples = 0.5;
};

inline double feedforward_force(const FeedforwardParams& params, const Theta& theta,
                                const SetpointSample& r) {
  return params.damping * r.velocity + params.mass * r.acceleration + theta[0] * r.velocity +
         theta[1] * r.acceleration + theta[2] * r.jerk + theta[3] * r.snap;
}

}  // namespace stagectl
