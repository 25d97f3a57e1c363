#pragma once
// The plant's parameters, described once (stagectl/schema/field.hpp). The plant file and
// ChainPlant's constructor both check against these ranges.

#include <limits>

#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl {

namespace plant_schema {
// 1000 samples (0.1 s at 10 kHz) is far beyond any drive; it bounds the delay line.
inline constexpr double kMaxDelaySamples = 1000.0;
// Sub-steps per sample: the automatic choice is clamped to this as well.
inline constexpr int kMaxSubsteps = 1000;
}  // namespace plant_schema

template <class A, schema::Is<RippleHarmonic> P>
void visit_fields(A& a, P& p) {
  a.number({"amplitude", "", "a_k of a_k sin(2πk x / period + φ_k), k = 2, 3, … in list order",
            false, "|a| + Σ |a_k| < 1"},
           p.amplitude, schema::above_below(-1.0, 1.0));
  a.number({"phase", "rad", "φ_k"}, p.phase, schema::any());
}

template <class A, schema::Is<ForceRipple> P>
void visit_fields(A& a, P& p) {
  // |a| < 1 keeps the force constant 1 + a sin(…) positive: the actuator never reverses
  // (with harmonics, validate_force_ripple asks |a| + Σ|a_k| < 1).
  a.number({"amplitude", "", "a of the force constant 1 + a sin(2π x / period + phase) + harmonics",
            false, "|a| + Σ |a_k| < 1"},
           p.amplitude, schema::above_below(-1.0, 1.0));
  a.number({"period", "m", "ripple period"}, p.period, schema::positive());
  a.number({"phase", "rad", "phase φ of the first order"}, p.phase, schema::any());
  a.list({"harmonics", "", "orders k = 2, 3, … in this order"}, p.harmonics);
}

template <class A, schema::Is<CoggingHarmonic> P>
void visit_fields(A& a, P& p) {
  a.number({"amplitude", "N", "A_k of A_k sin(2πk x / period + φ_k), k = 2, 3, … in list order"},
           p.amplitude, schema::any());
  a.number({"phase", "rad", "φ_k"}, p.phase, schema::any());
}

template <class A, schema::Is<Cogging> P>
void visit_fields(A& a, P& p) {
  a.number({"amplitude", "N", "A of the force A sin(2π x / period + phase) + harmonics"},
           p.amplitude, schema::any());
  a.number({"period", "m", "cogging period (the magnet pitch)"}, p.period, schema::positive());
  a.number({"phase", "rad", "phase φ of the first order"}, p.phase, schema::any());
  a.list({"harmonics", "", "orders k = 2, 3, … in this order"}, p.harmonics);
}

template <class A, schema::Is<PlantParams> P>
void visit_fields(A& a, P& p) {
  using schema::nonnegative;
  using schema::positive;
  const schema::IntRange body{0, std::numeric_limits<int>::max()};
  a.numbers({"masses", "kg", "body masses along the chain (at least one)", true}, p.masses,
            positive());
  a.numbers(
      {"springs", "N/m", "springs between neighbours (required when n > 1)", false, "n − 1 values"},
      p.springs, positive());
  a.numbers(
      {"dampers", "N s/m", "dampers between neighbours (default zeros)", false, "n − 1 values"},
      p.dampers, nonnegative());
  a.integer({"force_body", "", "body the force acts on", false, "< n"}, p.force_body, body);
  a.integer({"measured_body", "", "body the encoder measures", false, "< n"}, p.measured_body,
            body);
  a.number({"viscous_friction", "N s/m", "viscous friction to ground on the force body"},
           p.viscous_friction, nonnegative());
  a.number({"coulomb_friction", "N", "Coulomb friction on the force body (smoothed)"},
           p.coulomb_friction, nonnegative());
  a.number({"coulomb_velocity", "m/s", "smoothing width v_c of tanh(v / v_c)"}, p.coulomb_velocity,
           positive());
  a.section({"force_ripple", "", "position-dependent force constant"}, p.force_ripple);
  a.section({"cogging", "", "position-periodic force on the force body, without current"},
            p.cogging);
  // Relative change per second; at -1 the masses would vanish within a second.
  a.number({"mass_drift_per_s", "1/s", "relative change of every mass per second"},
           p.mass_drift_per_s, schema::above_below(-1.0, 1.0));
  a.number({"delay_samples", "samples", "actuator delay (fractional)"}, p.delay_samples,
           schema::closed(0.0, plant_schema::kMaxDelaySamples));
  a.number({"noise_rms", "m", "white measurement noise"}, p.noise_rms, nonnegative());
  a.number({"quantization", "m", "encoder resolution; 0: none"}, p.quantization, nonnegative());
  a.seed({"seed", "", "noise generator seed"}, p.seed);
  a.integer({"substeps", "", "sub-steps per sample; 0: automatic"}, p.substeps,
            schema::IntRange{0, plant_schema::kMaxSubsteps});
  // Read as an interval (travel_min, travel_max); absent: no end stops (±inf).
  a.custom({"travel", "m", "hard end stops [min, max] of the force body, min < max; absent: none"},
           p, schema::Custom::kInterval);
}

}  // namespace stagectl
