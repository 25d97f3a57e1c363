// YAML → validated typed configuration (docs/configuration.md is the reference).
// Runs once at start-up, never on the real-time thread. Parsing is strict: unknown keys,
// missing keys, wrong types, non-finite or out-of-range values are all errors that name the
// file, line, column and key path and say what is allowed.

#include "stagectl/io/config_loader.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "config_yaml.hpp"
#include "stagectl/control/loop_analysis.hpp"

namespace stagectl {

namespace {

using config_yaml::any;
using config_yaml::approx;
using config_yaml::closed;
using config_yaml::IntRange;
using config_yaml::join;
using config_yaml::Map;
using config_yaml::nonnegative;
using config_yaml::num;
using config_yaml::positive;
using config_yaml::Range;
using config_yaml::Value;

std::vector<std::string> basis_names() {
  return std::vector<std::string>(kBasisNames.begin(), kBasisNames.end());
}

int to_int(std::int64_t x) {
  return static_cast<int>(x);
}

// --- Sections ------------------------------------------------------------------------------

LoopParams parse_loop(const Value& v) {
  const Map m = v.map({"rate_hz", "clock", "priority", "cpu", "rx_window_us", "require_realtime"});
  LoopParams p;
  // 1 MHz is far above anything a CAN bus can carry; it only guards against typos.
  p.rate_hz = m.number_or("rate_hz", Range{0.0, 1.0e6, true, false}, p.rate_hz);
  if (const auto c = m.find("clock")) {
    p.clock = c->choice({"timer", "encoder"}) == 0 ? LoopParams::Clock::kTimer
                                                   : LoopParams::Clock::kEncoder;
  }
  // SCHED_FIFO priorities are 1..99 on Linux; 0 selects SCHED_OTHER.
  p.priority = to_int(m.integer_or("priority", IntRange{0, 99}, p.priority));
  p.cpu = to_int(m.integer_or("cpu", IntRange{-1, 4095}, p.cpu));
  const double period_us = 1.0e6 / p.rate_hz;
  Range window = nonnegative();
  window.hi = period_us;
  window.hi_open = true;
  if (const auto w = m.find("rx_window_us")) {
    p.rx_window_us = w->number(window);
  } else if (!window.contains(p.rx_window_us)) {
    m.fail("the default rx_window_us (" + num(p.rx_window_us) +
           " us) does not fit in the loop period of " + num(period_us) +
           " us; set rx_window_us to " + window.describe());
  }
  p.require_realtime = m.boolean_or("require_realtime", p.require_realtime);
  return p;
}

MotionBounds parse_bounds(const Value& v) {
  const Map m = v.map({"velocity", "acceleration", "jerk", "snap"});
  MotionBounds b;
  b.velocity = m.number("velocity", positive());
  b.acceleration = m.number("acceleration", positive());
  b.jerk = m.number("jerk", positive());
  b.snap = m.number("snap", positive());
  return b;
}

PidParams parse_pid(const Value& v) {
  const Map m = v.map({"kp", "ki", "kd", "wd_hz", "wi_hz"});
  const bool gains = m.has("ki") || m.has("kd");
  const bool freqs = m.has("wd_hz") || m.has("wi_hz");
  const std::string forms =
      "use exactly one of: {kp, ki, kd} (van Keulen et al., eq. (11)) or {kp, wd_hz, wi_hz} "
      "(van Keulen, Kleefstra, Beerens, eq. (2))";
  if (gains && freqs) {
    std::vector<std::string> present;
    for (const auto& k : m.keys()) present.push_back(k);
    m.fail("mixes the gains form (ki, kd) with the frequency form (wd_hz, wi_hz) (keys: " +
           join(present) + "); " + forms);
  }
  if (!gains && !freqs) m.fail("names no form; " + forms);
  PidParams p;
  p.kp = m.number("kp", positive());
  if (gains) {
    p.form = PidParams::Form::kGains;
    p.ki = m.number("ki", nonnegative());
    p.kd = m.number("kd", nonnegative());
  } else {
    p.form = PidParams::Form::kFrequencies;
    // ωd divides: it must be > 0. ωi = 0 removes the integrator.
    p.wd_hz = m.number("wd_hz", positive());
    p.wi_hz = m.number("wi_hz", nonnegative());
  }
  return p;
}

// Filter frequencies must lie below Nyquist: Tustin pre-warping tan(π f Ts) diverges there.
Range below_nyquist(double rate_hz) {
  Range r = positive();
  r.hi = rate_hz / 2.0;
  r.hi_open = true;
  return r;
}

LowpassParams parse_lowpass(const Value& v, double rate_hz) {
  const Map m = v.map({"frequency_hz", "damping"});
  LowpassParams p;
  p.frequency_hz = m.number("frequency_hz", below_nyquist(rate_hz));
  p.damping = m.number_or("damping", positive(), p.damping);
  return p;
}

FeedbackParams parse_feedback(const Value& v, const LoopParams& loop) {
  const Map m = v.map({"pid", "lowpass", "notches", "force_limit"});
  FeedbackParams p;
  p.pid = parse_pid(m.require("pid"));
  if (const auto lp = m.find("lowpass")) p.lowpass = parse_lowpass(*lp, loop.rate_hz);
  if (const auto notches = m.find("notches")) {
    for (const Value& item : notches->sequence("notch mappings")) {
      const Map n = item.map({"frequency_hz", "zero_damping", "pole_damping"});
      NotchParams notch;
      notch.frequency_hz = n.number("frequency_hz", below_nyquist(loop.rate_hz));
      // ζ_z = 0 is a perfect notch; ζ_p must be > 0 or the notch's poles sit on the axis.
      notch.zero_damping = n.number_or("zero_damping", nonnegative(), notch.zero_damping);
      notch.pole_damping = n.number_or("pole_damping", positive(), notch.pole_damping);
      p.notches.push_back(notch);
    }
  }
  p.force_limit = m.number("force_limit", positive());
  return p;
}

FeedforwardParams parse_feedforward(const Value& v) {
  const Map m = v.map({"mass", "damping", "theta", "time_advance_samples"});
  FeedforwardParams p;
  p.mass = m.number("mass", positive());
  p.damping = m.number_or("damping", nonnegative(), p.damping);
  if (const auto t = m.find("theta")) {
    const Map tm = t->map(basis_names());
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      p.theta[i] = tm.number_or(kBasisNames[i], any(), 0.0);
    }
  }
  p.time_advance_samples =
      m.number_or("time_advance_samples", closed(0.0, 10.0), p.time_advance_samples);
  return p;
}

CanParams parse_can(const Value& v) {
  const Map m = v.map({"interface", "fd", "node_id", "bitrate", "data_bitrate"});
  CanParams p;
  if (const auto i = m.find("interface")) {
    p.interface = i->string();
    // Linux interface names hold at most IFNAMSIZ - 1 = 15 characters.
    if (p.interface.empty() || p.interface.size() > 15) {
      i->fail("must be a network interface name of 1 to 15 characters, or 'virtual' (got '" +
              p.interface + "')");
    }
  }
  p.fd = m.boolean_or("fd", p.fd);
  // 0x180 + node_id and 0x200 + node_id must be 11-bit identifiers; CANopen node ids are
  // 0..127 (0x200 + 127 = 0x27F < 0x800).
  p.node_id = to_int(m.integer_or("node_id", IntRange{0, 127}, p.node_id));
  p.bitrate = m.integer_or("bitrate", IntRange{1, 1000000}, p.bitrate);
  // CAN FD data phases run up to 8-12 Mbit/s in practice; 20 Mbit/s guards typos.
  const auto data = m.find("data_bitrate");
  p.data_bitrate = m.integer_or("data_bitrate", IntRange{p.bitrate, 20000000}, p.data_bitrate);
  if (!data && p.data_bitrate < p.bitrate) {
    m.fail("the default data_bitrate (" + std::to_string(p.data_bitrate) +
           ") is below bitrate; set data_bitrate to an integer >= bitrate");
  }
  return p;
}

SafetyParams parse_safety(const Value& v) {
  const Map m = v.map({"encoder_timeout_cycles", "following_error_limit", "auto_clear_s"});
  SafetyParams p;
  p.encoder_timeout_cycles =
      to_int(m.integer_or("encoder_timeout_cycles", IntRange{1, 1000000}, 3));
  p.following_error_limit =
      m.number_or("following_error_limit", positive(), p.following_error_limit);
  p.auto_clear_s = m.number_or("auto_clear_s", nonnegative(), p.auto_clear_s);
  return p;
}

// --- Learning ------------------------------------------------------------------------------

// Default trust region (docs/configuration.md, "trust region"): centred on the initial θ with
// half-width 10·(|θ^IV| + |θ₀|). θ^IV is the user's guess of the parameter's scale (van Keulen
// et al. use θa^IV = 1.5 m̂), so the region admits parameters ten times larger than that guess
// while still catching a runaway. A parameter with neither scale gets ±1 in its own unit.
void default_trust_region(LearningParams& p, const Theta& theta0) {
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    double half = 10.0 * (std::fabs(p.instruments[i]) + std::fabs(theta0[i]));
    if (!(half > 0.0)) half = 1.0;
    p.theta_min[i] = theta0[i] - half;
    p.theta_max[i] = theta0[i] + half;
  }
}

