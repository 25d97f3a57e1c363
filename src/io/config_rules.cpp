// The rules between configuration keys (config_rules.hpp). Each reports at the key it
// concerns, in the same file:line:col: key.path: message (allowed …) form as the reader.

#include "config_rules.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

#include "stagectl/config/derived.hpp"
#include "stagectl/control/control_schema.hpp"
#include "stagectl/control/loop_analysis.hpp"
#include "stagectl/learning/learning_schema.hpp"
#include "stagectl/learning/regressor.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/codec.hpp"

namespace stagectl::config_rules {

namespace {

using config_yaml::approx;
using config_yaml::join;
using config_yaml::num;
using schema::IntRange;
using schema::Range;

std::string basis_path(const char* key, std::size_t i) {
  return std::string("learning.") + key + "." + std::string(kBasisNames[i]);
}

std::vector<std::size_t> learned_bases(const LearningParams& p) {
  std::vector<std::size_t> out;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (p.learn[i]) out.push_back(i);
  }
  return out;
}

bool has_system(const ReadContext& ctx, std::size_t i) {
  return ctx.has(basis_path("adaptation_system", i));
}

// Filter frequencies must lie below Nyquist: Tustin pre-warping tan(π f Ts) diverges there.
Range below_nyquist(double rate_hz) {
  return schema::above_below(0.0, rate_hz / 2.0);
}

}  // namespace

void resolve_pid_form(PidParams& pid, const std::string& path, const ReadContext& ctx) {
  const auto given = [&](std::string_view key) { return ctx.has(path + "." + std::string(key)); };
  const auto any_given = [&](const std::array<std::string_view, 2>& keys) {
    return std::any_of(keys.begin(), keys.end(), given);
  };
  const bool gains = any_given(kPidGainsKeys);
  const bool freqs = any_given(kPidFrequencyKeys);
  const std::string forms =
      "use exactly one of: {kp, ki, kd} (van Keulen et al., eq. (11)) or {kp, wd_hz, wi_hz} "
      "(van Keulen, Kleefstra, Beerens, eq. (2))";
  if (gains && freqs) {
    std::vector<std::string> present;
    for (const char* k : {"kp", "ki", "kd", "wd_hz", "wi_hz"}) {
      if (given(k)) present.emplace_back(k);
    }
    ctx.blame(path, "mixes the gains form (ki, kd) with the frequency form (wd_hz, wi_hz) (keys: " +
                        join(present) + "); " + forms);
  }
  if (!gains && !freqs) ctx.blame(path, "names no form; " + forms);
  pid.form = gains ? PidParams::Form::kGains : PidParams::Form::kFrequencies;
  for (const std::string_view k : pid_form_keys(pid.form)) {
    if (!given(k)) ctx.blame_missing(path, std::string(k));
  }
  // ωd divides in the frequency form: it must be > 0 there.
  if (!gains && !(pid.wd_hz > 0.0)) {
    ctx.blame(path + ".wd_hz", schema::out_of_range(schema::positive(), pid.wd_hz));
  }
}

