// JSON writer, diff and docs table of the configuration, from visit_fields (config_json.hpp).

#include "stagectl/io/config_json.hpp"

#include <cmath>
#include <optional>
#include <type_traits>

#include "stagectl/config/config_schema.hpp"
#include "stagectl/plant/plant_schema.hpp"
#include "stagectl/trajectory/trajectory_schema.hpp"

namespace stagectl {

namespace {

using nlohmann::json;
using schema::Custom;
using schema::Field;

// Writes a struct's fields into a JSON object (reads only).
class JsonWriter {
 public:
  explicit JsonWriter(json& out) : out_(out) {}

  template <class D>
  void number(const Field& f, const D& v, const schema::Range&) {
    put(f, v);
  }
  void optional_number(const Field& f, const std::optional<double>& v, const schema::Range&) {
    put(f, v ? json(*v) : json(nullptr));
  }
  template <class T>
  void integer(const Field& f, const T& v, const schema::IntRange&) {
    put(f, v);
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
    put(f, object_of(s));
  }
  template <class S>
  void optional_section(const Field& f, const std::optional<S>& s) {
    put(f, s ? object_of(*s) : json(nullptr));
  }
  template <class S>
  void list(const Field& f, const std::vector<S>& items) {
    json array = json::array();
    for (const S& item : items) array.push_back(object_of(item));
    put(f, array);
  }
  void numbers(const Field& f, const std::vector<double>& v, const schema::Range&) { put(f, v); }
  template <class A>
  void per_basis(const Field& f, const A& v, const schema::Range&) {
    json m = json::object();
    for (std::size_t i = 0; i < v.size(); ++i) m[std::string(kBasisNames[i])] = v[i];
    put(f, m);
  }
  void custom(const Field& f, const LimitsParams& p, Custom) {
    put(f, json::array({p.position_min, p.position_max}));
  }
  // travel: null when the plant has no end stops (the ±inf defaults).
  void custom(const Field& f, const PlantParams& p, Custom) {
    const bool none = std::isinf(p.travel_min) && std::isinf(p.travel_max);
    put(f, none ? json(nullptr) : json::array({p.travel_min, p.travel_max}));
  }
  void custom(const Field& f, const LearningParams& p, Custom kind) {
    switch (kind) {
      case Custom::kParameterList: {
        json names = json::array();
        for (std::size_t i = 0; i < kBasisCount; ++i) {
          if (p.learn[i]) names.push_back(std::string(kBasisNames[i]));
        }
        return put(f, names);
      }
      case Custom::kRateOrMap:
        return per_basis(f, p.adaptation_rate, schema::any());
      case Custom::kTrustRegion: {
        json m = json::object();
        for (std::size_t i = 0; i < kBasisCount; ++i) {
          m[std::string(kBasisNames[i])] = json::array({p.theta_min[i], p.theta_max[i]});
        }
        return put(f, m);
      }
      case Custom::kGainMatrix:
        return put(f, p.lowpass_gain);  // row-major in basis order
      case Custom::kAdaptationSystems: {
        if (!p.adaptation_system) return put(f, nullptr);
        json m = json::object();
        for (std::size_t i = 0; i < kBasisCount; ++i) {
          const AdaptationSystem& s = (*p.adaptation_system)[i];
          m[std::string(kBasisNames[i])] = {{"A", matrix_rows_json<json>(s.A)},
                                            {"B", matrix_rows_json<json>(s.B)},
                                            {"C", matrix_rows_json<json>(s.C)}};
        }
        return put(f, m);
      }
      case Custom::kInterval:
      case Custom::kDriveFromAxis:
        break;
    }
  }

  template <class S>
  static json object_of(S& s) {
    json out = json::object();
    JsonWriter writer(out);
    visit_fields(writer, s);
    return out;
  }

 private:
  void put(const Field& f, json value) { out_[std::string(f.key)] = std::move(value); }
  json& out_;
};

// Leaf paths of a = b, in a's order; an array of a different length differs as a whole.
void diff_into(const json& a, const json& b, const std::string& path,
               std::vector<std::string>& out) {
  if (a.type() != b.type()) {
    out.push_back(path);
  } else if (a.is_object()) {
    for (auto it = a.begin(); it != a.end(); ++it) {
      const std::string sub = path.empty() ? it.key() : path + "." + it.key();
      if (!b.contains(it.key())) {
        out.push_back(sub);
      } else {
        diff_into(it.value(), b.at(it.key()), sub, out);
      }
    }
  } else if (a.is_array()) {
    if (a.size() != b.size()) {
      out.push_back(path);
      return;
    }
    for (std::size_t i = 0; i < a.size(); ++i) {
      diff_into(a[i], b[i], path + "[" + std::to_string(i) + "]", out);
    }
  } else if (a != b) {
    out.push_back(path);
  }
}

// One markdown row per key: key path, unit, default, allowed values, doc.
// With `reload` (the controller file), a column says whether a reload applies the key live or
// it needs a restart (Field::apply, inherited from the sections; docs/reload.md).
class DocRows {
 public:
  DocRows(std::string prefix, std::string& out, bool reload = false, bool live = false)
      : prefix_(std::move(prefix)), out_(out), reload_(reload), live_(live) {}

