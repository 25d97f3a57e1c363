// The loop's trace tap (runtime/trace_tap.hpp): the stream keeps exactly the cycles whose k is
// a multiple of the decimation, a full ring drops and counts, the capture around a trigger
// holds exactly trace.pre_trigger_s before it and trace.post_trigger_s from it on, and
// rt_record allocates nothing (the allocation guard of tests/support).

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <thread>
#include <vector>

#include "stagectl/runtime/trace_tap.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

using test_support::AllocGuard;

TraceSample sample_at(std::int64_t k, bool faulted = false) {
  TraceSample s;
  s.k = k;
  s.t = static_cast<double>(k) * 1e-4;
  s.r = 1e-3 * static_cast<double>(k);
  s.y = s.r - 1e-9;
  s.e = s.r - s.y;
  s.u = 0.5 * static_cast<double>(k);
  s.u_ff = 0.25 * static_cast<double>(k);
  s.theta = {1.0, 2.0, 3.0, static_cast<double>(k)};
  s.state = faulted ? MachineState::kFault : MachineState::kEnabled;
  s.fault = faulted ? SafetyCause::kFollowingError : SafetyCause::kNone;
  return s;
}

TraceTapSettings settings(std::int64_t pre, std::int64_t post, std::size_t ring = 1 << 12) {
  TraceTapSettings s;
  s.ring_capacity = ring;
  s.pre_samples = pre;
  s.post_samples = post;
  return s;
}

TEST(TraceTap, StreamKeepsExactlyTheMultiplesOfTheDecimation) {
  for (const int decimate : {1, 3, 7, 10}) {
    TraceTap tap(settings(0, 1));
    const std::uint32_t epoch = tap.start_stream(decimate);
    for (std::int64_t k = 0; k < 1000; ++k) tap.rt_record(sample_at(k), false);
    tap.stop_stream();
    for (std::int64_t k = 1000; k < 1100; ++k) tap.rt_record(sample_at(k), false);
    std::vector<std::int64_t> ks;
    TraceSample s;
    while (tap.pop(s)) {
      EXPECT_EQ(s.epoch, epoch);
      EXPECT_EQ(s.u, 0.5 * static_cast<double>(s.k)) << "the values travel with their k";
      EXPECT_EQ(s.theta[3], static_cast<double>(s.k));
      ks.push_back(s.k);
    }
    const std::size_t expected = static_cast<std::size_t>((999 / decimate) + 1);
    ASSERT_EQ(ks.size(), expected) << "decimate " << decimate;
    for (std::size_t i = 0; i < ks.size(); ++i) {
      EXPECT_EQ(ks[i], static_cast<std::int64_t>(i) * decimate);
    }
    EXPECT_EQ(tap.overflows(), 0u);
  }
}

TEST(TraceTap, EachStreamHasItsOwnEpoch) {
  TraceTap tap(settings(0, 1));
  const std::uint32_t a = tap.start_stream(2);
  tap.rt_record(sample_at(0), false);
  tap.stop_stream();
  const std::uint32_t b = tap.start_stream(1);
  tap.rt_record(sample_at(1), false);
  EXPECT_NE(a, b);
  TraceSample s;
  ASSERT_TRUE(tap.pop(s));
  EXPECT_EQ(s.epoch, a);
  ASSERT_TRUE(tap.pop(s));
  EXPECT_EQ(s.epoch, b);
  EXPECT_FALSE(tap.pop(s));
}

TEST(TraceTap, AFullRingDropsAndCountsEverySampleItRefuses) {
  TraceTap tap(settings(0, 1, 64));
  ASSERT_EQ(tap.ring_capacity(), 64u);
  tap.start_stream(1);
  for (std::int64_t k = 0; k < 200; ++k) tap.rt_record(sample_at(k), false);
  EXPECT_EQ(tap.overflows(), 200u - 64u);
  // What is kept is the oldest: the writer sees a gap, not a reordering.
  TraceSample s;
  std::int64_t expected = 0;
  while (tap.pop(s)) EXPECT_EQ(s.k, expected++);
  EXPECT_EQ(expected, 64);
  // Once drained, the ring takes samples again.
  tap.rt_record(sample_at(200), false);
  ASSERT_TRUE(tap.pop(s));
  EXPECT_EQ(s.k, 200);
  EXPECT_EQ(tap.overflows(), 136u);
}

TEST(TraceTap, FaultCaptureHoldsExactlyThePreAndPostWindow) {
  constexpr std::int64_t kPre = 100, kPost = 50, kFault = 500;
  TraceTap tap(settings(kPre, kPost));
  std::vector<TraceSample> out;
  EXPECT_EQ(tap.read_capture(out).trigger, TraceTrigger::kNone);
  for (std::int64_t k = 0; k < 2000; ++k) {
    const bool faulted = k >= kFault;
    tap.rt_record(sample_at(k, faulted), k == kFault);
    if (k == kFault + kPost - 2) {
      EXPECT_FALSE(tap.capture_ready()) << "one post sample to go";
    }
  }
  ASSERT_TRUE(tap.capture_ready());
  EXPECT_EQ(tap.captures(), 1u);
  const TraceCaptureInfo info = tap.read_capture(out);
  EXPECT_EQ(info.trigger, TraceTrigger::kFault);
  EXPECT_EQ(info.cause, SafetyCause::kFollowingError);
  EXPECT_EQ(info.trigger_k, kFault);
  EXPECT_TRUE(info.complete);
  EXPECT_EQ(info.pre, static_cast<std::size_t>(kPre));
  EXPECT_EQ(info.post, static_cast<std::size_t>(kPost));
  ASSERT_EQ(out.size(), static_cast<std::size_t>(kPre + kPost));
  for (std::size_t i = 0; i < out.size(); ++i) {
    EXPECT_EQ(out[i].k, kFault - kPre + static_cast<std::int64_t>(i));
  }
  EXPECT_EQ(out[kPre - 1].fault, SafetyCause::kNone);
  EXPECT_EQ(out[kPre].fault, SafetyCause::kFollowingError);
  EXPECT_EQ(tap.missed_triggers(), 0u);

  // Re-armed, a command trigger captures again around the cycle after the request.
  tap.rearm();
  EXPECT_FALSE(tap.capture_ready());
  for (std::int64_t k = 2000; k < 2300; ++k) tap.rt_record(sample_at(k), false);
  tap.request_trigger();
  for (std::int64_t k = 2300; k < 2400; ++k) tap.rt_record(sample_at(k), false);
  ASSERT_TRUE(tap.capture_ready());
  const TraceCaptureInfo cmd = tap.read_capture(out);
  EXPECT_EQ(cmd.trigger, TraceTrigger::kCommand);
  EXPECT_EQ(cmd.trigger_k, 2300);
  ASSERT_EQ(out.size(), static_cast<std::size_t>(kPre + kPost));
  EXPECT_EQ(out.front().k, 2300 - kPre);
  EXPECT_EQ(out.back().k, 2300 + kPost - 1);
}