void parse_learning(const Value& v, ControllerConfig& config) {
  const Map m = v.map({"enabled",
                       "parameters",
                       "estimator",
                       "horizon",
                       "adaptation_rate",
                       "instruments",
                       "time_scale_ratio",
                       "trust_region",
                       "lowpass_gain",
                       "model",
                       "adaptation_system",
                       "collinearity_tolerance",
                       "divergence_factor",
                       "significance",
                       "estimate_limit",
                       "unexcited_ratio",
                       "divergence_blocks",
                       "divergence_explained",
                       "divergence_block_s",
                       "publish_hz",
                       "thread"});
  LearningParams& p = config.learning;
  const double ts = config.loop.sample_time();
  p.enabled = m.boolean_or("enabled", p.enabled);

  // Parameters, in the order written (the order of lowpass_gain's rows and columns).
  std::vector<std::size_t> order;
  if (const auto params = m.find("parameters")) {
    const std::vector<Value> items = params->sequence("parameter names");
    for (std::size_t k = 0; k < items.size(); ++k) {
      const std::size_t i =
          items[k].choice({kBasisNames[0], kBasisNames[1], kBasisNames[2], kBasisNames[3]});
      for (std::size_t j = 0; j < k; ++j) {
        if (order[j] == i) {
          items[k].fail("duplicate parameter '" + std::string(kBasisNames[i]) + "' (already at " +
                        params->path() + "[" + std::to_string(j) +
                        "]); each of velocity, acceleration, jerk, snap may appear once");
        }
      }
      order.push_back(i);
      p.learn[i] = true;
    }
  }
  if (p.enabled && order.empty()) {
    const auto en = m.find("enabled");
    en->fail(
        "is true, but learning.parameters names nothing to learn; list some of: velocity, "
        "acceleration, jerk, snap, or set enabled: false");
  }
  std::vector<std::string> learned_names;
  for (std::size_t i : order) learned_names.emplace_back(kBasisNames[i]);
  const std::string learned_text = order.empty() ? "none" : join(learned_names);

  if (const auto e = m.find("estimator")) {
    p.estimator =
        e->choice({"window", "lowpass"}) == 0 ? EstimatorKind::kWindow : EstimatorKind::kLowpass;
  }
  // The window holds T / Ts samples; fewer than two cannot form a least-squares estimate.
  Range horizon_range = positive();
  horizon_range.lo = 2.0 * ts;
  horizon_range.lo_open = false;
  if (const auto h = m.find("horizon")) {
    if (h->number(positive()) < 2.0 * ts) {
      h->fail("must be " + horizon_range.describe() + " (two samples at " +
              num(config.loop.rate_hz) + " Hz) (got " + num(h->number(positive())) + ")");
    }
    p.horizon = h->number(positive());
  }
  p.time_scale_ratio =
      m.number_or("time_scale_ratio", Range{0.0, 1.0, true, false}, p.time_scale_ratio);

  // Time-scale separation: adaptation must be slow against estimation, ω_F ≤ ratio · ω_T with
  // ω_T = 1/T (van Keulen, Kleefstra, Beerens, section III-C; van Keulen et al., section 3.4).
  const double omega_t = 1.0 / p.horizon;
  const double limit = p.time_scale_ratio * omega_t;
  const std::string separation = "omega_T = 1/horizon = " + approx(omega_t) +
                                 " rad/s and time_scale_ratio = " + num(p.time_scale_ratio) +
                                 " allow at most ratio * omega_T = " + approx(limit) + " rad/s";

  // General adaptation systems (van Keulen et al., eqs. (33)-(35)) replace the integrator of
  // their parameter; a learned parameter without one gets A = 0, B = ω_F, C = 1 (van Keulen,
  // Kleefstra, Beerens, eq. (17)). Sign convention (docs/learning.md): ẋ = A x − B θ̃,
  // θ = θ₀ + C x.
  std::array<bool, kBasisCount> has_system{};
  std::array<AdaptationSystem, kBasisCount> systems;
  const auto sys = m.find("adaptation_system");
  if (sys) {
    const Map sm = sys->map(basis_names());
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      const auto entry = sm.find(kBasisNames[i]);
      if (!entry) continue;
      if (!p.learn[i]) {
        entry->fail("'" + std::string(kBasisNames[i]) +
                    "' is not a learned parameter (learned: " + learned_text + ")");
      }
      const Map em = entry->map({"A", "B", "C"});
      const Value a = em.require("A");
      const auto rows = a.sequence("rows of the n x n matrix A");
      const auto n = static_cast<Eigen::Index>(rows.size());
      if (n == 0) a.fail("must be a non-empty n x n list of lists of finite numbers");
      AdaptationSystem& s = systems[i];
      s.A = a.matrix(n, n);
      s.B = em.require("B").matrix(n, 1);  // θ̃ is scalar: B is n×1
      s.C = em.require("C").matrix(1, n);  // θ is scalar: C is 1×n
      const Eigen::VectorXcd poles = Eigen::EigenSolver<Eigen::MatrixXd>(s.A, false).eigenvalues();
      const double fastest = poles.cwiseAbs().maxCoeff();
      if (fastest > limit) {
        a.fail(
            "violates time-scale separation: its fastest pole has |lambda| = " + approx(fastest) +
            " rad/s, but " + separation + "; adaptation must be slower than estimation");
      }
      // With the estimator quasi-static (θ̃ ≈ θ − θ*), the learning loop is ẋ = (A − B C) x.
      const Eigen::VectorXcd loop =
          Eigen::EigenSolver<Eigen::MatrixXd>(s.A - s.B * s.C, false).eigenvalues();
      const double re = loop.real().maxCoeff();
      if (!(re < 0.0)) {
        entry->fail(
            "the learning loop A - B C must be Hurwitz (every eigenvalue with real part "
            "< 0) or theta does not converge, but it has an eigenvalue with real part " +
            approx(re));
      }
      has_system[i] = true;
    }
  }

  // Adaptation rates ω_F [rad/s]: one number for every parameter, or a map per parameter;
  // required for each learned parameter without an adaptation system.
  bool rate_needed = false;
  for (std::size_t i : order) rate_needed = rate_needed || !has_system[i];
  const auto rate = m.find("adaptation_rate");
  if (rate) {
    if (rate->node().IsMap()) {
      const Map rm = rate->map(basis_names());
      for (std::size_t i = 0; i < kBasisCount; ++i) {
        if (p.learn[i] && !has_system[i]) {
          p.adaptation_rate[i] = rm.number(kBasisNames[i], positive());
        } else {
          p.adaptation_rate[i] = rm.number_or(kBasisNames[i], positive(), 0.0);
        }
      }
    } else {
      if (rate->node().IsSequence()) {
        rate->fail("must be " + positive().describe() +
                   " or a mapping per parameter with keys: velocity, acceleration, jerk, snap "
                   "(got a sequence)");
      }
      p.adaptation_rate.fill(rate->number(positive()));
    }
  } else if (rate_needed) {
    m.require("adaptation_rate");  // reports the missing key
  }
  for (std::size_t i : order) {
    if (has_system[i] || p.adaptation_rate[i] <= limit) continue;
    Value where = *rate;
    if (rate->node().IsMap()) where = *rate->map(basis_names()).find(kBasisNames[i]);
    where.fail("adaptation rate for " + std::string(kBasisNames[i]) +
               " violates time-scale separation: omega_F = " + num(p.adaptation_rate[i]) +
               " rad/s, but " + separation +
               "; adaptation must be slower than estimation (lower adaptation_rate, "
               "shorten horizon or raise time_scale_ratio)");
  }
  if (sys) {
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      if (has_system[i]) continue;
      systems[i].A = Eigen::MatrixXd::Zero(1, 1);
      systems[i].B = Eigen::MatrixXd::Constant(1, 1, p.adaptation_rate[i]);
      systems[i].C = Eigen::MatrixXd::Identity(1, 1);
    }
    p.adaptation_system = systems;
  }

  // Instruments θ^IV: required for each learned parameter, non-zero (they scale regressors).
  Range iv = any();
  iv.nonzero = true;
  if (const auto inst = m.find("instruments")) {
    const Map im = inst->map(basis_names());
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      if (p.learn[i]) {
        p.instruments[i] = im.number(kBasisNames[i], iv);
      } else {
        p.instruments[i] = im.number_or(kBasisNames[i], iv, 0.0);
      }
    }
  } else if (!order.empty()) {
    m.require("instruments");
  }

  // Trust region: defaults first, then the user's per-parameter [min, max].
  default_trust_region(p, config.feedforward.theta);
  if (const auto tr = m.find("trust_region")) {
    const Map tm = tr->map(basis_names());
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      const auto entry = tm.find(kBasisNames[i]);
      if (!entry) continue;
      const std::vector<double> bounds = entry->numbers(any());
      if (bounds.size() != 2) {
        entry->fail("must be [min, max], two finite numbers with min < max (got " +
                    std::to_string(bounds.size()) + " numbers)");
      }
      if (!(bounds[0] < bounds[1])) {
        entry->fail("must be [min, max] with min < max (got [" + num(bounds[0]) + ", " +
                    num(bounds[1]) + "])");
      }
      const double theta0 = config.feedforward.theta[i];
      if (theta0 < bounds[0] || theta0 > bounds[1]) {
        entry->fail("must contain the initial feedforward.theta." + std::string(kBasisNames[i]) +
                    " = " + num(theta0) + " (got [" + num(bounds[0]) + ", " + num(bounds[1]) +
                    "])");
      }
      p.theta_min[i] = bounds[0];
      p.theta_max[i] = bounds[1];
    }
  }

  // Low-pass estimator gain C: k×k over the learned parameters, rows and columns in the order
  // of `parameters`; stored row-major in basis order (velocity, acceleration, jerk, snap).
  if (const auto gain = m.find("lowpass_gain")) {
    const auto k = static_cast<Eigen::Index>(order.size());
    if (k == 0) gain->fail("needs learned parameters (learning.parameters is empty)");
    const Eigen::MatrixXd c = gain->matrix(k, k);
    const Eigen::JacobiSVD<Eigen::MatrixXd> svd(c);
    const Eigen::VectorXd s = svd.singularValues();
    const double smax = s(0);
    const double smin = s(k - 1);
    // Inverting C with a condition number beyond 1e12 loses all but ~4 significant digits of
    // the estimate in double precision; treat that as singular.
    if (!(smax > 0.0) || smin <= 1e-12 * smax) {
      gain->fail("must be an invertible " + std::to_string(k) + "x" + std::to_string(k) +
                 " matrix over [" + learned_text + "], but it is singular (singular values from " +
                 approx(smax) + " down to " + approx(smin) + "); the lowpass estimator inverts C");
    }
    // Basis-order positions of the learned parameters.
    std::vector<std::size_t> sorted = order;
    std::sort(sorted.begin(), sorted.end());
    std::vector<Eigen::Index> pos(order.size());
    for (std::size_t a = 0; a < order.size(); ++a) {
      pos[a] = static_cast<Eigen::Index>(std::find(sorted.begin(), sorted.end(), order[a]) -
                                         sorted.begin());
    }
    Eigen::MatrixXd basis_c(k, k);
    for (Eigen::Index r = 0; r < k; ++r) {
      for (Eigen::Index col = 0; col < k; ++col) {
        basis_c(pos[static_cast<std::size_t>(r)], pos[static_cast<std::size_t>(col)]) = c(r, col);
      }
    }
    p.lowpass_gain.clear();
    for (Eigen::Index r = 0; r < k; ++r) {
      for (Eigen::Index col = 0; col < k; ++col) p.lowpass_gain.push_back(basis_c(r, col));
    }
  }

  if (const auto model = m.find("model")) {
    const Map mm = model->map({"mass", "damping", "pid", "lowpass", "include_notches"});
    if (const auto x = mm.find("mass")) p.model.mass = x->number(positive());
    if (const auto x = mm.find("damping")) p.model.damping = x->number(nonnegative());
    if (const auto x = mm.find("pid")) p.model.pid = parse_pid(*x);
    if (const auto x = mm.find("lowpass")) p.model.lowpass = parse_lowpass(*x, config.loop.rate_hz);
    p.model.include_notches = mm.boolean_or("include_notches", p.model.include_notches);
  }

  p.collinearity_tolerance = m.number_or(
      "collinearity_tolerance", config_yaml::above_below(0.0, 1.0), p.collinearity_tolerance);
  // A factor ≤ 1 would freeze on any noise-level growth of the error.
  p.divergence_factor =
      m.number_or("divergence_factor", Range{1.0, 1e300, true, false}, p.divergence_factor);
  // Gates and watchdog of docs/learning.md ("Gating", "Watchdog"); defaults in learner.hpp.
  p.significance = m.number_or("significance", config_yaml::nonnegative(), p.significance);
  p.estimate_limit = m.number_or("estimate_limit", positive(), p.estimate_limit);
  p.unexcited_ratio =
      m.number_or("unexcited_ratio", config_yaml::above_below(0.0, 1.0), p.unexcited_ratio);
  p.divergence_blocks =
      to_int(m.integer_or("divergence_blocks", IntRange{1, 1000}, p.divergence_blocks));
  p.divergence_explained = m.number_or("divergence_explained", config_yaml::above_below(0.0, 1.0),
                                       p.divergence_explained);
  p.divergence_block_s = m.number_or("divergence_block_s", positive(), p.divergence_block_s);
  Range publish = positive();
  publish.hi = config.loop.rate_hz;
  if (const auto ph = m.find("publish_hz")) {
    const double x = ph->number(positive());
    if (x > config.loop.rate_hz) {
      ph->fail("must be " + publish.describe() + " (loop.rate_hz) (got " + num(x) + ")");
    }
    p.publish_hz = x;
  } else {
    p.publish_hz = std::min(p.publish_hz, config.loop.rate_hz);
  }

  if (const auto th = m.find("thread")) {
    const Map tm = th->map({"priority", "ring_capacity"});
    config.learning_thread.priority =
        to_int(tm.integer_or("priority", IntRange{0, 99}, config.learning_thread.priority));
    // At least a few samples; at most 2^24 entries (hundreds of MiB would be a typo).
    config.learning_thread.ring_capacity = to_int(tm.integer_or(
        "ring_capacity", IntRange{16, 1 << 24}, config.learning_thread.ring_capacity));
  }
}

