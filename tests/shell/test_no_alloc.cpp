// The steady-state real-time cycle allocates nothing, seen by the allocation guard of
// tests/support/alloc_guard.hpp (every malloc-family call and every operator new made on this
// thread while it is armed, Eigen's included). The cycle under test is the daemon's own:
// RtLoop::rt_cycle (encoder-frame receive and classification, θ read from the triple buffer,
// ServoController::rt_cycle, SafetyMonitor::rt_update, actuator encode and send on the
// VirtualBus, RtSample push into the SPSC ring, statistics), with the emulator core answering on
// the same bus. The control tests at the end prove the guard is live for each way of allocating
// (otherwise the zero counts could pass vacuously); they run in the plain build and under
// ASan+UBSan and TSan (tools/test), where the guard uses the sanitizer's allocator hook.

#include <gtest/gtest.h>
#include <malloc.h>

#include <Eigen/Dense>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <new>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/control/clock_pll.hpp"
#include "stagectl/emulator/emulator.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/os/realtime.hpp"
#include "stagectl/runtime/learning_worker.hpp"
#include "stagectl/runtime/rt_loop.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

using test_support::AllocGuard;

std::string source(const std::string& relative) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + relative;
}

// The three-body case, lockstep (loop.clock: encoder), a short explicit profile.
struct Rig {
  ControllerConfig config = load_controller_config(source("config/three-body.yaml"));
  PlantParams plant = load_plant_config(source("config/plant/three-body.yaml"));
  ProfileSpec profile;
  SetpointSchedule schedule;
  std::unique_ptr<ServoSession> session;
  SpscRing<LoopRequest> commands{16};
  SpscRing<RtSample> ring{1 << 16};
  TripleBuffer<ThetaTarget> theta;
  RtStats stats;
  VirtualBus bus;
  std::unique_ptr<CanTransport> loop_end, drive_end;
  std::unique_ptr<EmulatorCore> drive;
  std::unique_ptr<RtLoop> loop;

  Rig() {
    config.loop.clock = LoopParams::Clock::kEncoder;
    config.loop.priority = 0;
    // Single-threaded here: a descheduled test thread must not count as a lost drive.
    config.safety.encoder_timeout_cycles = 1000000;
    config.start.enable = StartParams::Enable::kOnStart;
    profile.moves = {MoveCommand{0.02, 0.02, std::nullopt}, MoveCommand{-0.01, 0.02, std::nullopt},
                     MoveCommand{0.0, 0.02, std::nullopt}};
    schedule = SetpointSchedule(profile, config.trajectory);
    const double ts = config.loop.sample_time();
    session = std::make_unique<ServoSession>(config, profile);
    const auto node = static_cast<std::uint32_t>(config.can.node_id);
    loop_end = bus.open_endpoint({encoder_id(node)}, 64);
    drive_end = bus.open_endpoint({actuator_id(node)}, 64);
    EmulatorSettings es;
    es.node_id = config.can.node_id;
    es.fd = config.can.fd;
    es.scaling = frame_scaling(config);
    es.sample_time = ts;
    es.lockstep = true;
    drive = std::make_unique<EmulatorCore>(plant, es);
    RtLoopSettings ls = rt_loop_settings(config);
    loop = std::make_unique<RtLoop>(ls, session->loop(), *loop_end, ring, theta, commands, stats);
    loop->rt_start();
  }

  // One lockstep round trip: drive sends sample k, the loop runs cycle k, the drive applies it.
  bool round_trip() {
    CanFrame frame;
    if (!drive->drive_encoder_frame(frame)) return false;
    drive_end->rt_send(frame);
    loop->rt_cycle();
    bool answered = false;
    while (drive_end->rt_receive(frame, 0) == RxStatus::kFrame)
      answered |= drive->drive_offer(frame);
    if (answered) drive->drive_step();
    RtSample sample;
    while (ring.pop(sample)) {
    }
    return answered;
  }
};

