// YAML → validated typed configuration (docs/configuration.md is the reference).
// Runs once at start-up, never on the real-time thread. Reading follows the parameter
// descriptions (visit_fields in the *_schema.hpp headers): unknown, duplicate and missing
// keys, wrong types, non-finite or out-of-range values are errors that name the file, line,
// column and key path and say what is allowed. The rules between keys are the named checks
// of config_rules.cpp, run after reading and blaming the key they concern.

#include "stagectl/io/config_loader.hpp"

#include <algorithm>
#include <string>
#include <vector>

#include "config_reader.hpp"
#include "config_rules.hpp"
#include "config_yaml.hpp"
#include "stagectl/config/config_schema.hpp"
#include "stagectl/control/loop_analysis.hpp"
#include "stagectl/plant/plant_schema.hpp"

namespace stagectl {

namespace config_yaml {

// --- Hand-read shapes ------------------------------------------------------------------------

namespace {

void read_parameter_list(const Value& v, LearningParams& p, ReadContext& ctx) {
  const std::vector<Value> items = v.sequence("parameter names");
  for (std::size_t k = 0; k < items.size(); ++k) {
    const std::size_t i = items[k].choice(Reader::basis_keys());
    for (std::size_t j = 0; j < k; ++j) {
      if (ctx.parameter_order[j] == i) {
        items[k].fail("duplicate parameter '" + std::string(kBasisNames[i]) + "' (already at " +
                      v.path() + "[" + std::to_string(j) + "]); each basis may appear once");
      }
    }
    ctx.parameter_order.push_back(i);
    p.learn[i] = true;
  }
}

void read_rate_or_map(const Value& v, LearningParams& p, ReadContext& ctx) {
  if (v.node().IsMap()) {
    const Map m = v.map(Reader::basis_keys());
    ctx.allowed[v.path()] = join(Reader::basis_keys());
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      if (const auto e = m.find(kBasisNames[i])) {
        ctx.marks[e->path()] = e->mark();
        p.adaptation_rate[i] = e->number(positive());
      }
    }
    return;
  }
  if (v.node().IsSequence()) {
    v.fail("must be " + positive().describe() + " or a mapping per parameter with keys: " +
           join(Reader::basis_keys()) + " (got a sequence)");
  }
  p.adaptation_rate.fill(v.number(positive()));
}

// General adaptation systems (van Keulen et al., eqs. (33)-(35)) replace the integrator of
// their parameter. Sign convention (docs/learning.md): ẋ = A x − B θ̃, θ = θ₀ + C x.
void read_adaptation_systems(const Value& v, LearningParams& p, ReadContext& ctx) {
  const Map sm = v.map(Reader::basis_keys());
  ctx.allowed[v.path()] = join(Reader::basis_keys());
  std::array<AdaptationSystem, kBasisCount> systems;
  std::vector<std::string> learned;
  for (std::size_t i : ctx.parameter_order) learned.emplace_back(kBasisNames[i]);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const auto entry = sm.find(kBasisNames[i]);
    if (!entry) continue;
    ctx.marks[entry->path()] = entry->mark();
    if (!p.learn[i]) {
      entry->fail("'" + std::string(kBasisNames[i]) + "' is not a learned parameter (learned: " +
                  (learned.empty() ? std::string("none") : join(learned)) + ")");
    }
    const Map em = entry->map({"A", "B", "C"});
    const Value a = em.require("A");
    ctx.marks[a.path()] = a.mark();
    const auto n = static_cast<Eigen::Index>(a.sequence("rows of the n x n matrix A").size());
    if (n == 0) a.fail("must be a non-empty n x n list of lists of finite numbers");
    AdaptationSystem& s = systems[i];
    s.A = a.matrix(n, n);
    s.B = em.require("B").matrix(n, 1);  // θ̃ is scalar: B is n×1
    s.C = em.require("C").matrix(1, n);  // θ is scalar: C is 1×n
  }
  p.adaptation_system = systems;  // the parameters without a system: integrators_for_the_rest
}

void read_trust_region(const Value& v, LearningParams& p, ReadContext& ctx) {
  const Map tm = v.map(Reader::basis_keys());
  ctx.allowed[v.path()] = join(Reader::basis_keys());
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const auto entry = tm.find(kBasisNames[i]);
    if (!entry) continue;
    ctx.marks[entry->path()] = entry->mark();
    const std::vector<double> bounds = entry->numbers(any());
    if (bounds.size() != 2) {
      entry->fail("must be [min, max], two finite numbers with min < max (got " +
                  std::to_string(bounds.size()) + " numbers)");
    }
    if (!(bounds[0] < bounds[1])) {
      entry->fail("must be [min, max] with min < max (got [" + num(bounds[0]) + ", " +
                  num(bounds[1]) + "])");
    }
    p.theta_min[i] = bounds[0];
    p.theta_max[i] = bounds[1];
  }
}

