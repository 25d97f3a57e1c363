// Tustin (bilinear) discretisation with pre-warping, and the biquad sections the feedback
// path runs on. Pure; construction may throw, rt_step (in the header) never does.

#include "stagectl/control/filters.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace stagectl {

std::complex<double> ContinuousSection::response_at(std::complex<double> s) const {
  const std::complex<double> n = num[0] + s * (num[1] + s * num[2]);
  const std::complex<double> d = den[0] + s * (den[1] + s * den[2]);
  return n / d;
}

std::complex<double> Biquad::response_at(std::complex<double> z) const {
  const std::complex<double> zi = 1.0 / z;
  const std::complex<double> n = b0 + zi * (b1 + zi * b2);
  const std::complex<double> d = 1.0 + zi * (a1 + zi * a2);
  return n / d;
}

StateSpace Biquad::state_space() const {
  // The transposed direct form II of rt_step, with x = [s1; s2] exactly as stored, so that a
  // simulation of this model from the same state reproduces rt_step sample by sample:
  //   y = b0 u + s1,  s1+ = b1 u - a1 y + s2,  s2+ = b2 u - a2 y.
  StateSpace out;
  out.A.resize(2, 2);
  out.A << -a1, 1.0, -a2, 0.0;
  out.B.resize(2, 1);
  out.B << b1 - a1 * b0, b2 - a2 * b0;
  out.C.resize(1, 2);
  out.C << 1.0, 0.0;
  out.D = Eigen::MatrixXd::Constant(1, 1, b0);
  return out;
}

Biquad tustin(const ContinuousSection& section, double sample_time, double prewarp_hz) {
  if (!(sample_time > 0.0) || !std::isfinite(sample_time)) {
    throw std::invalid_argument("tustin: sample time must be positive and finite");
  }
  if (!(prewarp_hz >= 0.0) || !std::isfinite(prewarp_hz)) {
    throw std::invalid_argument("tustin: pre-warp frequency must be >= 0 and finite");
  }
  for (const double c : section.num) {
    if (!std::isfinite(c)) throw std::invalid_argument("tustin: non-finite numerator");
  }
  for (const double c : section.den) {
    if (!std::isfinite(c)) throw std::invalid_argument("tustin: non-finite denominator");
  }
  // s = K (z - 1)/(z + 1). Plain Tustin: K = 2/Ts. Pre-warped at w0: K = w0 / tan(w0 Ts/2),
  // so that K tan(w0 Ts/2) = w0 and the discrete response at e^{j w0 Ts} equals the
  // continuous one at j w0 (in general: H_d(e^{j w Ts}) = H_c(j K tan(w Ts/2)) exactly).
  double k = 2.0 / sample_time;
  if (prewarp_hz > 0.0) {
    const double w0 = 2.0 * std::numbers::pi * prewarp_hz;
    const double half_angle = 0.5 * w0 * sample_time;
    if (!(half_angle < 0.5 * std::numbers::pi)) {
      throw std::invalid_argument("tustin: pre-warp frequency " + std::to_string(prewarp_hz) +
                                  " Hz must be below the Nyquist frequency " +
                                  std::to_string(0.5 / sample_time) + " Hz");
    }
    k = w0 / std::tan(half_angle);
  }

  const auto& b = section.num;
  const auto& a = section.den;
  const bool second_order = a[2] != 0.0;
  if (!second_order && b[2] != 0.0) {
    throw std::invalid_argument("tustin: improper section (numerator degree above denominator)");
  }
  double n0, n1, n2, d0, d1, d2;
  if (second_order) {
    // Multiply through by (z+1)^2 and divide by z^2:
    //   c0 (1 + z^-1)^2 + c1 K (1 - z^-2) + c2 K^2 (1 - z^-1)^2.
    const double k2 = k * k;
    n0 = b[0] + b[1] * k + b[2] * k2;
    n1 = 2.0 * (b[0] - b[2] * k2);
    n2 = b[0] - b[1] * k + b[2] * k2;
    d0 = a[0] + a[1] * k + a[2] * k2;
    d1 = 2.0 * (a[0] - a[2] * k2);
    d2 = a[0] - a[1] * k + a[2] * k2;
  } else {
    // First order: multiply by (z+1) only, so that no pole/zero pair is left cancelling at
    // z = -1 (a marginally stable hidden mode that rounding would excite).
    n0 = b[0] + b[1] * k;
    n1 = b[0] - b[1] * k;
    n2 = 0.0;
    d0 = a[0] + a[1] * k;
    d1 = a[0] - a[1] * k;
    d2 = 0.0;
  }
  if (d0 == 0.0 || !std::isfinite(d0)) {
    throw std::invalid_argument("tustin: discrete denominator has a zero leading coefficient");
  }
  Biquad out;
  out.b0 = n0 / d0;
  out.b1 = n1 / d0;
  out.b2 = n2 / d0;
  out.a1 = d1 / d0;
  out.a2 = d2 / d0;
  return out;
}

std::complex<double> SosCascade::response_at(std::complex<double> z) const {
  std::complex<double> h = 1.0;
  for (const auto& section : sections_) h *= section.response_at(z);
  return h;
}

StateSpace SosCascade::state_space() const {
  StateSpace out = static_gain(1.0);
  for (const auto& section : sections_) out = series(out, section.state_space());
  return out;
}

bool Biquad::rt_history(double& w1, double& w2) const noexcept {
  // s = M w with M from the transposed form's recursion written in the direct form's history
  // (filters.hpp); w = M⁻¹ s by Cramer's rule.
  const double m11 = b1 - b0 * a1;
  const double m12 = b2 - b0 * a2;
  const double m22 = a1 * b2 - a2 * b1;
  const double det = m11 * m22 - m12 * m12;
  const double scale = std::max({std::abs(m11), std::abs(m12), std::abs(m22)});
  // Relative to the entries' size: a pole-zero cancellation leaves det at rounding level.
  if (!(std::abs(det) > 1e-12 * scale * scale)) {
    w1 = w2 = 0.0;
    return false;
  }
  w1 = (m22 * s1 - m12 * s2) / det;
  w2 = (m11 * s2 - m12 * s1) / det;
  return true;
}

void Biquad::rt_set_history(double w1, double w2) noexcept {
  s1 = (b1 - b0 * a1) * w1 + (b2 - b0 * a2) * w2;
  s2 = (b2 - b0 * a2) * w1 + (a1 * b2 - a2 * b1) * w2;
}

bool Biquad::rt_set_rest(double x) noexcept {
  const double den = 1.0 + a1 + a2;  // A(1)
  if (std::abs(den) < 1e-12) {
    s1 = s2 = 0.0;
    return false;
  }
  const double w = x / den;
  rt_set_history(w, w);
  return true;
}

}  // namespace stagectl
