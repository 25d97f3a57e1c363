// Feedback controller: PID · second-order low-pass · notches, discretised by Tustin with
// pre-warping; output saturation with conditional-integration anti-windup.
// van Keulen et al., eqs. (11)-(13); van Keulen, Kleefstra, Beerens, eqs. (2)-(4).
// The realisation and its justification are in docs/feedback.md.

#include "stagectl/control/feedback.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace stagectl {

namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

void require(bool condition, const std::string& message) {
  if (!condition) throw std::invalid_argument("FeedbackController: " + message);
}

bool finite_nonnegative(double v) {
  return std::isfinite(v) && v >= 0.0;
}

// ω² / (s² + 2βωs + ω²), van Keulen et al., eq. (11).
ContinuousSection lowpass_section(const LowpassParams& lp) {
  const double w = kTwoPi * lp.frequency_hz;
  return ContinuousSection{{w * w, 0.0, 0.0}, {w * w, 2.0 * lp.damping * w, 1.0}};
}

// (s² + 2β_z ω s + ω²) / (s² + 2β_p ω s + ω²), van Keulen et al., eq. (12), zero and pole at
// the same frequency.
ContinuousSection notch_section(const NotchParams& n) {
  const double w = kTwoPi * n.frequency_hz;
  return ContinuousSection{{w * w, 2.0 * n.zero_damping * w, 1.0},
                           {w * w, 2.0 * n.pole_damping * w, 1.0}};
}

}  // namespace

double PidParams::gain_kp() const {
  return kp;
}

double PidParams::gain_ki() const {
  if (form == Form::kGains) return ki;
  // kp ωi / s, van Keulen, Kleefstra, Beerens, eq. (2); wi_hz = 0: no integral action.
  return kp * kTwoPi * wi_hz;
}

double PidParams::gain_kd() const {
  if (form == Form::kGains) return kd;
  // kp s / ωd; wd_hz = 0 means "no derivative action" (ωd → ∞), not a division by zero.
  if (wd_hz == 0.0) return 0.0;
  return kp / (kTwoPi * wd_hz);
}

std::complex<double> feedback_continuous_response(const FeedbackParams& params,
                                                  std::complex<double> s, bool include_notches) {
  const double kp = params.pid.gain_kp();
  const double ki = params.pid.gain_ki();
  const double kd = params.pid.gain_kd();
  std::complex<double> c = kp + kd * s;
  if (ki != 0.0) c += ki / s;
  if (params.lowpass.frequency_hz > 0.0) c *= lowpass_section(params.lowpass).response_at(s);
  if (include_notches) {
    for (const auto& notch : params.notches) c *= notch_section(notch).response_at(s);
  }
  return c;
}