void check_can_interface(const CanParams& can, const ReadContext& ctx) {
  // Linux interface names hold at most IFNAMSIZ - 1 = 15 characters.
  if (can.interface.empty() || can.interface.size() > 15) {
    ctx.blame("can.interface",
              "must be a network interface name of 1 to 15 characters, or 'virtual' (got '" +
                  can.interface + "')");
  }
  // Empty: the frames share can.interface.
  const auto check = [&](const char* key, const std::string& name) {
    if (name.size() > 15) {
      ctx.blame(key,
                "must be empty (can.interface) or a network interface name of 1 to 15 "
                "characters, or 'virtual' (got '" +
                    name + "')");
    }
  };
  check("can.rx_interface", can.rx_interface);
  check("can.tx_interface", can.tx_interface);
  // The in-process buses connect the loop to the embedded emulator: both directions are on
  // them or neither is, and can.interface is `virtual` (in_process_interface).
  const bool virtual_bus = can.interface == "virtual";
  if (!virtual_bus && in_process_interface(can.interface)) {
    ctx.blame("can.interface", "is '" + can.interface +
                                   "', a second in-process bus: the in-process set-up is "
                                   "can.interface 'virtual', with can.tx_interface or "
                                   "can.rx_interface '" +
                                   can.interface + "' for a bus per direction");
  }
  const bool rx_virtual = in_process_interface(rx_interface(can));
  const bool tx_virtual = in_process_interface(tx_interface(can));
  if (rx_virtual != virtual_bus || tx_virtual != virtual_bus) {
    const char* key = rx_virtual != virtual_bus ? "can.rx_interface" : "can.tx_interface";
    ctx.blame(key, "mixes the in-process bus (virtual) with network interfaces (can.interface '" +
                       can.interface + "', encoder frames on '" + rx_interface(can) +
                       "', actuator frames on '" + tx_interface(can) +
                       "'); the in-process buses need can.interface virtual, with rx_interface "
                       "and tx_interface empty, virtual, or virtual followed by digits "
                       "(virtual1: a bus per direction)");
  }
}

void check_data_bitrate(const CanParams& can, const ReadContext& ctx) {
  if (can.data_bitrate >= can.bitrate) return;
  if (ctx.has("can.data_bitrate")) {
    ctx.blame("can.data_bitrate",
              schema::out_of_range(IntRange{can.bitrate, 20000000}, can.data_bitrate));
  }
  ctx.blame("can.data_bitrate",
            "the default data_bitrate (" + std::to_string(can.data_bitrate) +
                ") is below bitrate; set data_bitrate to an integer >= bitrate");
}

// A bus must carry one cycle's frames within the cycle, in the worst case of bit stuffing
// (docs/bus.md); the 70 % warning is check_config's and the daemon's. Blames the key that
// names the bus.
void check_bus_load(const ControllerConfig& config, const ReadContext& ctx) {
  for (const BusBudget& b : bus_budgets(config)) {
    if (b.load_worst <= kBusLoadLimit) continue;
    ctx.blame(b.key, describe_bus_load(b, config) +
                         "; more than 100 % cannot be carried: raise can.bitrate or "
                         "can.data_bitrate, use CAN FD with the bit-rate switch (can.fd, "
                         "can.brs), lower loop.rate_hz, or give each direction its own bus "
                         "(can.rx_interface, can.tx_interface)");
  }
}

void check_rx_window(const LoopParams& loop, const ReadContext& ctx) {
  const double period_us = 1.0e6 / loop.rate_hz;
  const Range window = schema::from_below(0.0, period_us);
  if (window.contains(loop.rx_window_us)) return;
  if (ctx.has("loop.rx_window_us")) {
    ctx.blame("loop.rx_window_us", schema::out_of_range(window, loop.rx_window_us));
  }
  ctx.blame("loop.rx_window_us", "the default rx_window_us (" + num(loop.rx_window_us) +
                                     " us) does not fit in the loop period of " + num(period_us) +
                                     " us; set rx_window_us to " + window.describe());
}

