// Ranges and number formatting of the parameter descriptions (see field.hpp).

#include "stagectl/schema/field.hpp"

#include <charconv>
#include <cmath>
#include <cstdlib>

namespace stagectl::schema {

namespace {

std::string format_g(double x, int precision) {
  char buffer[64];
  const auto result =
      std::to_chars(buffer, buffer + sizeof buffer, x, std::chars_format::general, precision);
  return std::string(buffer, result.ptr);
}

}  // namespace

std::string num(double x) {
  // The shortest of 6, 10 or 17 significant digits that reads back as x (as printf %g).
  std::string text;
  for (const int precision : {6, 10, 17}) {
    text = format_g(x, precision);
    if (!std::isfinite(x) || std::strtod(text.c_str(), nullptr) == x) break;
  }
  return text;
}

std::string approx(double x) {
  return format_g(x, 6);
}

std::string join(const std::vector<std::string>& items, std::string_view sep) {
  std::string out;
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (i != 0) out += sep;
    out += items[i];
  }
  return out;
}

bool Range::contains(double x) const {
  if (!std::isfinite(x)) return false;
  if (nonzero && x == 0.0) return false;
  if (lo_open ? !(x > lo) : !(x >= lo)) return false;
  if (hi_open ? !(x < hi) : !(x <= hi)) return false;
  return true;
}

std::string Range::describe() const {
  const bool has_lo = std::isfinite(lo);
  const bool has_hi = std::isfinite(hi);
  std::string text = "a finite number";
  if (nonzero) text = "a finite nonzero number";
  if (has_lo && has_hi) {
    text += std::string(" in ") + (lo_open ? "(" : "[") + num(lo) + ", " + num(hi) +
            (hi_open ? ")" : "]");
  } else if (has_lo) {
    text += std::string(lo_open ? " > " : " >= ") + num(lo);
  } else if (has_hi) {
    text += std::string(hi_open ? " < " : " <= ") + num(hi);
  }
  return text;
}

Range any() {
  return Range{};
}
Range positive() {
  Range r;
  r.lo = 0.0;
  r.lo_open = true;
  return r;
}
Range nonnegative() {
  Range r;
  r.lo = 0.0;
  return r;
}
Range nonzero() {
  Range r;
  r.nonzero = true;
  return r;
}
Range closed(double lo, double hi) {
  Range r;
  r.lo = lo;
  r.hi = hi;
  return r;
}
Range above_below(double lo, double hi) {
  Range r = closed(lo, hi);
  r.lo_open = true;
  r.hi_open = true;
  return r;
}
Range above_upto(double lo, double hi) {
  Range r = closed(lo, hi);
  r.lo_open = true;
  return r;
}
Range from_below(double lo, double hi) {
  Range r = closed(lo, hi);
  r.hi_open = true;
  return r;
}

std::string IntRange::describe() const {
  const bool has_lo = lo != std::numeric_limits<std::int64_t>::min();
  const bool has_hi = hi != std::numeric_limits<std::int64_t>::max();
  if (has_lo && has_hi) {
    return "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
  }
  if (has_lo) return "an integer >= " + std::to_string(lo);
  if (has_hi) return "an integer <= " + std::to_string(hi);
  return "an integer";
}

std::string out_of_range(const Range& range, double x) {
  return "must be " + range.describe() + " (got " + num(x) + ")";
}

std::string out_of_range(const IntRange& range, std::int64_t x) {
  return "must be " + range.describe() + " (got " + std::to_string(x) + ")";
}

}  // namespace stagectl::schema
