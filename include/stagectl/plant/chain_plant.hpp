#pragma once
// The emulator's physics: a chain of n ≥ 1 bodies joined by springs and dampers, force on one
// body, the position of one body measured. The linear part is discretised exactly at the loop
// rate (zero-order hold by matrix exponential); nonlinear effects are integrated with
// sub-steps. Pure and deterministic: noise comes from a seeded generator.

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "stagectl/dynamics/matrix_exponential.hpp"
#include "stagectl/dynamics/state_space.hpp"

namespace stagectl {

// Order k ≥ 2 of the force-constant ripple: a_k·sin(2πk x / P + φ_k).
struct RippleHarmonic {
  double amplitude = 0.0;  // a_k, relative to the nominal force constant
  double phase = 0.0;      // φ_k [rad]
};

// The force constant along the stroke (docs/plant.md, "Force ripple and cogging"):
// 1 + a·sin(2π x / P + φ) + Σ_k a_k·sin(2πk x / P + φ_k), k = 2, 3, … in list order.
struct ForceRipple {
  double amplitude = 0.0;                   // a
  double period = 0.01;                     // P [m]
  double phase = 0.0;                       // φ [rad]
  std::vector<RippleHarmonic> harmonics{};  // orders k = 2, 3, …
};

// Order k ≥ 2 of the cogging force: A_k·sin(2πk x / P + φ_k).
struct CoggingHarmonic {
  double amplitude = 0.0;  // A_k [N]
  double phase = 0.0;      // φ_k [rad]
};

// An additive force on the force body, periodic in its position (magnet pitch P), present
// with no current: A·sin(2π x / P + φ) + Σ_k A_k·sin(2πk x / P + φ_k), k = 2, 3, ….
struct Cogging {
  double amplitude = 0.0;                    // A [N]
  double period = 0.01;                      // P [m]
  double phase = 0.0;                        // φ [rad]
  std::vector<CoggingHarmonic> harmonics{};  // orders k = 2, 3, …
};

struct PlantParams {
  std::vector<double> masses{1.0};  // [kg]
  std::vector<double> springs;      // [N/m], size n-1
  std::vector<double> dampers;      // [N s/m], size n-1
  int force_body = 0;
  int measured_body = 0;
  double viscous_friction = 0.0;   // [N s/m] to ground, on the force body
  double coulomb_friction = 0.0;   // [N], smoothed, on the force body
  double coulomb_velocity = 1e-4;  // [m/s] smoothing width of tanh(v / v_c)
  ForceRipple force_ripple;
  Cogging cogging;
  double mass_drift_per_s = 0.0;  // relative change of every mass per second
  double delay_samples = 0.0;     // actuator delay, fractional samples
  double noise_rms = 0.0;         // [m] white measurement noise
  double quantization = 0.0;      // [m] encoder resolution (0: none)
  std::uint64_t seed = 1;
  int substeps = 0;  // 0: chosen automatically from the fastest mode and the nonlinearities
  // Hard end stops of the force body [m] (plant file key travel: [min, max]); infinite: none.
  // Inelastic: a body that would leave [min, max] is held at the stop with zero velocity.
  double travel_min = -std::numeric_limits<double>::infinity();
  double travel_max = std::numeric_limits<double>::infinity();
};

// Theoretical optimum of the feedforward parameters for this plant (docs/plant.md):
// θv* = ζ − ζ̂, θa* = m − m̂, θj* from the actuator delay, θd* = −m² G_flex(0), in the order
// velocity, acceleration, jerk, snap: the kinematic part of θ*, which session/theta_optimal.hpp
// maps onto the basis table (control/basis.hpp, a layer this one may not include).
std::array<double, 4> theta_optimal(const PlantParams& plant, double mass_hat, double damping_hat,
                                    double sample_time);

// G_flex(0): the static compliance of the flexible modes from the force body to the measured
// body, G(s) = 1/(m s² + ζ s) + G_flex(s) (van Keulen, Kleefstra, Beerens, eq. (1)), at the
// nominal masses. Exact, from the quasi-static deformation under the inertial load
// (docs/plant.md, "Static compliance"). Zero for a single body. Throws std::invalid_argument
// on bad parameters.
double flexible_compliance(const PlantParams& plant);

// Throws std::invalid_argument with a message naming the field when params are unusable.
void validate_plant_params(const PlantParams& params);

// The ripple's rule beyond each field's range: |a| + Σ_k |a_k| < 1, so that the force constant
// stays positive at every position (the actuator never reverses). Throws std::invalid_argument
// (the message does not name the key: the plant file's reader blames force_ripple's line and
// column, validate_plant_params prefixes "force_ripple: ").
void validate_force_ripple(const ForceRipple& ripple);

// The ripple's relative change of the force constant at position x [m]:
// a·sin(2π x / P + φ) + Σ_k a_k·sin(2πk x / P + φ_k). Real-time safe.
double ripple_deviation(const ForceRipple& ripple, double x);
// The cogging force [N] at position x [m]. Real-time safe.
double cogging_force(const Cogging& cogging, double x);

// Thread contract: one thread owns a ChainPlant; step() allocates nothing, locks nothing and
// throws nothing (the emulator thread and the simulator call it every sample).
class ChainPlant {
 public:
  // Masses are re-scaled for mass drift and the plant re-discretised every this many samples.
  static constexpr std::uint64_t kRediscretiseInterval = 100;