// The PLL's deadline comes rx_phase_us after the frame, within the period (the phase error is
// wrapped into half periods: a phase of a period or more is another frame's phase). A cycle
// without the frame by then waits rx_window_us more: phase + window must end before the next
// frame's deadline, or every late frame would push the loop past its next deadline. Only the
// timer clock with clock_sync pll uses the phase; the range check applies always, like
// rx_window_us's, so that a configuration does not become wrong by switching clocks.
void check_rx_phase(const LoopParams& loop, const ReadContext& ctx) {
  const double period_us = 1.0e6 / loop.rate_hz;
  const Range phase = schema::from_below(0.0, period_us);
  if (!phase.contains(loop.rx_phase_us)) {
    if (ctx.has("loop.rx_phase_us")) {
      ctx.blame("loop.rx_phase_us", schema::out_of_range(phase, loop.rx_phase_us));
    }
    ctx.blame("loop.rx_phase_us", "the default rx_phase_us (" + num(loop.rx_phase_us) +
                                      " us) does not fit in the loop period of " + num(period_us) +
                                      " us; set rx_phase_us to " + phase.describe());
  }
  if (loop.clock != LoopParams::Clock::kTimer || loop.clock_sync != LoopParams::ClockSync::kPll) {
    return;
  }
  if (loop.rx_phase_us + loop.rx_window_us < period_us) return;
  const std::string path = ctx.has("loop.rx_phase_us") || !ctx.has("loop.rx_window_us")
                               ? "loop.rx_phase_us"
                               : "loop.rx_window_us";
  ctx.blame(path, "rx_phase_us + rx_window_us = " + num(loop.rx_phase_us + loop.rx_window_us) +
                      " us must be below the loop period of " + num(period_us) +
                      " us (clock: timer, clock_sync: pll): the wait for a late frame would run "
                      "into the next frame's deadline");
}

void check_filters_below_nyquist(const ControllerConfig& config, const ReadContext& ctx) {
  const Range r = below_nyquist(config.loop.rate_hz);
  const auto check = [&](const std::string& path, double f) {
    if (ctx.has(path) && !r.contains(f)) {
      ctx.blame(path, schema::out_of_range(r, f) + " (below Nyquist, loop.rate_hz / 2 = " +
                          num(config.loop.rate_hz / 2.0) + " Hz)");
    }
  };
  check("feedback.lowpass.frequency_hz", config.feedback.lowpass.frequency_hz);
  for (std::size_t i = 0; i < config.feedback.notches.size(); ++i) {
    check("feedback.notches[" + std::to_string(i) + "].frequency_hz",
          config.feedback.notches[i].frequency_hz);
  }
  if (config.learning.model.lowpass) {
    check("learning.model.lowpass.frequency_hz", config.learning.model.lowpass->frequency_hz);
  }
}

void check_force_fits_actuator_field(const ControllerConfig& config, const ReadContext& ctx) {
  // The actuator frame carries the force as signed 32-bit counts (docs/protocol.md); with
  // |counts| <= 2³¹ − 1 the force limit fits either sign of the scale.
  const double scale = std::fabs(config.actuator.newton_per_count);
  const double counts = config.feedback.force_limit / scale;
  if (counts > 2147483647.0) {
    ctx.blame("actuator.newton_per_count",
              "must be nonzero with |newton_per_count| >= feedback.force_limit / 2147483647 = " +
                  num(config.feedback.force_limit / 2147483647.0) +
                  " N so that the force limit fits the 32-bit force field (got " +
                  num(config.actuator.newton_per_count) + ")");
  }
}

void check_travel_fits_position_field(const ControllerConfig& config, const ReadContext& ctx) {
  // The encoder frame carries (position − offset_m) · counts_per_meter as signed 40-bit counts
  // (docs/protocol.md): the whole travel must be representable, or the position saturates
  // inside limits.position. A negative scale swaps the ends; |·| covers both.
  const double offset = config.encoder.offset_m;
  const double reach = std::max(std::fabs(config.limits.position_min - offset),
                                std::fabs(config.limits.position_max - offset));
  const double most = static_cast<double>(kPositionMax) / reach;
  const double scale = std::fabs(config.encoder.counts_per_meter);
  if (scale <= most) return;
  // The offset is to blame when the travel would fit without it.
  const double unshifted =
      static_cast<double>(kPositionMax) /
      std::max(std::fabs(config.limits.position_min), std::fabs(config.limits.position_max));
  const bool offset_to_blame = ctx.has("encoder.offset_m") && scale <= unshifted;
  ctx.blame(offset_to_blame ? "encoder.offset_m" : "encoder.counts_per_meter",
            "|counts_per_meter| must be <= (2^39 - 1) / max(|limits.position - encoder.offset_m|) "
            "= " +
                approx(most) + " so that the travel fits the 40-bit position field (got " +
                num(config.encoder.counts_per_meter) + " with offset_m " + num(offset) + ")");
}

