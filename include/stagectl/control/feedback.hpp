#pragma once
// Feedback controller: PID in series with a second-order low-pass and any number of notches,
// van Keulen et al., eqs. (11)-(13); van Keulen, Kleefstra, Beerens, eqs. (2)-(4).
// Output saturation at the actuator force limit with integrator anti-windup.

#include <complex>
#include <cstdint>
#include <vector>

#include "stagectl/control/filters.hpp"
#include "stagectl/dynamics/state_space.hpp"

namespace stagectl {

struct PidParams {
  enum class Form { kGains, kFrequencies };
  Form form = Form::kGains;
  // Form kGains: (kd s² + kp s + ki)/s (van Keulen et al., eq. (11)).
  double kp = 0.0, ki = 0.0, kd = 0.0;
  // Form kFrequencies: kp (1 + s/ωd + ωi/s) (van Keulen, Kleefstra, Beerens, eq. (2)).
  double wd_hz = 0.0, wi_hz = 0.0;
  // The equivalent gains of either form.
  double gain_kp() const;
  double gain_ki() const;
  double gain_kd() const;
};

struct LowpassParams {
  double frequency_hz = 0.0;  // 0: no low-pass
  double damping = 0.5;
};

struct NotchParams {
  double frequency_hz = 0.0;
  double zero_damping = 0.005;
  double pole_damping = 0.1;
};

struct FeedbackParams {
  PidParams pid;
  LowpassParams lowpass;
  std::vector<NotchParams> notches;
  double force_limit = 0.0;  // |u| ≤ force_limit [N]
};

// The controller's continuous transfer function C(s) (for analysis and documentation).
std::complex<double> feedback_continuous_response(const FeedbackParams& params,
                                                  std::complex<double> s,
                                                  bool include_notches = true);

struct FeedbackOutput {
  double force = 0.0;     // total, saturated: sat(u_fb + u_ff)
  double feedback = 0.0;  // u_fb before saturation
  bool saturated = false;
};

class FeedbackController {
 public:
  FeedbackController() = default;
  // Discretises at sample_time; throws std::invalid_argument on bad parameters.
  FeedbackController(const FeedbackParams& params, double sample_time, bool include_notches = true);

  // One sample: error e = r - y, feedforward force u_ff. Real-time safe.
  FeedbackOutput rt_step(double error, double feedforward) noexcept;
  void reset();

  // u_fb that the next rt_step(error, ·) would give (before saturation, with this sample's
  // integration; the anti-windup hold ignored). Changes nothing. Real-time safe.
  double rt_preview(double error) const noexcept;
  // ∂u_fb/∂e of the next sample: the direct feedthrough D of the linear controller.
  double direct_gain() const noexcept;

  // How a retuned controller takes over from the running one (docs/feedback.md, "Bumpless
  // retuning"). Both carry the filter states over by their meaning (the direct-form history
  // of each section, Biquad::rt_history) and the last error; kBumpless then re-initialises
  // the integrator so that the output for the last error is the old controller's, and the
  // first output differs from the old controller's by (D_new − D_old)(e_k − e_{k−1}) only;
  // kCarryStates keeps the old integral force (for comparison: the step it leaves is the gain
  // change on the current error and states).
  enum class Handover : std::uint8_t { kBumpless, kCarryStates };
  // Called on the new controller (built off the loop thread with the same sample time), with
  // the running one, right before the new one's first rt_step. No allocation. Real-time safe.
  void rt_take_over(const FeedbackController& old,
                    Handover handover = Handover::kBumpless) noexcept;

  // Discrete response C(z) of the linear (unsaturated) controller.
  std::complex<double> response_at(std::complex<double> z) const;
  std::complex<double> frequency_response(double hz) const;
  // Discrete state space from e to u_fb of the linear controller.
  StateSpace state_space() const;
  const FeedbackParams& params() const { return params_; }
  double sample_time() const { return sample_time_; }

  // Introspection (tests, traces, analysis). Not needed in the loop.
  // The integral force ki∫e currently held by the integrator (added before the notches).
  double integrator() const { return integrator_; }
  // True when the PID runs with the second-order low-pass (the parallel realisation below).
  bool has_lowpass() const { return has_lowpass_; }
  // The notch cascade (empty when notches are excluded or none are configured).
  const SosCascade& notch_filters() const { return filters_; }

 private:
  // Realisation (docs/feedback.md): u_fb = N(z) [ I(z) e + R(z) e ] with
  //   I(z) = (ki Ts/2)(z+1)/(z-1)  — Tustin integrator (K = 2/Ts), the explicit anti-windup
  //                                  state integrator_;
  //   R(z)  = Tustin, pre-warped at ω_lp, of PID·LP − ki/s
  //         = ((kd ω² − ki) s + (kp ω² − 2 β ω ki)) / (s² + 2 β ω s + ω²)  (strictly proper);
  //   without a low-pass: R(z) = kp + kd (1 − z⁻¹)/Ts (backward-difference derivative);
  //   N(z)  = the notches, each Tustin pre-warped at its own centre.
  // The notch cascade's output for this input, without stepping it (anti-windup decision).
  double rt_preview_filters(double input) const noexcept;

  FeedbackParams params_{};
  double sample_time_ = 1e-4;
  double kp_ = 0.0, ki_ = 0.0, kd_ = 0.0;  // equivalent gains of either PID form
  double integrator_gain_ = 0.0;           // ki Ts / 2: I_k = I_{k-1} + c (e_k + e_{k-1})
  double derivative_gain_ = 0.0;           // kd / Ts (only without a low-pass)
  double integrator_ = 0.0;                // I_k, the integral force [N]
  double previous_error_ = 0.0;            // e_{k-1}
  bool has_lowpass_ = false;
  Biquad pid_lowpass_;  // R(z) above (only with a low-pass)
  SosCascade filters_;  // the notches, in configuration order
};

}  // namespace stagectl
