#pragma once
// θ* of every basis of the basis table for a plant model (docs/plant.md, "Theoretical
// optimum"): the plant layer gives the physical facts, each table row says how its θ* follows
// from them. For `stagectl sim`, the daemon's embedded emulator and the tests.

#include "stagectl/control/basis.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/plant/chain_plant.hpp"

namespace stagectl {

// The facts of `plant` the rows' θ* read, against the model m̂, ζ̂ at sample time Ts.
// Throws std::invalid_argument on bad plant parameters.
BasisPlantFacts basis_plant_facts(const PlantParams& plant, double mass_hat, double damping_hat,
                                  double sample_time);

// θ* per basis for the feedforward's m̂, ζ̂ and basis constants.
Theta basis_theta_optimal(const PlantParams& plant, const FeedforwardParams& feedforward,
                          double sample_time);

}  // namespace stagectl