// The warning starts a controlled stop before the limit's category 0 trip: a warning at or
// above the limit could never act, since the trip comes first.
void check_following_error_warning(const SafetyParams& safety, const ReadContext& ctx) {
  if (!(safety.following_error_warning > 0.0)) return;  // 0: no warning stop
  if (safety.following_error_warning < safety.following_error_limit) return;
  ctx.blame("safety.following_error_warning",
            "must be 0 (off) or a finite number in (0, " + num(safety.following_error_limit) +
                ") below safety.following_error_limit, which trips first (got " +
                num(safety.following_error_warning) + ")");
}

void check_learning_names_parameters(const LearningParams& p, const ReadContext& ctx) {
  if (p.enabled && learned_bases(p).empty()) {
    ctx.blame("learning.enabled",
              "is true, but learning.parameters names nothing to learn; list some of: velocity, "
              "acceleration, jerk, snap, or set enabled: false");
  }
}

void check_horizon_samples(const ControllerConfig& config, const ReadContext& ctx) {
  const HorizonCheck check = check_horizon(config.learning.horizon, config.loop.rate_hz);
  if (!check.error.empty()) ctx.blame("learning.horizon", check.error);
}

void complete_publish_rate(ControllerConfig& config, const ReadContext& ctx) {
  LearningParams& p = config.learning;
  if (!ctx.has("learning.publish_hz")) {
    p.publish_hz = std::min(p.publish_hz, config.loop.rate_hz);  // default min(1000, rate_hz)
    return;
  }
  if (p.publish_hz > config.loop.rate_hz) {
    ctx.blame("learning.publish_hz", "must be " +
                                         schema::above_upto(0.0, config.loop.rate_hz).describe() +
                                         " (loop.rate_hz) (got " + num(p.publish_hz) + ")");
  }
}

// Adaptation rates are required for each learned parameter without an adaptation system.
void check_adaptation_given(const LearningParams& p, const ReadContext& ctx) {
  for (std::size_t i : learned_bases(p)) {
    if (has_system(ctx, i)) continue;
    if (!ctx.has("learning.adaptation_rate")) ctx.blame_missing("learning", "adaptation_rate");
    if (ctx.is_mapping("learning.adaptation_rate") && !ctx.has(basis_path("adaptation_rate", i))) {
      ctx.blame_missing("learning.adaptation_rate", std::string(kBasisNames[i]));
    }
  }
}

// Time-scale separation: adaptation must be slow against estimation, ω_F ≤ ratio · ω_T with
// ω_T = 1/T (van Keulen, Kleefstra, Beerens, section III-C; van Keulen et al., section 3.4).
void check_time_scale_separation(const LearningParams& p, const ReadContext& ctx) {
  for (std::size_t i : learned_bases(p)) {
    if (has_system(ctx, i)) continue;
    if (const auto problem = adaptation_rate_problem(p.adaptation_rate[i], p)) {
      const std::string path = ctx.is_mapping("learning.adaptation_rate")
                                   ? basis_path("adaptation_rate", i)
                                   : std::string("learning.adaptation_rate");
      ctx.blame(path, "adaptation rate for " + std::string(kBasisNames[i]) + " " + *problem);
    }
  }
}

// A learned parameter without a system gets A = 0, B = ω_F, C = 1 (van Keulen, Kleefstra,
// Beerens, eq. (17)); each given system must be slow, and its learning loop A − B C Hurwitz.
void complete_adaptation_systems(LearningParams& p, const ReadContext& ctx) {
  if (!p.adaptation_system) return;
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    AdaptationSystem& s = (*p.adaptation_system)[i];
    if (!has_system(ctx, i)) {
      s.A = Eigen::MatrixXd::Zero(1, 1);
      s.B = Eigen::MatrixXd::Constant(1, 1, p.adaptation_rate[i]);
      s.C = Eigen::MatrixXd::Identity(1, 1);
      continue;
    }
    if (const auto problem = adaptation_system_problem(s, p)) {
      const bool of_a = problem->kind == AdaptationSystemProblem::Kind::kFastPole;
      ctx.blame(basis_path("adaptation_system", i) + (of_a ? ".A" : ""), problem->message);
    }
  }
}

