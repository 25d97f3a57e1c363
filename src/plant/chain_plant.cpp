// The emulator's physics: a chain of bodies, discretised exactly by zero-order hold.
// Derivations (exponential, sub-steps, fractional delay, θ*) are in docs/plant.md.

#include "stagectl/plant/chain_plant.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "stagectl/plant/plant_schema.hpp"
#include "stagectl/schema/check.hpp"

namespace stagectl {
namespace {

using plant_schema::kMaxSubsteps;
// Mass drift cannot make a mass vanish: the scale is held at or above this value.
constexpr double kMinMassScale = 0.05;

void require(bool condition, const std::string& message) {
  if (!condition) throw std::invalid_argument("plant: " + message);
}

bool finite(double value) {
  return std::isfinite(value);
}

std::size_t body_count(const PlantParams& p) {
  return p.masses.size();
}

// Adds the stiffness and damping matrices of the chain (and the viscous friction to ground
// on the force body) into k and d, which must be zero n×n on entry. Allocation-free.
template <typename Kmat, typename Dmat>
void add_chain_matrices(const PlantParams& p, Kmat&& k, Dmat&& d) {
  const std::size_t n = body_count(p);
  for (std::size_t j = 0; j + 1 < n; ++j) {
    const auto a = static_cast<Eigen::Index>(j), b = a + 1;
    k(a, a) += p.springs[j];
    k(b, b) += p.springs[j];
    k(a, b) -= p.springs[j];
    k(b, a) -= p.springs[j];
    d(a, a) += p.dampers[j];
    d(b, b) += p.dampers[j];
    d(a, b) -= p.dampers[j];
    d(b, a) -= p.dampers[j];
  }
  const auto f = static_cast<Eigen::Index>(p.force_body);
  d(f, f) += p.viscous_friction;
}

// Fills aug (2n+1 square) with h·[T A T⁻¹, T B; 0, 0] where A, B are the continuous plant at
// masses scale·mᵢ and T = diag(scale_x·I, I) scales positions so that the exponential is well
// balanced (‖A‖ is otherwise dominated by k/m ~ 1e7 while the dynamics are ~ 1e4 rad/s).
// Allocation-free: the chain's K and D entries are accumulated straight into aug.
void fill_augmented(const PlantParams& p, double mass_scale, double scale_x, double h,
                    Eigen::MatrixXd& aug) {
  const auto n = static_cast<Eigen::Index>(body_count(p));
  aug.setZero();
  // Accumulate K into the lower-left block and D into the lower-right block, then scale
  // each row by -h/(mass) and the K block additionally by 1/scale_x.
  add_chain_matrices(p, aug.block(n, 0, n, n), aug.block(n, n, n, n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const double mass = mass_scale * p.masses[static_cast<std::size_t>(i)];
    for (Eigen::Index c = 0; c < n; ++c) {
      aug(n + i, c) *= -h / (mass * scale_x);
      aug(n + i, n + c) *= -h / mass;
    }
    aug(i, n + i) = scale_x * h;
  }
  const auto f = static_cast<Eigen::Index>(p.force_body);
  aug(n + f, 2 * n) = h / (mass_scale * p.masses[static_cast<std::size_t>(p.force_body)]);
}

// Undoes the position scaling of the exponential of fill_augmented's matrix.
template <typename Amat, typename Bvec>
void extract_discrete(const Eigen::MatrixXd& e, Eigen::Index n, double scale_x, Amat& ad,
                      Bvec& bd) {
  for (Eigen::Index i = 0; i < 2 * n; ++i) {
    const double ti = i < n ? scale_x : 1.0;
    for (Eigen::Index j = 0; j < 2 * n; ++j) {
      const double tj = j < n ? scale_x : 1.0;
      ad(i, j) = e(i, j) * tj / ti;
    }
    bd(i) = e(i, 2 * n) / ti;
  }
}

double balancing_scale(const PlantParams& p, double sample_time) {
  double fastest = 0.0;
  const std::size_t n = body_count(p);
  for (std::size_t i = 0; i < n; ++i) {
    double k = 0.0;
    if (i > 0) k += p.springs[i - 1];
    if (i + 1 < n) k += p.springs[i];
    fastest = std::max(fastest, k / p.masses[i]);
  }
  return std::max(std::sqrt(fastest), 1.0 / sample_time);
}

// Highest undamped natural frequency [Hz]: eigenvalues of M^{-1/2} K M^{-1/2}.
double fastest_mode_hz(const PlantParams& p) {
  const auto n = static_cast<Eigen::Index>(body_count(p));
  if (n < 2) return 0.0;
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(n, n), d = Eigen::MatrixXd::Zero(n, n);
  add_chain_matrices(p, k, d);
  Eigen::VectorXd inv_sqrt_m(n);
  for (Eigen::Index i = 0; i < n; ++i)
    inv_sqrt_m(i) = 1.0 / std::sqrt(p.masses[static_cast<std::size_t>(i)]);
  const Eigen::MatrixXd sym = inv_sqrt_m.asDiagonal() * k * inv_sqrt_m.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> solver(sym, Eigen::EigenvaluesOnly);
  return std::sqrt(std::max(solver.eigenvalues().maxCoeff(), 0.0)) / (2.0 * std::numbers::pi);
}

// a·sin(θ + φ) + Σ_k a_k·sin(kθ + φ_k), θ = 2π x / P, k = 2, 3, … (docs/plant.md, "Force ripple
// and cogging"). Allocation-free. With φ = 0 and no harmonics this is a·sin(2π x / P) to the bit.
template <class Harmonics>
double periodic_series(double x, double period, double amplitude, double phase,
                       const Harmonics& harmonics) {
  const double angle = 2.0 * std::numbers::pi * x / period;
  double sum = amplitude * std::sin(angle + phase);
  double order = 2.0;
  for (const auto& h : harmonics) {
    sum += h.amplitude * std::sin(order * angle + h.phase);
    order += 1.0;
  }
  return sum;
}

template <class Effect>
bool has_amplitude(const Effect& e) {
  return e.amplitude != 0.0 || std::any_of(e.harmonics.begin(), e.harmonics.end(),
                                           [](const auto& h) { return h.amplitude != 0.0; });
}

bool has_nonlinear_effects(const PlantParams& p) {
  return p.coulomb_friction > 0.0 || has_amplitude(p.force_ripple) || has_amplitude(p.cogging);
}

// docs/plant.md, "Sub-steps": the nonlinear forces are held constant over a sub-step, so the
// sub-step must resolve the fastest mode (20 sub-steps per period) and keep the explicit
// evaluation of the steep tanh friction law stable (h ≤ 0.2 m_f v_c / F_c; the slope of the
// friction force is F_c/v_c and explicit evaluation is stable for h < 2 m_f v_c / F_c).
int choose_substeps(const PlantParams& p, double sample_time) {
  if (p.substeps > 0) return p.substeps;
  if (!has_nonlinear_effects(p)) return 1;
  double h_max = sample_time;
  const double f_max = fastest_mode_hz(p);
  if (f_max > 0.0) h_max = std::min(h_max, 1.0 / (20.0 * f_max));
  if (p.coulomb_friction > 0.0) {
    const double m_f = p.masses[static_cast<std::size_t>(p.force_body)];
    h_max = std::min(h_max, 0.2 * m_f * p.coulomb_velocity / p.coulomb_friction);
  }
  const double count = std::ceil(sample_time / h_max - 1e-9);
  return static_cast<int>(std::clamp(count, 1.0, static_cast<double>(kMaxSubsteps)));
}

// The feedforward that inverts the plant to order s⁴, minus the nominal part ζ̂ s + m̂ s²:
// e^{sτ}(ζ s + m s² − m² G0 s⁴) truncated at s⁴ (docs/plant.md, "Theoretical optimum").
std::array<double, 4> theta_from(double mass, double damping, double compliance, double delay,
                                 double mass_hat, double damping_hat) {
  return {damping - damping_hat,                         // velocity
          mass + damping * delay - mass_hat,             // acceleration
          mass * delay + damping * delay * delay / 2.0,  // jerk
          -mass * mass * compliance + mass * delay * delay / 2.0 +
              damping * delay * delay * delay / 6.0};  // snap
}

}  // namespace

double ripple_deviation(const ForceRipple& r, double x) {
  return periodic_series(x, r.period, r.amplitude, r.phase, r.harmonics);
}

double cogging_force(const Cogging& c, double x) {
  return periodic_series(x, c.period, c.amplitude, c.phase, c.harmonics);
}

void validate_force_ripple(const ForceRipple& r) {
  // The bound of |ripple_deviation| over x: the force constant is positive wherever it is < 1.
  double bound = std::abs(r.amplitude);
  for (const RippleHarmonic& h : r.harmonics) bound += std::abs(h.amplitude);
  if (!(bound < 1.0)) {
    throw std::invalid_argument(
        "|amplitude| + Σ |harmonics[i].amplitude| must be < 1, so that the force "
        "constant stays positive (got " +
        schema::num(bound) + ")");
  }
}

void validate_plant_params(const PlantParams& p) {
  // Every field against its documented range (plant_schema.hpp), as the plant file is checked.
  schema::check_fields(p, "plant: ", "");
  try {
    validate_force_ripple(p.force_ripple);
  } catch (const std::invalid_argument& e) {
    require(false, std::string("force_ripple: ") + e.what());
  }
  const std::size_t n = body_count(p);
  require(n >= 1, "masses: at least one body is required");
  require(p.springs.size() == n - 1, "springs: expected " + std::to_string(n - 1) +
                                         " values (one per neighbour pair), got " +
                                         std::to_string(p.springs.size()));
  require(p.dampers.size() == n - 1, "dampers: expected " + std::to_string(n - 1) +
                                         " values (one per neighbour pair), got " +
                                         std::to_string(p.dampers.size()));
  const int count = static_cast<int>(n);
  require(p.force_body < count, "force_body must be in [0, " + std::to_string(count - 1) + "]");
  require(p.measured_body < count,
          "measured_body must be in [0, " + std::to_string(count - 1) + "]");
  // ±inf is "no stop" on that side; NaN compares false and is refused here too.
  require(p.travel_min < p.travel_max && p.travel_min < std::numeric_limits<double>::infinity() &&
              p.travel_max > -std::numeric_limits<double>::infinity(),
          "travel: must be [min, max] with min < max (got [" + schema::num(p.travel_min) + ", " +
              schema::num(p.travel_max) + "])");
}

double flexible_compliance(const PlantParams& p) {
  validate_plant_params(p);
  const auto n = static_cast<Eigen::Index>(body_count(p));
  if (n == 1) return 0.0;
  // docs/plant.md, "Static compliance": K y = b − M 1 (1ᵀb)/m with 1ᵀ M y = 0, solved as one
  // non-singular saddle-point system (Lagrange multiplier λ, which comes out zero).
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(n, n), d = Eigen::MatrixXd::Zero(n, n);
  PlantParams undamped = p;
  undamped.viscous_friction = 0.0;
  add_chain_matrices(undamped, k, d);
  double total = 0.0;
  for (double m : p.masses) total += m;
  Eigen::MatrixXd saddle = Eigen::MatrixXd::Zero(n + 1, n + 1);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n + 1);
  saddle.topLeftCorner(n, n) = k;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double mi = p.masses[static_cast<std::size_t>(i)];
    saddle(i, n) = mi;
    saddle(n, i) = mi;
    rhs(i) = -mi / total;
  }
  rhs(p.force_body) += 1.0;
  const Eigen::VectorXd solution = saddle.fullPivLu().solve(rhs);
  return solution(p.measured_body);
}