// Assumption 2 of van Keulen et al.: the feedback must stabilise the rigid-body model.
void check_rigid_body_stable(const ControllerConfig& config, const Value& feedback) {
  const double ts = config.loop.sample_time();
  LoopAnalysis analysis;
  try {
    const FeedbackController controller(config.feedback, ts);
    analysis = analyze_loop(
        controller, rigid_body_plant(config.feedforward.mass, config.feedforward.damping, ts));
  } catch (const std::invalid_argument& e) {
    feedback.fail(std::string("rejected by the controller: ") + e.what());
  }
  if (!analysis.stable) {
    feedback.fail(
        "must stabilise its own rigid-body model 1/(m s^2 + d s) with m = feedforward.mass = " +
        num(config.feedforward.mass) + " kg, d = feedforward.damping = " +
        num(config.feedforward.damping) + " N s/m at Ts = " + num(ts) +
        " s (van Keulen et al., Assumption 2), but the closed loop is unstable: largest "
        "closed-loop pole |z| = " +
        approx(analysis.max_pole_magnitude) + " >= 1");
  }
}

ControllerConfig parse_controller_document(const std::string& text, const std::string& source) {
  const YAML::Node doc = config_yaml::parse_document(text, source);
  const Value root(&source, doc, "");
  const Map m = root.map({"loop", "trajectory", "feedback", "feedforward", "learning", "can",
                          "encoder", "actuator", "safety", "limits", "run"});
  ControllerConfig config;
  config.source = source;
  if (const auto v = m.find("run")) {
    // Files the daemon plays when the command line names none; relative to this file.
    const Map rm = v->map({"plant", "profile"});
    const auto resolve = [&source](const std::string& file) {
      if (file.empty() || file.front() == '/') return file;
      const auto slash = source.find_last_of('/');
      return slash == std::string::npos ? file : source.substr(0, slash + 1) + file;
    };
    if (const auto f = rm.find("plant")) config.run_plant = resolve(f->string());
    if (const auto f = rm.find("profile")) config.run_profile = resolve(f->string());
  }
  // The loop first: the sample rate bounds filter frequencies, horizon and publish rate.
  if (const auto v = m.find("loop")) config.loop = parse_loop(*v);
  config.trajectory = parse_bounds(m.require("trajectory"));
  const Value feedback = m.require("feedback");
  config.feedback = parse_feedback(feedback, config.loop);
  config.feedback_location = config_yaml::location(source, feedback.mark());
  config.feedforward = parse_feedforward(m.require("feedforward"));
  if (const auto v = m.find("can")) config.can = parse_can(*v);
  if (const auto v = m.find("encoder")) {
    config.encoder.counts_per_meter =
        v->map({"counts_per_meter"})
            .number_or("counts_per_meter", positive(), config.encoder.counts_per_meter);
  }
  if (const auto v = m.find("actuator")) {
    const Map am = v->map({"newton_per_count"});
    config.actuator.newton_per_count =
        am.number_or("newton_per_count", positive(), config.actuator.newton_per_count);
    // The actuator frame carries the force as signed 32-bit counts (docs/protocol.md).
    const double counts = config.feedback.force_limit / config.actuator.newton_per_count;
    if (counts > 2147483647.0) {
      (am.find("newton_per_count") ? *am.find("newton_per_count") : v.value())
          .fail("must be >= feedback.force_limit / 2147483647 = " +
                num(config.feedback.force_limit / 2147483647.0) +
                " N so that the force limit fits the 32-bit force field (got " +
                num(config.actuator.newton_per_count) + ")");
    }
  }
  if (const auto v = m.find("safety")) config.safety = parse_safety(*v);
  if (const auto v = m.find("limits")) {
    const Map lm = v->map({"position"});
    if (const auto pos = lm.find("position")) {
      const std::vector<double> bounds = pos->numbers(any());
      if (bounds.size() != 2 || !(bounds[0] < bounds[1])) {
        pos->fail("must be [min, max], two finite numbers in metres with min < max");
      }
      config.limits.position_min = bounds[0];
      config.limits.position_max = bounds[1];
    }
  }

  const auto learning = m.find("learning");
  if (learning) parse_learning(*learning, config);
  try {
    validate_learning_params(config.learning);
  } catch (const std::invalid_argument& e) {
    const Value where = learning ? *learning : root;
    config_yaml::fail_at(source, where.mark(), "learning", e.what());
  }

  check_rigid_body_stable(config, feedback);
  return config;
}

