#pragma once
// Continuous-to-discrete conversion by Tustin with frequency pre-warping, and the
// second-order sections the feedback path runs on. Pure; rt_step allocates nothing.

#include <array>
#include <complex>
#include <vector>

#include "stagectl/dynamics/state_space.hpp"

namespace stagectl {

// Continuous second-order section (b2 s² + b1 s + b0) / (a2 s² + a1 s + a0).
// Coefficients are in ascending powers of s: num = {b0, b1, b2}, den = {a0, a1, a2}.
// A first-order section has b2 = a2 = 0.
struct ContinuousSection {
  std::array<double, 3> num{};
  std::array<double, 3> den{};
  std::complex<double> response_at(std::complex<double> s) const;
};

// Discrete biquad (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²), transposed direct form II.
struct Biquad {
  double b0 = 1.0, b1 = 0.0, b2 = 0.0, a1 = 0.0, a2 = 0.0;
  double s1 = 0.0, s2 = 0.0;  // state

  double rt_step(double input) noexcept {
    const double output = b0 * input + s1;
    s1 = b1 * input - a1 * output + s2;
    s2 = b2 * input - a2 * output;
    return output;
  }
  void reset() { s1 = s2 = 0.0; }
  std::complex<double> response_at(std::complex<double> z) const;
  StateSpace state_space() const;

  // The state as the direct-form-II history (w[n−1], w[n−2]) of the internal signal
  // w = x / A(z). It depends on the denominator and the input history only, not on the
  // numerator, so it is what a retuned section with the same poles would hold had it always
  // run (docs/feedback.md, "Bumpless retuning"). The transposed form's state is
  //   s1 = (b1 − b0 a1) w1 + (b2 − b0 a2) w2,   s2 = (b2 − b0 a2) w1 + (a1 b2 − a2 b1) w2.
  // False (w = 0) when that map is singular: numerator and denominator share a root.
  bool rt_history(double& w1, double& w2) const noexcept;
  void rt_set_history(double w1, double w2) noexcept;
  // At rest with the constant input x (w[n] = x / (1 + a1 + a2) for every n). False (state
  // zero) for a pole at z = 1, which has no rest with x ≠ 0.
  bool rt_set_rest(double x) noexcept;
};

// Tustin (bilinear) transform of a continuous section, pre-warped so the discrete response
// equals the continuous one exactly at prewarp_hz (0: no pre-warping).
Biquad tustin(const ContinuousSection& section, double sample_time, double prewarp_hz = 0.0);

// A cascade of biquads in series.
class SosCascade {
 public:
  SosCascade() = default;
  explicit SosCascade(std::vector<Biquad> sections) : sections_(std::move(sections)) {}
  double rt_step(double input) noexcept {
    for (auto& section : sections_) input = section.rt_step(input);
    return input;
  }
  void reset() {
    for (auto& section : sections_) section.reset();
  }
  std::complex<double> response_at(std::complex<double> z) const;
  StateSpace state_space() const;
  const std::vector<Biquad>& sections() const { return sections_; }
  std::vector<Biquad>& sections() { return sections_; }

 private:
  std::vector<Biquad> sections_;
};

}  // namespace stagectl