// Instruments θ^IV: required for each learned parameter (non-zero: they scale regressors),
// unless its basis row has a default.
void complete_instruments(LearningParams& p, const ReadContext& ctx) {
  for (std::size_t i : learned_bases(p)) {
    if (ctx.has(basis_path("instruments", i))) continue;
    if (kBasisTable[i].instrument != 0.0) {
      p.instruments[i] = kBasisTable[i].instrument;
      continue;
    }
    if (!ctx.has("learning.instruments")) ctx.blame_missing("learning", "instruments");
    ctx.blame_missing("learning.instruments", std::string(kBasisNames[i]));
  }
}

// A basis that is learned or has a non-zero initial θ needs its constant (its signal is 0
// without it: a learned basis would never be excited, a fixed one never act).
void check_basis_constants(const ControllerConfig& config, const ReadContext& ctx) {
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const BasisRow& row = kBasisTable[i];
    if (row.constant == nullptr || config.feedforward.bases.*row.constant > 0.0) continue;
    const bool learned = config.learning.learn[i];
    if (!learned && config.feedforward.theta[i] == 0.0) continue;
    const std::string key(basis_constant_key(row.constant));
    const std::string why = learned ? "learning.parameters names " + std::string(row.name)
                                    : "feedforward.theta." + std::string(row.name) + " is not 0";
    if (!ctx.has("feedforward.bases." + key)) {
      ctx.blame(learned ? "learning.parameters" : "feedforward.theta." + std::string(row.name),
                "basis " + std::string(row.name) + " needs feedforward.bases." + key + " > 0");
    }
    ctx.blame("feedforward.bases." + key,
              "must be > 0: " + why + " (got " + num(config.feedforward.bases.*row.constant) + ")");
  }
}

// Default trust region (docs/configuration.md, "trust region"): centred on the initial θ with
// half-width 10·(|θ^IV| + |θ₀|). θ^IV is the user's guess of the parameter's scale (van Keulen
// et al. use θa^IV = 1.5 m̂), so the region admits parameters ten times larger than that guess
// while still catching a runaway. A parameter with neither scale gets ±1 in its own unit. A
// given [min, max] must contain θ₀.
void complete_trust_region(LearningParams& p, const Theta& theta0, const ReadContext& ctx) {
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const std::string path = basis_path("trust_region", i);
    if (!ctx.has(path)) {
      double half = kBasisTable[i].bound != 0.0
                        ? kBasisTable[i].bound
                        : 10.0 * (std::fabs(p.instruments[i]) + std::fabs(theta0[i]));
      if (!(half > 0.0)) half = 1.0;
      p.theta_min[i] = theta0[i] - half;
      p.theta_max[i] = theta0[i] + half;
    } else if (theta0[i] < p.theta_min[i] || theta0[i] > p.theta_max[i]) {
      ctx.blame(path, "must contain the initial feedforward.theta." + std::string(kBasisNames[i]) +
                          " = " + num(theta0[i]) + " (got [" + num(p.theta_min[i]) + ", " +
                          num(p.theta_max[i]) + "])");
    }
  }
}

void check_lowpass_gain(const LearningParams& p, const ReadContext& ctx) {
  if (!ctx.has("learning.lowpass_gain")) return;
  const std::size_t k = ctx.parameter_order.size();
  if (const auto problem = lowpass_gain_problem(p.lowpass_gain, k)) {
    std::vector<std::string> names;
    for (std::size_t i : ctx.parameter_order) names.emplace_back(kBasisNames[i]);
    ctx.blame("learning.lowpass_gain", "must be an invertible " + std::to_string(k) + "x" +
                                           std::to_string(k) + " matrix over [" + join(names) +
                                           "], but it " + *problem);
  }
}