// --- Plant ---------------------------------------------------------------------------------

PlantParams parse_plant_document(const std::string& text, const std::string& source) {
  const YAML::Node doc = config_yaml::parse_document(text, source);
  const Value root(&source, doc, "");
  const Map m =
      root.map({"masses", "springs", "dampers", "force_body", "measured_body", "viscous_friction",
                "coulomb_friction", "coulomb_velocity", "force_ripple", "mass_drift_per_s",
                "delay_samples", "noise_rms", "quantization", "seed", "substeps"});
  PlantParams p;
  const Value masses = m.require("masses");
  p.masses = masses.numbers(positive());
  if (p.masses.empty()) masses.fail("must be a non-empty sequence of finite numbers > 0");
  const std::size_t n = p.masses.size();
  const std::string links = std::to_string(n - 1);
  auto link_list = [&](const char* key, const Range& range, bool required) {
    std::vector<double> values;
    const auto v = m.find(key);
    if (!v) {
      if (required && n > 1) m.require(key);
      return std::vector<double>(n - 1, 0.0);
    }
    values = v->numbers(range);
    if (values.size() != n - 1) {
      v->fail("must list " + links + " values (one per neighbour pair of the " + std::to_string(n) +
              " masses), each " + range.describe() + " (got " + std::to_string(values.size()) +
              ")");
    }
    return values;
  };
  p.springs = link_list("springs", positive(), true);
  p.dampers = link_list("dampers", nonnegative(), false);
  const IntRange body{0, static_cast<std::int64_t>(n) - 1};
  p.force_body = to_int(m.integer_or("force_body", body, p.force_body));
  p.measured_body = to_int(m.integer_or("measured_body", body, p.measured_body));
  p.viscous_friction = m.number_or("viscous_friction", nonnegative(), p.viscous_friction);
  p.coulomb_friction = m.number_or("coulomb_friction", nonnegative(), p.coulomb_friction);
  p.coulomb_velocity = m.number_or("coulomb_velocity", positive(), p.coulomb_velocity);
  if (const auto r = m.find("force_ripple")) {
    const Map rm = r->map({"amplitude", "period"});
    // |a| < 1 keeps the force constant 1 + a sin(…) positive: the actuator never reverses.
    p.force_ripple.amplitude =
        rm.number_or("amplitude", config_yaml::above_below(-1.0, 1.0), p.force_ripple.amplitude);
    p.force_ripple.period = rm.number_or("period", positive(), p.force_ripple.period);
  }
  // Relative change per second; below -1 the masses would vanish within a second.
  p.mass_drift_per_s =
      m.number_or("mass_drift_per_s", config_yaml::above_below(-1.0, 1.0), p.mass_drift_per_s);
  // 1000 samples (0.1 s at 10 kHz) is far beyond any drive; it bounds the delay line.
  p.delay_samples = m.number_or("delay_samples", closed(0.0, 1000.0), p.delay_samples);
  p.noise_rms = m.number_or("noise_rms", nonnegative(), p.noise_rms);
  p.quantization = m.number_or("quantization", nonnegative(), p.quantization);
  if (const auto s = m.find("seed")) p.seed = s->unsigned_integer();
  p.substeps = to_int(m.integer_or("substeps", IntRange{0, 100000}, p.substeps));
  return p;
}

