#include "stagectl/session/theta_optimal.hpp"

namespace stagectl {

BasisPlantFacts basis_plant_facts(const PlantParams& plant, double mass_hat, double damping_hat,
                                  double sample_time) {
  BasisPlantFacts facts;
  facts.kinematic = theta_optimal(plant, mass_hat, damping_hat, sample_time);
  facts.coulomb_force = plant.coulomb_friction;
  if (plant.force_ripple.amplitude != 0.0) {
    facts.ripple.period = plant.force_ripple.period;
    facts.ripple.harmonics[0] = {plant.force_ripple.amplitude, 0.0};
  }
  return facts;
}

Theta basis_theta_optimal(const PlantParams& plant, const FeedforwardParams& feedforward,
                          double sample_time) {
  return basis_theta_star(
      basis_plant_facts(plant, feedforward.mass, feedforward.damping, sample_time),
      feedforward.bases);
}

}  // namespace stagectl
