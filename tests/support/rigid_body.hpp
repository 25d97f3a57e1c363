#pragma once
// The core tests' rigid body: a 4 kg mass servoed at 10 kHz by the PID and low-pass below, with
// the feedforward's mass 2 % high (m̂ = 1.02 m, so that θa* = −0.08 kg), learning off. Each test
// adds what it is about (learning, limits, safety) to a copy. Header-only; any thread.

#include "stagectl/config/config.hpp"

namespace stagectl::test {

inline constexpr double kRigidBodyMass = 4.0;  // [kg]

inline ControllerConfig rigid_body_servo_config() {
  ControllerConfig c;
  c.loop.rate_hz = 10000.0;
  c.trajectory = MotionBounds{1.0, 20.0, 2000.0, 5.0e5};
  c.feedback.pid.kp = 5.9218e5;
  c.feedback.pid.ki = 3.10e7;
  c.feedback.pid.kd = 1.5708e3;
  c.feedback.lowpass = LowpassParams{250.0, 0.5};
  c.feedback.force_limit = 500.0;
  c.feedforward.mass = 1.02 * kRigidBodyMass;
  c.learning.enabled = false;
  return c;
}

// The same, learning θa with the window estimator (T = 10 ms, ω_F = 2 rad/s, θ^IV = 1.5 m̂).
inline ControllerConfig rigid_body_learning_config() {
  ControllerConfig c = rigid_body_servo_config();
  constexpr auto a = static_cast<std::size_t>(Basis::kAcceleration);
  c.learning.enabled = true;
  c.learning.learn[a] = true;
  c.learning.estimator = EstimatorKind::kWindow;
  c.learning.horizon = 0.01;
  c.learning.adaptation_rate[a] = 2.0;
  c.learning.instruments[a] = 1.5 * c.feedforward.mass;
  c.learning.publish_hz = 1000.0;
  return c;
}

}  // namespace stagectl::test