TEST(NoAlloc, SteadyStateRtCycleAllocatesNothing) {
  Rig rig;
  for (int i = 0; i < 200; ++i) ASSERT_TRUE(rig.round_trip());  // warm-up: first frame etc.
  int answered = 0;
  AllocGuard guard;
  // Through both moves and their dwells: moving and standstill branches, θ publications.
  for (int i = 0; i < 8000; ++i) {
    if (i % 10 == 0) rig.theta.publish(ThetaTarget{Theta{0.0, 0.01 * i, 0.0, 1e-9}, 0});
    answered += rig.round_trip() ? 1 : 0;
  }
  const std::uint64_t allocations = guard.stop();
  EXPECT_EQ(allocations, 0u) << "the real-time cycle allocated " << guard.bytes() << " bytes";
  // Not vacuous: the loop closed every cycle, nothing tripped, samples went to the ring.
  EXPECT_EQ(answered, 8000);
  EXPECT_EQ(rig.stats.closed_cycles.load(), 8200u);
  EXPECT_FALSE(rig.loop->session().safety().latched())
      << safety_cause_name(rig.loop->session().safety().latch().cause);
  EXPECT_EQ(rig.ring.pushed(), 8200u);
  EXPECT_GT(rig.drive->plant().true_position(), -0.02);
}

TEST(NoAlloc, SafeStateAndShutdownAllocateNothing) {
  Rig rig;
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(rig.round_trip());
  AllocGuard guard;
  rig.drive->drive_activate_fault(EmulatorFault::kFaultBit);  // drive fault → safe state
  for (int i = 0; i < 500; ++i) rig.round_trip();
  rig.loop->rt_shutdown();
  const std::uint64_t allocations = guard.stop();
  EXPECT_EQ(allocations, 0u);
  EXPECT_EQ(rig.loop->session().state(), MachineState::kFault);
  EXPECT_TRUE(rig.loop->session().safety().latched());
  EXPECT_EQ(rig.loop->session().safety().latch().cause, SafetyCause::kDriveFault);
}

TEST(NoAlloc, ControlledStopHoldAndDisableAllocateNothing) {
  Rig rig;
  for (int i = 0; i < 300; ++i) ASSERT_TRUE(rig.round_trip());  // inside the first move
  AllocGuard guard;
  ASSERT_TRUE(rig.commands.rt_push(LoopCommand::kStop));
  int cycles = 0;
  while (rig.loop->session().state() != MachineState::kDisabled && cycles < 20000) {
    rig.round_trip();
    ++cycles;
  }
  const std::uint64_t allocations = guard.stop();
  EXPECT_EQ(allocations, 0u);
  EXPECT_EQ(rig.loop->session().state(), MachineState::kDisabled);
  EXPECT_GE(rig.loop->session().stop_begin_cycle(), 0);
}

TEST(NoAlloc, LearnerStepAllocatesNothing) {
  Rig rig;
  auto learner = std::make_unique<Learner>(
      rig.config.learning, rig.config.feedback,
      FeedforwardParams{rig.config.feedforward.mass, rig.config.feedforward.damping,
                        rig.config.feedforward.theta, rig.config.feedforward.time_advance_samples},
      rig.config.loop.sample_time(), &rig.schedule);
  Learner& l = *learner;
  for (int i = 0; i < 100; ++i) rig.round_trip();
  std::vector<RtSample> samples;
  samples.reserve(4000);
  for (int i = 0; i < 4000; ++i) {
    CanFrame frame;
    rig.drive->drive_encoder_frame(frame);
    rig.drive_end->rt_send(frame);
    rig.loop->rt_cycle();
    while (rig.drive_end->rt_receive(frame, 0) == RxStatus::kFrame) rig.drive->drive_offer(frame);
    rig.drive->drive_step();
    RtSample s;
    while (rig.ring.pop(s)) samples.push_back(s);
  }
  ASSERT_GE(samples.size(), 4000u);
  AllocGuard guard;
  for (const auto& s : samples) l.step(s.learning);
  const std::uint64_t allocations = guard.stop();
  EXPECT_EQ(allocations, 0u) << "Learner::step allocated";
  EXPECT_EQ(l.status().samples, samples.size());
}