FeedbackController::FeedbackController(const FeedbackParams& params, double sample_time,
                                       bool include_notches)
    : params_(params), sample_time_(sample_time) {
  require(std::isfinite(sample_time) && sample_time > 0.0,
          "sample time must be positive and finite");
  const double nyquist_hz = 0.5 / sample_time;
  const PidParams& pid = params.pid;
  if (pid.form == PidParams::Form::kFrequencies) {
    require(finite_nonnegative(pid.kp), "pid.kp must be finite and >= 0");
    require(finite_nonnegative(pid.wd_hz), "pid.wd_hz must be finite and >= 0 (0: no D)");
    require(finite_nonnegative(pid.wi_hz), "pid.wi_hz must be finite and >= 0 (0: no I)");
  }
  kp_ = pid.gain_kp();
  ki_ = pid.gain_ki();
  kd_ = pid.gain_kd();
  require(finite_nonnegative(kp_), "pid kp must be finite and >= 0");
  require(finite_nonnegative(ki_), "pid ki must be finite and >= 0");
  require(finite_nonnegative(kd_), "pid kd must be finite and >= 0");
  require(std::isfinite(params.force_limit), "force_limit must be finite (<= 0: unlimited)");

  const LowpassParams& lp = params.lowpass;
  require(finite_nonnegative(lp.frequency_hz), "lowpass.frequency_hz must be >= 0 (0: none)");
  has_lowpass_ = lp.frequency_hz > 0.0;
  if (has_lowpass_) {
    require(lp.frequency_hz < nyquist_hz,
            "lowpass.frequency_hz must be below Nyquist (" + std::to_string(nyquist_hz) + " Hz)");
    require(std::isfinite(lp.damping) && lp.damping > 0.0, "lowpass.damping must be > 0");
  }
  for (const auto& notch : params.notches) {
    require(std::isfinite(notch.frequency_hz) && notch.frequency_hz > 0.0 &&
                notch.frequency_hz < nyquist_hz,
            "notch frequency_hz must be in (0, Nyquist = " + std::to_string(nyquist_hz) + " Hz)");
    require(finite_nonnegative(notch.zero_damping), "notch zero_damping must be >= 0");
    require(std::isfinite(notch.pole_damping) && notch.pole_damping > 0.0,
            "notch pole_damping must be > 0");
  }

  // Integral path: Tustin with K = 2/Ts (not pre-warped), so a constant error is integrated
  // at exactly ki per second and the low-frequency asymptote ki/(jω) is matched.
  integrator_gain_ = 0.5 * ki_ * sample_time;

  if (has_lowpass_) {
    // PID(s)·LP(s) = ki/s + R(s) by partial fractions (the residue at s = 0 is ki):
    //   R(s) = ((kd ω² − ki) s + (kp ω² − 2βω ki)) / (s² + 2βω s + ω²), strictly proper.
    // R is Tustin-discretised pre-warped at the low-pass cut-off, as the low-pass itself.
    const double w = kTwoPi * lp.frequency_hz;
    const double w2 = w * w;
    const ContinuousSection r{{kp_ * w2 - 2.0 * lp.damping * w * ki_, kd_ * w2 - ki_, 0.0},
                              {w2, 2.0 * lp.damping * w, 1.0}};
    pid_lowpass_ = tustin(r, sample_time, lp.frequency_hz);
    derivative_gain_ = 0.0;
  } else {
    // No low-pass: the ideal derivative kd s is improper. A Tustin derivative would put a pole
    // at z = −1 (an undamped Nyquist oscillation), so use the backward difference kd(1−z⁻¹)/Ts.
    derivative_gain_ = kd_ / sample_time;
  }

  std::vector<Biquad> sections;
  if (include_notches) {
    sections.reserve(params.notches.size());
    for (const auto& notch : params.notches) {
      sections.push_back(tustin(notch_section(notch), sample_time, notch.frequency_hz));
    }
  }
  filters_ = SosCascade(std::move(sections));
}

double FeedbackController::rt_preview_filters(double input) const noexcept {
  // Output of each TDF-II section is b0·in + s1: a pure function of the current state.
  for (const auto& section : filters_.sections()) input = section.b0 * input + section.s1;
  return input;
}

FeedbackOutput FeedbackController::rt_step(double error, double feedforward) noexcept {
  // Proportional/derivative part (with the low-pass: everything except the pure integral).
  double linear = 0.0;
  if (has_lowpass_) {
    linear = pid_lowpass_.rt_step(error);
  } else {
    linear = kp_ * error + derivative_gain_ * (error - previous_error_);
  }
  const double increment = integrator_gain_ * (error + previous_error_);
  previous_error_ = error;

  const double limit = params_.force_limit;
  double integrator = integrator_ + increment;
  if (limit > 0.0) {
    // Conditional integration (clamping): if the output with this sample's integration would
    // be saturated and the increment pushes further into that same limit, hold the integrator.
    // An increment that leads out of saturation is always taken, so recovery is immediate.
    const double total = rt_preview_filters(integrator + linear) + feedforward;
    if ((total > limit && increment > 0.0) || (total < -limit && increment < 0.0)) {
      integrator = integrator_;
    }
  }
  integrator_ = integrator;

  FeedbackOutput out;
  out.feedback = filters_.rt_step(integrator + linear);
  out.force = out.feedback + feedforward;
  if (limit > 0.0) {
    if (out.force > limit) {
      out.force = limit;
      out.saturated = true;
    } else if (out.force < -limit) {
      out.force = -limit;
      out.saturated = true;
    }
  }
  return out;
}

double FeedbackController::rt_preview(double error) const noexcept {
  const double linear = has_lowpass_ ? pid_lowpass_.b0 * error + pid_lowpass_.s1
                                     : kp_ * error + derivative_gain_ * (error - previous_error_);
  const double integrator = integrator_ + integrator_gain_ * (error + previous_error_);
  return rt_preview_filters(integrator + linear);
}

double FeedbackController::direct_gain() const noexcept {
  double gain = 1.0;
  for (const auto& section : filters_.sections()) gain *= section.b0;
  const double linear = has_lowpass_ ? pid_lowpass_.b0 : kp_ + derivative_gain_;
  return gain * (linear + integrator_gain_);
}

