#pragma once
// Set-point sample: position and its first four time derivatives, all analytic.

namespace stagectl {

struct MotionBounds {
  double velocity = 1.0;      // v̄ [m/s]
  double acceleration = 1.0;  // ā [m/s²]
  double jerk = 1.0;          // j̄ [m/s³]
  double snap = 1.0;          // d̄ [m/s⁴]
};

struct SetpointSample {
  double position = 0.0;
  double velocity = 0.0;
  double acceleration = 0.0;
  double jerk = 0.0;
  double snap = 0.0;
};

}  // namespace stagectl