// ---- The guard is live: each way of allocating is seen ---------------------------------------
// If one of these fails, the zero counts above prove nothing for that kind of allocation.

// Keeps the compiler from eliding an allocation whose block is never used (it may drop a
// malloc/free or new/delete pair otherwise).
void escape(const void* p) {
  asm volatile("" : : "g"(p) : "memory");
}

template <typename Allocate>
std::uint64_t allocations_of(Allocate allocate) {
  AllocGuard guard;
  allocate();
  return guard.stop();
}

// The timer clock's PLL, per cycle on the loop thread: acquisition, locking, frames missing
// (holdover, loss) and relocking allocate nothing.
TEST(NoAlloc, ClockPllUpdateAllocatesNothing) {
  ClockPll pll(clock_pll_params(100'000, 20'000));
  std::int64_t deadline = 1'000'000;
  std::int64_t arrival = 990'000;
  AllocGuard guard;
  for (int k = 0; k < 5000; ++k) {
    const bool frame = k < 3000 || k >= 3300;  // 300 cycles silent: the lock is lost
    deadline = pll.rt_update(deadline, frame, arrival);
    arrival += 99'990;  // the drive's clock +100 ppm
  }
  const std::uint64_t allocations = guard.stop();
  EXPECT_EQ(allocations, 0u);
  EXPECT_GE(pll.losses(), 1u);
  EXPECT_GE(pll.locks(), 1u);
}

