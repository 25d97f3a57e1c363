// The safety monitor: every cause trips with its stop category, the first cause latches, the
// closed-loop checks run only while the loop is closed, only rt_clear() releases the latch,
// samples lost in a sequence jump count as missed cycles.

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
  return l;
}

SafetyInput healthy() {
  SafetyInput in;
  in.encoder_fresh = true;
  in.encoder_status = EncoderStatus::kDriveEnabled;
  in.following_error = 1e-6;
  in.force_demand = 10.0;
  in.closed = true;
  return in;
}

TEST(Safety, HealthyStaysOperational) {
  SafetyMonitor m(limits());
  for (int k = 0; k < 1000; ++k) {
    const auto d = m.rt_update(k, healthy());
    ASSERT_FALSE(d.latched);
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
      ASSERT_FALSE(d.latched);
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
    ASSERT_FALSE(d.latched) << k;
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
    EXPECT_FALSE(m.rt_update(0, healthy()).latched);
    SafetyInput in = healthy();
    in.following_error = 0.99e-3;  // below: fine
    EXPECT_FALSE(m.rt_update(1, in).latched);
    in.following_error = e;
    EXPECT_TRUE(m.rt_update(2, in).tripped) << e;
    EXPECT_EQ(m.latch().cause, SafetyCause::kFollowingError);
  }
}

TEST(Safety, ForceLimitNeedsSustainedSaturation) {
  SafetyMonitor m(limits());
  SafetyInput in = healthy();
  in.force_demand = -600.0;
  for (int k = 0; k < 3; ++k) EXPECT_FALSE(m.rt_update(k, in).latched);
  in.force_demand = 100.0;  // one healthy cycle resets the count
  EXPECT_FALSE(m.rt_update(3, in).latched);
  in.force_demand = 500.0;
  for (int k = 4; k < 7; ++k) EXPECT_FALSE(m.rt_update(k, in).latched);
  EXPECT_TRUE(m.rt_update(7, in).tripped);
  EXPECT_EQ(m.latch().cause, SafetyCause::kForceLimit);
  EXPECT_DOUBLE_EQ(m.latch().value, 500.0);
}

TEST(Safety, FirstCauseLatchesAndTheDetectedCauseIsStillReported) {
  SafetyMonitor m(limits());
  SafetyInput in = healthy();
  in.encoder_status |= EncoderStatus::kDriveFault;
  EXPECT_TRUE(m.rt_update(0, in).tripped);
  SafetyInput bad = healthy();
  bad.following_error = 1.0;
  for (int k = 1; k < 100; ++k) {
    const auto d = m.rt_update(k, bad);
    ASSERT_TRUE(d.latched);
    ASSERT_FALSE(d.tripped);
    ASSERT_EQ(d.detected, SafetyCause::kFollowingError);  // escalation needs to see it
  }
  EXPECT_EQ(m.latch().cause, SafetyCause::kDriveFault);
  EXPECT_EQ(m.trips(), 1u);
  m.rt_clear();
  EXPECT_FALSE(m.latched());
  EXPECT_EQ(m.last_trip().cause, SafetyCause::kDriveFault);  // kept for the report
  EXPECT_TRUE(m.rt_update(100, bad).tripped);
  EXPECT_EQ(m.latch().cause, SafetyCause::kFollowingError);
}

TEST(Safety, ClosedLoopChecksOnlyWhileClosed) {
  SafetyMonitor m(limits());
  SafetyInput open = healthy();
  open.closed = false;  // disabled: the error and the force are not the loop's
  open.following_error = 1.0;
  open.force_demand = 1e6;
  for (int k = 0; k < 100; ++k) ASSERT_FALSE(m.rt_update(k, open).latched);
}

TEST(Safety, NothingClearsTheLatchButTheClear) {
  SafetyMonitor m(limits());
  m.rt_trip(0, SafetyCause::kExternal);
  for (int k = 1; k < 100000; ++k) ASSERT_TRUE(m.rt_update(k, healthy()).latched);
  m.rt_clear();
  EXPECT_FALSE(m.rt_update(100000, healthy()).latched);
}

TEST(Safety, LostSamplesCountAsConsecutiveMissedCycles) {
  SafetyMonitor m(limits());  // timeout 3
  SafetyInput jump = healthy();
  jump.lost_samples = 2;  // one frame arrived after two were lost: 2 < 3
  EXPECT_FALSE(m.rt_update(0, jump).latched);
  SafetyInput missing = healthy();
  missing.encoder_fresh = false;
  EXPECT_FALSE(m.rt_update(1, missing).latched);  // 1 missed
  jump.lost_samples = 2;                          // 1 + 2 = 3 consecutive
  const auto d = m.rt_update(2, jump);
  EXPECT_TRUE(d.tripped);
  EXPECT_EQ(m.latch().cause, SafetyCause::kEncoderTimeout);
  EXPECT_DOUBLE_EQ(m.latch().value, 3.0);
}

TEST(Safety, AWaitWithoutAFrameInTheDriveClockIsNotAMissedCycle) {
  SafetyMonitor m(limits());
  SafetyInput wait = healthy();
  wait.encoder_fresh = false;
  wait.missed_cycles = 0;  // encoder clock: counted in the drive's samples only
  for (int k = 0; k < 1000; ++k) ASSERT_FALSE(m.rt_update(k, wait).latched);
}

TEST(Safety, WarningBandIsACategoryOneCauseAndTheLimitCategoryZero) {
  SafetyLimits l = limits();
  l.following_error_warning = 0.5e-3;
  SafetyMonitor m(l);
  SafetyInput in = healthy();
  in.following_error = 0.4e-3;
  EXPECT_FALSE(m.rt_update(0, in).latched);
  in.following_error = -0.6e-3;
  auto d = m.rt_update(1, in);
  EXPECT_TRUE(d.tripped);
  EXPECT_EQ(d.detected, SafetyCause::kFollowingErrorWarning);
  EXPECT_EQ(stop_category(d.detected), StopCategory::kControlled);
  in.following_error = 1.5e-3;
  d = m.rt_update(2, in);
  EXPECT_EQ(d.detected, SafetyCause::kFollowingError);
  EXPECT_EQ(stop_category(d.detected), StopCategory::kImmediate);
}

TEST(Safety, CategoriesOfTheIssueCauses) {
  for (SafetyCause c :
       {SafetyCause::kEncoderTimeout, SafetyCause::kDriveFault, SafetyCause::kForceLimit,
        SafetyCause::kBusOff, SafetyCause::kFollowingError, SafetyCause::kNoDevice,
        SafetyCause::kNetDown, SafetyCause::kPeerLost}) {
    EXPECT_EQ(stop_category(c), StopCategory::kImmediate) << safety_cause_name(c);
  }
  for (SafetyCause c : {SafetyCause::kErrorPassive, SafetyCause::kFollowingErrorWarning,
                        SafetyCause::kLearningDiverged}) {
    EXPECT_EQ(stop_category(c), StopCategory::kControlled) << safety_cause_name(c);
  }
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