namespace {

bool same_coefficients(const Biquad& a, const Biquad& b) {
  return a.b0 == b.b0 && a.b1 == b.b1 && a.b2 == b.b2 && a.a1 == b.a1 && a.a2 == b.a2;
}

// A section of the new controller from the old one's section in the same place: verbatim when
// the coefficients are the same, else through the direct-form history (the same poles: exactly
// the state it would hold; other poles: the old filter's history of its input, the closest
// estimate the state carries), else at rest on `level`.
void take_section(Biquad& next, const Biquad& old, double level) noexcept {
  if (same_coefficients(next, old)) {
    next.s1 = old.s1;
    next.s2 = old.s2;
    return;
  }
  double w1 = 0.0;
  double w2 = 0.0;
  if (old.rt_history(w1, w2)) {
    next.rt_set_history(w1, w2);
  } else {
    next.rt_set_rest(level);
  }
}

}  // namespace

void FeedbackController::rt_take_over(const FeedbackController& old, Handover handover) noexcept {
  // The error the old controller saw last, e_{k−1}: the new one's derivative and integrator
  // increments continue from it, and it is where the output is matched (e_k is not known yet).
  const double e = old.previous_error_;
  previous_error_ = e;
  const double target = old.rt_preview(e);
  if (has_lowpass_) {
    if (old.has_lowpass_) {
      take_section(pid_lowpass_, old.pid_lowpass_, e);
    } else {
      pid_lowpass_.rt_set_rest(e);
    }
  }
  // The notches' signals are all u_fb at low frequency (unit DC gain): a new section starts at
  // rest on the output.
  auto& sections = filters_.sections();
  const auto& old_sections = old.filters_.sections();
  for (std::size_t i = 0; i < sections.size(); ++i) {
    if (i < old_sections.size()) {
      take_section(sections[i], old_sections[i], target);
    } else {
      sections[i].rt_set_rest(target);
    }
  }
  // Without integral action there is no integrator to absorb the difference: the new
  // controller is exactly its C(z), and the old integral force is dropped (a step of that size).
  integrator_ = 0.0;
  if (integrator_gain_ == 0.0) return;
  if (handover == Handover::kCarryStates) {
    integrator_ = old.integrator_;
    return;
  }
  // rt_preview is affine in the integrator with slope Π b0 of the notches (> 0: each is
  // (K² + 2ζ_z ωK + ω²)/(K² + 2ζ_p ωK + ω²)): solve rt_preview(e) = target for it.
  double slope = 1.0;
  for (const auto& section : sections) slope *= section.b0;
  if (!(std::abs(slope) > 1e-12)) return;
  integrator_ = (target - rt_preview(e)) / slope;
}

void FeedbackController::reset() {
  integrator_ = 0.0;
  previous_error_ = 0.0;
  pid_lowpass_.reset();
  filters_.reset();
}

std::complex<double> FeedbackController::response_at(std::complex<double> z) const {
  std::complex<double> c = 0.0;
  if (integrator_gain_ != 0.0) c += integrator_gain_ * (z + 1.0) / (z - 1.0);
  if (has_lowpass_) {
    c += pid_lowpass_.response_at(z);
  } else {
    c += kp_ + derivative_gain_ * (1.0 - 1.0 / z);
  }
  return c * filters_.response_at(z);
}

std::complex<double> FeedbackController::frequency_response(double hz) const {
  return response_at(std::polar(1.0, kTwoPi * hz * sample_time_));
}

StateSpace FeedbackController::state_space() const {
  // Integrator c(z+1)/(z−1) = c + 2c/(z−1): x+ = x + 2c e, I = x + c e, with x = I_{k−1} +
  // c e_{k−1}. Only included when there is integral action (no spurious mode at z = 1).
  StateSpace pid = static_gain(0.0);
  if (integrator_gain_ != 0.0) {
    StateSpace integ;
    integ.A = Eigen::MatrixXd::Constant(1, 1, 1.0);
    integ.B = Eigen::MatrixXd::Constant(1, 1, 2.0 * integrator_gain_);
    integ.C = Eigen::MatrixXd::Constant(1, 1, 1.0);
    integ.D = Eigen::MatrixXd::Constant(1, 1, integrator_gain_);
    pid = integ;
  }
  if (has_lowpass_) {
    pid = parallel(pid, pid_lowpass_.state_space());
  } else if (derivative_gain_ != 0.0) {
    // kp + g(1 − z⁻¹): x+ = e, y = (kp + g) e − g x.
    StateSpace pd;
    pd.A = Eigen::MatrixXd::Zero(1, 1);
    pd.B = Eigen::MatrixXd::Constant(1, 1, 1.0);
    pd.C = Eigen::MatrixXd::Constant(1, 1, -derivative_gain_);
    pd.D = Eigen::MatrixXd::Constant(1, 1, kp_ + derivative_gain_);
    pid = parallel(pid, pd);
  } else {
    pid = parallel(pid, static_gain(kp_));
  }
  return series(pid, filters_.state_space());
}

}  // namespace stagectl