// The timer clock's whole cycle on the loop thread (loop.clock timer, clock_sync pll): the wait
// for the PLL's deadline, the frame assigned by its receive time, the servo step, the send, the
// statistics, with a drive on its own real-time clock (+50 ppm) answering from another thread.
// The guard counts this thread only: the drive's thread is not the loop's.
TEST(NoAlloc, TimerClockCycleWithPllAllocatesNothing) {
  ControllerConfig config = load_controller_config(source("config/three-body.yaml"));
  const PlantParams plant = load_plant_config(source("config/plant/three-body.yaml"));
  config.loop.clock = LoopParams::Clock::kTimer;
  config.loop.clock_sync = LoopParams::ClockSync::kPll;
  config.loop.priority = 0;
  // A shared machine deschedules SCHED_OTHER threads for milliseconds: this test is about
  // allocation, not timing, so neither a late frame nor a run of overruns may trip.
  config.safety.encoder_timeout_cycles = 30000;
  config.safety.max_consecutive_overruns = 1000000;
  config.safety.max_frame_age_periods = 1000.0;
  config.drive.command_timeout_cycles = 1000000;
  // Nor may a loop descheduled for milliseconds mid-move (the drive keeps its last force) trip
  // on its following error or on the drive's enable confirmation.
  config.safety.following_error_limit = 1.0;
  config.safety.enable_confirm_cycles = 1000000;
  config.start.enable = StartParams::Enable::kOnStart;
  ProfileSpec profile;
  profile.moves = {MoveCommand{0.001, 0.01, std::nullopt}, MoveCommand{0.0, 0.01, std::nullopt}};
  ServoSession session(config, profile);
  SpscRing<LoopRequest> commands{16};
  SpscRing<RtSample> ring{1 << 16};
  TripleBuffer<ThetaTarget> theta;
  RtStats stats;
  VirtualBus bus;
  const auto node = static_cast<std::uint32_t>(config.can.node_id);
  auto loop_end = bus.open_endpoint({encoder_id(node)}, 1024);
  auto drive_end = bus.open_endpoint({actuator_id(node)}, 1024);
  EmulatorSettings es;
  es.node_id = config.can.node_id;
  es.fd = config.can.fd;
  es.scaling = frame_scaling(config);
  es.sample_time = config.loop.sample_time();
  es.lockstep = false;
  es.clock_ppm = 50.0;
  es.command_timeout_cycles = config.drive.command_timeout_cycles;
  EmulatorCore drive(plant, es);
  EmulatorRunner runner(drive, *drive_end);
  std::atomic<bool> drive_stop{false};
  // Both threads with the 1 ns timer slack the daemon gives its SCHED_OTHER threads: at the
  // default 50 µs a clock_nanosleep wakes up to half a period late at random, and the PLL
  // acquires slowly through that jitter (CI, beside the soak: no lock in 5 s).
  ThreadRealtimeRequest slack_only;
  slack_only.prefault_stack_bytes = 0;
  std::thread drive_thread([&] {
    apply_thread_realtime(slack_only);
    runner.run(&drive_stop);
  });
  apply_thread_realtime(slack_only);
  RtLoop loop(rt_loop_settings(config), session.loop(), *loop_end, ring, theta, commands, stats);
  loop.rt_start();
  RtSample sample;
  // Warm-up: the first frame, the enable, the PLL's acquisition: locked within ~1000 cycles on
  // a quiet machine; a loaded one (SCHED_OTHER here) can take longer, so up to 20 s, and at
  // least 3000 cycles.
  for (int i = 0; i < 3000 || (stats.pll_locks.load() == 0 && i < 200'000); ++i) {
    loop.rt_cycle();
    while (ring.pop(sample)) {
    }
  }
  const std::uint64_t fresh_before = stats.fresh_cycles.load();
  AllocGuard guard;
  for (int i = 0; i < 5000; ++i) {
    if (i % 10 == 0) theta.publish(ThetaTarget{Theta{0.0, 0.0, 0.0, 1e-9}, 0});
    loop.rt_cycle();
    while (ring.pop(sample)) {
    }
  }
  const std::uint64_t allocations = guard.stop();
  drive_stop.store(true);
  drive_thread.join();
  EXPECT_EQ(allocations, 0u) << "the timer-clock cycle allocated " << guard.bytes() << " bytes";
  // Not vacuous: the drive answered most periods, the PLL locked, the loop closed the servo.
  EXPECT_GT(stats.fresh_cycles.load() - fresh_before, 2500u);
  EXPECT_GE(stats.pll_locks.load(), 1u)
      << "PLL " << pll_state_name(static_cast<PllState>(stats.pll_state.load())) << ", phase error "
      << stats.pll_phase_error_ns.load() << " ns, period " << stats.pll_period_ppm.load()
      << " ppm, losses " << stats.pll_losses.load() << ", fresh " << stats.fresh_cycles.load()
      << " of " << stats.iterations.load() << " iterations, overruns " << stats.overruns.load()
      << ", stale " << stats.stale_frames.load() << ", ahead " << stats.samples_ahead.load()
      << ", behind " << stats.samples_behind.load();
  EXPECT_GT(stats.closed_cycles.load(), 2500u);
  EXPECT_FALSE(loop.session().safety().latched())
      << safety_cause_name(loop.session().safety().latch().cause);
}

struct alignas(64) CacheLine {
  double values[8];
};

TEST(AllocGuardControl, SeesEveryWayOfAllocating) {
  EXPECT_EQ(allocations_of([] {}), 0u);
  EXPECT_EQ(allocations_of([] {
              void* p = std::malloc(24);
              escape(p);
              std::free(p);
            }),
            1u)
      << "malloc";
  EXPECT_EQ(allocations_of([] {
              void* p = std::calloc(3, 8);
              escape(p);
              std::free(p);
            }),
            1u)
      << "calloc";
  EXPECT_EQ(allocations_of([] {
              void* p = std::malloc(8);
              escape(p);
              p = std::realloc(p, 4096);  // counted: malloc + realloc
              escape(p);
              std::free(p);
            }),
            2u)
      << "realloc";
  EXPECT_EQ(allocations_of([] {
              void* p = nullptr;
              if (posix_memalign(&p, 64, 100) == 0) escape(p);
              std::free(p);
            }),
            1u)
      << "posix_memalign";
  EXPECT_EQ(allocations_of([] {
              void* p = std::aligned_alloc(64, 128);
              escape(p);
              std::free(p);
            }),
            1u)
      << "aligned_alloc";
  EXPECT_EQ(allocations_of([] {
              void* p = memalign(64, 100);
              escape(p);
              std::free(p);
            }),
            1u)
      << "memalign";
  EXPECT_EQ(allocations_of([] {
              int* p = new int(7);
              escape(p);
              delete p;
            }),
            1u)
      << "new";
  EXPECT_EQ(allocations_of([] {
              int* p = new int[33];
              escape(p);
              delete[] p;
            }),
            1u)
      << "new[]";
  EXPECT_EQ(allocations_of([] {
              auto* p = new CacheLine;
              escape(p);
              delete p;
            }),
            1u)
      << "aligned new";
  EXPECT_EQ(allocations_of([] {
              auto* p = new CacheLine[3];
              escape(p);
              delete[] p;
            }),
            1u)
      << "aligned new[]";
  EXPECT_EQ(allocations_of([] {
              int* p = new (std::nothrow) int(7);
              escape(p);
              delete p;
            }),
            1u)
      << "nothrow new";
  // Eigen's dynamic matrices allocate with malloc (or its aligned forms), not operator new.
  EXPECT_EQ(allocations_of([] {
              Eigen::MatrixXd m = Eigen::MatrixXd::Identity(6, 6);
              escape(m.data());
            }),
            1u)
      << "Eigen::MatrixXd";
  EXPECT_EQ(allocations_of([] {
              std::vector<double> v(16, 1.0);
              escape(v.data());
            }),
            1u)
      << "std::vector";
}

TEST(AllocGuardControl, SeesAnAllocationInsideTheRtCycle) {
  Rig rig;
  for (int i = 0; i < 50; ++i) rig.round_trip();
  std::vector<double> grows;
  AllocGuard guard;
  for (int i = 0; i < 100; ++i) {
    rig.round_trip();
    grows.push_back(static_cast<double>(i));  // the deliberate allocation
  }
  const std::uint64_t allocations = guard.stop();
  EXPECT_GT(allocations, 0u);
  EXPECT_EQ(grows.size(), 100u);
}

TEST(AllocGuardControl, CountsFromConstructionAndNests) {
  AllocGuard outer;
  void* before = std::malloc(8);
  escape(before);
  std::uint64_t inner_count = 0;
  {
    AllocGuard inner;
    void* p = std::malloc(8);
    escape(p);
    std::free(p);
    inner_count = inner.stop();
  }
  std::free(before);
  EXPECT_EQ(inner_count, 1u);
  EXPECT_EQ(outer.stop(), 2u);
  EXPECT_GE(outer.bytes(), 16u);
  // Stopped: later allocations are not counted.
  void* after = std::malloc(8);
  escape(after);
  std::free(after);
  EXPECT_EQ(outer.count(), 2u);
}

// Thread-local arming: another thread's allocations do not count for this thread's guard, and a
// guard on another thread does not see this thread's; Threads::kAll sees them all.
TEST(AllocGuardControl, CountsOnlyItsOwnThreadUnlessAskedForAll) {
  constexpr int kAllocations = 25;
  auto allocate_n = [] {
    for (int i = 0; i < kAllocations; ++i) {
      void* p = std::malloc(32);
      escape(p);
      std::free(p);
    }
  };
  std::atomic<bool> go{false};
  std::atomic<bool> done{false};
  std::thread worker([&] {
    while (!go.load()) std::this_thread::yield();
    allocate_n();
    done.store(true);
  });
  AllocGuard mine;
  AllocGuard all(AllocGuard::Threads::kAll);
  go.store(true);
  while (!done.load()) std::this_thread::yield();
  const std::uint64_t all_count = all.stop();
  const std::uint64_t my_count = mine.stop();
  worker.join();
  EXPECT_EQ(my_count, 0u);
  EXPECT_GE(all_count, static_cast<std::uint64_t>(kAllocations));

  std::uint64_t other = 1;
  std::thread quiet([&] {
    AllocGuard guard;
    other = guard.stop();
  });
  allocate_n();
  quiet.join();
  EXPECT_EQ(other, 0u);
}

}  // namespace
}  // namespace stagectl