std::array<double, 4> theta_optimal(const PlantParams& plant, double mass_hat, double damping_hat,
                                    double sample_time) {
  require(finite(sample_time) && sample_time > 0.0, "sample_time must be finite and > 0");
  const double compliance = flexible_compliance(plant);  // validates
  double total = 0.0;
  for (double m : plant.masses) total += m;
  return theta_from(total, plant.viscous_friction, compliance, plant.delay_samples * sample_time,
                    mass_hat, damping_hat);
}

ChainPlant::ChainPlant(const PlantParams& params, double sample_time)
    : params_(params), sample_time_(sample_time), rng_(params.seed) {
  validate_plant_params(params_);
  require(finite(sample_time) && sample_time > 0.0, "sample_time must be finite and > 0");
  n_ = static_cast<Eigen::Index>(body_count(params_));
  flexible_compliance_ = flexible_compliance(params_);
  state_ = Eigen::VectorXd::Zero(2 * n_);
  work_ = Eigen::VectorXd::Zero(2 * n_);
  for (std::size_t i = 0; i < kPieceCount; ++i) {
    Ad_[i] = Eigen::MatrixXd::Identity(2 * n_, 2 * n_);
    Bd_[i] = Eigen::VectorXd::Zero(2 * n_);
  }
  augmented_ = Eigen::MatrixXd::Zero(2 * n_ + 1, 2 * n_ + 1);
  piece_exponential_ = FixedSizeExponential(2 * n_ + 1);
  state_scale_ = balancing_scale(params_, sample_time_);
  nonlinear_ = has_nonlinear_effects(params_);
  ripple_ = has_amplitude(params_.force_ripple);
  cogging_ = has_amplitude(params_.cogging);
  // The sub-step count does not depend on the end stops: a plant whose stops are never reached
  // behaves bit-identically to one without.
  end_stops_ = std::isfinite(params_.travel_min) || std::isfinite(params_.travel_max);
  substeps_ = choose_substeps(params_, sample_time_);

  // docs/plant.md, "Actuator delay": D = n + f samples. Over each sample the applied force is
  // u[k−n−1] for the first f·Ts and u[k−n] for the rest; the switch time f·Ts falls in
  // sub-step switch_substep_, which is split in two when the switch is strictly inside it.
  delay_whole_ = static_cast<std::size_t>(std::floor(params_.delay_samples));
  delay_fraction_ = params_.delay_samples - static_cast<double>(delay_whole_);
  delay_line_.assign(delay_whole_ + 2, 0.0);
  const double h = sample_time_ / static_cast<double>(substeps_);
  const double switch_time = delay_fraction_ * sample_time_;
  switch_substep_ = static_cast<int>(std::floor(switch_time / h));
  double before = switch_time - static_cast<double>(switch_substep_) * h;
  const double tolerance = 1e-9 * h;
  if (h - before <= tolerance) {
    ++switch_substep_;
    before = 0.0;
  }
  split_switch_ = before > tolerance;
  piece_length_[kWhole] = h;
  piece_length_[kBeforeSwitch] = split_switch_ ? before : 0.0;
  piece_length_[kAfterSwitch] = split_switch_ ? h - before : 0.0;

  mass_scale_ = 1.0;
  if (params_.mass_drift_per_s != 0.0) {
    // Each block of kRediscretiseInterval samples uses the masses at its midpoint.
    mass_scale_ = std::max(kMinMassScale, 1.0 + params_.mass_drift_per_s * 0.5 *
                                                    static_cast<double>(kRediscretiseInterval) *
                                                    sample_time_);
  }
  rediscretise();
  update_measurement();
}

