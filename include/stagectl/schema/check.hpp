#pragma once
// The validator every constructor shares with the loader: walks a struct's visit_fields and
// throws std::invalid_argument "<label><key.path>: must be … (got …)" for the first field
// outside its documented range. Only the static ranges; cross-field rules are the callers'.

#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "stagectl/schema/field.hpp"

namespace stagectl::schema {

class Checker {
 public:
  Checker(std::string label, std::string prefix)
      : label_(std::move(label)), prefix_(std::move(prefix)) {}

  template <class D>
  void number(const Field& f, D& value, const Range& range) {
    if (!range.contains(value)) fail(path(f), out_of_range(range, value));
  }
  template <class D>
  void optional_number(const Field& f, D& value, const Range& range) {
    if (value) number(f, *value, range);
  }
  template <class T>
  void integer(const Field& f, T& value, const IntRange& range) {
    if (!range.contains(static_cast<std::int64_t>(value))) {
      fail(path(f), out_of_range(range, static_cast<std::int64_t>(value)));
    }
  }
  template <class T>
  void seed(const Field&, T&) {}
  template <class T>
  void boolean(const Field&, T&) {}
  template <class T>
  void text(const Field&, T&) {}
  template <class E, class Words>
  void choice(const Field&, E&, const Words&) {}
  template <class S>
  void section(const Field& f, S& s) {
    Checker sub(label_, path(f));
    visit_fields(sub, s);
  }
  template <class S>
  void optional_section(const Field& f, S& s) {
    if (s) section(f, *s);
  }
  template <class V>
  void list(const Field& f, V& items) {
    for (std::size_t i = 0; i < items.size(); ++i) {
      Checker sub(label_, path(f) + "[" + std::to_string(i) + "]");
      visit_fields(sub, items[i]);
    }
  }
  template <class V>
  void numbers(const Field& f, V& values, const Range& range) {
    for (std::size_t i = 0; i < values.size(); ++i) {
      if (!range.contains(values[i])) {
        fail(path(f) + "[" + std::to_string(i) + "]", out_of_range(range, values[i]));
      }
    }
  }
  // Per-basis values: 0 stands for "not given", so only a non-zero value must be in range. The
  // vector type names its entries (A::name(i), the basis table of control/basis.hpp).
  template <class A>
  void per_basis(const Field& f, A& values, const Range& range) {
    for (std::size_t i = 0; i < values.size(); ++i) {
      if (values[i] != 0.0 && !range.contains(values[i])) {
        fail(path(f) + "." + std::string(std::remove_cvref_t<A>::name(i)),
             out_of_range(range, values[i]));
      }
    }
  }
  template <class O>
  void custom(const Field&, O&, Custom) {}

 private:
  std::string path(const Field& f) const {
    return prefix_.empty() ? std::string(f.key) : prefix_ + "." + std::string(f.key);
  }
  [[noreturn]] void fail(const std::string& where, const std::string& message) const {
    throw std::invalid_argument(label_ + where + ": " + message);
  }
  std::string label_;
  std::string prefix_;
};

// Checks every field of `params` against its range; paths start at `prefix` (e.g.
// "learning"), messages with `label` (e.g. "plant: ").
template <class P>
void check_fields(const P& params, const std::string& label, const std::string& prefix) {
  Checker checker(label, prefix);
  visit_fields(checker, params);
}

}  // namespace stagectl::schema
