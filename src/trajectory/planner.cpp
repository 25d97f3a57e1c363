#include "stagectl/trajectory/planner.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace stagectl {
namespace {

void require_positive_finite(double value, const char* name) {
  if (!std::isfinite(value) || !(value > 0.0)) {
    throw std::invalid_argument(std::string("Move::plan: bound '") + name +
                                "' must be positive and finite, got " + std::to_string(value));
  }
}

// Exact Taylor propagation of a constant-snap segment of length tau (Horner form).
SetpointSample propagate(const SetpointSample& s, double snap, double tau) {
  SetpointSample out;
  out.position =
      s.position +
      tau * (s.velocity + tau * (s.acceleration / 2.0 + tau * (s.jerk / 6.0 + tau * snap / 24.0)));
  out.velocity = s.velocity + tau * (s.acceleration + tau * (s.jerk / 2.0 + tau * snap / 6.0));
  out.acceleration = s.acceleration + tau * (s.jerk + tau * snap / 2.0);
  out.jerk = s.jerk + tau * snap;
  out.snap = snap;
  return out;
}

// The state at T - t of a symmetric rest-to-rest move over x, from the state at t:
// p(T-t) = x - p(t), v(T-t) = v(t), a(T-t) = -a(t), j(T-t) = j(t) (docs/planner.md, §2).
SetpointSample mirror(const SetpointSample& s, double x) {
  SetpointSample out;
  out.position = x - s.position;
  out.velocity = s.velocity;
  out.acceleration = -s.acceleration;
  out.jerk = s.jerk;
  return out;
}

// Positive root y >= 0 of y^3 - D y^2 - c = 0 (c > 0, D >= 0). f is increasing and convex
// for y > D/3 and y_up = cbrt(c) + D satisfies f(y_up) >= 0, so Newton started at y_up
// decreases monotonically onto the root; stop when it no longer decreases
// (docs/planner.md, case 4).
double cubic_root_above(double D, double c) {
  double y = std::cbrt(c) + D;
  for (int i = 0; i < 200; ++i) {
    const double f = y * y * (y - D) - c;
    const double df = y * (3.0 * y - 2.0 * D);
    if (!(f > 0.0) || !(df > 0.0)) break;
    const double next = y - f / df;
    if (!(next < y)) break;
    y = next;
  }
  return y;
}

// Which constraint fixed a phase duration. Order = tie-breaking preference: on a tie the
// earlier entry wins, so that a vanished later phase is exactly 0 (no rounding residue).
enum class Limit { distance, velocity, acceleration, jerk };

}  // namespace

