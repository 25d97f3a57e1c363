// The map between axes and drives (stagectl/kinematics/axis_map.hpp): p = T q, q = T⁻¹ p,
// f = T⁻ᵀ F, F = Tᵀ f. Round trips, the virtual-work identity and a beam of two drives.

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include "stagectl/kinematics/axis_map.hpp"

namespace stagectl {
namespace {

// Two drives at ±d/2 from the centre of a beam, axes translation z and yaw φ (small
// angles): p1 = z + (d/2) φ, p2 = z − (d/2) φ.
constexpr double kHalfSpan = 0.4;  // [m]
AxisMap beam() {
  return AxisMap::constant(2, {1.0, kHalfSpan, 1.0, -kHalfSpan});
}

TEST(AxisMap, IdentityCopiesExactly) {
  const AxisMap map = AxisMap::identity(3);
  const AxisVector q{0.1, -0.2, 1e-300};
  AxisVector p{}, back{}, f{};
  map.rt_drive_positions(q, q, p);
  map.rt_axis_positions(q, p, back);
  map.rt_drive_forces(q, q, f);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(p[i], q[i]);
    EXPECT_EQ(back[i], q[i]);
    EXPECT_EQ(f[i], q[i]);
  }
}

TEST(AxisMap, BeamNumbers) {
  const AxisMap map = beam();
  // 1 mm up and 1 mrad of yaw: the drives at 1 ± 0.4 mm.
  const AxisVector q{1e-3, 1e-3};
  AxisVector p{};
  map.rt_drive_positions(q, q, p);
  EXPECT_NEAR(p[0], 1.4e-3, 1e-18);
  EXPECT_NEAR(p[1], 0.6e-3, 1e-18);
  // A force of 10 N on the translation and a torque of 2 N·m: each drive pushes half the force
  // and the couple ±τ/(2·d/2) = ±2.5 N.
  const AxisVector F{10.0, 2.0};
  AxisVector f{};
  map.rt_drive_forces(q, F, f);
  EXPECT_NEAR(f[0], 5.0 + 2.5, 1e-12);
  EXPECT_NEAR(f[1], 5.0 - 2.5, 1e-12);
  // And back: Tᵀ f is the axis force and torque.
  AxisVector back{};
  map.rt_axis_forces(q, f, back);
  EXPECT_NEAR(back[0], 10.0, 1e-12);
  EXPECT_NEAR(back[1], 2.0, 1e-12);
  EXPECT_NEAR(map.condition_number(), 1.0 / kHalfSpan, 1e-12);  // singular values √2, 0.4·√2
}

TEST(AxisMap, RoundTripAndVirtualWork) {
  const AxisMap map = AxisMap::constant(3, {1.0, 0.2, -0.3, 0.1, 1.5, 0.0, -0.4, 0.3, 0.8});
  const AxisVector q{0.12, -0.05, 0.33};
  AxisVector p{}, back{};
  map.rt_drive_positions(q, q, p);
  map.rt_axis_positions(q, p, back);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_NEAR(back[i], q[i], 1e-15);
  // Fᵀ q̇ = fᵀ ṗ for any velocity q̇ (ṗ = T q̇) when f = T⁻ᵀ F: the map neither makes nor
  // loses power.
  const AxisVector F{3.0, -7.0, 0.5};
  const AxisVector qdot{0.4, 0.9, -1.3};
  AxisVector f{}, pdot{};
  map.rt_drive_forces(q, F, f);
  map.rt_drive_positions(q, qdot, pdot);
  double axis_power = 0.0, drive_power = 0.0;
  for (std::size_t i = 0; i < 3; ++i) {
    axis_power += F[i] * qdot[i];
    drive_power += f[i] * pdot[i];
  }
  EXPECT_NEAR(drive_power, axis_power, 1e-13 * std::abs(axis_power));
}

TEST(AxisMap, RefusesWhatIsNotAMap) {
  EXPECT_THROW(AxisMap::identity(0), std::invalid_argument);
  EXPECT_THROW(AxisMap::identity(kMaxAxes + 1), std::invalid_argument);
  EXPECT_THROW(AxisMap::constant(2, {1.0, 0.0, 0.0}), std::invalid_argument);
  EXPECT_THROW(AxisMap::constant(2, {1.0, 2.0, 2.0, 4.0}), std::invalid_argument);
  EXPECT_THROW(AxisMap::constant(2, {1.0, NAN, 0.0, 1.0}), std::invalid_argument);
  EXPECT_THROW(AxisMap::constant(2, {1.0, 0.0, 0.0, 1e-7}), std::invalid_argument);
  EXPECT_NO_THROW(AxisMap::constant(2, {1.0, 0.0, 0.0, 1e-5}));
  EXPECT_EQ(AxisMap::constant(2, {0.0, 1.0, 1.0, 0.0}).kind().name, "constant");
}

}  // namespace
}  // namespace stagectl