  // Throws std::invalid_argument on bad parameters (validate_plant_params) or sample_time ≤ 0.
  ChainPlant(const PlantParams& params, double sample_time);

  // Applies the force command for one sample period (zero-order hold, after the configured
  // actuator delay) and advances the state and time by one sample. Real-time safe.
  void step(double force_command);

  // What the encoder reads at the current sample: noise and quantisation applied.
  double measured_position() const { return measured_; }
  // The true, noise-free position of the measured body.
  double true_position() const;
  double velocity_of(int body) const;
  double position_of(int body) const;
  double time() const { return time_; }
  double total_mass() const;
  const PlantParams& params() const { return params_; }
  // Current mass scale 1 + mass_drift_per_s·t as used by the present discretisation.
  double mass_scale() const { return mass_scale_; }
  // Sub-steps per sample actually used (params.substeps, or the automatic choice).
  int substeps() const { return substeps_; }
  double sample_time() const { return sample_time_; }
  // Whether the force body rests against an end stop (after the last sub-step), and how often
  // it came into contact with one (entries, not sub-steps in contact).
  bool at_end_stop() const { return at_end_stop_; }
  std::uint64_t end_stop_hits() const { return end_stop_hits_; }
  // θ* at the current (drifted) masses s·mᵢ, s = mass_scale(). G_flex(0) does not depend on
  // a common mass scale (docs/plant.md), so θa* = s·m − m̂ and θd* = −(s·m)² G_flex(0).
  std::array<double, 4> theta_optimal_now(double mass_hat, double damping_hat) const;

  // Sets positions and velocities (each of size n) and re-reads the encoder. Not real-time.
  // Throws std::invalid_argument on a size mismatch.
  void set_state(const Eigen::VectorXd& positions, const Eigen::VectorXd& velocities);

  // The linear, delay-free plant from force to measured position, ZOH-discretised at
  // sample_time (at the nominal masses).
  StateSpace discrete_state_space() const;
  StateSpace continuous_state_space() const;
  // The same linear plant including the configured actuator delay of n + f samples, exact at
  // the samples (fractional part included; docs/plant.md, "Actuator delay"). Order 2n_bodies +
  // n + 1. For the loop analysis: analyze_loop(controller, delayed_discrete_state_space(), 0).
  StateSpace delayed_discrete_state_space() const;

 private:
  // One interval of constant input: a whole sub-step, or one of the two parts of the sub-step
  // in which the fractionally delayed force switches (docs/plant.md, "Actuator delay").
  enum Piece : std::size_t { kWhole = 0, kBeforeSwitch = 1, kAfterSwitch = 2, kPieceCount = 3 };

  void rediscretise();  // allocation-free: fills Ad_/Bd_ for mass_scale_
  void update_measurement();
  double next_gaussian();
  void apply_piece(Piece piece, double command);
  void apply_end_stops();

  PlantParams params_;
  double sample_time_;
  double time_ = 0.0;
  double mass_scale_ = 1.0;
  std::uint64_t samples_ = 0;
  Eigen::Index n_ = 1;
  Eigen::VectorXd state_;  // [positions; velocities]
  Eigen::VectorXd work_;   // scratch of the same size
  std::array<Eigen::MatrixXd, kPieceCount> Ad_;
  std::array<Eigen::VectorXd, kPieceCount> Bd_;
  std::array<double, kPieceCount> piece_length_{};
  // The augmented ZOH matrix (size 2n + 1) and its allocation-free exponential. The pieces are
  // discretised with it at construction too, not with Eigen's: mass-drift re-discretisations in
  // step() then continue the first block's numbers, and the encoder quantisation does not turn a
  // 1e-16 difference between the two exponentials into a different count.
  Eigen::MatrixXd augmented_;
  FixedSizeExponential piece_exponential_;
  double flexible_compliance_ = 0.0;  // G_flex(0) at the nominal masses
  double state_scale_ = 1.0;          // positions are scaled by this inside the exponential
  int substeps_ = 1;
  int switch_substep_ = 0;     // sub-step in which the delayed force switches
  bool split_switch_ = false;  // the switch falls strictly inside that sub-step
  bool nonlinear_ = false;
  bool ripple_ = false;     // a ripple order with a nonzero amplitude
  bool cogging_ = false;    // a cogging order with a nonzero amplitude
  bool end_stops_ = false;  // a finite travel_min or travel_max
  bool at_end_stop_ = false;
  std::uint64_t end_stop_hits_ = 0;
  std::vector<double> delay_line_;  // the last delay_whole_ + 2 commands, ring buffer
  std::size_t delay_head_ = 0;
  std::size_t delay_whole_ = 0;
  double delay_fraction_ = 0.0;
  double measured_ = 0.0;
  std::mt19937_64 rng_;
  bool has_spare_gaussian_ = false;
  double spare_gaussian_ = 0.0;
};

}  // namespace stagectl
