// Loop analysis of the sampled loop: closed-loop poles and frequency-sweep margins.
// Method in docs/plant.md, "Loop analysis". Not real-time: allocates.

#include "stagectl/control/loop_analysis.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>
#include <stdexcept>
#include <string>

namespace stagectl {
namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kLowestHz = 0.1;
// Log-spaced grid points from 0.1 Hz to Nyquist. At 1 kHz the spacing is ~0.3 Hz, well below
// the ~3 Hz half-power width of the three-body resonances (ξ ≈ 1.6e-3); crossings and the
// modulus-margin minimum are then refined on the exact response.
constexpr int kGridPoints = 30000;
constexpr int kRefineIterations = 60;

void require(bool condition, const std::string& message) {
  if (!condition) throw std::invalid_argument("analyze_loop: " + message);
}

bool is_siso(const StateSpace& s) {
  const Eigen::Index n = s.A.rows();
  return s.A.cols() == n && s.B.rows() == n && s.B.cols() == 1 && s.C.rows() == 1 &&
         s.C.cols() == n && s.D.rows() == 1 && s.D.cols() == 1;
}

// z^{-d}: a chain of d unit delays (d ≥ 1), or a unit static gain for d = 0.
StateSpace delay_chain(int samples) {
  const auto d = static_cast<Eigen::Index>(samples);
  StateSpace s;
  if (d == 0) {
    s.A = Eigen::MatrixXd::Zero(0, 0);
    s.B = Eigen::MatrixXd::Zero(0, 1);
    s.C = Eigen::MatrixXd::Zero(1, 0);
    s.D = Eigen::MatrixXd::Constant(1, 1, 1.0);
    return s;
  }
  s.A = Eigen::MatrixXd::Zero(d, d);
  for (Eigen::Index i = 1; i < d; ++i) s.A(i, i - 1) = 1.0;
  s.B = Eigen::MatrixXd::Zero(d, 1);
  s.B(0, 0) = 1.0;
  s.C = Eigen::MatrixXd::Zero(1, d);
  s.C(0, d - 1) = 1.0;
  s.D = Eigen::MatrixXd::Zero(1, 1);
  return s;
}

// Bisection of a sign change of g on [lo, hi] (log-frequency), returns the frequency.
double refine_root(const std::function<double(double)>& g, double lo, double hi) {
  double glo = g(lo);
  for (int i = 0; i < kRefineIterations; ++i) {
    const double mid = std::sqrt(lo * hi);
    const double gm = g(mid);
    if ((gm > 0.0) == (glo > 0.0)) {
      lo = mid;
      glo = gm;
    } else {
      hi = mid;
    }
  }
  return std::sqrt(lo * hi);
}

// Parlett–Reinsch balancing by powers of two (a diagonal similarity, eigenvalues unchanged):
// the closed loop mixes plant entries ~1e-8 with controller gains ~1e6, and an unbalanced
// matrix loses digits in the clustered poles near z = 1 (integrator and rigid body).
void balance(Eigen::MatrixXd& a) {
  const Eigen::Index n = a.rows();
  bool converged = false;
  for (int sweep = 0; sweep < 100 && !converged; ++sweep) {
    converged = true;
    for (Eigen::Index i = 0; i < n; ++i) {
      double column = 0.0, row = 0.0;
      for (Eigen::Index j = 0; j < n; ++j) {
        if (j == i) continue;
        column += std::abs(a(j, i));
        row += std::abs(a(i, j));
      }
      if (column == 0.0 || row == 0.0) continue;
      double f = 1.0;
      const double sum = column + row;
      while (column < row / 2.0) {
        column *= 2.0;
        row /= 2.0;
        f *= 2.0;
      }
      while (column >= row * 2.0) {
        column /= 2.0;
        row *= 2.0;
        f /= 2.0;
      }
      if (column + row < 0.95 * sum) {
        converged = false;
        a.col(i) *= f;
        a.row(i) /= f;
      }
    }
  }
}

double wrap_degrees(double deg) {
  while (deg > 180.0) deg -= 360.0;
  while (deg <= -180.0) deg += 360.0;
  return deg;
}

}  // namespace

