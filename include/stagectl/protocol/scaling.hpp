#pragma once
// Physical units ↔ frame counts with the scaling of a configuration, as the real-time loop,
// the emulator and `stagectl sim` use them. Thin wrappers over the codec's conversions
// (stagectl/protocol/codec.hpp), so that every user quantises identically.
//
// position = counts / counts_per_meter + offset_m and force = counts · newton_per_count
// (docs/protocol.md, "Units and quantisation"). A negative scale is an encoder or an actuator
// that counts the other way; zero is no scale. Both directions use the same formula, so a
// negative sign changes the counts on the bus and nothing else: round() is symmetric and a
// division or multiplication by −s is exactly the negation of the one by s.

#include <cstdint>

#include "stagectl/protocol/codec.hpp"

namespace stagectl {

struct FrameScaling {
  double counts_per_meter = 1.0e10;  // encoder.counts_per_meter (nonzero)
  double newton_per_count = 1.0e-6;  // actuator.newton_per_count (nonzero)
  double offset_m = 0.0;             // encoder.offset_m: the position at count 0 [m]
};

// Round to the nearest count, saturating to the field's range (NaN → 0). Real-time safe.
inline std::int64_t position_to_counts(double meters, const FrameScaling& s) {
  return meters_to_counts(meters - s.offset_m, s.counts_per_meter).counts;
}
inline double counts_to_position(std::int64_t counts, const FrameScaling& s) {
  return counts_to_meters(counts, s.counts_per_meter) + s.offset_m;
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

// The three scales checked as check_counts_per_meter, check_newton_per_count and
// check_position_offset do; throws std::invalid_argument naming the key.
inline void check_frame_scaling(const FrameScaling& s) {
  check_counts_per_meter(s.counts_per_meter);
  check_newton_per_count(s.newton_per_count);
  check_position_offset(s.offset_m);
}

}  // namespace stagectl