void ChainPlant::rediscretise() {
  for (std::size_t i = 0; i < kPieceCount; ++i) {
    if (piece_length_[i] <= 0.0) continue;
    fill_augmented(params_, mass_scale_, state_scale_, piece_length_[i], augmented_);
    extract_discrete(piece_exponential_.compute(augmented_), n_, state_scale_, Ad_[i], Bd_[i]);
  }
}

void ChainPlant::apply_piece(Piece piece, double command) {
  double force = command;
  if (nonlinear_) {
    const auto f = static_cast<Eigen::Index>(params_.force_body);
    const double x = state_(f);
    const double v = state_(n_ + f);
    if (ripple_) force *= 1.0 + ripple_deviation(params_.force_ripple, x);
    if (params_.coulomb_friction > 0.0)
      force -= params_.coulomb_friction * std::tanh(v / params_.coulomb_velocity);
    if (cogging_) force += cogging_force(params_.cogging, x);
  }
  work_.noalias() = Ad_[piece] * state_;
  work_ += Bd_[piece] * force;
  state_.swap(work_);
  if (end_stops_) apply_end_stops();
}

// docs/plant.md, "End stops": after each interval of constant input, a force body beyond a stop
// is put back on it with zero velocity (a perfectly inelastic impact). The other bodies keep
// their state: the springs to them then pull or push the force body, which leaves the stop as
// soon as the integration moves it back inside.
void ChainPlant::apply_end_stops() {
  const auto f = static_cast<Eigen::Index>(params_.force_body);
  double& x = state_(f);
  double& v = state_(n_ + f);
  bool contact = false;
  if (x >= params_.travel_max) {
    x = params_.travel_max;
    if (v > 0.0) v = 0.0;
    contact = true;
  } else if (x <= params_.travel_min) {
    x = params_.travel_min;
    if (v < 0.0) v = 0.0;
    contact = true;
  }
  if (contact && !at_end_stop_) ++end_stop_hits_;
  at_end_stop_ = contact;
}

