#pragma once
// Physical units ↔ frame counts with the scaling of a configuration, as the real-time loop,
// the emulator and `stagectl sim` use them. Thin wrappers over the codec's conversions
// (stagectl/protocol/codec.hpp), so that every user quantises identically.

#include <cstdint>

#include "stagectl/protocol/codec.hpp"

namespace stagectl {

struct FrameScaling {
  double counts_per_meter = 1.0e10;  // encoder.counts_per_meter
  double newton_per_count = 1.0e-6;  // actuator.newton_per_count
};

// Round to the nearest count, saturating to the field's range (NaN → 0). Real-time safe.
inline std::int64_t position_to_counts(double meters, const FrameScaling& s) {
  return meters_to_counts(meters, s.counts_per_meter).counts;
}
inline double counts_to_position(std::int64_t counts, const FrameScaling& s) {
  return counts_to_meters(counts, s.counts_per_meter);
}
inline std::int32_t force_to_counts(double newton, const FrameScaling& s) {
  return newtons_to_counts(newton, s.newton_per_count).counts;
}
inline double counts_to_force(std::int32_t counts, const FrameScaling& s) {
  return counts_to_newtons(counts, s.newton_per_count);
}
inline double quantize_position(double meters, const FrameScaling& s) {
  return counts_to_position(position_to_counts(meters, s), s);
}
inline double quantize_force(double newton, const FrameScaling& s) {
  return counts_to_force(force_to_counts(newton, s), s);
}

}  // namespace stagectl
