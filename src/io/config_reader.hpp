#pragma once
// Private to src/io: the YAML reader driven by the parameter descriptions (visit_fields). A
// section's allowed keys are the keys its visit_fields names; every value read records its
// position, so the cross-field checks run after reading can blame any key path in the
// `file:line:col: key.path: message` form.

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "config_yaml.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/config/machine.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl::config_yaml {

// What one document's reading left behind for the cross-field checks.
struct ReadContext {
  const std::string* file = nullptr;
  std::map<std::string, YAML::Mark> marks;     // key path → position of its value
  std::map<std::string, std::string> allowed;  // mapping path → its allowed keys
  std::vector<std::size_t> parameter_order;    // learning.parameters as written
  // Per learning section (its path: "learning", "axes[1].learning"), as written.
  std::map<std::string, std::vector<std::size_t>> parameter_orders;
  // A machine file's axis: the checks name the paths of a single-axis file ("feedback.kp"),
  // found in the file where machine_key_path puts them for this axis. SIZE_MAX: the file's own.
  std::size_t machine_axis = static_cast<std::size_t>(-1);
  // Otherwise: the paths the checks name are below this one in the file ("axes.x" of a
  // machine's plant file); empty: the file's own.
  std::string path_prefix;

  // The path in the file of a path the checks name.
  std::string file_path(const std::string& path) const;
  bool has(const std::string& path) const { return marks.count(file_path(path)) != 0; }
  bool is_mapping(const std::string& path) const { return allowed.count(file_path(path)) != 0; }
  // Fails at `path`'s own position, or at the nearest enclosing key that was given.
  [[noreturn]] void blame(const std::string& path, const std::string& message) const;
  // "file:line:col" of `path`, or of the nearest enclosing key that was given.
  std::string where(const std::string& path) const;
  // "missing required key …" at the mapping `parent` (which should hold it).
  [[noreturn]] void blame_missing(const std::string& parent, const std::string& key) const;
};

// load_controller_config that also returns what the reading left (for check_config's
// warnings). `path` must outlive ctx.
ControllerConfig load_controller_config_into(const std::string& path, ReadContext& ctx);

// Collects the keys a visit_fields names, in order.
class KeyLister {
 public:
  std::vector<std::string> keys;
  template <class... R>
  void number(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void optional_number(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void integer(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void seed(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void boolean(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void text(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void choice(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void section(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void optional_section(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void list(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void numbers(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void per_basis(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
  template <class... R>
  void custom(const schema::Field& f, R&&...) {
    keys.emplace_back(f.key);
  }
};

template <class S>
std::vector<std::string> keys_of(S& s) {
  KeyLister lister;
  visit_fields(lister, s);
  return lister.keys;
}

// The hand-read shapes (config_loader.cpp).
void read_custom(const Value& v, LearningParams& p, schema::Custom kind, ReadContext& ctx);
void read_custom(const Value& v, LimitsParams& p, schema::Custom kind, ReadContext& ctx);
void read_custom(const Value& v, PlantParams& p, schema::Custom kind, ReadContext& ctx);
void read_custom(const Value& v, MapSpec& p, schema::Custom kind, ReadContext& ctx);

template <class S>
void read_section(const Value& v, S& s, ReadContext& ctx);

class Reader {
 public:
  Reader(const Map& map, ReadContext& ctx) : map_(map), ctx_(ctx) {}

  void number(const schema::Field& f, double& v, const schema::Range& r) {
    if (const auto x = find(f)) v = x->number(r);
  }
  void optional_number(const schema::Field& f, std::optional<double>& v, const schema::Range& r) {
    if (const auto x = find(f)) v = x->number(r);
  }
  template <class T>
  void integer(const schema::Field& f, T& v, const schema::IntRange& r) {
    if (const auto x = find(f)) v = static_cast<T>(x->integer(r));
  }
  void seed(const schema::Field& f, std::uint64_t& v) {
    if (const auto x = find(f)) v = x->unsigned_integer();
  }
  void boolean(const schema::Field& f, bool& v) {
    if (const auto x = find(f)) v = x->boolean();
  }
  void text(const schema::Field& f, std::string& v) {
    if (const auto x = find(f)) v = x->string();
  }
  template <class E, class Words>
  void choice(const schema::Field& f, E& v, const Words& words) {
    if (const auto x = find(f)) {
      v = static_cast<E>(x->choice(std::vector<std::string>(words.begin(), words.end())));
    }
  }
  template <class S>
  void section(const schema::Field& f, S& s) {
    if (const auto x = find(f)) read_section(*x, s, ctx_);
  }
  template <class S>
  void optional_section(const schema::Field& f, std::optional<S>& s) {
    if (const auto x = find(f)) {
      S value{};
      read_section(*x, value, ctx_);
      s = value;
    }
  }
  template <class S>
  void list(const schema::Field& f, std::vector<S>& items) {
    if (const auto x = find(f)) {
      // Default-initialised, and read in place: GCC 12 at -O3 reports a bogus
      // -Wmaybe-uninitialized in the destructor of a value-initialised local S (a DriveConfig
      // holds a whole ControllerConfig).
      S probe;
      const std::string what = "mappings with keys: " + join(keys_of(probe));
      for (const Value& item : x->sequence(what)) {
        read_section(item, items.emplace_back(), ctx_);  // a failed item ends the load
      }
    }
  }
  void numbers(const schema::Field& f, std::vector<double>& v, const schema::Range& r) {
    if (const auto x = find(f)) {
      v = x->numbers(r);
      for (std::size_t i = 0; i < v.size(); ++i) {
        ctx_.marks[x->path() + "[" + std::to_string(i) + "]"] = x->node()[i].Mark();
      }
    }
  }
  template <class Array>
  void per_basis(const schema::Field& f, Array& v, const schema::Range& r) {
    if (const auto x = find(f)) {
      const Map m = mapping(*x, basis_keys());
      for (std::size_t i = 0; i < v.size(); ++i) {
        if (const auto e = m.find(kBasisNames[i])) {
          ctx_.marks[e->path()] = e->mark();
          v[i] = e->number(r);
        }
      }
    }
  }
  template <class O>
  void custom(const schema::Field& f, O& owner, schema::Custom kind) {
    if (const auto x = find(f)) read_custom(*x, owner, kind, ctx_);
  }

  static std::vector<std::string> basis_keys() {
    return std::vector<std::string>(kBasisNames.begin(), kBasisNames.end());
  }
  // A mapping with these keys, recorded for blame_missing.
  Map mapping(const Value& v, const std::vector<std::string>& keys) {
    Map m = v.map(keys);
    ctx_.allowed[v.path()] = join(keys);
    return m;
  }

 private:
  std::optional<Value> find(const schema::Field& f) {
    std::optional<Value> x;
    if (f.required) {
      x = map_.require(f.key);
    } else {
      x = map_.find(f.key);
    }
    if (x) ctx_.marks[x->path()] = x->mark();
    return x;
  }

  const Map& map_;
  ReadContext& ctx_;
};

template <class S>
void read_section(const Value& v, S& s, ReadContext& ctx) {
  const std::vector<std::string> keys = keys_of(s);
  const Map m = v.map(keys);
  ctx.allowed[v.path()] = join(keys);
  ctx.marks[v.path()] = v.mark();
  Reader reader(m, ctx);
  visit_fields(reader, s);
}

}  // namespace stagectl::config_yaml