Move Move::plan(double start, double distance, const MotionBounds& bounds) {
  if (!std::isfinite(start)) throw std::invalid_argument("Move::plan: start must be finite");
  if (!std::isfinite(distance)) throw std::invalid_argument("Move::plan: distance must be finite");
  require_positive_finite(bounds.velocity, "velocity");
  require_positive_finite(bounds.acceleration, "acceleration");
  require_positive_finite(bounds.jerk, "jerk");
  require_positive_finite(bounds.snap, "snap");

  Move m;
  m.start_ = start;
  m.distance_ = distance;
  m.scale_ = distance < 0.0 ? -1.0 : 1.0;
  m.bounds_ = bounds;
  if (distance == 0.0) return m;  // empty move: duration 0, rests at start

  const double x = std::abs(distance);
  const double vb = bounds.velocity;
  const double ab = bounds.acceleration;
  const double jb = bounds.jerk;
  const double d = bounds.snap;
  m.snap_ = d;

  // --- t_d: the largest constant-snap phase any constraint allows (docs/planner.md, §3).
  double D = std::sqrt(std::sqrt(x / (8.0 * d)));  // distance: x = 8 d t_d^4
  Limit limit = Limit::distance;
  const double Dv = std::cbrt(vb / (2.0 * d));  // velocity: v = 2 d t_d^3
  if (Dv < D) {
    D = Dv;
    limit = Limit::velocity;
  }
  const double Da = std::sqrt(ab / d);  // acceleration: a = d t_d^2
  if (Da < D) {
    D = Da;
    limit = Limit::acceleration;
  }
  const double Dj = jb / d;  // jerk: van Keulen et al., eq. (18)
  if (Dj < D) {
    D = Dj;
    limit = Limit::jerk;
  }

  double J = 0.0;
  double A = 0.0;
  double V = 0.0;
  bool solve_a = limit == Limit::acceleration;
  bool solve_v = limit == Limit::velocity;
  if (limit == Limit::jerk) {
    // --- t_j with the jerk bound reached, jp = d t_d (docs/planner.md, §4).
    const double jp = d * D;
    // distance: x = 2 jp (t_d + t_j)(2 t_d + t_j)^2, i.e. y^3 - t_d y^2 = x/(2 jp), y = 2t_d+t_j
    double Jx = cubic_root_above(D, x / (2.0 * jp)) - 2.0 * D;
    Limit jl = Limit::distance;
    // velocity: jp u (u + t_d) = v, u = t_d + t_j (stable form of the quadratic root)
    const double q = vb / jp;
    const double Jv = 2.0 * q / (D + std::sqrt(D * D + 4.0 * q)) - D;
    if (Jv < Jx) {
      Jx = Jv;
      jl = Limit::velocity;
    }
    const double Ja = ab / jp - D;  // acceleration: van Keulen et al., eq. (19)
    if (Ja < Jx) {
      Jx = Ja;
      jl = Limit::acceleration;
    }
    J = std::max(0.0, Jx);
    solve_a = jl == Limit::acceleration;
    solve_v = jl == Limit::velocity;
  }
  if (solve_a) {
    // --- t_a with the acceleration bound reached, ap = d t_d (t_d + t_j) (docs §5).
    const double ap = d * D * (D + J);
    const double p = 2.0 * D + J;
    // distance: x = ap (p + t_a)(2p + t_a), stable form of the positive quadratic root
    const double r = x / ap;
    double Ax = 2.0 * (r - 2.0 * p * p) / (3.0 * p + std::sqrt(p * p + 4.0 * r));
    const double Av = vb / ap - p;  // velocity: van Keulen et al., eq. (20)
    solve_v = Av < Ax;
    A = std::max(0.0, std::min(Ax, Av));
  }

  // --- Switch states of the acceleration half by exact integration (docs §2).
  const double dur[7] = {D, J, D, A, D, J, D};
  const double snp[7] = {d, 0.0, -d, 0.0, -d, 0.0, d};
  double t = 0.0;
  m.switch_time_[0] = 0.0;
  m.switch_state_[0] = SetpointSample{};
  for (int k = 0; k < 7; ++k) {
    m.switch_snap_[k] = snp[k];
    m.switch_state_[k + 1] = propagate(m.switch_state_[k], snp[k], dur[k]);
    m.switch_state_[k + 1].snap = 0.0;
    t += dur[k];
    m.switch_time_[k + 1] = t;
  }
  const double t1 = t;  // end of the acceleration half, 4 t_d + 2 t_j + t_a
  // Acceleration and jerk are exactly zero at the end of the acceleration half; clearing the
  // rounding residue keeps the constant-velocity segment free of drift.
  m.switch_state_[7].acceleration = 0.0;
  m.switch_state_[7].jerk = 0.0;
  if (solve_v) {
    // --- t_v with the velocity bound reached (van Keulen et al., eq. (22)), from the integrated
    // half-distance so that p(T/2) agrees from both sides to rounding.
    V = std::max(0.0, (x - 2.0 * m.switch_state_[7].position) / m.switch_state_[7].velocity);
  }

  m.timing_.t_d = D;
  m.timing_.t_j = J;
  m.timing_.t_a = A;
  m.timing_.t_v = V;
  const double T = 8.0 * D + 4.0 * J + 2.0 * A + V;
  m.timing_.duration = T;

  // --- Deceleration half from the exact symmetry (docs §2): t_{15-k} = T - t_k and
  // state_{15-k} = mirror(state_k); snap of segment 14-k = -(snap of segment k).
  m.switch_snap_[7] = 0.0;  // constant velocity
  for (int k = 0; k <= 7; ++k) {
    m.switch_time_[15 - k] = T - m.switch_time_[k];
    m.switch_state_[15 - k] = mirror(m.switch_state_[k], x);
  }
  for (int k = 0; k < 7; ++k) m.switch_snap_[14 - k] = -m.switch_snap_[k];
  m.switch_snap_[15] = 0.0;
  m.switch_time_[8] = std::max(m.switch_time_[8], t1);  // keep the times non-decreasing
  m.switch_count_ = kSwitchCount;
  return m;
}

Move Move::along_path(const Move& path, double start, double cosine, double displacement) {
  Move m = path;  // the switch times, states and snaps of the path, unchanged
  m.start_ = start;
  m.distance_ = displacement;
  m.scale_ = path.scale_ * cosine;
  const double magnitude = std::abs(cosine);
  m.bounds_ = MotionBounds{path.bounds_.velocity * magnitude, path.bounds_.acceleration * magnitude,
                           path.bounds_.jerk * magnitude, path.bounds_.snap * magnitude};
  return m;
}

MotionBounds Move::peaks() const {
  MotionBounds pk{0.0, 0.0, 0.0, 0.0};
  if (switch_count_ == 0) return pk;
  const double D = timing_.t_d;
  const double J = timing_.t_j;
  const double A = timing_.t_a;
  pk.snap = snap_;
  pk.jerk = snap_ * D;
  pk.acceleration = pk.jerk * (D + J);
  pk.velocity = pk.acceleration * (2.0 * D + J + A);
  // An axis of a path: its peaks are the path's times |cosine| (exactly 1 for a planned move).
  const double magnitude = std::abs(scale_);
  pk.velocity *= magnitude;
  pk.acceleration *= magnitude;
  pk.jerk *= magnitude;
  pk.snap *= magnitude;
  return pk;
}

SetpointSample Move::sample(double t) const {
  SetpointSample out;
  if (switch_count_ == 0 || !(t < timing_.duration)) {
    out.position = end();
    return out;
  }
  if (!(t >= 0.0)) {
    out.position = start_;
    return out;
  }
  // Last switch time <= t; times are non-decreasing, zero-length segments are skipped.
  const double* it = std::upper_bound(switch_time_, switch_time_ + kSwitchCount, t);
  int k = static_cast<int>(it - switch_time_) - 1;
  k = std::clamp(k, 0, kSwitchCount - 2);
  const SetpointSample s = propagate(switch_state_[k], switch_snap_[k], t - switch_time_[k]);
  out.position = start_ + scale_ * s.position;
  out.velocity = scale_ * s.velocity;
  out.acceleration = scale_ * s.acceleration;
  out.jerk = scale_ * s.jerk;
  out.snap = scale_ * s.snap;
  return out;
}

}  // namespace stagectl
