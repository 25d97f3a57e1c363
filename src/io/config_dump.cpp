// The running configuration as a loadable controller file, from visit_fields (config_dump.hpp).

#include "stagectl/io/config_dump.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <optional>

#include "stagectl/config/config_schema.hpp"
#include "stagectl/io/config_json.hpp"

namespace stagectl {

namespace {

using Json = nlohmann::ordered_json;
using schema::Custom;
using schema::Field;

// The integrator the loader fills in for a learned parameter without a system of its own
// (config_rules.cpp, complete_adaptation_systems): A = 0, B = ω_F, C = 1.
bool is_default_integrator(const AdaptationSystem& s, double rate) {
  return s.A.rows() == 1 && s.A.cols() == 1 && s.A(0, 0) == 0.0 && s.B.rows() == 1 &&
         s.B.cols() == 1 && s.B(0, 0) == rate && s.C.rows() == 1 && s.C.cols() == 1 &&
         s.C(0, 0) == 1.0;
}

// Writes a struct's fields, in schema order, as the loader reads them back (reads only).
class DumpWriter {
 public:
  explicit DumpWriter(Json& out) : out_(out) {}
  // A required key was left out (its value is the loader's "not given"): the section is too.
  bool dropped_required = false;

  template <class D>
  void number(const Field& f, const D& v, const schema::Range& r) {
    if (r.contains(v)) {
      put(f, v);
    } else {
      drop(f);
    }
  }
  void optional_number(const Field& f, const std::optional<double>& v, const schema::Range& r) {
    if (v) number(f, *v, r);
  }
  template <class T>
  void integer(const Field& f, const T& v, const schema::IntRange& r) {
    if (r.contains(static_cast<std::int64_t>(v))) {
      put(f, static_cast<std::int64_t>(v));
    } else {
      drop(f);
    }
  }
  void seed(const Field& f, const std::uint64_t& v) { put(f, v); }
  void boolean(const Field& f, const bool& v) { put(f, v); }
  void text(const Field& f, const std::string& v) { put(f, v); }
  template <class E, class Words>
  void choice(const Field& f, const E& v, const Words& words) {
    put(f, std::string(words[static_cast<std::size_t>(v)]));
  }
  template <class S>
  void section(const Field& f, S& s) {
    if (auto j = object_of(s)) {
      put(f, std::move(*j));
    } else {
      drop(f);
    }
  }
  template <class S>
  void optional_section(const Field& f, const std::optional<S>& s) {
    if (s) section(f, *s);
  }
  template <class S>
  void list(const Field& f, const std::vector<S>& items) {
    Json array = Json::array();
    for (const S& item : items) {
      if (auto j = object_of(item)) array.push_back(std::move(*j));
    }
    put(f, std::move(array));
  }
  void numbers(const Field& f, const std::vector<double>& v, const schema::Range&) { put(f, v); }
  // Entries outside the range are the loader's "missing ones 0" (instruments of a parameter
  // not learned).
  template <class A>
  void per_basis(const Field& f, const A& v, const schema::Range& r) {
    Json m = Json::object();
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (r.contains(v[i])) m[std::string(kBasisNames[i])] = v[i];
    }
    put(f, std::move(m));
  }
  void custom(const Field& f, const LimitsParams& p, Custom) {
    put(f, Json::array({p.position_min, p.position_max}));
  }
  void custom(const Field& f, const LearningParams& p, Custom kind) {
    switch (kind) {
      case Custom::kParameterList: {
        Json names = Json::array();
        for (std::size_t i = 0; i < kBasisCount; ++i) {
          if (p.learn[i]) names.push_back(std::string(kBasisNames[i]));
        }
        return put(f, std::move(names));
      }
      case Custom::kRateOrMap: {
        // A parameter with an adaptation system needs no rate; the loader leaves it 0.
        Json m = Json::object();
        for (std::size_t i = 0; i < kBasisCount; ++i) {
          if (p.adaptation_rate[i] > 0.0) m[std::string(kBasisNames[i])] = p.adaptation_rate[i];
        }
        if (!m.empty()) put(f, std::move(m));
        return;
      }
      case Custom::kTrustRegion: {
        Json m = Json::object();
        for (std::size_t i = 0; i < kBasisCount; ++i) {
          if (!(p.theta_min[i] < p.theta_max[i])) continue;  // not set up (an unloaded config)
          m[std::string(kBasisNames[i])] = Json::array({p.theta_min[i], p.theta_max[i]});
        }
        if (!m.empty()) put(f, std::move(m));
        return;
      }
      case Custom::kGainMatrix: {
        // Stored row-major in basis order over the learned parameters; the file's rows and
        // columns follow learning.parameters, which is written in basis order too.
        if (p.lowpass_gain.empty()) return;  // derived from the profile at start
        const auto k = static_cast<std::size_t>(std::count(p.learn.begin(), p.learn.end(), true));
        if (k == 0 || p.lowpass_gain.size() != k * k) return;
        Json rows = Json::array();
        for (std::size_t r = 0; r < k; ++r) {
          rows.push_back(Json(std::vector<double>(
              p.lowpass_gain.begin() + static_cast<std::ptrdiff_t>(r * k),
              p.lowpass_gain.begin() + static_cast<std::ptrdiff_t>((r + 1) * k))));
        }
        return put(f, std::move(rows));
      }
      case Custom::kAdaptationSystems: {
        if (!p.adaptation_system) return;
        Json m = Json::object();
        for (std::size_t i = 0; i < kBasisCount; ++i) {
          const AdaptationSystem& s = (*p.adaptation_system)[i];
          if (!p.learn[i] || is_default_integrator(s, p.adaptation_rate[i])) continue;
          m[std::string(kBasisNames[i])] = {{"A", matrix_rows_json<Json>(s.A)},
                                            {"B", matrix_rows_json<Json>(s.B)},
                                            {"C", matrix_rows_json<Json>(s.C)}};
        }
        return put(f, std::move(m));  // {} when every learned parameter has the integrator
      }
      case Custom::kInterval:
        break;
    }
  }

