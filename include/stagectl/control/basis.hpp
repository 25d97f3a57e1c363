#pragma once
// The basis table: every feedforward basis ψᵢ is one row of kBasisTable, and everything that
// knows the bases (the feedforward, the regressors, the configuration reader, validator, JSON
// and YAML writers, the CSV columns, the state file's fingerprint, the summary's units, θ*,
// tools/plot through the summary, the key table of docs/configuration.md) takes them from it.
// The feedforward is u_ff = ζ̂ v + m̂ a + Σᵢ θᵢ ψᵢ (van Keulen, Kleefstra, Beerens, eqs.
// (5)-(7)); each ψᵢ is linear in its θᵢ, so the instrumental-variable estimators, the gating,
// the trust region and the adaptation take every row alike (docs/learning.md, "Bases").
//
// A row's signal sees the set-points of every axis (axes[0] is the axis the feedforward
// drives), so a coupling basis of another axis's motion is a row like any other.

#include <array>
#include <cmath>
#include <cstddef>
#include <initializer_list>
#include <numbers>
#include <optional>
#include <span>
#include <string_view>

#include "stagectl/trajectory/setpoint.hpp"

namespace stagectl {

// The configured constants of the bases (feedforward.bases; control_schema.hpp). A constant
// that is 0 leaves its bases' signals 0; the loader refuses a basis that is learned or has a
// non-zero θ without its constant.
struct BasisConstants {
  double coulomb_band = 0.0;    // v_b [m/s] of tanh(v / v_b)
  double ripple_period = 0.0;   // P [m] of the force-constant ripple (the magnet pitch)
  double cogging_period = 0.0;  // P [m] of the cogging force
};

// What a basis signal sees at one sample: the set-points of the axes (time-advanced as the
// feedforward samples them; axes[0] is this axis) and the nominal feedforward force
// F_nom = ζ̂ v + m̂ a of this axis.
struct BasisInput {
  std::span<const SetpointSample> axes;
  double nominal_force = 0.0;
  const BasisConstants* constants = nullptr;
};

// One order of a position-periodic effect: amplitude·sin(2πk x / P + phase).
struct BasisHarmonic {
  double amplitude = 0.0;
  double phase = 0.0;  // [rad]
};
inline constexpr std::size_t kMaxBasisHarmonics = 8;
struct PeriodicEffect {
  double period = 0.0;                                        // P [m]; 0: none
  std::array<BasisHarmonic, kMaxBasisHarmonics> harmonics{};  // order k at [k − 1]
};

// What the plant model says about the effects the bases compensate, for θ* (filled from the
// plant parameters by the session layer, session/theta_optimal.hpp; docs/plant.md).
struct BasisPlantFacts {
  // θ* of velocity, acceleration, jerk and snap: the rigid body, viscous friction, actuator
  // delay and compliance (theta_optimal of plant/chain_plant.hpp).
  std::array<double, 4> kinematic{};
  double coulomb_force = 0.0;  // F_c [N] of the friction −F_c tanh(v / v_c)
  PeriodicEffect ripple;       // relative force constant 1 + Σ a_k sin(2πk x / P + φ_k)
  PeriodicEffect cogging;      // additive force Σ A_k sin(2πk x / P + φ_k) [N]
};

// One basis. instrument and bound are defaults (0: none; then learning.instruments must give
// θ^IV, and the trust region is derived from θ^IV and θ₀, docs/configuration.md).
struct BasisRow {
  std::string_view name;  // the key in feedforward.theta, learning.parameters, JSON, CSV
  std::string_view unit;  // the unit of θᵢ
  double (*signal)(const BasisInput&);
  double instrument = 0.0;  // default θ^IV
  double bound = 0.0;       // default trust-region half-width |θ − θ₀|
  double (*theta_star)(const BasisPlantFacts&, const BasisConstants&);
  std::string_view theta_star_doc;  // where θ* comes from (docs/plant.md)
  std::string_view doc;             // the line in docs/configuration.md
  // The configured constant the signal needs (nullptr: none).
  double BasisConstants::*constant = nullptr;
};

namespace basis_signal {
inline double velocity(const BasisInput& in) {
  return in.axes[0].velocity;
}
inline double acceleration(const BasisInput& in) {
  return in.axes[0].acceleration;
}
inline double jerk(const BasisInput& in) {
  return in.axes[0].jerk;
}
inline double snap(const BasisInput& in) {
  return in.axes[0].snap;
}
// Coulomb friction, smoothed over the velocity band v_b.
inline double coulomb(const BasisInput& in) {
  const double band = in.constants->coulomb_band;
  return band > 0.0 ? std::tanh(in.axes[0].velocity / band) : 0.0;
}
// 2πk r / P, or nullopt without a period.
template <int K>
std::optional<double> periodic_angle(const BasisInput& in, double period) {
  if (!(period > 0.0)) return std::nullopt;
  return 2.0 * std::numbers::pi * static_cast<double>(K) * in.axes[0].position / period;
}
// Force-constant ripple: the nominal force modulated by order K of the magnet pitch.
template <int K>
double ripple_sin(const BasisInput& in) {
  const auto angle = periodic_angle<K>(in, in.constants->ripple_period);
  return angle ? in.nominal_force * std::sin(*angle) : 0.0;
}
template <int K>
double ripple_cos(const BasisInput& in) {
  const auto angle = periodic_angle<K>(in, in.constants->ripple_period);
  return angle ? in.nominal_force * std::cos(*angle) : 0.0;
}
// Cogging: a force periodic in the position, order K.
template <int K>
double cogging_sin(const BasisInput& in) {
  const auto angle = periodic_angle<K>(in, in.constants->cogging_period);
  return angle ? std::sin(*angle) : 0.0;
}
template <int K>
double cogging_cos(const BasisInput& in) {
  const auto angle = periodic_angle<K>(in, in.constants->cogging_period);
  return angle ? std::cos(*angle) : 0.0;
}
}  // namespace basis_signal

// θ* per row (docs/plant.md, "Theoretical optimum"). The periodic rows' θ* is the plant's
// order K when the configured period is the plant's, and 0 otherwise (no order of the plant's
// effect has that period).
namespace basis_optimum {
template <std::size_t I>
double kinematic(const BasisPlantFacts& plant, const BasisConstants&) {
  return plant.kinematic[I];
}
inline double coulomb(const BasisPlantFacts& plant, const BasisConstants&) {
  return plant.coulomb_force;
}
// a sin(θ + φ) = a cos φ sin θ + a sin φ cos θ; the feedforward cancels it with the opposite
// sign: θ*_sin = −a cos φ, θ*_cos = −a sin φ (for the ripple to first order in a).
template <int K, bool Cosine>
double periodic(const PeriodicEffect& effect, double configured_period) {
  if (!(effect.period > 0.0) || effect.period != configured_period) return 0.0;
  const BasisHarmonic& h = effect.harmonics[K - 1];
  return Cosine ? -h.amplitude * std::sin(h.phase) : -h.amplitude * std::cos(h.phase);
}
template <int K, bool Cosine>
double ripple(const BasisPlantFacts& plant, const BasisConstants& c) {
  return periodic<K, Cosine>(plant.ripple, c.ripple_period);
}
template <int K, bool Cosine>
double cogging(const BasisPlantFacts& plant, const BasisConstants& c) {
  return periodic<K, Cosine>(plant.cogging, c.cogging_period);
}
}  // namespace basis_optimum

// The ripple's θ is relative (dimensionless); 0.05 (5 %) is the scale of a linear motor's
// force-constant ripple, and a 20 % bound keeps 1 + Σθψ/F_nom far from reversing the force.
inline constexpr double kRippleInstrument = 0.05;
inline constexpr double kRippleBound = 0.2;

inline constexpr auto kBasisTable = std::to_array<BasisRow>({
    {"velocity", "N s/m", basis_signal::velocity, 0.0, 0.0, basis_optimum::kinematic<0>, "ζ − ζ̂",
     "ψ = v: viscous friction"},
    {"acceleration", "N s^2/m", basis_signal::acceleration, 0.0, 0.0, basis_optimum::kinematic<1>,
     "m − m̂ + ζ τ", "ψ = a: mass"},
    {"jerk", "N s^3/m", basis_signal::jerk, 0.0, 0.0, basis_optimum::kinematic<2>, "m τ + ζ τ²/2",
     "ψ = j: actuator delay τ"},
    {"snap", "N s^4/m", basis_signal::snap, 0.0, 0.0, basis_optimum::kinematic<3>,
     "−m² G_flex(0) + m τ²/2 + ζ τ³/6", "ψ = d: compliance"},
    {"coulomb", "N", basis_signal::coulomb, 0.0, 0.0, basis_optimum::coulomb,
     "coulomb_friction F_c", "ψ = tanh(v / v_b): Coulomb friction", &BasisConstants::coulomb_band},
    {"ripple_sin1", "", basis_signal::ripple_sin<1>, kRippleInstrument, kRippleBound,
     basis_optimum::ripple<1, false>, "−a₁ cos φ₁",
     "ψ = F_nom sin(2π r / P): force-constant ripple", &BasisConstants::ripple_period},
    {"ripple_cos1", "", basis_signal::ripple_cos<1>, kRippleInstrument, kRippleBound,
     basis_optimum::ripple<1, true>, "−a₁ sin φ₁", "ψ = F_nom cos(2π r / P)",
     &BasisConstants::ripple_period},
    {"ripple_sin2", "", basis_signal::ripple_sin<2>, kRippleInstrument, kRippleBound,
     basis_optimum::ripple<2, false>, "−a₂ cos φ₂", "ψ = F_nom sin(4π r / P)",
     &BasisConstants::ripple_period},
    {"ripple_cos2", "", basis_signal::ripple_cos<2>, kRippleInstrument, kRippleBound,
     basis_optimum::ripple<2, true>, "−a₂ sin φ₂", "ψ = F_nom cos(4π r / P)",
     &BasisConstants::ripple_period},
    {"ripple_sin3", "", basis_signal::ripple_sin<3>, kRippleInstrument, kRippleBound,
     basis_optimum::ripple<3, false>, "−a₃ cos φ₃", "ψ = F_nom sin(6π r / P)",
     &BasisConstants::ripple_period},
    {"ripple_cos3", "", basis_signal::ripple_cos<3>, kRippleInstrument, kRippleBound,
     basis_optimum::ripple<3, true>, "−a₃ sin φ₃", "ψ = F_nom cos(6π r / P)",
     &BasisConstants::ripple_period},
    {"cogging_sin1", "N", basis_signal::cogging_sin<1>, 0.0, 0.0, basis_optimum::cogging<1, false>,
     "−A₁ cos φ₁", "ψ = sin(2π r / P): cogging force", &BasisConstants::cogging_period},
    {"cogging_cos1", "N", basis_signal::cogging_cos<1>, 0.0, 0.0, basis_optimum::cogging<1, true>,
     "−A₁ sin φ₁", "ψ = cos(2π r / P)", &BasisConstants::cogging_period},
    {"cogging_sin2", "N", basis_signal::cogging_sin<2>, 0.0, 0.0, basis_optimum::cogging<2, false>,
     "−A₂ cos φ₂", "ψ = sin(4π r / P)", &BasisConstants::cogging_period},
    {"cogging_cos2", "N", basis_signal::cogging_cos<2>, 0.0, 0.0, basis_optimum::cogging<2, true>,
     "−A₂ sin φ₂", "ψ = cos(4π r / P)", &BasisConstants::cogging_period},
});

inline constexpr std::size_t kBasisCount = kBasisTable.size();
// θ's capacity: the estimators' fixed-size matrices are this large (learning/estimator.hpp).
inline constexpr std::size_t kMaxBases = 16;
static_assert(kBasisCount <= kMaxBases);

inline constexpr std::array<std::string_view, kBasisCount> kBasisNames = [] {
  std::array<std::string_view, kBasisCount> names{};
  for (std::size_t i = 0; i < kBasisCount; ++i) names[i] = kBasisTable[i].name;
  return names;
}();

// The row named `name`; nullopt for an unknown name.
constexpr std::optional<std::size_t> basis_index(std::string_view name) {
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (kBasisTable[i].name == name) return i;
  }
  return std::nullopt;
}