  template <class D>
  void number(const Field& f, const D& v, const schema::Range& r) {
    row(f, schema::num(v), r.describe());
  }
  void optional_number(const Field& f, const std::optional<double>&, const schema::Range& r) {
    row(f, "—", r.describe());
  }
  template <class T>
  void integer(const Field& f, const T& v, const schema::IntRange& r) {
    row(f, std::to_string(v), r.describe());
  }
  void seed(const Field& f, const std::uint64_t& v) {
    row(f, std::to_string(v), "an integer in [0, 2⁶⁴ − 1]");
  }
  void boolean(const Field& f, const bool& v) { row(f, v ? "true" : "false", "true or false"); }
  void text(const Field& f, const std::string& v) {
    row(f, v.empty() ? "—" : "`" + v + "`", "a string");
  }
  template <class E, class Words>
  void choice(const Field& f, const E& v, const Words& words) {
    // Appended piece by piece: "`" + std::string(w) trips GCC 12's bogus -Wrestrict at -O3
    // (GCC bug 105329).
    const auto code = [](std::string_view w) {
      std::string out;
      out += '`';
      out += w;
      out += '`';
      return out;
    };
    std::vector<std::string> list;
    for (const auto& w : words) list.push_back(code(w));
    row(f, code(words[static_cast<std::size_t>(v)]), "one of " + schema::join(list, " | "));
  }
  template <class S>
  void section(const Field& f, S& s) {
    DocRows sub(path(f) + ".", out_, reload_, live(f));
    visit_fields(sub, s);
  }
  template <class S>
  void optional_section(const Field& f, const std::optional<S>&) {
    const S probe{};
    DocRows sub(path(f) + ".", out_, reload_, live(f));
    visit_fields(sub, probe);
  }
  template <class S>
  void list(const Field& f, const std::vector<S>&) {
    const S probe{};
    DocRows sub(path(f) + "[i].", out_, reload_, live(f));
    visit_fields(sub, probe);
  }
  void numbers(const Field& f, const std::vector<double>&, const schema::Range& r) {
    row(f, "—", "a list, each " + r.describe());
  }
  template <class A>
  void per_basis(const Field& f, const A&, const schema::Range& r) {
    row(f, "0", "mapping of a basis name (basis table) to " + r.describe());
  }
  template <class O>
  void custom(const Field& f, const O&, Custom) {
    row(f, "—", "see below");
  }

 private:
  std::string path(const Field& f) const { return prefix_ + std::string(f.key); }
  // A '|' inside a cell would end it.
  static std::string cell(std::string_view text) {
    std::string out;
    for (const char c : text) {
      if (c == '|') out += '\\';
      out += c;
    }
    return out;
  }
  void row(const Field& f, const std::string& fallback, const std::string& allowed) {
    std::string text = allowed;
    if (!f.also.empty()) text += "; " + std::string(f.also);
    out_ += "| `" + path(f) + "` | " + (f.unit.empty() ? "" : std::string(f.unit)) + " | " +
            (f.required ? std::string("required") : fallback) + " | " + cell(text) + " | " +
            (reload_ ? std::string(live(f) ? "live" : "restart") + " | " : std::string()) +
            cell(f.doc) + " |\n";
  }
  bool live(const Field& f) const { return live_ || f.apply == schema::Apply::kLive; }
  std::string prefix_;
  std::string& out_;
  bool reload_;
  bool live_;
};

template <class S>
std::string table_of(const std::string& title, const S& defaults, bool reload = false) {
  std::string out = "### " + title + "\n\n| key | unit | default | allowed | " +
                    (reload ? "reload | " : "") + "meaning |\n|---|---|---|---|---|" +
                    (reload ? "---|" : "") + "\n";
  DocRows rows("", out, reload);
  visit_fields(rows, defaults);
  return out;
}

}  // namespace

json config_to_json(const ControllerConfig& config) {
  return JsonWriter::object_of(config);
}

json plant_to_json(const PlantParams& plant) {
  return JsonWriter::object_of(plant);
}

json profile_to_json(const ProfileSpec& profile) {
  return JsonWriter::object_of(profile);
}

std::vector<std::string> config_diff(const ControllerConfig& a, const ControllerConfig& b) {
  std::vector<std::string> out;
  diff_into(config_to_json(a), config_to_json(b), "", out);
  return out;
}

// One row per basis of the basis table (control/basis.hpp): the names that feedforward.theta,
// learning.parameters, learning.instruments, learning.trust_region and the outputs use.
std::string basis_table_markdown() {
  std::string out =
      "**Bases** (the names of `feedforward.theta`, `learning.parameters` and the per-parameter "
      "mappings; θ* as `stagectl sim` computes it for the plant model, docs/plant.md)\n\n"
      "| basis | θ unit | signal ψ | default θ^IV | default trust region | θ* |\n"
      "|---|---|---|---|---|---|\n";
  for (const BasisRow& row : kBasisTable) {
    out += "| `" + std::string(row.name) + "` | " + std::string(row.unit) + " | " +
           std::string(row.doc) + " | " +
           (row.instrument != 0.0 ? schema::num(row.instrument) : std::string("required")) + " | " +
           (row.bound != 0.0 ? "θ₀ ± " + schema::num(row.bound)
                             : std::string("θ₀ ± 10 (\\|θ^IV\\| + \\|θ₀\\|)")) +
           " | " + std::string(row.theta_star_doc) + " |\n";
  }
  return out;
}

std::string config_key_tables() {
  ControllerConfig controller;
  return table_of("Controller file", controller, true) + "\n" + basis_table_markdown() + "\n" +
         table_of("Plant file", PlantParams{}) + "\n" + table_of("Profile file", ProfileSpec{});
}

}  // namespace stagectl