  // The section's object, or nothing when it lost a required key.
  template <class S>
  static std::optional<Json> object_of(S& s) {
    Json out = Json::object();
    DumpWriter writer(out);
    visit_fields(writer, s);
    if (writer.dropped_required) return std::nullopt;
    return out;
  }
  // A PID writes the keys of its form alone: the loader refuses a mix.
  static std::optional<Json> object_of(const PidParams& p) {
    Json out = Json::object();
    DumpWriter writer(out);
    visit_fields(writer, p);
    const auto& unused =
        pid_form_keys(p.form == PidParams::Form::kGains ? PidParams::Form::kFrequencies
                                                        : PidParams::Form::kGains);
    for (const std::string_view key : unused) out.erase(std::string(key));
    if (writer.dropped_required) return std::nullopt;
    return out;
  }

 private:
  void put(const Field& f, Json value) { out_[std::string(f.key)] = std::move(value); }
  void drop(const Field& f) {
    if (f.required) dropped_required = true;
  }
  Json& out_;
};

bool is_changed(const std::vector<std::string>& changed, const std::string& path) {
  return std::find(changed.begin(), changed.end(), path) != changed.end();
}

void emit_scalar(YAML::Emitter& out, const Json& v) {
  if (v.is_boolean()) {
    out << (v.get<bool>() ? "true" : "false");
  } else if (v.is_number_integer()) {
    out << std::to_string(v.get<std::int64_t>());
  } else if (v.is_number_unsigned()) {
    out << std::to_string(v.get<std::uint64_t>());
  } else if (v.is_number()) {
    out << schema::num(v.get<double>());  // the shortest text that reads back
  } else if (v.is_string()) {
    out << YAML::DoubleQuoted << v.get<std::string>();
  } else {
    out << YAML::Null;
  }
}

bool all_scalars(const Json& v) {
  return std::all_of(v.begin(), v.end(), [](const Json& e) {
    return !e.is_object() && !(e.is_array() && !all_scalars(e));
  });
}

void emit_value(YAML::Emitter& out, const Json& v, const std::string& path,
                const std::vector<std::string>& changed) {
  if (v.is_object()) {
    out << YAML::BeginMap;
    for (auto it = v.begin(); it != v.end(); ++it) {
      const std::string sub = path.empty() ? it.key() : path + "." + it.key();
      out << YAML::Key << it.key() << YAML::Value;
      emit_value(out, *it, sub, changed);
      if (is_changed(changed, sub) && !it->is_object()) {
        out << YAML::Comment("changed by the last reload");
      }
    }
    out << YAML::EndMap;
  } else if (v.is_array()) {
    // Lists of numbers and matrices in flow style, as the files write them; lists of sections
    // as blocks.
    if (all_scalars(v)) out << YAML::Flow;
    out << YAML::BeginSeq;
    for (std::size_t i = 0; i < v.size(); ++i) {
      emit_value(out, v[i], path + "[" + std::to_string(i) + "]", changed);
    }
    out << YAML::EndSeq;
  } else {
    emit_scalar(out, v);
  }
}

}  // namespace

std::string config_to_yaml(const ControllerConfig& config, const std::vector<std::string>& changed,
                           const std::vector<std::string>& header) {
  std::string text;
  for (const std::string& line : header) text += "# " + line + "\n";
  YAML::Emitter out;
  out.SetIndent(2);
  emit_value(out, DumpWriter::object_of(config).value_or(Json::object()), "", changed);
  return text + out.c_str() + "\n";
}

}  // namespace stagectl