// One value per basis, in table order: a fixed-capacity vector (no heap, so it is copied on the
// real-time thread and in the learning step freely), of size kBasisCount.
template <class T>
class BasisVector {
 public:
  constexpr BasisVector() = default;
  // The first values in table order; the rest are T{}.
  constexpr BasisVector(std::initializer_list<T> values) {
    std::size_t i = 0;
    for (const T& v : values) {
      if (i < kMaxBases) data_[i++] = v;
    }
  }
  static constexpr std::size_t capacity() { return kMaxBases; }
  constexpr std::size_t size() const { return size_; }
  constexpr T& operator[](std::size_t i) { return data_[i]; }
  constexpr const T& operator[](std::size_t i) const { return data_[i]; }
  constexpr T* begin() { return data_.data(); }
  constexpr T* end() { return data_.data() + size_; }
  constexpr const T* begin() const { return data_.data(); }
  constexpr const T* end() const { return data_.data() + size_; }
  constexpr T* data() { return data_.data(); }
  constexpr const T* data() const { return data_.data(); }
  constexpr void fill(const T& v) {
    for (std::size_t i = 0; i < size_; ++i) data_[i] = v;
  }
  // The name of entry i (the schema's per_basis archives spell paths with it).
  static constexpr std::string_view name(std::size_t i) { return kBasisTable[i].name; }
  friend constexpr bool operator==(const BasisVector& a, const BasisVector& b) {
    if (a.size_ != b.size_) return false;
    for (std::size_t i = 0; i < a.size_; ++i) {
      if (!(a.data_[i] == b.data_[i])) return false;
    }
    return true;
  }

 private:
  std::array<T, kMaxBases> data_{};
  std::size_t size_ = kBasisCount;
};

using Theta = BasisVector<double>;

// ψᵢ of every row at one sample. Real-time safe.
inline BasisVector<double> basis_signals(const BasisInput& in) {
  BasisVector<double> psi;
  for (std::size_t i = 0; i < kBasisCount; ++i) psi[i] = kBasisTable[i].signal(in);
  return psi;
}

// θ* of every row for the plant facts.
inline Theta basis_theta_star(const BasisPlantFacts& plant, const BasisConstants& constants) {
  Theta out;
  for (std::size_t i = 0; i < kBasisCount; ++i)
    out[i] = kBasisTable[i].theta_star(plant, constants);
  return out;
}

}  // namespace stagectl