LoopAnalysis analyze_loop(const FeedbackController& controller, const StateSpace& plant,
                          int delay_samples) {
  require(is_siso(plant), "plant must be SISO with consistent dimensions");
  require(delay_samples >= 0 && delay_samples <= 10000, "delay_samples must be in [0, 10000]");
  const double ts = controller.sample_time();
  LoopAnalysis out;

  // --- Closed-loop poles: e → C → z^{-d} → P → y, with e = −y (r = 0).
  const StateSpace open =
      series(series(controller.state_space(), delay_chain(delay_samples)), plant);
  const double d = open.D(0, 0);
  require(std::abs(1.0 + d) > 1e-12, "the loop is algebraically ill-posed (1 + D = 0)");
  if (open.order() > 0) {
    Eigen::MatrixXd closed = open.A - open.B * open.C / (1.0 + d);
    balance(closed);
    Eigen::EigenSolver<Eigen::MatrixXd> solver(closed, false);
    require(solver.info() == Eigen::Success, "eigenvalue computation failed");
    const Eigen::VectorXcd poles = solver.eigenvalues();
    for (Eigen::Index i = 0; i < poles.size(); ++i) {
      out.poles.push_back(poles(i));
      out.max_pole_magnitude = std::max(out.max_pole_magnitude, std::abs(poles(i)));
    }
  }
  out.stable = out.max_pole_magnitude < 1.0;

  // --- Frequency sweep of L(e^{jωTs}).
  const double nyquist = 0.5 / ts;
  auto loop = [&](double hz) {
    const double angle = kTwoPi * hz * ts;
    const std::complex<double> z = std::polar(1.0, angle);
    return controller.response_at(z) * plant.response_at(z) *
           std::polar(1.0, -angle * static_cast<double>(delay_samples));
  };
  // The grid stops just short of Nyquist, where L is real; the endpoint is handled apart.
  const double top = nyquist * (1.0 - 1e-7);
  std::vector<double> f(kGridPoints);
  std::vector<std::complex<double>> l(kGridPoints);
  for (int i = 0; i < kGridPoints; ++i) {
    const double a = static_cast<double>(i) / static_cast<double>(kGridPoints - 1);
    f[static_cast<std::size_t>(i)] = kLowestHz * std::pow(top / kLowestHz, a);
    l[static_cast<std::size_t>(i)] = loop(f[static_cast<std::size_t>(i)]);
  }

  auto magnitude_minus_one = [&](double hz) { return std::abs(loop(hz)) - 1.0; };
  auto imaginary = [&](double hz) { return loop(hz).imag(); };
  auto consider_phase_crossover = [&](double hz, std::complex<double> value) {
    if (value.real() >= 0.0) return;
    const double margin = -20.0 * std::log10(std::abs(value));
    if (std::abs(value) < 1.0) {
      if (margin < out.gain_margin_db) {
        out.gain_margin_db = margin;
        out.phase_crossover_hz = hz;
      }
    } else {
      out.lower_gain_margin_db = std::max(out.lower_gain_margin_db, margin);
    }
  };

  std::size_t best = 0;
  for (std::size_t i = 0; i < l.size(); ++i) {
    if (std::abs(1.0 + l[i]) < std::abs(1.0 + l[best])) best = i;
    if (i == 0) continue;
    const double m0 = std::abs(l[i - 1]) - 1.0, m1 = std::abs(l[i]) - 1.0;
    if ((m0 > 0.0) != (m1 > 0.0)) {
      const double hz = refine_root(magnitude_minus_one, f[i - 1], f[i]);
      if (out.bandwidth_hz == 0.0) out.bandwidth_hz = hz;
      const double margin = wrap_degrees(180.0 + std::arg(loop(hz)) * 180.0 / std::numbers::pi);
      if (margin < out.phase_margin_deg) {
        out.phase_margin_deg = margin;
        out.gain_crossover_hz = hz;
      }
    }
    const double i0 = l[i - 1].imag(), i1 = l[i].imag();
    if ((i0 > 0.0) != (i1 > 0.0) && (l[i - 1].real() < 0.0 || l[i].real() < 0.0)) {
      const double hz = refine_root(imaginary, f[i - 1], f[i]);
      consider_phase_crossover(hz, loop(hz));
    }
  }
  // At Nyquist z = −1 and L is real: a phase crossover whenever it is negative.
  const std::complex<double> at_nyquist = controller.response_at(-1.0) * plant.response_at(-1.0) *
                                          (delay_samples % 2 == 0 ? 1.0 : -1.0);
  consider_phase_crossover(nyquist, {at_nyquist.real(), 0.0});

  // Modulus margin: golden-section refinement of min |1 + L| around the best grid point.
  double lo = f[best == 0 ? 0 : best - 1], hi = f[std::min(best + 1, f.size() - 1)];
  const double phi = (std::sqrt(5.0) - 1.0) / 2.0;
  auto distance = [&](double hz) { return std::abs(1.0 + loop(hz)); };
  double x1 = hi - phi * (hi - lo), x2 = lo + phi * (hi - lo);
  double d1 = distance(x1), d2 = distance(x2);
  for (int i = 0; i < kRefineIterations; ++i) {
    if (d1 < d2) {
      hi = x2;
      x2 = x1;
      d2 = d1;
      x1 = hi - phi * (hi - lo);
      d1 = distance(x1);
    } else {
      lo = x1;
      x1 = x2;
      d1 = d2;
      x2 = lo + phi * (hi - lo);
      d2 = distance(x2);
    }
  }
  out.modulus_margin = std::abs(1.0 + l[best]);
  out.modulus_margin_hz = f[best];
  if (std::min(d1, d2) < out.modulus_margin) {
    out.modulus_margin = std::min(d1, d2);
    out.modulus_margin_hz = d1 < d2 ? x1 : x2;
  }
  const double at_nyquist_distance = std::abs(1.0 + at_nyquist);
  if (at_nyquist_distance < out.modulus_margin) {
    out.modulus_margin = at_nyquist_distance;
    out.modulus_margin_hz = nyquist;
  }
  return out;
}