// Assumption 2 of van Keulen et al.: the feedback must stabilise the rigid-body model.
void check_rigid_body_stable(const ControllerConfig& config, const ReadContext& ctx) {
  const double ts = config.loop.sample_time();
  LoopAnalysis analysis;
  try {
    const FeedbackController controller(config.feedback, ts);
    analysis = analyze_loop(
        controller, rigid_body_plant(config.feedforward.mass, config.feedforward.damping, ts));
  } catch (const std::invalid_argument& e) {
    ctx.blame("feedback", std::string("rejected by the controller with the rigid-body model of "
                                      "feedforward.mass = ") +
                              num(config.feedforward.mass) + " kg: " + e.what());
  }
  if (!analysis.stable) {
    ctx.blame("feedback",
              "must stabilise its own rigid-body model 1/(m s^2 + d s) with m = feedforward.mass "
              "= " +
                  num(config.feedforward.mass) + " kg, d = feedforward.damping = " +
                  num(config.feedforward.damping) + " N s/m at Ts = " + num(ts) +
                  " s (van Keulen et al., Assumption 2), but the closed loop is unstable: "
                  "largest closed-loop pole |z| = " +
                  approx(analysis.max_pole_magnitude) + " >= 1");
  }
}

// The regressors' model loop (learning.model over feedforward and feedback) must be stable
// too (van Keulen et al., Assumption 2); the same RegressorBank the Learner builds decides.
void check_learning_model_stable(const ControllerConfig& config, const ReadContext& ctx) {
  const LearningParams& p = config.learning;
  if (!p.enabled) return;
  FeedbackParams fb = config.feedback;
  if (p.model.pid) fb.pid = *p.model.pid;
  if (p.model.lowpass) fb.lowpass = *p.model.lowpass;
  try {
    const RegressorBank bank(
        resolve_regressor_model(p.model.mass.value_or(config.feedforward.mass),
                                p.model.damping.value_or(config.feedforward.damping), fb,
                                p.model.include_notches),
        p.learn, p.instruments, config.loop.sample_time());
  } catch (const std::invalid_argument& e) {
    ctx.blame(ctx.has("learning.model") ? "learning.model" : "learning", e.what());
  }
}

void run_controller_checks(ControllerConfig& config, const ReadContext& ctx) {
  // Files named by run: are relative to the configuration file's folder, and kept absolute so
  // that the running configuration (`stagectl config`) loads from anywhere.
  const auto resolve = [&](std::string& file) {
    if (file.empty()) return;
    namespace fs = std::filesystem;
    fs::path path(file);
    if (path.is_relative()) path = fs::path(config.source).parent_path() / path;
    std::error_code error;  // no working directory: the path stays as it is
    const fs::path absolute = fs::absolute(path, error);
    file = (error ? path : absolute).lexically_normal().string();
  };
  resolve(config.run_plant);
  resolve(config.run_profile);
  check_rx_window(config.loop, ctx);
  check_rx_phase(config.loop, ctx);
  resolve_pid_form(config.feedback.pid, "feedback.pid", ctx);
  check_filters_below_nyquist(config, ctx);
  check_can_interface(config.can, ctx);
  check_data_bitrate(config.can, ctx);
  check_bus_load(config, ctx);
  check_force_fits_actuator_field(config, ctx);
  check_travel_fits_position_field(config, ctx);
  check_following_error_warning(config.safety, ctx);
  // Where the travel is set, for the travel check of a profile played later.
  config.limits_location = ctx.has("limits.position")
                               ? ctx.where("limits.position")
                               : config.source + " (limits.position: default)";

  LearningParams& p = config.learning;
  if (p.model.pid) resolve_pid_form(*p.model.pid, "learning.model.pid", ctx);
  check_learning_names_parameters(p, ctx);
  check_horizon_samples(config, ctx);
  check_adaptation_given(p, ctx);
  check_time_scale_separation(p, ctx);
  complete_adaptation_systems(p, ctx);
  complete_instruments(p, ctx);
  check_basis_constants(config, ctx);
  complete_trust_region(p, config.feedforward.theta, ctx);
  check_lowpass_gain(p, ctx);
  complete_publish_rate(config, ctx);
  try {
    validate_learning_params(p);
  } catch (const std::invalid_argument& e) {
    ctx.blame("learning", e.what());
  }
  check_rigid_body_stable(config, ctx);
  check_learning_model_stable(config, ctx);
}

