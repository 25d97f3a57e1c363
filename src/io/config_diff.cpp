// Reload diff from the schema (config_diff.hpp).

#include "stagectl/io/config_diff.hpp"

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>

#include "stagectl/config/config_schema.hpp"
#include "stagectl/io/config_json.hpp"

namespace stagectl {

namespace {

using schema::Apply;
using schema::Field;

// Every key path of the schema (list elements without an index) with its Apply flag; a live
// section makes its keys live.
class ApplyMap {
 public:
  ApplyMap(std::string prefix, bool live, std::map<std::string, Apply>& out)
      : prefix_(std::move(prefix)), live_(live), out_(out) {}

  template <class D>
  void number(const Field& f, const D&, const schema::Range&) {
    leaf(f);
  }
  void optional_number(const Field& f, const std::optional<double>&, const schema::Range&) {
    leaf(f);
  }
  template <class T>
  void integer(const Field& f, const T&, const schema::IntRange&) {
    leaf(f);
  }
  void seed(const Field& f, const std::uint64_t&) { leaf(f); }
  void boolean(const Field& f, const bool&) { leaf(f); }
  void text(const Field& f, const std::string&) { leaf(f); }
  template <class E, class Words>
  void choice(const Field& f, const E&, const Words&) {
    leaf(f);
  }
  template <class S>
  void section(const Field& f, S& s) {
    ApplyMap sub(leaf(f) + ".", is_live(f), out_);
    visit_fields(sub, s);
  }
  template <class S>
  void optional_section(const Field& f, const std::optional<S>&) {
    const S probe{};
    ApplyMap sub(leaf(f) + ".", is_live(f), out_);
    visit_fields(sub, probe);
  }
  template <class S>
  void list(const Field& f, const std::vector<S>&) {
    const S probe{};
    ApplyMap sub(leaf(f) + ".", is_live(f), out_);
    visit_fields(sub, probe);
  }
  void numbers(const Field& f, const std::vector<double>&, const schema::Range&) { leaf(f); }
  template <class A>
  void per_basis(const Field& f, const A&, const schema::Range&) {
    leaf(f);
  }
  template <class O>
  void custom(const Field& f, const O&, schema::Custom) {
    leaf(f);
  }

 private:
  bool is_live(const Field& f) const { return live_ || f.apply == Apply::kLive; }
  std::string leaf(const Field& f) {
    std::string path = prefix_ + std::string(f.key);
    out_[path] = is_live(f) ? Apply::kLive : Apply::kRestart;
    return path;
  }
  std::string prefix_;
  bool live_;
  std::map<std::string, Apply>& out_;
};

const std::map<std::string, Apply>& apply_map() {
  static const std::map<std::string, Apply> map = [] {
    std::map<std::string, Apply> m;
    const ControllerConfig defaults;
    ApplyMap visitor("", false, m);
    visit_fields(visitor, defaults);
    return m;
  }();
  return map;
}

// "feedback.notches[1].pole_damping" → "feedback.notches.pole_damping".
std::string without_indices(const std::string& path) {
  std::string out;
  bool in_index = false;
  for (const char c : path) {
    if (c == '[') {
      in_index = true;
    } else if (c == ']') {
      in_index = false;
    } else if (!in_index) {
      out += c;
    }
  }
  return out;
}

}  // namespace

Apply key_apply(const std::string& path) {
  const auto& map = apply_map();
  std::string at = without_indices(path);
  while (!at.empty()) {
    if (const auto it = map.find(at); it != map.end()) return it->second;
    const auto cut = at.find_last_of('.');
    at = cut == std::string::npos ? std::string() : at.substr(0, cut);
  }
  return Apply::kRestart;
}

std::vector<std::string> live_keys() {
  std::vector<std::string> out;
  for (const auto& [path, apply] : apply_map()) {
    if (apply == Apply::kLive) out.push_back(path);
  }
  return out;
}

ConfigChanges diff_config(const ControllerConfig& running, const ControllerConfig& loaded) {
  ConfigChanges changes;
  for (std::string& path : config_diff(running, loaded)) {
    (key_apply(path) == Apply::kLive ? changes.live : changes.restart).push_back(std::move(path));
  }
  return changes;
}

ControllerConfig with_live_keys(const ControllerConfig& running, const ControllerConfig& loaded) {
  // The sections config_schema.hpp marks live, each as a whole (tests/shell/test_config_diff.cpp
  // checks that no live key is left behind: the result differs from `loaded` in none).
  ControllerConfig out = running;
  out.feedback = loaded.feedback;
  out.feedback_location = loaded.feedback_location;
  return out;
}

}  // namespace stagectl