void ChainPlant::step(double force_command) {
  if (params_.mass_drift_per_s != 0.0 && samples_ > 0 && samples_ % kRediscretiseInterval == 0) {
    const double block_mid =
        time_ + 0.5 * static_cast<double>(kRediscretiseInterval) * sample_time_;
    mass_scale_ = std::max(kMinMassScale, 1.0 + params_.mass_drift_per_s * block_mid);
    rediscretise();
  }
  const std::size_t length = delay_line_.size();
  delay_line_[delay_head_] = force_command;
  const double newer = delay_line_[(delay_head_ + length - delay_whole_) % length];
  const double older = delay_line_[(delay_head_ + length - delay_whole_ - 1) % length];
  delay_head_ = (delay_head_ + 1) % length;

  for (int j = 0; j < substeps_; ++j) {
    if (split_switch_ && j == switch_substep_) {
      apply_piece(kBeforeSwitch, older);
      apply_piece(kAfterSwitch, newer);
    } else {
      apply_piece(kWhole, j < switch_substep_ ? older : newer);
    }
  }
  ++samples_;
  time_ = static_cast<double>(samples_) * sample_time_;
  update_measurement();
}

double ChainPlant::next_gaussian() {
  // Box–Muller on the raw 64-bit stream: std::normal_distribution is implementation-defined,
  // this is bit-identical on every standard library.
  if (has_spare_gaussian_) {
    has_spare_gaussian_ = false;
    return spare_gaussian_;
  }
  const double unit = std::ldexp(1.0, -53);
  const double u1 = static_cast<double>((rng_() >> 11) + 1) * unit;  // (0, 1]
  const double u2 = static_cast<double>(rng_() >> 11) * unit;        // [0, 1)
  const double radius = std::sqrt(-2.0 * std::log(u1));
  const double angle = 2.0 * std::numbers::pi * u2;
  spare_gaussian_ = radius * std::sin(angle);
  has_spare_gaussian_ = true;
  return radius * std::cos(angle);
}