// Low-pass estimator gain C: k×k over the learned parameters, rows and columns in the order
// of `parameters`; stored row-major in basis order (the basis table's).
void read_gain_matrix(const Value& v, LearningParams& p, ReadContext& ctx) {
  const std::vector<std::size_t>& order = ctx.parameter_order;
  const auto k = static_cast<Eigen::Index>(order.size());
  if (k == 0) v.fail("needs learned parameters (learning.parameters is empty)");
  const Eigen::MatrixXd c = v.matrix(k, k);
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

}  // namespace

void read_custom(const Value& v, LearningParams& p, schema::Custom kind, ReadContext& ctx) {
  switch (kind) {
    case schema::Custom::kParameterList:
      return read_parameter_list(v, p, ctx);
    case schema::Custom::kRateOrMap:
      return read_rate_or_map(v, p, ctx);
    case schema::Custom::kAdaptationSystems:
      return read_adaptation_systems(v, p, ctx);
    case schema::Custom::kTrustRegion:
      return read_trust_region(v, p, ctx);
    case schema::Custom::kGainMatrix:
      return read_gain_matrix(v, p, ctx);
    case schema::Custom::kInterval:
      break;
  }
  v.fail("internal: no reader for this key");
}

namespace {

// Every Custom::kInterval key ([min, max] in metres): two finite numbers with min < max.
void read_interval(const Value& v, schema::Custom kind, double& min, double& max) {
  if (kind != schema::Custom::kInterval) v.fail("internal: no reader for this key");
  const std::vector<double> bounds = v.numbers(any());
  if (bounds.size() != 2 || !(bounds[0] < bounds[1])) {
    v.fail("must be [min, max], two finite numbers in metres with min < max");
  }
  min = bounds[0];
  max = bounds[1];
}

}  // namespace

void read_custom(const Value& v, LimitsParams& p, schema::Custom kind, ReadContext&) {
  read_interval(v, kind, p.position_min, p.position_max);  // limits.position
}

void read_custom(const Value& v, PlantParams& p, schema::Custom kind, ReadContext&) {
  read_interval(v, kind, p.travel_min, p.travel_max);  // travel
}

namespace {

YAML::Mark nearest_mark(const ReadContext& ctx, const std::string& path) {
  std::string at = path;
  while (!ctx.has(at) && !at.empty()) {
    const auto cut = at.find_last_of(".[");
    at = cut == std::string::npos ? std::string() : at.substr(0, cut);
  }
  const auto it = ctx.marks.find(at);
  return it == ctx.marks.end() ? YAML::Mark::null_mark() : it->second;
}

}  // namespace

void ReadContext::blame(const std::string& path, const std::string& message) const {
  fail_at(*file, nearest_mark(*this, path), path, message);
}

std::string ReadContext::where(const std::string& path) const {
  return location(*file, nearest_mark(*this, path));
}

void ReadContext::blame_missing(const std::string& parent, const std::string& key) const {
  const auto it = allowed.find(parent);
  blame(parent.empty() ? key : parent + "." + key,
        "missing required key '" + key +
            "'; allowed keys: " + (it == allowed.end() ? std::string("?") : it->second));
}

}  // namespace config_yaml

namespace {

using config_yaml::ReadContext;
using config_yaml::Value;

template <class S>
S read_document(const std::string& text, const std::string& source, S value, ReadContext& ctx) {
  const YAML::Node doc = config_yaml::parse_document(text, source);
  ctx.file = &source;
  config_yaml::read_section(Value(&source, doc, ""), value, ctx);
  return value;
}

ControllerConfig parse_controller_document(const std::string& text, const std::string& source,
                                           ReadContext& ctx) {
  ControllerConfig config;
  config.source = source;
  config = read_document(text, source, config, ctx);
  config.feedback_location =
      ctx.has("feedback") ? config_yaml::location(source, ctx.marks.at("feedback")) : source;
  config_rules::run_controller_checks(config, ctx);
  return config;
}

PlantParams parse_plant_document(const std::string& text, const std::string& source) {
  ReadContext ctx;
  PlantParams p = read_document(text, source, PlantParams{}, ctx);
  config_rules::run_plant_checks(p, ctx);
  return p;
}

ProfileSpec parse_profile_document(const std::string& text, const std::string& source) {
  ReadContext ctx;
  ProfileSpec p = read_document(text, source, ProfileSpec{}, ctx);
  config_rules::run_profile_checks(p, ctx);
  return p;
}

}  // namespace

// --- Public API ------------------------------------------------------------------------------

ControllerConfig parse_controller_config(const std::string& yaml_text,
                                         const std::string& source_name) {
  ReadContext ctx;
  return parse_controller_document(yaml_text, source_name, ctx);
}

ControllerConfig load_controller_config(const std::string& path) {
  ReadContext ctx;
  return parse_controller_document(config_yaml::read_file(path), path, ctx);
}

ControllerConfig config_yaml::load_controller_config_into(const std::string& path,
                                                          ReadContext& ctx) {
  return parse_controller_document(config_yaml::read_file(path), path, ctx);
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
                      " (with " + config_yaml::approx(plant.delay_samples) +
                      " samples of actuator delay), but the sampled closed loop is unstable: "
                      "largest closed-loop pole |z| = " +
                      config_yaml::approx(analysis.max_pole_magnitude) + " >= 1");
  }
}

}  // namespace stagectl