StateSpace rigid_body_plant(double mass, double damping, double sample_time) {
  if (!(std::isfinite(mass) && mass > 0.0))
    throw std::invalid_argument("rigid_body_plant: mass must be finite and > 0");
  if (!(std::isfinite(damping) && damping >= 0.0))
    throw std::invalid_argument("rigid_body_plant: damping must be finite and >= 0");
  if (!(std::isfinite(sample_time) && sample_time > 0.0))
    throw std::invalid_argument("rigid_body_plant: sample_time must be finite and > 0");
  // ẋ = v, m v̇ = u − ζ v. With a = ζ/m, exact ZOH (docs/plant.md, "Rigid-body model"):
  //   Ad = [1, g; 0, e^{−aT}],  Bd = [h/m; g/m],  g = (1 − e^{−aT})/a,  h = (T − g)/a,
  // and g → T, h → T²/2 as a → 0. For aT ≤ 1 the series g = Σ_{k≥1} (−a)^{k−1} T^k/k!,
  // h = Σ_{k≥2} (−a)^{k−2} T^k/k! avoid the cancellation in T − g.
  const double a = damping / mass, t = sample_time;
  double g = 0.0, h = 0.0, decay = 1.0;
  if (a * t <= 1.0) {
    double term = t;  // (−a)^{k−1} T^k / k! for k = 1
    for (int k = 1; k <= 30; ++k) {
      g += term;
      term *= -a * t / static_cast<double>(k + 1);
    }
    double hterm = t * t / 2.0;  // k = 2
    for (int k = 2; k <= 31; ++k) {
      h += hterm;
      hterm *= -a * t / static_cast<double>(k + 1);
    }
    decay = 1.0 - a * g;
  } else {
    decay = std::exp(-a * t);
    g = -std::expm1(-a * t) / a;
    h = (t - g) / a;
  }
  StateSpace s;
  s.A = Eigen::MatrixXd(2, 2);
  s.A << 1.0, g, 0.0, decay;
  s.B = Eigen::MatrixXd(2, 1);
  s.B << h / mass, g / mass;
  s.C = Eigen::MatrixXd(1, 2);
  s.C << 1.0, 0.0;
  s.D = Eigen::MatrixXd::Zero(1, 1);
  return s;
}

}  // namespace stagectl
