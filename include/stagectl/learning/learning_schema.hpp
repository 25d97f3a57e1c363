#pragma once
// The learning parameters, described once (stagectl/schema/field.hpp). The loader and
// validate_learning_params (the Learner's constructor) both check against these ranges.

#include <string>

#include "stagectl/control/control_schema.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl {

inline constexpr std::array<std::string_view, 2> kEstimatorWords = {"window", "lowpass"};

template <class A, schema::Is<LearningModelParams> P>
void visit_fields(A& a, P& p) {
  a.optional_number({"mass", "kg", "model mass (default feedforward.mass)"}, p.mass,
                    schema::positive());
  a.optional_number({"damping", "N s/m", "model damping (default feedforward.damping)"}, p.damping,
                    schema::nonnegative());
  a.optional_section({"pid", "", "model PID (default feedback.pid)"}, p.pid);
  a.optional_section({"lowpass", "", "model low-pass (default feedback.lowpass)"}, p.lowpass);
  a.boolean({"include_notches", "", "the model loop includes the notches"}, p.include_notches);
}

template <class A, schema::Is<LearningParams> P>
void visit_fields(A& a, P& p) {
  using schema::above_below;
  using schema::Custom;
  using schema::positive;
  a.boolean({"enabled", "", "learn online; true needs parameters"}, p.enabled);
  a.custom({"parameters", "", "distinct basis names (table below)"}, p, Custom::kParameterList);
  a.choice({"estimator", "", "window: eq. (15); lowpass: eq. (16)"}, p.estimator, kEstimatorWords);
  a.number({"horizon", "s", "estimation horizon T, ω_T = 1/T", false, ">= 2 samples"}, p.horizon,
           positive());
  a.custom({"adaptation_rate", "rad/s",
            "ω_F: one number or a mapping per parameter; required per learned parameter "
            "without an adaptation system"},
           p, Custom::kRateOrMap);
  a.per_basis(
      {"instruments", "",
       "θ^IV per parameter, required per learned parameter without a default (table below)"},
      p.instruments, schema::nonzero());
  a.number({"time_scale_ratio", "", "every adaptation rate <= ratio · ω_T"}, p.time_scale_ratio,
           schema::above_upto(0.0, 1.0));
  a.custom({"trust_region", "",
            "param: [min, max] containing the initial θ (default "
            "θ₀ ± 10 (|θ^IV| + |θ₀|))"},
           p, Custom::kTrustRegion);
  a.custom({"lowpass_gain", "",
            "k×k gain C in the order of parameters, invertible (default: "
            "from the nominal profile)"},
           p, Custom::kGainMatrix);
  a.section({"model", "", "overrides of the regressor model"}, p.model);
  a.custom({"adaptation_system", "",
            "param: {A: n×n, B: n×1, C: 1×n}, slow and with A − B C Hurwitz (default: "
            "integrators)"},
           p, Custom::kAdaptationSystems);
  a.number({"collinearity_tolerance", "", "excitation gate on normalised Gram eigenvalues"},
           p.collinearity_tolerance, above_below(0.0, 1.0));
  // A factor <= 1 would freeze on any noise-level growth of the error.
  a.number({"divergence_factor", "", "watchdog: growth of the normalised error that freezes"},
           p.divergence_factor, schema::above_upto(1.0, 1e300));
  // Gates and watchdog of docs/learning.md ("Gating", "Watchdog").
  a.number({"significance", "", "standard errors an estimate must exceed; 0 disables"},
           p.significance, schema::nonnegative());
  a.number({"estimate_limit", "", "bound on |θ^δ| per window"}, p.estimate_limit, positive());
  a.number(
      {"unexcited_ratio", "", "regressor energy fraction below which a parameter is unexcited"},
      p.unexcited_ratio, above_below(0.0, 1.0));
  a.integer({"divergence_blocks", "", "consecutive bad blocks before the watchdog freezes"},
            p.divergence_blocks, schema::IntRange{1, 1000});
  a.number({"divergence_explained", "", "share of the error energy θ's movement must explain"},
           p.divergence_explained, above_below(0.0, 1.0));
  a.number({"divergence_block_s", "s", "longest watchdog block"}, p.divergence_block_s, positive());
  a.boolean({"from_commanded_motion", "",
             "learn from commanded moves and profiles and the holds between them, as from the "
             "start-up profile (docs/stops.md, Learning)"},
            p.from_commanded_motion);
  a.number({"publish_hz", "Hz", "θ publication rate (default min(1000, rate_hz))", false,
            "<= loop.rate_hz"},
           p.publish_hz, positive());
  a.optional_number({"handover_s", "s",
                     "a reset or restored θ ramps in over this time (default 1/ω_F of the slowest "
                     "adaptation; docs/learning.md, Bumpless θ changes)"},
                    p.handover_s, positive());
}

// learning.horizon against loop.rate_hz, the one rule the field's range above cannot say (it
// needs the other key): the window holds T / Ts samples, at least kMinHorizonSamples (fewer
// cannot form a least-squares estimate) and at most kMaxHorizonSamples (rounded; the window's
// sample count); below kNoisyHorizonSamples the estimate is noisy. The loader refuses `error`,
// the Learner's constructor throws it, `stagectl check-config` warns `warning`.
inline constexpr double kMinHorizonSamples = 2.0;
inline constexpr double kMaxHorizonSamples = 1e7;
inline constexpr double kNoisyHorizonSamples = 20.0;
struct HorizonCheck {
  std::string error;    // what learning.horizon must be ("": usable)
  std::string warning;  // why a usable horizon is poor ("": it is not)
};
HorizonCheck check_horizon(double horizon, double rate_hz);

}  // namespace stagectl