void ChainPlant::update_measurement() {
  double y = true_position();
  if (params_.noise_rms > 0.0) y += params_.noise_rms * next_gaussian();
  if (params_.quantization > 0.0) y = params_.quantization * std::round(y / params_.quantization);
  measured_ = y;
}

double ChainPlant::true_position() const {
  return state_(params_.measured_body);
}

double ChainPlant::position_of(int body) const {
  if (body < 0 || body >= static_cast<int>(n_))
    throw std::out_of_range("plant: body index out of range");
  return state_(body);
}

double ChainPlant::velocity_of(int body) const {
  if (body < 0 || body >= static_cast<int>(n_))
    throw std::out_of_range("plant: body index out of range");
  return state_(n_ + body);
}

double ChainPlant::total_mass() const {
  double total = 0.0;
  for (double m : params_.masses) total += m;
  return mass_scale_ * total;
}

std::array<double, 4> ChainPlant::theta_optimal_now(double mass_hat, double damping_hat) const {
  return theta_from(total_mass(), params_.viscous_friction, flexible_compliance_,
                    params_.delay_samples * sample_time_, mass_hat, damping_hat);
}

void ChainPlant::set_state(const Eigen::VectorXd& positions, const Eigen::VectorXd& velocities) {
  require(positions.size() == n_ && velocities.size() == n_,
          "set_state: positions and velocities must have one entry per body");
  state_.head(n_) = positions;
  state_.tail(n_) = velocities;
  update_measurement();
}

