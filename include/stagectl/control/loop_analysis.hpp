#pragma once
// Analysis of the sampled loop L(z) = C(z) z^{-d} P(z): closed-loop poles and classical margins.
// van Keulen et al., Assumption 2: the feedback must stabilise the plant model.
// Pure; allocates (not for the real-time thread). Method in docs/plant.md, "Loop analysis".

#include <complex>
#include <limits>
#include <vector>

#include "stagectl/control/feedback.hpp"
#include "stagectl/dynamics/state_space.hpp"

namespace stagectl {

struct LoopAnalysis {
  bool stable = false;
  double max_pole_magnitude = 0.0;  // discrete closed-loop poles, stable when < 1
  double bandwidth_hz = 0.0;        // first crossing of |L| = 1 (0 when |L| < 1 throughout)
  double modulus_margin = 0.0;      // min |1 + L| over (0, Nyquist]
  // Smallest factor (in dB) by which the loop gain can be *raised* before a closed-loop pole
  // crosses the unit circle: min of −20 log10 |L| over the phase crossovers (L on the negative
  // real axis) with |L| < 1. +inf when there is none.
  double gain_margin_db = std::numeric_limits<double>::infinity();
  // Conditionally stable loops (PID on a double integrator: phase −270° at low frequency) also
  // have phase crossovers with |L| > 1; this is the largest −20 log10 |L| among those, i.e. by
  // how much the gain can be *lowered* (a negative number). −inf when there is none.
  double lower_gain_margin_db = -std::numeric_limits<double>::infinity();
  // Smallest 180° + ∠L over all gain crossovers (wrapped to (−180°, 180°]); +inf if none.
  double phase_margin_deg = std::numeric_limits<double>::infinity();
  double gain_crossover_hz = 0.0;           // the crossover where phase_margin_deg occurs
  double phase_crossover_hz = 0.0;          // the crossover where gain_margin_db occurs (0: none)
  double modulus_margin_hz = 0.0;           // where min |1 + L| occurs
  std::vector<std::complex<double>> poles;  // closed-loop poles
};

// plant: discrete state space from force to measured position at the controller's sample
// time; delay_samples whole samples of actuator delay are added to the loop.
// Throws std::invalid_argument for a non-SISO plant or a negative delay.
LoopAnalysis analyze_loop(const FeedbackController& controller, const StateSpace& plant,
                          int delay_samples = 0);

// The rigid-body model 1/(m̂ s² + ζ̂ s), ZOH-discretised exactly (ζ̂ = 0 allowed).
// State [position; velocity]. Throws std::invalid_argument on m ≤ 0, ζ < 0 or Ts ≤ 0.
StateSpace rigid_body_plant(double mass, double damping, double sample_time);

}  // namespace stagectl
