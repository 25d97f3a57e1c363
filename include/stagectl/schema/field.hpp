#pragma once
// The lowest layer: how a configuration parameter is described once. Each parameter struct
// has a visit_fields(archive, struct) next to it (the layer's *_schema.hpp) that names every
// field with its YAML key, unit, range or allowed words and a one-line doc. The same
// description drives the YAML reader (io), the constructors' validation (check_fields), the
// JSON writer and diff of the running configuration (io) and the key table of
// docs/configuration.md (render_key_table). No dependencies; allowed from every layer.
//
// An archive is any class with these members (each may ignore what it does not need):
//   number(f, double&, Range)        integer(f, int& | std::int64_t&, IntRange)
//   seed(f, std::uint64_t&)          boolean(f, bool&)         text(f, std::string&)
//   choice(f, E&, words)             optional_number(f, std::optional<double>&, Range)
//   section(f, S&)                   optional_section(f, std::optional<S>&)
//   list(f, std::vector<S>&)         numbers(f, std::vector<double>&, Range)
//   per_basis(f, BasisVector<double>&, Range)  one value per row of the basis table
//   custom(f, Owner&, Custom)        a shape read and written by hand (Custom says which)
// where f is a Field. Sections and lists recurse through visit_fields of their element.

#include <array>
#include <cstdint>
#include <limits>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

namespace stagectl::schema {

// A numeric interval with open or closed ends; describe() gives the allowed-values text.
struct Range {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_open = false;
  bool hi_open = false;
  bool nonzero = false;
  bool contains(double x) const;
  std::string describe() const;  // e.g. "a finite number > 0", "a finite number in (0, 1]"
};
Range any();
Range positive();     // > 0
Range nonnegative();  // >= 0
Range nonzero();      // != 0
Range closed(double lo, double hi);
Range above_below(double lo, double hi);  // (lo, hi)
Range above_upto(double lo, double hi);   // (lo, hi]
Range from_below(double lo, double hi);   // [lo, hi)

struct IntRange {
  std::int64_t lo = std::numeric_limits<std::int64_t>::min();
  std::int64_t hi = std::numeric_limits<std::int64_t>::max();
  bool contains(std::int64_t x) const { return x >= lo && x <= hi; }
  std::string describe() const;
};

// Hand-read shapes (the YAML reader, the JSON writer and the docs know each by name).
enum class Custom {
  kParameterList,      // learning.parameters: distinct basis names, in written order
  kRateOrMap,          // learning.adaptation_rate: one number or a mapping per parameter
  kAdaptationSystems,  // learning.adaptation_system: param: {A: n×n, B: n×1, C: 1×n}
  kTrustRegion,        // learning.trust_region: param: [min, max]
  kGainMatrix,         // learning.lowpass_gain: k×k in the order of parameters
  kInterval,           // limits.position: [min, max]
  kDriveFromAxis,      // map.drive_from_axis: a square list of lists (p = T q)
};

// When a changed value takes effect: at a restart only (the default, so that a new key is never
// taken for live without code that applies it), or live, at a reload (docs/reload.md). A
// section marked kLive makes every key inside it live.
enum class Apply : std::uint8_t { kRestart, kLive };

struct Field {
  std::string_view key;
  std::string_view unit;  // "" when dimensionless or not a number
  std::string_view doc;
  bool required = false;
  // Allowed values beyond the static range (a cross-field rule), for the docs table.
  std::string_view also = {};
  Apply apply = Apply::kRestart;
};

// A number for messages: the shortest of 6, 10 or 17 significant digits that reads back.
std::string num(double x);
// A computed number for messages, to 6 significant digits.
std::string approx(double x);
std::string join(const std::vector<std::string>& items, std::string_view sep = ", ");

// "must be <allowed> (got <x>)" for a value outside its range.
std::string out_of_range(const Range& range, double x);
std::string out_of_range(const IntRange& range, std::int64_t x);

}  // namespace stagectl::schema

namespace stagectl::schema {

// visit_fields(archive, P& p) is written once per struct for P and const P alike.
template <class P, class T>
concept Is = std::is_same_v<std::remove_const_t<P>, T>;

}  // namespace stagectl::schema
