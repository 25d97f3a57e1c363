#pragma once
// The parameters of feedback and feedforward, described once (stagectl/schema/field.hpp).

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/feedforward.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl {

// The form (gains or frequencies) is not a key: it follows from which keys are given. These
// are the keys of each form besides kp (the loader's form check, the YAML dump).
inline constexpr std::array<std::string_view, 2> kPidGainsKeys = {"ki", "kd"};
inline constexpr std::array<std::string_view, 2> kPidFrequencyKeys = {"wd_hz", "wi_hz"};
inline const std::array<std::string_view, 2>& pid_form_keys(PidParams::Form form) {
  return form == PidParams::Form::kGains ? kPidGainsKeys : kPidFrequencyKeys;
}

template <class A, schema::Is<PidParams> P>
void visit_fields(A& a, P& p) {
  using schema::nonnegative;
  a.number({"kp", "N/m", "proportional gain", true}, p.kp, schema::positive());
  a.number({"ki", "N/(m s)", "integral gain, gains form (van Keulen et al., eq. (11))"}, p.ki,
           nonnegative());
  a.number({"kd", "N s/m", "derivative gain, gains form"}, p.kd, nonnegative());
  a.number(
      {"wd_hz", "Hz", "derivative corner, frequency form (van Keulen, Kleefstra, Beerens, eq. (2))",
       false, "> 0 in the frequency form"},
      p.wd_hz, nonnegative());
  a.number({"wi_hz", "Hz", "integrator corner, frequency form; 0: no integrator"}, p.wi_hz,
           nonnegative());
}

template <class A, schema::Is<LowpassParams> P>
void visit_fields(A& a, P& p) {
  a.number({"frequency_hz", "Hz", "second-order low-pass corner", true, "< rate_hz / 2"},
           p.frequency_hz, schema::positive());
  a.number({"damping", "", "low-pass damping β"}, p.damping, schema::positive());
}

template <class A, schema::Is<NotchParams> P>
void visit_fields(A& a, P& p) {
  a.number({"frequency_hz", "Hz", "notch centre", true, "< rate_hz / 2"}, p.frequency_hz,
           schema::positive());
  a.number({"zero_damping", "", "zero damping ζ_z; 0 is a perfect notch"}, p.zero_damping,
           schema::nonnegative());
  a.number({"pole_damping", "", "pole damping ζ_p"}, p.pole_damping, schema::positive());
}

template <class A, schema::Is<FeedbackParams> P>
void visit_fields(A& a, P& p) {
  a.section({"pid", "", "PID: {kp, ki, kd} or {kp, wd_hz, wi_hz}", true}, p.pid);
  a.section({"lowpass", "", "low-pass in series with the PID; absent: none"}, p.lowpass);
  a.list({"notches", "", "notches in series, in this order"}, p.notches);
  a.number({"force_limit", "N", "|u| <= force_limit", true}, p.force_limit, schema::positive());
}

template <class A, schema::Is<BasisConstants> P>
void visit_fields(A& a, P& p) {
  using schema::nonnegative;
  a.number({"coulomb_band", "m/s", "velocity band v_b of the coulomb basis tanh(v / v_b)", false,
            "> 0 when coulomb is used"},
           p.coulomb_band, nonnegative());
  a.number({"ripple_period", "m", "period P of the ripple_* bases (the magnet pitch)", false,
            "> 0 when a ripple_* basis is used"},
           p.ripple_period, nonnegative());
  a.number({"cogging_period", "m", "period P of the cogging_* bases", false,
            "> 0 when a cogging_* basis is used"},
           p.cogging_period, nonnegative());
}

// The key of a basis constant (the one its BasisRow::constant points to), for messages.
inline std::string_view basis_constant_key(double BasisConstants::*constant) {
  struct Finder {
    const double* target;
    std::string_view key;
    void number(const schema::Field& f, const double& v, const schema::Range&) {
      if (&v == target) key = f.key;
    }
  };
  const BasisConstants probe{};
  Finder finder{&(probe.*constant), {}};
  visit_fields(finder, probe);
  return finder.key;
}

template <class A, schema::Is<FeedforwardParams> P>
void visit_fields(A& a, P& p) {
  a.number({"mass", "kg", "m̂ of ζ̂ s + m̂ s²", true}, p.mass, schema::positive());
  a.number({"damping", "N s/m", "ζ̂"}, p.damping, schema::nonnegative());
  a.per_basis({"theta", "", "initial θ per basis (missing ones 0)"}, p.theta, schema::any());
  a.number({"time_advance_samples", "samples", "set-point advance for the zero-order hold"},
           p.time_advance_samples, schema::closed(0.0, 10.0));
  a.section({"bases", "", "constants of the bases (the basis table below)"}, p.bases);
}

}  // namespace stagectl