void complete_plant_chain(PlantParams& p, const ReadContext& ctx) {
  if (p.masses.empty()) ctx.blame("masses", "must be a non-empty sequence of finite numbers > 0");
  const std::size_t n = p.masses.size();
  const auto links = [&](const char* key, std::vector<double>& values, const Range& range) {
    if (!ctx.has(key)) {
      values.assign(n - 1, 0.0);
      return;
    }
    if (values.size() != n - 1) {
      ctx.blame(key, "must list " + std::to_string(n - 1) +
                         " values (one per neighbour pair of the " + std::to_string(n) +
                         " masses), each " + range.describe() + " (got " +
                         std::to_string(values.size()) + ")");
    }
  };
  if (n > 1 && !ctx.has("springs")) ctx.blame_missing("", "springs");
  links("springs", p.springs, schema::positive());
  links("dampers", p.dampers, schema::nonnegative());
  const IntRange body{0, static_cast<std::int64_t>(n) - 1};
  if (!body.contains(p.force_body)) {
    ctx.blame("force_body", schema::out_of_range(body, p.force_body));
  }
  if (!body.contains(p.measured_body)) {
    ctx.blame("measured_body", schema::out_of_range(body, p.measured_body));
  }
}

void run_plant_checks(PlantParams& p, const ReadContext& ctx) {
  complete_plant_chain(p, ctx);
  try {
    validate_force_ripple(p.force_ripple);
  } catch (const std::invalid_argument& e) {
    ctx.blame("force_ripple", e.what());
  }
  try {
    validate_plant_params(p);
  } catch (const std::invalid_argument& e) {
    ctx.blame("", e.what());
  }
}

void complete_profile_shape(ProfileSpec& p, const ReadContext& ctx) {
  const bool moves = ctx.has("moves");
  const bool random = ctx.has("random");
  if (moves && random)
    ctx.blame("random", "a profile has exactly one of: moves, random (both given)");
  if (!moves && !random)
    ctx.blame("", "a profile needs exactly one of: moves, random (neither given)");
  if (moves && p.moves.empty()) {
    ctx.blame("moves", "must be a non-empty sequence of {to, dwell, bounds} mappings");
  }
  if (!p.random) return;
  RandomProfileSpec& r = *p.random;
  const Range distance = schema::closed(r.min_distance, std::numeric_limits<double>::infinity());
  if (!distance.contains(r.max_distance)) {
    ctx.blame("random.max_distance", schema::out_of_range(distance, r.max_distance));
  }
  if (!ctx.has("random.max_dwell")) r.max_dwell = r.min_dwell;  // default: min_dwell
  const Range dwell = schema::closed(r.min_dwell, std::numeric_limits<double>::infinity());
  if (!dwell.contains(r.max_dwell)) {
    ctx.blame("random.max_dwell", schema::out_of_range(dwell, r.max_dwell));
  }
  // A move of min_distance must fit inside [-limit, limit].
  if (r.limit < r.min_distance / 2.0) {
    const Range lim = schema::closed(r.min_distance / 2.0, std::numeric_limits<double>::infinity());
    ctx.blame("random.limit",
              "must be " + lim.describe() +
                  " (min_distance / 2, so that a move of min_distance fits within ±limit) (got " +
                  num(r.limit) + ")");
  }
}

void run_profile_checks(ProfileSpec& p, const ReadContext& ctx) {
  complete_profile_shape(p, ctx);
}

}  // namespace stagectl::config_rules
