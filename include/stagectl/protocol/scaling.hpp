#pragma once
// Physical units ↔ frame counts. The codec and `stagectl sim` both use these, so that the
// simulator quantises position and force exactly as the frames do.

#include <cmath>
#include <cstdint>

namespace stagectl {

struct FrameScaling {
  double counts_per_meter = 1.0e10;  // encoder.counts_per_meter
  double newton_per_count = 1.0e-6;  // actuator.newton_per_count
};

inline constexpr std::int64_t kPositionCountMax = (std::int64_t{1} << 47) - 1;  // signed 48-bit
inline constexpr std::int64_t kPositionCountMin = -(std::int64_t{1} << 47);
inline constexpr std::int64_t kForceCountMax = 2147483647;  // signed 32-bit
inline constexpr std::int64_t kForceCountMin = -2147483647 - 1;

// Rounds to the nearest count and saturates to the field's range (NaN → 0).
inline std::int64_t position_to_counts(double meters, const FrameScaling& s) {
  const double c = std::round(meters * s.counts_per_meter);
  if (!(c == c)) return 0;
  if (c >= static_cast<double>(kPositionCountMax)) return kPositionCountMax;
  if (c <= static_cast<double>(kPositionCountMin)) return kPositionCountMin;
  return static_cast<std::int64_t>(c);
}
inline double counts_to_position(std::int64_t counts, const FrameScaling& s) {
  return static_cast<double>(counts) / s.counts_per_meter;
}
inline std::int32_t force_to_counts(double newton, const FrameScaling& s) {
  const double c = std::round(newton / s.newton_per_count);
  if (!(c == c)) return 0;
  if (c >= static_cast<double>(kForceCountMax)) return static_cast<std::int32_t>(kForceCountMax);
  if (c <= static_cast<double>(kForceCountMin)) return static_cast<std::int32_t>(kForceCountMin);
  return static_cast<std::int32_t>(c);
}
inline double counts_to_force(std::int32_t counts, const FrameScaling& s) {
  return static_cast<double>(counts) * s.newton_per_count;
}
inline double quantize_position(double meters, const FrameScaling& s) {
  return counts_to_position(position_to_counts(meters, s), s);
}
inline double quantize_force(double newton, const FrameScaling& s) {
  return counts_to_force(force_to_counts(newton, s), s);
}

}  // namespace stagectl
