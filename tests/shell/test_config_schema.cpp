// The one description of the parameters (the *_schema.hpp headers) and what comes from it:
// the docs table, the JSON of the running configuration, the diff, check-config, and the
// property that a configuration the loader accepts never fails at construction.

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "stagectl/config/config_schema.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/control/servo.hpp"
#include "stagectl/io/config_json.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/config_report.hpp"
#include "stagectl/plant/plant_schema.hpp"

namespace stagectl {
namespace {

const std::string kRoot = STAGECTL_SOURCE_DIR;

std::string read(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// --- The docs table ----------------------------------------------------------------------------

constexpr const char* kBegin =
    "<!-- BEGIN KEY TABLE (generated: STAGECTL_UPDATE_DOCS=1 test_config_schema) -->\n";
constexpr const char* kEnd = "<!-- END KEY TABLE -->";

TEST(ConfigSchema, DocsTableMatchesTheSchema) {
  const std::string path = kRoot + "/docs/configuration.md";
  std::string doc = read(path);
  const auto begin = doc.find(kBegin);
  auto end = doc.find(kEnd);
  ASSERT_NE(begin, std::string::npos) << "no BEGIN KEY TABLE marker in " << path;
  ASSERT_NE(end, std::string::npos) << "no END KEY TABLE marker in " << path;
  const auto from = begin + std::string(kBegin).size();
  const std::string table = "\n" + config_key_tables() + "\n";
  if (std::getenv("STAGECTL_UPDATE_DOCS") != nullptr) {
    doc.replace(from, end - from, table);
    std::ofstream(path) << doc;
    end = doc.find(kEnd);
  }
  EXPECT_EQ(doc.substr(from, end - from), table)
      << "docs/configuration.md's key table differs from the schema; regenerate it with "
         "STAGECTL_UPDATE_DOCS=1 build/…/tests/test_config_schema";
}

// --- JSON and diff -------------------------------------------------------------------------------

TEST(ConfigSchema, JsonHoldsTheRunningValues) {
  const ControllerConfig c = load_controller_config(kRoot + "/config/three-body.yaml");
  const nlohmann::json j = config_to_json(c);
  EXPECT_EQ(j["loop"]["rate_hz"].get<double>(), c.loop.rate_hz);
  EXPECT_EQ(j["loop"]["clock"].get<std::string>(), "timer");
  EXPECT_EQ(j["feedback"]["notches"][1]["frequency_hz"].get<double>(), 1420.0);
  EXPECT_EQ(j["learning"]["instruments"]["snap"].get<double>(), c.learning.instruments[3]);
  EXPECT_EQ(j["learning"]["thread"]["ring_capacity"].get<int>(), c.learning_thread.ring_capacity);
  EXPECT_EQ(j["learning"]["parameters"], nlohmann::json::array({"acceleration", "snap"}));
  EXPECT_TRUE(j["learning"]["model"]["mass"].is_null());
  // The keys of the safety upgrade, with the file's values or their defaults.
  EXPECT_EQ(j["start"]["enable"].get<std::string>(), "on_start");
  EXPECT_EQ(j["stop"]["hold_s"].get<double>(), c.stop.hold_s);
  EXPECT_EQ(j["drive"]["command_timeout_cycles"].get<int>(), c.drive.command_timeout_cycles);
  EXPECT_EQ(j["safety"]["following_error_warning"].get<double>(), 0.0);
  EXPECT_EQ(j["safety"]["enable_confirm_cycles"].get<int>(), 20);
  EXPECT_EQ(j["safety"]["disable_confirm_cycles"].get<int>(), 20);
  EXPECT_EQ(j["safety"]["max_consecutive_overruns"].get<int>(), 10);
  EXPECT_EQ(j["safety"]["max_frame_age_periods"].get<double>(), 0.5);
  EXPECT_EQ(j["safety"]["peer_timeout_s"].get<double>(), 0.5);
  EXPECT_EQ(j["safety"]["on_learning_divergence"].get<std::string>(), "freeze");
  EXPECT_FALSE(j["safety"].contains("auto_clear_s"));
  const nlohmann::json p =
      plant_to_json(load_plant_config(kRoot + "/config/plant/three-body.yaml"));
  EXPECT_EQ(p["masses"][1].get<double>(), 2.0);
}

TEST(ConfigSchema, DiffNamesTheChangedKeys) {
  const ControllerConfig a = load_controller_config(kRoot + "/config/three-body.yaml");
  EXPECT_TRUE(config_diff(a, a).empty());
  ControllerConfig b = a;
  b.feedback.notches[1].pole_damping = 0.2;
  b.learning.adaptation_rate[1] = 1.0;
  b.can.interface = "can0";
  // Keys in the JSON object's order (alphabetical within each level).
  const std::vector<std::string> expected = {"can.interface", "feedback.notches[1].pole_damping",
                                             "learning.adaptation_rate.acceleration"};
  EXPECT_EQ(config_diff(a, b), expected);
  b = a;
  b.safety.on_learning_divergence = SafetyParams::LearningDivergence::kStop;
  b.start.enable = StartParams::Enable::kCommand;
  b.stop.hold_s = 0.5;
  b.drive.command_timeout_cycles = 4;
  EXPECT_EQ(config_diff(a, b), (std::vector<std::string>{"drive.command_timeout_cycles",
                                                         "safety.on_learning_divergence",
                                                         "start.enable", "stop.hold_s"}));
  b = a;
  b.feedback.notches.pop_back();
  EXPECT_EQ(config_diff(a, b), std::vector<std::string>{"feedback.notches"});
}

// --- One range in one place
// ------------------------------------------------------------------------

std::string plant_with(const std::string& key, const std::string& value) {
  return read(kRoot + "/config/plant/three-body.yaml") + key + ": " + value + "\n";
}

TEST(ConfigSchema, LoaderAndPlantShareTheirRanges) {
  const double ts = 1e-4;
  // The largest substeps the loader accepts constructs; one more is refused at its key.
  const PlantParams ok = parse_plant_config(plant_with("substeps", "1000"), "p.yaml");
  EXPECT_NO_THROW(ChainPlant(ok, ts));
  try {
    parse_plant_config(plant_with("substeps", "1001"), "p.yaml");
    ADD_FAILURE() << "substeps 1001 accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("substeps: must be an integer in [0, 1000]"),
              std::string::npos)
        << e.what();
  }
  // mass_drift_per_s: the plant refuses what the loader refuses.
  PlantParams drift = ok;
  drift.mass_drift_per_s = 1.0;
  EXPECT_THROW(ChainPlant(drift, ts), std::invalid_argument);
  EXPECT_THROW(
      parse_plant_config(
          read(kRoot + "/config/plant/three-body.yaml")
              .replace(read(kRoot + "/config/plant/three-body.yaml").find("mass_drift_per_s: 0.0"),
                       21, "mass_drift_per_s: 1.0"),
          "p.yaml"),
      ConfigError);
}

// --- check-config --------------------------------------------------------------------------------

std::string write(const std::string& name, const std::string& text) {
  const std::string path = std::string(STAGECTL_BINARY_DIR) + "/" + name;
  std::ofstream(path) << text;
  return path;
}

TEST(ConfigSchema, CheckConfigExitCodes) {
  // The shipped files have a bus per direction (docs/bus.md) and are clean.
  for (const char* file : {"three-body.yaml", "wafer-stage.yaml", "demo.yaml"}) {
    const ConfigCheckReport r = check_config_file(kRoot + "/config/" + file);
    EXPECT_EQ(r.exit_code(), 0) << file << ": "
                                << (r.diagnostics.empty() ? "" : r.diagnostics[0].message);
  }
  const std::string base = read(kRoot + "/config/three-body.yaml");
  // On one bus the defaults (CAN FD at 1/8 Mbit/s) need 96 % of each cycle and warn.
  const std::string two_buses = "can: {interface: vcan0, tx_interface: vcan1}";
  ASSERT_NE(base.find(two_buses), std::string::npos);
  std::string one_bus = base;
  one_bus.replace(one_bus.find(two_buses), two_buses.size(), "can: {interface: vcan0}");
  const ConfigCheckReport loaded = check_config_file(write("cc_one_bus.yaml", one_bus));
  EXPECT_EQ(loaded.exit_code(), 1);
  ASSERT_EQ(loaded.diagnostics.size(), 1u);
  EXPECT_NE(loaded.diagnostics[0].message.find("can.interface: bus vcan0 (can.interface) needs "
                                               "96.25 %"),
            std::string::npos)
      << loaded.diagnostics[0].message;
  // The line and column of a key appended to the file: computed from the text.
  const std::string appended_line = std::to_string(std::count(base.begin(), base.end(), '\n') + 1);
  // 5e-10 m is within 10 encoder counts of 1e-10 m: quantisation alone may trip it.
  const ConfigCheckReport warned =
      check_config_file(write("cc_warn.yaml", base + "safety: {following_error_limit: 5.0e-10}\n"));
  EXPECT_EQ(warned.exit_code(), 1);
  ASSERT_FALSE(warned.diagnostics.empty());
  EXPECT_NE(warned.diagnostics[0].message.find(
                "cc_warn.yaml:" + appended_line +
                ":33: safety.following_error_limit: is 5e-10 m, within 10 encoder counts"),
            std::string::npos)
      << warned.diagnostics[0].message;
  const ConfigCheckReport bad =
      check_config_file(write("cc_bad.yaml", base + "safety: {max_frame_age_periods: 0}\n"));
  EXPECT_EQ(bad.exit_code(), 2);
  ASSERT_FALSE(bad.diagnostics.empty());
  EXPECT_NE(bad.diagnostics[0].message.find("cc_bad.yaml:" + appended_line +
                                            ":33: safety.max_frame_age_periods: "),
            std::string::npos)
      << bad.diagnostics[0].message;
  // The removed auto-clear is an error, not a silently ignored key.
  const ConfigCheckReport old =
      check_config_file(write("cc_old.yaml", base + "safety: {auto_clear_s: 0.5}\n"));
  EXPECT_EQ(old.exit_code(), 2);
  ASSERT_FALSE(old.diagnostics.empty());
  EXPECT_NE(old.diagnostics[0].message.find("safety.auto_clear_s: unknown key"), std::string::npos)
      << old.diagnostics[0].message;
}

// check-config refuses a run.profile that leaves the travel, as the daemon would at start:
// here a target inside the travel that a controlled stop at 1 m/s overshoots.
TEST(ConfigSchema, CheckConfigChecksTheRunProfileAgainstTheTravel) {
  const std::string base = read(kRoot + "/config/three-body.yaml");
  write("cc_edge_profile.yaml", "moves: [{to: 0.499, dwell: 0.01}]\n");
  const std::string text =
      base + "limits: {position: [-0.5, 0.5]}\nrun: {profile: cc_edge_profile.yaml}\n";
  const ConfigCheckReport r = check_config_file(write("cc_edge.yaml", text));
  EXPECT_EQ(r.exit_code(), 2);
  ASSERT_FALSE(r.diagnostics.empty());
  const std::string& m = r.diagnostics[0].message;
  const std::string limits_line = std::to_string(std::count(base.begin(), base.end(), '\n') + 1);
  EXPECT_NE(m.find("cc_edge_profile.yaml: move 0 (to 0.499 m): a controlled stop begun "),
            std::string::npos)
      << m;
  EXPECT_NE(m.find("outside limits.position [-0.5, 0.5] (" + std::string(STAGECTL_BINARY_DIR) +
                   "/cc_edge.yaml:" + limits_line + ":20)"),
            std::string::npos)
      << m;
  // The same profile with room to stop passes.
  const std::string roomy =
      base + "limits: {position: [-0.5, 0.6]}\nrun: {profile: cc_edge_profile.yaml}\n";
  EXPECT_EQ(check_config_file(write("cc_roomy.yaml", roomy)).exit_code(), 0);
}

// --- Property: accepted → constructible ----------------------------------------------------------

struct NumericKey {
  std::string path;
  std::vector<std::string> ends;  // YAML spellings of the two ends of the documented range
};

std::string spell(double x) {
  std::ostringstream s;
  s.precision(17);
  s << x;
  return s.str();
}

// Inside ends of a range: the closed end itself, the nearest double inside an open end, and
// ±1e300 for an unbounded side (the largest magnitude that is still a plain YAML number).
std::vector<std::string> ends_of(const schema::Range& r) {
  const double inf = std::numeric_limits<double>::infinity();
  double lo = std::isfinite(r.lo) ? r.lo : -1e300;
  double hi = std::isfinite(r.hi) ? r.hi : 1e300;
  if (r.lo_open && std::isfinite(r.lo)) lo = std::nextafter(r.lo, inf);
  if (r.hi_open && std::isfinite(r.hi)) hi = std::nextafter(r.hi, -inf);
  if (r.nonzero && lo == 0.0) lo = std::nextafter(0.0, inf);
  return {spell(lo), spell(hi)};
}

class KeyCollector {
 public:
  KeyCollector(std::string prefix, std::vector<NumericKey>& out)
      : prefix_(std::move(prefix)), out_(out) {}
  template <class D>
  void number(const schema::Field& f, D&, const schema::Range& r) {
    out_.push_back({path(f), ends_of(r)});
  }
  template <class D>
  void optional_number(const schema::Field& f, D&, const schema::Range& r) {
    out_.push_back({path(f), ends_of(r)});
  }
  template <class T>
  void integer(const schema::Field& f, T&, const schema::IntRange& r) {
    out_.push_back({path(f), {std::to_string(r.lo), std::to_string(r.hi)}});
  }
  template <class T>
  void seed(const schema::Field& f, T&) {
    out_.push_back({path(f), {"0", "18446744073709551615"}});
  }
  template <class... T>
  void boolean(const schema::Field&, T&&...) {}
  template <class... T>
  void text(const schema::Field&, T&&...) {}
  template <class... T>
  void choice(const schema::Field&, T&&...) {}
  template <class S>
  void section(const schema::Field& f, S& s) {
    KeyCollector sub(path(f) + ".", out_);
    visit_fields(sub, s);
  }
  template <class S>
  void optional_section(const schema::Field& f, S& s) {
    if (s) section(f, *s);
  }
  template <class V>
  void list(const schema::Field& f, V& items) {
    for (std::size_t i = 0; i < items.size(); ++i) {
      KeyCollector sub(path(f) + "[" + std::to_string(i) + "].", out_);
      visit_fields(sub, items[i]);
    }
  }
  template <class V>
  void numbers(const schema::Field& f, V& values, const schema::Range& r) {
    for (std::size_t i = 0; i < values.size(); ++i) {
      out_.push_back({path(f) + "[" + std::to_string(i) + "]", ends_of(r)});
    }
  }
  template <class A>
  void per_basis(const schema::Field& f, A&, const schema::Range& r) {
    for (const auto word : kBasisNames) {
      out_.push_back({path(f) + "." + std::string(word), ends_of(r)});
    }
  }
  template <class... T>
  void custom(const schema::Field&, T&&...) {}