TEST(TraceTap, EarlyTriggerHasOnlyThePastThereIsAndLaterTriggersAreCountedNotTaken) {
  TraceTap tap(settings(100, 10));
  for (std::int64_t k = 0; k < 30; ++k) tap.rt_record(sample_at(k), k == 20);
  // The history had 20 cycles before the trigger; 10 from it on complete the capture. A trip
  // while the capture waits to be read is counted, not captured.
  tap.rt_record(sample_at(30), true);
  ASSERT_TRUE(tap.capture_ready());
  std::vector<TraceSample> out;
  const TraceCaptureInfo info = tap.read_capture(out);
  EXPECT_EQ(info.pre, 20u);
  EXPECT_EQ(info.post, 10u);
  EXPECT_EQ(out.front().k, 0);
  EXPECT_EQ(out.back().k, 29);
  EXPECT_EQ(tap.missed_triggers(), 1u);
}

TEST(TraceTap, CaptureCutShortByTheEndOfTheRunIsIncomplete) {
  TraceTap tap(settings(10, 100));
  for (std::int64_t k = 0; k < 50; ++k) tap.rt_record(sample_at(k), k == 40);
  EXPECT_FALSE(tap.capture_ready());
  std::vector<TraceSample> out;
  const TraceCaptureInfo info = tap.read_capture(out);  // the loop has "stopped"
  EXPECT_EQ(info.trigger, TraceTrigger::kFault);
  EXPECT_FALSE(info.complete);
  EXPECT_EQ(info.pre, 10u);
  EXPECT_EQ(info.post, 10u);
  ASSERT_EQ(out.size(), 20u);
  EXPECT_EQ(out.front().k, 30);
}

TEST(TraceTap, SettingsFromTheConfiguration) {
  ControllerConfig c;
  c.loop.rate_hz = 10000.0;
  c.trace.pre_trigger_s = 0.05;
  c.trace.post_trigger_s = 0.02;
  const TraceTapSettings s = trace_tap_settings(c);
  EXPECT_EQ(s.pre_samples, 500);
  EXPECT_EQ(s.post_samples, 200);
  EXPECT_DOUBLE_EQ(s.sample_time, 1e-4);
  c.trace.post_trigger_s = 0.0;
  EXPECT_EQ(trace_tap_settings(c).post_samples, 1) << "the trigger cycle itself";
}

// Every path of rt_record — stream push, full ring, history, trigger, post window, ready —
// with the guard armed. A control allocation proves the guard counts.
TEST(TraceTap, RtRecordAllocatesNothing) {
  TraceTap tap(settings(1000, 1000, 256));
  tap.start_stream(1);
  AllocGuard guard;
  for (std::int64_t k = 0; k < 5000; ++k) {
    if (k == 3000) tap.request_trigger();
    tap.rt_record(sample_at(k, k >= 1500), k == 1500);
  }
  EXPECT_EQ(guard.stop(), 0u);
  EXPECT_GT(tap.overflows(), 0u) << "the full-ring path ran";
  EXPECT_TRUE(tap.capture_ready());
  EXPECT_GE(tap.missed_triggers(), 1u) << "the ready path ran";

  AllocGuard control;
  auto* p = new std::vector<int>(16);
  delete p;
  EXPECT_GE(control.stop(), 1u) << "the guard sees allocations";
}

TEST(TraceTap, WriterOnAnotherThreadSeesEveryDecimatedSampleOnce) {
  TraceTap tap(settings(10, 10, 1 << 10));
  tap.start_stream(4);
  std::atomic<bool> done{false};
  std::vector<std::int64_t> ks;
  std::thread writer([&] {
    TraceSample s;
    for (;;) {
      const bool finished = done.load(std::memory_order_acquire);
      while (tap.pop(s)) ks.push_back(s.k);
      if (finished) break;
      std::this_thread::yield();
    }
  });
  for (std::int64_t k = 0; k < 200000; ++k) {
    tap.rt_record(sample_at(k), false);
    if (k % 256 == 0) std::this_thread::yield();
  }
  done.store(true, std::memory_order_release);
  writer.join();
  // What was not dropped arrived once and in order.
  EXPECT_EQ(ks.size() + tap.overflows(), 50000u);
  for (std::size_t i = 1; i < ks.size(); ++i) {
    ASSERT_GT(ks[i], ks[i - 1]);
    ASSERT_EQ(ks[i] % 4, 0);
  }
}

}  // namespace
}  // namespace stagectl
