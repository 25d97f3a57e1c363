// The runtime's parts on their own: deadline arithmetic and the periodic timer (overruns are
// skipped, never caught up in a burst), the real-time set-up report, signal flags, the
// emulator core's protocol behaviour and faults, and the learning worker's overflow handling.

#include <gtest/gtest.h>
#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/emulator/emulator.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/os/realtime.hpp"
#include "stagectl/os/signals.hpp"
#include "stagectl/runtime/learning_worker.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {
namespace {

std::string source(const std::string& relative) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + relative;
}

TEST(Deadlines, PeriodsToSkip) {
  EXPECT_EQ(periods_to_skip(1000, 999, 100), 0);
  EXPECT_EQ(periods_to_skip(1000, 1000, 100), 1);  // exactly on it: cannot be served
  EXPECT_EQ(periods_to_skip(1000, 1099, 100), 1);
  EXPECT_EQ(periods_to_skip(1000, 1100, 100), 2);
  EXPECT_EQ(periods_to_skip(1000, 1350, 100), 4);
}

TEST(Deadlines, GridIsCommonToEveryCaller) {
  const std::int64_t period = 100'000;
  for (std::int64_t now : {0LL, 1LL, 99'999LL, 100'000LL, 123'456'789LL}) {
    const std::int64_t d = next_grid_deadline(now, period, 0);
    EXPECT_GT(d, now);
    EXPECT_LE(d - now, period);
    EXPECT_EQ(d % period, 0);
    const std::int64_t e = next_grid_deadline(now, period, -25'000);
    EXPECT_GT(e, now);
    EXPECT_EQ((e + 25'000) % period, 0);
  }
}

TEST(PeriodicTimer, KeepsTheRateAndSkipsOverrunsWithoutBurst) {
  // 10 ms: coarse enough that a thread descheduled for milliseconds on a loaded machine still
  // wakes within the periods this test counts.
  constexpr std::int64_t kPeriod = 10'000'000;
  PeriodicTimer timer(kPeriod);
  const std::int64_t start = monotonic_ns() + kPeriod;
  timer.start(start);
  TimerTick first = timer.wait_next();
  EXPECT_GE(first.wake_ns, first.deadline_ns);
  EXPECT_EQ(first.deadline_ns, start);
  // A cycle that overruns by 3.4 periods.
  sleep_until_ns(first.deadline_ns + 34 * kPeriod / 10);
  const TimerTick late = timer.wait_next();
  // The deadlines that passed are skipped (D1, D2; D3 at 3 T is within half a period of the
  // wake-up and served late, later ones only if this thread woke later still): the deadline
  // served is never more than half a period behind the end of the overrun.
  EXPECT_GE(late.skipped, 2);
  EXPECT_GT(late.deadline_ns, first.deadline_ns + 34 * kPeriod / 10 - kPeriod / 2);
  EXPECT_EQ(late.index, 1 + late.skipped);
  EXPECT_EQ(late.deadline_ns, start + late.index * kPeriod);
  EXPECT_GE(timer.overruns(), 1u);
  EXPECT_EQ(timer.skipped_periods(), static_cast<std::uint64_t>(late.skipped));
  // The following tick is one period later, not back-to-back.
  const TimerTick next = timer.wait_next();
  EXPECT_EQ(next.deadline_ns, late.deadline_ns + kPeriod);
  EXPECT_GE(next.wake_ns, next.deadline_ns);
}

TEST(Realtime, ReportSaysWhatFailedAndHowToFix) {
  RealtimeReport report;
  std::thread([&] {
    // Priority 200 is outside SCHED_FIFO's 1..99; CPU 100000 beyond any machine.
    report = apply_thread_realtime(ThreadRealtimeRequest{200, 100000, 4096, "rt-test"});
  }).join();
  ASSERT_EQ(report.steps.size(), 3u);
  EXPECT_FALSE(report.all_ok());
  const auto failures = report.failures();
  ASSERT_EQ(failures.size(), 2u);
  EXPECT_NE(failures[0].find("CPU affinity 100000"), std::string::npos);
  EXPECT_NE(failures[0].find("fix:"), std::string::npos);
  EXPECT_NE(failures[1].find("SCHED_FIFO priority 200"), std::string::npos);
  EXPECT_NE(failures[1].find("1..99"), std::string::npos);
  EXPECT_NE(report.describe().find("FAILED"), std::string::npos);
  EXPECT_NO_THROW(enforce_realtime(report, false, "test"));
  EXPECT_THROW(enforce_realtime(report, true, "test"), RealtimeError);
  // Nothing requested: nothing fails, nothing throws.
  RealtimeReport none;
  std::thread([&] { none = apply_thread_realtime(ThreadRealtimeRequest{0, -1, 0, ""}); }).join();
  EXPECT_TRUE(none.all_ok());
  EXPECT_NO_THROW(enforce_realtime(none, true, "test"));
}

// avoid_cpu: the thread keeps every CPU it had but that one (what the daemon's threads other
// than the loop get with loop.cpu set); with that CPU the only one, the step fails and says so,
// and the mask is left as it was.
TEST(Realtime, AvoidCpuKeepsEveryOtherAllowedCpu) {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  ASSERT_EQ(sched_getaffinity(0, sizeof(allowed), &allowed), 0);
  int first = -1;
  for (int c = 0; c < CPU_SETSIZE && first < 0; ++c) {
    if (CPU_ISSET(c, &allowed)) first = c;
  }
  ASSERT_GE(first, 0);
  ThreadRealtimeRequest request;
  request.prefault_stack_bytes = 0;
  request.timer_slack_ns = 0;
  request.avoid_cpu = first;
  if (CPU_COUNT(&allowed) > 1) {
    RealtimeReport report;
    cpu_set_t after;
    CPU_ZERO(&after);
    std::thread([&] {
      report = apply_thread_realtime(request);
      pthread_getaffinity_np(pthread_self(), sizeof(after), &after);
    }).join();
    ASSERT_EQ(report.steps.size(), 1u);
    EXPECT_TRUE(report.all_ok()) << report.describe();
    EXPECT_EQ(report.steps[0].what, "CPU affinity: all but " + std::to_string(first));
    EXPECT_FALSE(CPU_ISSET(first, &after));
    EXPECT_EQ(CPU_COUNT(&after), CPU_COUNT(&allowed) - 1);
  }
  // The only CPU: pin a thread to it first, then ask it to keep off it.
  RealtimeReport only;
  cpu_set_t after_only;
  CPU_ZERO(&after_only);
  std::thread([&] {
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET(static_cast<std::size_t>(first), &one);
    pthread_setaffinity_np(pthread_self(), sizeof(one), &one);
    only = apply_thread_realtime(request);
    pthread_getaffinity_np(pthread_self(), sizeof(after_only), &after_only);
  }).join();
  ASSERT_EQ(only.steps.size(), 1u);
  EXPECT_FALSE(only.all_ok());
  EXPECT_NE(only.describe().find("the only CPU"), std::string::npos) << only.describe();
  EXPECT_TRUE(CPU_ISSET(first, &after_only));
  EXPECT_EQ(CPU_COUNT(&after_only), 1);
}

TEST(Signals, HandlersOnlySetFlags) {
  install_signal_handlers();
  reset_stop_flag();
  EXPECT_FALSE(stop_requested());
  const std::uint32_t usr1 = usr1_count();
  std::raise(SIGUSR1);
  EXPECT_EQ(usr1_count(), usr1 + 1);
  const std::uint32_t usr2 = usr2_count();
  std::raise(SIGUSR2);  // its default action would end the process
  EXPECT_EQ(usr2_count(), usr2 + 1);
  EXPECT_EQ(usr1_count(), usr1 + 1);
  EXPECT_FALSE(stop_requested());
  std::raise(SIGTERM);
  EXPECT_TRUE(stop_requested());
  EXPECT_EQ(stop_signal(), SIGTERM);
  reset_stop_flag();
  std::raise(SIGINT);
  EXPECT_TRUE(stop_requested());
  EXPECT_EQ(stop_signal(), SIGINT);
  reset_stop_flag();
}

struct Drive {
  PlantParams plant = load_plant_config(source("config/plant/three-body.yaml"));
  EmulatorSettings settings;
  Drive() { settings.lockstep = true; }
};

TEST(EmulatorCore, LockstepAppliesOnlyTheEchoOfTheCurrentSample) {
  Drive d;
  d.plant.quantization = 0.0;
  EmulatorCore core(d.plant, d.settings);
  CanFrame enc;
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  EXPECT_EQ(enc.id, encoder_id(1));
  EncoderMessage m;
  ASSERT_EQ(decode_encoder(enc, 1, m), DecodeStatus::kOk);
  EXPECT_EQ(m.sequence, 0);
  EXPECT_EQ(m.status & EncoderStatus::kDriveEnabled, 0);
  // An echo of another sample is stale; the echo of sample 0 is accepted.
  EXPECT_FALSE(core.drive_offer(encode_actuator({1000000, 7, true}, 1, true)));
  EXPECT_EQ(core.counters().actuator_stale, 1u);
  EXPECT_TRUE(core.drive_offer(encode_actuator({1000000, 0, true}, 1, true)));  // 1 N
  core.drive_step();
  // 1 N on the 4 kg chain for 100 µs from rest: x = F t² / (2 m) on the rigid body, and the
  // force body (1 kg, springs 4e7) starts faster; bound it between the two.
  const double t = 1e-4;
  EXPECT_GT(core.plant().true_position(), 1.0 * t * t / (2 * 4.0));
  EXPECT_LT(core.plant().true_position(), 1.0 * t * t / (2 * 1.0) * 1.0001);
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  ASSERT_EQ(decode_encoder(enc, 1, m), DecodeStatus::kOk);
  EXPECT_EQ(m.sequence, 1);
  EXPECT_NE(m.status & EncoderStatus::kDriveEnabled, 0);
  EXPECT_EQ(m.position_counts,
            position_to_counts(core.plant().measured_position(), d.settings.scaling));
  // enable = 0: zero force whatever the force field says.
  EXPECT_TRUE(core.drive_offer(encode_actuator({1000000, 1, false}, 1, true)));
  const double v_before = core.plant().velocity_of(0);
  core.drive_step();
  EXPECT_EQ(core.counters().disabled_cycles, 1u);
  EXPECT_LE(core.plant().velocity_of(0), v_before + 1e-12);
  // A malformed frame is rejected and counted.
  CanFrame bad = encode_actuator({5, 2, true}, 1, true);
  bad.length = 7;
  EXPECT_FALSE(core.drive_offer(bad));
  EXPECT_EQ(core.counters().actuator_rejected, 1u);
}

TEST(EmulatorCore, FaultsStopCorruptFaultBit) {
  Drive d;
  d.settings.fault_after_cycles = 2;
  d.settings.fault = EmulatorFault::kCorrupt;
  {
    EmulatorCore core(d.plant, d.settings);
    CanFrame enc;
    EncoderMessage m;
    for (int k = 0; k < 2; ++k) {
      ASSERT_TRUE(core.drive_encoder_frame(enc));
      core.drive_step();
    }
    ASSERT_TRUE(core.drive_encoder_frame(enc));  // sample 2: corrupt
    EXPECT_EQ(decode_encoder(enc, 1, m), DecodeStatus::kReservedBits);
    EXPECT_TRUE(core.drive_frame_unanswerable());
    core.drive_step();                           // the drive's clock runs on
    ASSERT_TRUE(core.drive_encoder_frame(enc));  // a one-frame burst: sample 3 is fine again
    EXPECT_EQ(decode_encoder(enc, 1, m), DecodeStatus::kOk);
    EXPECT_EQ(m.sequence, 3);
    EXPECT_FALSE(core.drive_frame_unanswerable());
    EXPECT_EQ(core.active_fault(), EmulatorFault::kNone);
  }
  d.settings.fault = EmulatorFault::kStop;
  {
    EmulatorCore core(d.plant, d.settings);
    CanFrame enc;
    for (int k = 0; k < 2; ++k) {
      ASSERT_TRUE(core.drive_encoder_frame(enc));
      core.drive_step();
    }
    EXPECT_FALSE(core.drive_encoder_frame(enc));
    EXPECT_EQ(core.active_fault(), EmulatorFault::kStop);
  }
  d.settings.fault = EmulatorFault::kFaultBit;
  {
    EmulatorCore core(d.plant, d.settings);
    CanFrame enc;
    EncoderMessage m;
    for (int k = 0; k < 3; ++k) {
      ASSERT_TRUE(core.drive_encoder_frame(enc));
      ASSERT_EQ(decode_encoder(enc, 1, m), DecodeStatus::kOk);
      EXPECT_EQ((m.status & EncoderStatus::kDriveFault) != 0, k >= 2) << k;
      core.drive_step();
    }
  }
  EXPECT_EQ(parse_emulator_fault("fault-bit"), EmulatorFault::kFaultBit);
  EXPECT_EQ(parse_emulator_fault("drop"), EmulatorFault::kDrop);
  EXPECT_THROW(parse_emulator_fault("smoke"), std::invalid_argument);
}

// A burst of N: N samples without a usable frame while the plant steps on, so the first frame
// after it jumps the sequence by N + 1; corrupt frames are sent (and rejected by a decoder),
// dropped ones are not.
TEST(EmulatorCore, DropAndCorruptBurstsLoseExactlyTheirFrames) {
  for (const EmulatorFault fault : {EmulatorFault::kDrop, EmulatorFault::kCorrupt}) {
    Drive d;
    d.settings.fault_after_cycles = 5;
    d.settings.fault = fault;
    d.settings.burst_frames = 7;
    EmulatorCore core(d.plant, d.settings);
    int sent = 0;
    int decoded = 0;
    int unanswerable = 0;
    std::int64_t last_ok = -1;
    std::int64_t largest_jump = 0;
    for (int k = 0; k < 20; ++k) {
      CanFrame enc;
      EncoderMessage m;
      if (core.drive_encoder_frame(enc)) {
        ++sent;
        if (decode_encoder(enc, 1, m) == DecodeStatus::kOk) {
          ++decoded;
          if (last_ok >= 0)
            largest_jump = std::max<std::int64_t>(largest_jump, m.sequence - last_ok);
          last_ok = m.sequence;
        }
      }
      if (core.drive_frame_unanswerable()) ++unanswerable;
      core.drive_step();
    }
    const std::string name(emulator_fault_name(fault));
    EXPECT_EQ(unanswerable, 7) << name;
    EXPECT_EQ(decoded, 13) << name;
    EXPECT_EQ(sent, fault == EmulatorFault::kDrop ? 13 : 20) << name;
    EXPECT_EQ(largest_jump, 8) << name;  // sample 4, then sample 12
    EXPECT_EQ(core.cycle(), 20) << name;
    EXPECT_EQ(core.counters().faults_injected, 1u) << name;
    EXPECT_EQ(core.active_fault(), EmulatorFault::kNone) << name;
  }
}

// The drive's fault reset ends a lasting fault from the current sample on, and ends a burst
// early; a fault injected again after it is active again.
TEST(EmulatorCore, AFaultResetEndsTheActiveFault) {
  Drive d;
  EmulatorCore core(d.plant, d.settings);
  CanFrame enc;
  EncoderMessage m;
  core.drive_activate_fault(EmulatorFault::kFaultBit);
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  ASSERT_EQ(decode_encoder(enc, 1, m), DecodeStatus::kOk);
  EXPECT_NE(m.status & EncoderStatus::kDriveFault, 0);
  core.drive_clear_fault();
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  ASSERT_EQ(decode_encoder(enc, 1, m), DecodeStatus::kOk);
  EXPECT_EQ(m.status & EncoderStatus::kDriveFault, 0);

  core.drive_activate_fault(EmulatorFault::kStop);
  EXPECT_FALSE(core.drive_encoder_frame(enc));
  core.drive_clear_fault();
  EXPECT_TRUE(core.drive_encoder_frame(enc));

  d.settings.burst_frames = 100;
  EmulatorCore bursty(d.plant, d.settings);
  bursty.drive_activate_fault(EmulatorFault::kDrop);
  EXPECT_FALSE(bursty.drive_encoder_frame(enc));
  bursty.drive_step();
  bursty.drive_clear_fault();
  EXPECT_FALSE(bursty.drive_frame_unanswerable());
  EXPECT_TRUE(bursty.drive_encoder_frame(enc));
  EXPECT_EQ(bursty.counters().faults_injected, 1u);
}

TEST(EmulatorCore, BurstLengthOutsideTheSequenceRangeIsRefused) {
  Drive d;
  d.settings.burst_frames = 0;
  EXPECT_THROW(EmulatorCore(d.plant, d.settings), std::invalid_argument);
  d.settings.burst_frames = 65536;
  EXPECT_THROW(EmulatorCore(d.plant, d.settings), std::invalid_argument);
}

TEST(LearningWorker, RingOverflowRestartsTheWindowAndIsCounted) {
  ControllerConfig config = load_controller_config(source("config/three-body.yaml"));
  config.loop.rate_hz = 10000.0;
  config.learning.publish_hz = 1000.0;  // a publication every 10 samples
  ProfileSpec profile;
  profile.moves = {MoveCommand{0.01, 0.01, std::nullopt}};
  ServoSession session(config, profile);
  ASSERT_TRUE(session.plan().learning);
  ASSERT_EQ(session.plan().publish_every, 10);
  const SetpointSchedule& schedule = session.schedule();
  const double ts = config.loop.sample_time();
  SpscRing<RtSample> ring(16);
  TripleBuffer<ThetaTarget> theta;
  RtStats stats;
  SessionLearning& learning = session.learning();
  LearningWorker worker(learning, ring, theta, stats);
  // The producer side as RtLoop does it: a push_sequence per attempt, full ring refused.
  std::uint64_t attempts = 0;
  auto push = [&](int n) {
    for (int i = 0; i < n; ++i) {
      RtSample s;
      s.cycle = static_cast<std::int64_t>(attempts);
      s.time = static_cast<double>(attempts) * ts;
      s.learning.reference = schedule.sample(s.time);
      s.learning.moving = schedule.moving_at(s.time);
      s.move_index = schedule.move_index_at(s.time);
      s.push_sequence = attempts++;
      ring.rt_push(s);
    }
  };
  push(10);
  EXPECT_EQ(worker.drain(), 10u);
  EXPECT_EQ(learning.stats().gaps, 0u);
  EXPECT_EQ(learning.stats().publications, 1u);
  EXPECT_EQ(theta.publications(), 1u);
  const std::uint64_t restarts_before = learning.learner()->status().window_restarts;
  push(40);  // 16 fit, 24 overflow
  EXPECT_EQ(ring.overflows(), 24u);
  EXPECT_EQ(worker.drain(), 16u);
  push(5);  // after the gap
  EXPECT_EQ(worker.drain(), 5u);
  EXPECT_EQ(learning.stats().gaps, 1u);
  EXPECT_EQ(learning.stats().lost_samples, 24u);
  EXPECT_EQ(learning.learner()->status().window_restarts, restarts_before + 1);
  EXPECT_EQ(worker.consumed().load(), attempts);
  // The safe state freezes the learner; leaving it unfreezes with a fresh window.
  stats.safe_state = true;
  worker.drain();
  EXPECT_TRUE(learning.learner()->status().frozen);
  EXPECT_EQ(learning.stats().freezes_external, 1u);
  ASSERT_FALSE(learning.events().empty());
  EXPECT_EQ(learning.events().back().event, LearnerEvent::kFrozenExternal);
  stats.safe_state = false;
  worker.drain();
  EXPECT_FALSE(learning.learner()->status().frozen);
}

}  // namespace
}  // namespace stagectl
