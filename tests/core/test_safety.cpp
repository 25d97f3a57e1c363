// The safety monitor's state machine: every cause trips, the first cause latches, the
// closed-loop checks pause in the safe state, clear() and auto-clear release it.

#include <gtest/gtest.h>

#include <cmath>

#include "stagectl/config/derived.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/protocol/messages.hpp"

namespace stagectl {
namespace {

SafetyLimits limits() {
  SafetyLimits l;
  l.encoder_timeout_cycles = 3;
  l.following_error_limit = 1e-3;
  l.force_limit = 500.0;
  l.force_limit_cycles = 4;
  l.auto_clear_cycles = 0;
  return l;
}

SafetyInput healthy() {
  SafetyInput in;
  in.encoder_fresh = true;
  in.encoder_status = EncoderStatus::kDriveEnabled;
  in.following_error = 1e-6;
  in.force_demand = 10.0;
  return in;
}

TEST(Safety, HealthyStaysOperational) {
  SafetyMonitor m(limits());
  for (int k = 0; k < 1000; ++k) {
    const auto d = m.rt_update(k, healthy());
    ASSERT_FALSE(d.safe_state);
    ASSERT_FALSE(d.tripped);
  }
  EXPECT_EQ(m.trips(), 0u);
}

TEST(Safety, EncoderTimeoutTripsExactlyAtTheConfiguredCount) {
  for (int timeout : {1, 3, 7}) {
    SafetyLimits l = limits();
    l.encoder_timeout_cycles = timeout;
    SafetyMonitor m(l);
    m.rt_update(0, healthy());
    SafetyInput missing = healthy();
    missing.encoder_fresh = false;
    int tripped_at = -1;
    for (int k = 1; k <= 20; ++k) {
      const auto d = m.rt_update(k, missing);
      if (d.tripped) {
        tripped_at = k;
        break;
      }
      ASSERT_FALSE(d.safe_state);
    }
    EXPECT_EQ(tripped_at, timeout) << "trip on the timeout-th missing cycle";
    EXPECT_EQ(m.latch().cause, SafetyCause::kEncoderTimeout);
    EXPECT_EQ(m.latch().cycle, timeout);
  }
}

TEST(Safety, IntermittentMissesBelowTheTimeoutDoNotTrip) {
  SafetyMonitor m(limits());
  SafetyInput missing = healthy();
  missing.encoder_fresh = false;
  for (int k = 0; k < 300; ++k) {
    const auto d = m.rt_update(k, k % 3 == 0 ? healthy() : missing);  // 2 missing in a row
    ASSERT_FALSE(d.safe_state) << k;
  }
}

TEST(Safety, FaultBitsTripWithTheirCause) {
  {
    SafetyMonitor m(limits());
    SafetyInput in = healthy();
    in.encoder_status |= EncoderStatus::kEncoderFault;
    EXPECT_TRUE(m.rt_update(5, in).tripped);
    EXPECT_EQ(m.latch().cause, SafetyCause::kEncoderFault);
    EXPECT_EQ(m.latch().cycle, 5);
  }
  {
    SafetyMonitor m(limits());
    SafetyInput in = healthy();
    in.encoder_status |= EncoderStatus::kDriveFault;
    EXPECT_TRUE(m.rt_update(0, in).tripped);
    EXPECT_EQ(m.latch().cause, SafetyCause::kDriveFault);
  }
}

TEST(Safety, FollowingErrorTripsAboveTheLimitEitherSignAndOnNaN) {
  for (double e : {1.01e-3, -1.01e-3, std::nan("")}) {
    SafetyMonitor m(limits());
    EXPECT_FALSE(m.rt_update(0, healthy()).safe_state);
    SafetyInput in = healthy();
    in.following_error = 0.99e-3;  // below: fine
    EXPECT_FALSE(m.rt_update(1, in).safe_state);
    in.following_error = e;
    EXPECT_TRUE(m.rt_update(2, in).tripped) << e;
    EXPECT_EQ(m.latch().cause, SafetyCause::kFollowingError);
  }
}

TEST(Safety, ForceLimitNeedsSustainedSaturation) {
  SafetyMonitor m(limits());
  SafetyInput in = healthy();
  in.force_demand = -600.0;
  for (int k = 0; k < 3; ++k) EXPECT_FALSE(m.rt_update(k, in).safe_state);
  in.force_demand = 100.0;  // one healthy cycle resets the count
  EXPECT_FALSE(m.rt_update(3, in).safe_state);
  in.force_demand = 500.0;
  for (int k = 4; k < 7; ++k) EXPECT_FALSE(m.rt_update(k, in).safe_state);
  EXPECT_TRUE(m.rt_update(7, in).tripped);
  EXPECT_EQ(m.latch().cause, SafetyCause::kForceLimit);
  EXPECT_DOUBLE_EQ(m.latch().value, 500.0);
}

TEST(Safety, FirstCauseLatchesAndFollowingErrorIsIgnoredWhileSafe) {
  SafetyMonitor m(limits());
  SafetyInput in = healthy();
  in.encoder_status |= EncoderStatus::kDriveFault;
  EXPECT_TRUE(m.rt_update(0, in).tripped);
  SafetyInput bad = healthy();
  bad.following_error = 1.0;  // the reference runs away from a stopped stage
  bad.force_demand = 1e6;
  for (int k = 1; k < 100; ++k) {
    const auto d = m.rt_update(k, bad);
    ASSERT_TRUE(d.safe_state);
    ASSERT_FALSE(d.tripped);
    ASSERT_EQ(d.cause, SafetyCause::kDriveFault);
  }
  EXPECT_EQ(m.trips(), 1u);
  m.clear();
  EXPECT_FALSE(m.safe_state());
  EXPECT_EQ(m.last_trip().cause, SafetyCause::kDriveFault);  // kept for the report
  EXPECT_TRUE(m.rt_update(100, bad).tripped);                // closed again: the error trips
  EXPECT_EQ(m.latch().cause, SafetyCause::kFollowingError);
}

TEST(Safety, NoAutoClearWhenNotConfigured) {
  SafetyMonitor m(limits());
  m.rt_trip(0, SafetyCause::kExternal);
  for (int k = 1; k < 100000; ++k) ASSERT_TRUE(m.rt_update(k, healthy()).safe_state);
}

TEST(Safety, AutoClearAfterTheConfiguredHealthyTime) {
  SafetyLimits l = limits();
  l.auto_clear_cycles = 50;
  SafetyMonitor m(l);
  SafetyInput faulty = healthy();
  faulty.encoder_status |= EncoderStatus::kEncoderFault;
  EXPECT_TRUE(m.rt_update(0, faulty).tripped);
  // The fault persists for 100 cycles: no clear while it lasts.
  for (int k = 1; k <= 100; ++k) ASSERT_TRUE(m.rt_update(k, faulty).safe_state);
  int cleared_at = -1;
  for (int k = 101; k < 300; ++k) {
    const auto d = m.rt_update(k, healthy());
    if (d.cleared) {
      cleared_at = k;
      break;
    }
    ASSERT_TRUE(d.safe_state);
  }
  EXPECT_EQ(cleared_at, 150) << "50 healthy cycles after the fault went away";
  EXPECT_FALSE(m.safe_state());
}

TEST(Safety, AutoClearWaitsForTheEncoderToComeBack) {
  SafetyLimits l = limits();
  l.auto_clear_cycles = 10;
  SafetyMonitor m(l);
  SafetyInput missing = healthy();
  missing.encoder_fresh = false;
  int k = 0;
  for (; k < 3; ++k) m.rt_update(k, missing);
  ASSERT_TRUE(m.safe_state());
  for (; k < 1000; ++k) ASSERT_TRUE(m.rt_update(k, missing).safe_state);
  for (int n = 0; n < 9; ++n, ++k) ASSERT_TRUE(m.rt_update(k, healthy()).safe_state);
  EXPECT_TRUE(m.rt_update(k, healthy()).cleared);
}

TEST(Safety, FromConfigAndBadLimits) {
  ControllerConfig c;
  c.loop.rate_hz = 10000;
  c.safety.encoder_timeout_cycles = 5;
  c.safety.following_error_limit = 2e-3;
  c.feedback.force_limit = 300;
  const SafetyLimits l = safety_limits_from_config(c);
  EXPECT_EQ(l.encoder_timeout_cycles, 5);
  EXPECT_DOUBLE_EQ(l.force_limit, 300);
  SafetyLimits bad = limits();
  bad.encoder_timeout_cycles = 0;
  EXPECT_THROW(SafetyMonitor{bad}, std::invalid_argument);
  EXPECT_EQ(safety_cause_name(SafetyCause::kEncoderTimeout), "encoder_timeout");
}

}  // namespace
}  // namespace stagectl
