// Regressor model loops: docs/learning.md, "Regressors".
#include "stagectl/learning/regressor.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace stagectl {

RigidBodyZoh RigidBodyZoh::make(double mass, double damping, double sample_time) {
  // ẋ = v, m v̇ = −ζ v + u, held constant over [0, Ts). With c = ζ/m:
  //   v(Ts) = e^{−cTs} v0 + (1 − e^{−cTs})/ζ · u
  //   x(Ts) = x0 + (1 − e^{−cTs})/c · v0 + (Ts − (1 − e^{−cTs})/c)/(m c) · u
  // For cTs → 0 the series avoids cancellation; at ζ = 0 it is the double integrator
  // A = [[1, Ts], [0, 1]], B = [Ts²/(2m), Ts/m].
  RigidBodyZoh z;
  const double T = sample_time;
  const double c = damping / mass;
  const double x = c * T;
  // φ₁(x) = (1 − e^{−x})/x and φ₂(x) = (e^{−x} − 1 + x)/x², by series for small x (where the
  // closed forms cancel) and by expm1 otherwise; both are 1 and 1/2 at x = 0.
  double phi1 = 0.0;
  double phi2 = 0.0;
  if (x < 0.5) {
    double term = 1.0;  // (−x)^n / (n + 2)! accumulated for φ₂, (−x)^n/(n + 1)! for φ₁
    double f1 = 1.0;
    double f2 = 0.5;
    phi1 = 0.0;
    phi2 = 0.0;
    for (int n = 0; n < 30; ++n) {
      phi1 += term * f1;
      phi2 += term * f2;
      term *= -x;
      f1 /= static_cast<double>(n + 2);
      f2 /= static_cast<double>(n + 3);
    }
  } else {
    phi1 = -std::expm1(-x) / x;
    phi2 = (x + std::expm1(-x)) / (x * x);
  }
  z.a11 = 1.0 - x * phi1;
  z.a01 = T * phi1;
  z.b1 = T / mass * phi1;
  z.b0 = T * T / mass * phi2;
  return z;
}

RegressorModel resolve_regressor_model(double mass, double damping, const FeedbackParams& feedback,
                                       bool include_notches) {
  RegressorModel m;
  m.mass = mass;
  m.damping = damping;
  m.feedback = feedback;
  m.feedback.force_limit = 0.0;  // the model loop is linear: no saturation
  m.include_notches = include_notches;
  return m;
}

RegressorBank::RegressorBank(const RegressorModel& model, const BasisVector<bool>& learn,
                             const Theta& instruments, double sample_time)
    : feedforward_(model.feedforward), learn_(learn), instruments_(instruments) {
  if (!(std::isfinite(model.mass) && model.mass > 0.0)) {
    throw std::invalid_argument("learning.model.mass: the regressor model needs a mass > 0, got " +
                                std::to_string(model.mass));
  }
  if (!(std::isfinite(model.damping) && model.damping >= 0.0)) {
    throw std::invalid_argument("learning.model.damping: must be finite and >= 0, got " +
                                std::to_string(model.damping));
  }
  if (!(std::isfinite(sample_time) && sample_time > 0.0)) {
    throw std::invalid_argument("learning: sample time must be > 0");
  }
  plant_ = RigidBodyZoh::make(model.mass, model.damping, sample_time);
  FeedbackParams fb = model.feedback;
  fb.force_limit = 0.0;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    loops_[i].controller = FeedbackController(fb, sample_time, model.include_notches);
  }

  // Closed-loop poles of the model loop (van Keulen et al., Assumption 2): plant
  // x⁺ = Ap x + Bp u, y = Cp x; controller xc⁺ = Ac xc + Bc e, u = Cc xc + Dc e; e = −y.
  const StateSpace c = loops_[0].controller.state_space();
  const Eigen::Index nc = c.A.rows();
  Eigen::Matrix2d Ap;
  Ap << 1.0, plant_.a01, 0.0, plant_.a11;
  Eigen::Vector2d Bp(plant_.b0, plant_.b1);
  Eigen::RowVector2d Cp(1.0, 0.0);
  const double Dc = c.D.size() > 0 ? c.D(0, 0) : 0.0;
  Eigen::MatrixXd Acl = Eigen::MatrixXd::Zero(2 + nc, 2 + nc);
  Acl.topLeftCorner(2, 2) = Ap - Bp * Dc * Cp;
  if (nc > 0) {
    Acl.topRightCorner(2, nc) = Bp * c.C;
    Acl.bottomLeftCorner(nc, 2) = -c.B * Cp;
    Acl.bottomRightCorner(nc, nc) = c.A;
  }
  // A model whose sampled matrices overflow (e.g. a mass of a few ulps) has no meaningful
  // spectrum: Eigen's solver and maxCoeff give arbitrary values on inf/NaN, so such a model is
  // refused as unstable rather than judged by chance.
  spectral_radius_ = std::numeric_limits<double>::infinity();
  if (Acl.allFinite()) {
    Eigen::EigenSolver<Eigen::MatrixXd> es(Acl, false);
    const Eigen::VectorXd magnitudes = es.eigenvalues().cwiseAbs();
    if (es.info() == Eigen::Success && !magnitudes.hasNaN()) {
      spectral_radius_ = magnitudes.maxCoeff();
    }
  }
  if (!(spectral_radius_ < 1.0)) {
    throw std::invalid_argument(
        "learning.model: the regressor model loop (rigid body m̂ = " + std::to_string(model.mass) +
        " kg, ζ̂ = " + std::to_string(model.damping) +
        " N s/m, with the configured feedback) is unstable: largest closed-loop pole |z| = " +
        std::to_string(spectral_radius_) + " (van Keulen et al., Assumption 2)");
  }
}

const BasisVector<double>& RegressorBank::noalloc_step(const SetpointSample& r) {
  const BasisInput in = basis_input(feedforward_, r);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!learn_[i]) continue;
    const double psi = kBasisTable[i].signal(in);
    Loop& loop = loops_[i];
    // y_k is the plant output before the sample's force acts (strictly proper ZOH plant),
    // exactly as the servo measures y_k and then applies u_k over [t_k, t_k + Ts).
    const double e_model = -loop.position;
    const double u = loop.controller.rt_step(e_model, psi).force;
    const double p = loop.position + plant_.a01 * loop.velocity + plant_.b0 * u;
    loop.velocity = plant_.a11 * loop.velocity + plant_.b1 * u;
    loop.position = p;
    // φᵢ = −θᵢ^IV Ŝp ψᵢ r = θᵢ^IV · (error response to the force ψᵢ r).
    phi_[i] = instruments_[i] * e_model;
  }
  return phi_;
}

void RegressorBank::reset() {
  for (auto& loop : loops_) {
    loop.controller.reset();
    loop.position = loop.velocity = 0.0;
  }
  phi_.fill(0.0);
}

}  // namespace stagectl