 private:
  std::string path(const schema::Field& f) const { return prefix_ + std::string(f.key); }
  std::string prefix_;
  std::vector<NumericKey>& out_;
};

// Sets `path` (dots and [i]) in a YAML document to a plain scalar.
void set_path(YAML::Node node, const std::string& path, const std::string& value) {
  std::size_t pos = 0;
  while (true) {
    const std::size_t next = path.find_first_of(".[", pos);
    const std::string key = path.substr(pos, next - pos);
    YAML::Node child;
    if (!key.empty()) {
      child = node[key];
    } else {
      child = node;
    }
    if (next == std::string::npos) {
      node[key] = value;
      return;
    }
    if (path[next] == '[') {
      const std::size_t close = path.find(']', next);
      const std::size_t index = std::stoul(path.substr(next + 1, close - next - 1));
      YAML::Node element = child[index];
      if (close + 1 >= path.size()) {
        child[index] = value;
        return;
      }
      node.reset(element);
      pos = close + 2;  // skip "]."
    } else {
      node.reset(child);
      pos = next + 1;
    }
  }
}

std::string with(const std::string& text, const std::string& path, const std::string& value) {
  YAML::Node doc = YAML::Load(text);
  set_path(doc, path, value);
  YAML::Emitter out;
  out << doc;
  return out.c_str();
}

void construct(const ControllerConfig& c, const PlantParams& plant, const ProfileSpec& profile) {
  const double ts = c.loop.sample_time();
  const SetpointSchedule schedule(profile, c.trajectory);
  const ServoController servo(c.feedback, c.feedforward, schedule, ts);
  const SafetyMonitor safety(safety_limits_from_config(c));
  if (c.learning.enabled) {
    const Learner learner(c.learning, c.feedback, c.feedforward, ts, &schedule);
  }
  const ChainPlant chain(plant, ts);
}

// A refusal must name the key itself, or a key of the same section it conflicts with.
bool names_key(const std::string& message, const std::string& path) {
  const std::string section = path.substr(0, path.find_first_of(".["));
  return message.find(": " + path) != std::string::npos ||
         message.find(": " + section) != std::string::npos ||
         message.find(path) != std::string::npos;
}

TEST(ConfigSchema, EveryNumericKeyAtItsRangeEndsLoadsOrIsRefusedAtLoad) {
  const std::string controller_text = read(kRoot + "/config/three-body.yaml");
  const std::string plant_text = read(kRoot + "/config/plant/three-body.yaml");
  // A short profile keeps the nominal-gain and schedule construction fast.
  const ProfileSpec profile = parse_profile("moves: [{to: 0.01, dwell: 0.01}]\n", "p.yaml");
  ControllerConfig base = load_controller_config(kRoot + "/config/three-body.yaml");
  PlantParams plant_base = load_plant_config(kRoot + "/config/plant/three-body.yaml");
  std::vector<NumericKey> controller_keys, plant_keys;
  KeyCollector cc("", controller_keys);
  visit_fields(cc, base);
  KeyCollector pc("", plant_keys);
  visit_fields(pc, plant_base);
  ASSERT_GT(controller_keys.size(), 40u);
  ASSERT_GT(plant_keys.size(), 15u);
  int accepted = 0, refused = 0;
  for (const NumericKey& key : controller_keys) {
    for (const std::string& end : key.ends) {
      ControllerConfig c;
      try {
        c = parse_controller_config(with(controller_text, key.path, end), "c.yaml");
      } catch (const ConfigError& e) {
        EXPECT_TRUE(names_key(e.what(), key.path)) << key.path << " = " << end << ": " << e.what();
        ++refused;
        continue;
      }
      EXPECT_NO_THROW(construct(c, plant_base, profile)) << key.path << " = " << end;
      ++accepted;
    }
  }
  for (const NumericKey& key : plant_keys) {
    for (const std::string& end : key.ends) {
      PlantParams p;
      try {
        p = parse_plant_config(with(plant_text, key.path, end), "p.yaml");
      } catch (const ConfigError& e) {
        EXPECT_TRUE(names_key(e.what(), key.path)) << key.path << " = " << end << ": " << e.what();
        ++refused;
        continue;
      }
      EXPECT_NO_THROW(construct(base, p, profile)) << key.path << " = " << end;
      ++accepted;
    }
  }
  EXPECT_GT(accepted, 0);
  EXPECT_GT(refused, 0);
}

TEST(ConfigSchema, CrossFieldRulesBlameTheirKey) {
  const std::string base = read(kRoot + "/config/three-body.yaml");
  const auto error_of = [](const std::string& text) {
    try {
      parse_controller_config(text, "c.yaml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  // ±0.5 m of travel at 1.2e12 counts/m needs 6e11 counts: beyond the 40-bit position field
  // (2^39 − 1 ≈ 5.5e11); 1e12 counts/m needs 5e11 and fits.
  const std::string fine = with(base, "encoder.counts_per_meter", "1.0e12");
  EXPECT_EQ(error_of(fine), "accepted");
  const std::string e = error_of(with(base, "encoder.counts_per_meter", "1.2e12"));
  EXPECT_NE(e.find(": encoder.counts_per_meter: |counts_per_meter| must be <= (2^39 - 1) / "
                   "max(|limits.position - encoder.offset_m|)"),
            std::string::npos)
      << e;
  // A regressor model the feedback cannot stabilise is refused at learning.model (it would
  // fail in the Learner's constructor otherwise).
  const std::string m = error_of(with(base, "learning.model.mass", "1.0e-4"));
  EXPECT_NE(m.find(": learning.model: "), std::string::npos) << m;
}

}  // namespace
}  // namespace stagectl
