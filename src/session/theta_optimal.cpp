#include "stagectl/session/theta_optimal.hpp"

#include <algorithm>

namespace stagectl {

namespace {

// Order 1 from the effect's own amplitude and phase, orders 2, 3, … from its harmonics list;
// orders beyond the table's capacity have no basis and are left out.
template <class Effect>
PeriodicEffect periodic_effect(const Effect& effect) {
  PeriodicEffect out;
  out.period = effect.period;
  out.harmonics[0] = {effect.amplitude, effect.phase};
  const std::size_t n = std::min(effect.harmonics.size(), kMaxBasisHarmonics - 1);
  for (std::size_t k = 0; k < n; ++k) {
    out.harmonics[k + 1] = {effect.harmonics[k].amplitude, effect.harmonics[k].phase};
  }
  return out;
}

}  // namespace

BasisPlantFacts basis_plant_facts(const PlantParams& plant, double mass_hat, double damping_hat,
                                  double sample_time) {
  BasisPlantFacts facts;
  facts.kinematic = theta_optimal(plant, mass_hat, damping_hat, sample_time);
  facts.coulomb_force = plant.coulomb_friction;
  facts.ripple = periodic_effect(plant.force_ripple);
  facts.cogging = periodic_effect(plant.cogging);
  return facts;
}

Theta basis_theta_optimal(const PlantParams& plant, const FeedforwardParams& feedforward,
                          double sample_time) {
  Theta theta =
      basis_theta_star(basis_plant_facts(plant, feedforward.mass, feedforward.damping, sample_time),
                       feedforward.bases);
  for (double& v : theta) v += 0.0;  // −0 (an absent order's −0·cos φ) reads as 0
  return theta;
}

}  // namespace stagectl