StateSpace ChainPlant::discrete_state_space() const {
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(2 * n_ + 1, 2 * n_ + 1);
  const double scale = balancing_scale(params_, sample_time_);
  fill_augmented(params_, 1.0, scale, sample_time_, x);
  const Eigen::MatrixXd result = matrix_exponential(x);
  StateSpace ss;
  ss.A.resize(2 * n_, 2 * n_);
  ss.B.resize(2 * n_, 1);
  auto b = ss.B.col(0);
  extract_discrete(result, n_, scale, ss.A, b);
  ss.C = Eigen::MatrixXd::Zero(1, 2 * n_);
  ss.C(0, params_.measured_body) = 1.0;
  ss.D = Eigen::MatrixXd::Zero(1, 1);
  return ss;
}

StateSpace ChainPlant::delayed_discrete_state_space() const {
  // Over one sample: x+ = A x + A_g B_f u[k−n−1] + B_g u[k−n], with the ZOH pairs of the
  // lengths f·Ts (before the switch) and g·Ts = (1 − f)·Ts (after). Delay-line states
  // w_i = u[k−i], i = 1 … n+1.
  const Eigen::Index ns = 2 * n_;
  const double scale = balancing_scale(params_, sample_time_);
  auto zoh = [&](double length, Eigen::MatrixXd& ad, Eigen::VectorXd& bd) {
    ad = Eigen::MatrixXd::Identity(ns, ns);
    bd = Eigen::VectorXd::Zero(ns);
    if (length <= 0.0) return;
    Eigen::MatrixXd x = Eigen::MatrixXd::Zero(ns + 1, ns + 1);
    fill_augmented(params_, 1.0, scale, length, x);
    extract_discrete(matrix_exponential(x), n_, scale, ad, bd);
  };
  Eigen::MatrixXd a_f, a_g;
  Eigen::VectorXd b_f, b_g;
  zoh(delay_fraction_ * sample_time_, a_f, b_f);
  zoh((1.0 - delay_fraction_) * sample_time_, a_g, b_g);
  const Eigen::VectorXd g_old = a_g * b_f, g_new = b_g;
  const auto whole = static_cast<Eigen::Index>(delay_whole_);
  const Eigen::Index nw = whole + 1;
  StateSpace ss;
  ss.A = Eigen::MatrixXd::Zero(ns + nw, ns + nw);
  ss.B = Eigen::MatrixXd::Zero(ns + nw, 1);
  ss.A.topLeftCorner(ns, ns) = a_g * a_f;
  ss.A.block(0, ns + whole, ns, 1) = g_old;  // w_{n+1} = u[k−n−1]
  if (whole == 0) {
    ss.B.topRows(ns) = g_new;  // u[k] itself
  } else {
    ss.A.block(0, ns + whole - 1, ns, 1) = g_new;  // w_n = u[k−n]
  }
  ss.B(ns, 0) = 1.0;  // w_1+ = u[k]
  for (Eigen::Index i = 1; i < nw; ++i) ss.A(ns + i, ns + i - 1) = 1.0;
  ss.C = Eigen::MatrixXd::Zero(1, ns + nw);
  ss.C(0, params_.measured_body) = 1.0;
  ss.D = Eigen::MatrixXd::Zero(1, 1);
  return ss;
}

StateSpace ChainPlant::continuous_state_space() const {
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(2 * n_ + 1, 2 * n_ + 1);
  fill_augmented(params_, 1.0, 1.0, 1.0, x);  // h = 1, no balancing: the plain [A B; 0 0]
  StateSpace ss;
  ss.A = x.topLeftCorner(2 * n_, 2 * n_);
  ss.B = x.topRightCorner(2 * n_, 1);
  ss.C = Eigen::MatrixXd::Zero(1, 2 * n_);
  ss.C(0, params_.measured_body) = 1.0;
  ss.D = Eigen::MatrixXd::Zero(1, 1);
  return ss;
}

}  // namespace stagectl