// --- Profile -------------------------------------------------------------------------------

ProfileSpec parse_profile_document(const std::string& text, const std::string& source) {
  const YAML::Node doc = config_yaml::parse_document(text, source);
  const Value root(&source, doc, "");
  const Map m = root.map({"moves", "random", "repeat", "start_position", "initial_dwell"});
  ProfileSpec p;
  const auto moves = m.find("moves");
  const auto random = m.find("random");
  if (moves && random) {
    config_yaml::fail_at(source, random->node().Mark(), "random",
                         "a profile has exactly one of: moves, random (both given)");
  }
  if (!moves && !random) {
    m.fail("a profile needs exactly one of: moves, random (neither given)");
  }
  if (moves) {
    const auto items = moves->sequence("move mappings {to, dwell, bounds}");
    if (items.empty()) moves->fail("must be a non-empty sequence of {to, dwell, bounds} mappings");
    for (const Value& item : items) {
      const Map mm = item.map({"to", "dwell", "bounds"});
      MoveCommand cmd;
      cmd.target = mm.number("to", any());
      cmd.dwell = mm.number_or("dwell", nonnegative(), 0.0);
      if (const auto b = mm.find("bounds")) cmd.bounds = parse_bounds(*b);
      p.moves.push_back(cmd);
    }
  } else {
    const Map rm = random->map(
        {"count", "min_distance", "max_distance", "min_dwell", "max_dwell", "seed", "limit"});
    RandomProfileSpec r;
    r.count = to_int(rm.require("count").integer(IntRange{1, 10000000}));
    r.min_distance = rm.number("min_distance", positive());
    Range at_least = nonnegative();
    at_least.lo = r.min_distance;
    r.max_distance = rm.number("max_distance", at_least);
    r.min_dwell = rm.number_or("min_dwell", nonnegative(), 0.0);
    Range dwell = nonnegative();
    dwell.lo = r.min_dwell;
    r.max_dwell = rm.number_or("max_dwell", dwell, r.min_dwell);
    if (const auto s = rm.find("seed")) r.seed = s->unsigned_integer();
    // A move of min_distance must fit inside [-limit, limit].
    Range lim = positive();
    lim.lo = std::max(0.0, r.min_distance / 2.0);
    lim.lo_open = false;
    const Value limit = rm.require("limit");
    r.limit = limit.number(positive());
    if (r.limit < r.min_distance / 2.0) {
      limit.fail("must be " + lim.describe() +
                 " (min_distance / 2, so that a move of min_distance fits within ±limit) (got " +
                 num(r.limit) + ")");
    }
    p.random = r;
  }
  p.repeat = to_int(m.integer_or("repeat", IntRange{1, 1000000}, 1));
  p.start_position = m.number_or("start_position", any(), 0.0);
  p.initial_dwell = m.number_or("initial_dwell", nonnegative(), 0.0);
  return p;
}

}  // namespace

