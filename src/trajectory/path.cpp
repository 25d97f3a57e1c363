#include "stagectl/trajectory/path.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace stagectl {

namespace {

// The largest b <= candidate with fl(magnitude · b) <= bound: fl(|c|·fl(b/|c|)) may exceed b by
// an ulp, and an axis bound must hold as written, not to rounding. One or two steps at most.
double within(double candidate, double magnitude, double bound) {
  double b = candidate;
  while (magnitude * b > bound && b > 0.0) b = std::nextafter(b, 0.0);
  return b;
}

}  // namespace

MotionBounds bounds_along_path(std::span<const double> cosine,
                               std::span<const MotionBounds> bounds) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  MotionBounds b{kInf, kInf, kInf, kInf};
  const std::size_t n = std::min(cosine.size(), bounds.size());
  for (std::size_t i = 0; i < n; ++i) {
    const double c = std::abs(cosine[i]);
    if (!(c > 0.0)) continue;  // a held axis does not bound the path
    b.velocity = std::fmin(b.velocity, bounds[i].velocity / c);
    b.acceleration = std::fmin(b.acceleration, bounds[i].acceleration / c);
    b.jerk = std::fmin(b.jerk, bounds[i].jerk / c);
    b.snap = std::fmin(b.snap, bounds[i].snap / c);
  }
  for (std::size_t i = 0; i < n; ++i) {
    const double c = std::abs(cosine[i]);
    if (!(c > 0.0)) continue;
    b.velocity = within(b.velocity, c, bounds[i].velocity);
    b.acceleration = within(b.acceleration, c, bounds[i].acceleration);
    b.jerk = within(b.jerk, c, bounds[i].jerk);
    b.snap = within(b.snap, c, bounds[i].snap);
  }
  return b;
}

CoordinatedMove CoordinatedMove::plan(std::span<const double> start, std::span<const double> target,
                                      std::span<const MotionBounds> axis_bounds) {
  const std::size_t n = start.size();
  if (target.size() != n || axis_bounds.size() != n) {
    throw std::invalid_argument("CoordinatedMove::plan: " + std::to_string(n) + " starts, " +
                                std::to_string(target.size()) + " targets and " +
                                std::to_string(axis_bounds.size()) +
                                " bounds; give one of each per axis");
  }
  if (n > kMaxAxes) {
    throw std::invalid_argument("CoordinatedMove::plan: " + std::to_string(n) + " axes, at most " +
                                std::to_string(kMaxAxes));
  }
  CoordinatedMove m;
  m.axis_count_ = n;
  m.line_.axis_count = n;
  std::array<double, kMaxAxes> displacement{};
  double largest = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(start[i]) || !std::isfinite(target[i])) {
      throw std::invalid_argument("CoordinatedMove::plan: axis " + std::to_string(i) +
                                  ": start and target must be finite");
    }
    // Move::plan's own check of the bounds, for every axis, moving or not.
    (void)Move::plan(0.0, 0.0, axis_bounds[i]);
    displacement[i] = target[i] - start[i];
    if (!std::isfinite(displacement[i])) {
      throw std::invalid_argument("CoordinatedMove::plan: axis " + std::to_string(i) +
                                  ": target − start overflows");
    }
    largest = std::fmax(largest, std::abs(displacement[i]));
    m.line_.origin[i] = start[i];
  }
  if (largest == 0.0) {
    // Nothing moves: every axis rests at its start for a move of duration 0.
    m.path_ = Move::plan(0.0, 0.0, axis_bounds.empty() ? MotionBounds{} : axis_bounds[0]);
    for (std::size_t i = 0; i < n; ++i) m.axis_[i] = Move::plan(start[i], 0.0, axis_bounds[i]);
    return m;
  }
  // L = m √(Σ (d_i/m)²): no overflow or underflow of the squares, and exactly |d| (each ratio
  // ±1 or 0) when one axis moves.
  double sum = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double r = displacement[i] / largest;
    sum += r * r;
  }
  const double length = largest * std::sqrt(sum);
  for (std::size_t i = 0; i < n; ++i) m.line_.cosine[i] = displacement[i] / length;
  const std::span<const double> cosine(m.line_.cosine.data(), n);
  m.path_ = Move::plan(0.0, length, bounds_along_path(cosine, axis_bounds));
  for (std::size_t i = 0; i < n; ++i) {
    m.axis_[i] = Move::along_path(m.path_, start[i], m.line_.cosine[i], displacement[i]);
  }
  return m;
}

PathState CoordinatedMove::state_at(double t) const {
  PathState s;
  s.line = line_;
  s.along = path_.sample(t);
  return s;
}

}  // namespace stagectl