// --- Public API ------------------------------------------------------------------------------

ControllerConfig parse_controller_config(const std::string& yaml_text,
                                         const std::string& source_name) {
  return parse_controller_document(yaml_text, source_name);
}

ControllerConfig load_controller_config(const std::string& path) {
  return parse_controller_document(config_yaml::read_file(path), path);
}

PlantParams parse_plant_config(const std::string& yaml_text, const std::string& source_name) {
  return parse_plant_document(yaml_text, source_name);
}

PlantParams load_plant_config(const std::string& path) {
  return parse_plant_document(config_yaml::read_file(path), path);
}

ProfileSpec parse_profile(const std::string& yaml_text, const std::string& source_name) {
  return parse_profile_document(yaml_text, source_name);
}

ProfileSpec load_profile(const std::string& path) {
  return parse_profile_document(config_yaml::read_file(path), path);
}

void check_loop_stable(const ControllerConfig& config, const PlantParams& plant,
                       const std::string& plant_source) {
  const double ts = config.loop.sample_time();
  const std::string where = config.feedback_location.empty()
                                ? (config.source.empty() ? "<config>" : config.source)
                                : config.feedback_location;
  LoopAnalysis analysis;
  try {
    const FeedbackController controller(config.feedback, ts);
    const ChainPlant model(plant, ts);
    // The exact sampled model of the fractional actuator delay, not a rounded one.
    analysis = analyze_loop(controller, model.delayed_discrete_state_space(), 0);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(where + ": feedback: cannot analyse the loop with plant " + plant_source +
                      ": " + e.what());
  }
  if (!analysis.stable) {
    throw ConfigError(where + ": feedback: must stabilise the plant of " + plant_source +
                      " (with " + approx(plant.delay_samples) +
                      " samples of actuator delay), but the sampled closed loop is unstable: "
                      "largest closed-loop pole |z| = " +
                      approx(analysis.max_pole_magnitude) + " >= 1");
  }
}

}  // namespace stagectl
