// The steady-state real-time cycle allocates nothing: a global operator new/delete override
// counts allocations made on a thread while its thread-local flag is set. The cycle under test
// is the daemon's own: RtLoop::rt_cycle (encoder-frame receive and classification, θ read from
// the triple buffer, ServoController::rt_cycle, SafetyMonitor::rt_update, actuator encode and
// send on the VirtualBus, RtSample push into the SPSC ring, statistics), with the emulator core
// answering on the same bus. A second test proves the counter is live: an allocating call in
// the counted region is seen (otherwise the first test could pass vacuously).

#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <string>
#include <vector>

#include "stagectl/config/derived.hpp"
#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/emulator/emulator.hpp"
#include "stagectl/runtime/learning_worker.hpp"
#include "stagectl/runtime/rt_loop.hpp"

// The replacement operator delete below frees what the replacement operator new malloc'ed;
// GCC cannot see that pairing through inlining and warns about free() on a new'ed pointer.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

namespace {

thread_local bool t_counting = false;
thread_local std::uint64_t t_allocations = 0;

void* counted_alloc(std::size_t size, std::size_t align) {
  if (t_counting) ++t_allocations;
  if (size == 0) size = 1;
  void* p = align > alignof(std::max_align_t)
                ? std::aligned_alloc(align, (size + align - 1) / align * align)
                : std::malloc(size);
  return p;
}

struct CountScope {
  CountScope() {
    t_allocations = 0;
    t_counting = true;
  }
  ~CountScope() { t_counting = false; }
  std::uint64_t count() const { return t_allocations; }
};

}  // namespace

void* operator new(std::size_t size) {
  if (void* p = counted_alloc(size, 0)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) {
  if (void* p = counted_alloc(size, 0)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t size, std::align_val_t align) {
  if (void* p = counted_alloc(size, static_cast<std::size_t>(align))) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t align) {
  if (void* p = counted_alloc(size, static_cast<std::size_t>(align))) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  return counted_alloc(size, 0);
}
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  return counted_alloc(size, 0);
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete[](void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}

namespace stagectl {
namespace {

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
  std::unique_ptr<SafetyMonitor> safety;
  SpscRing<RtSample> ring{1 << 16};
  TripleBuffer<Theta> theta;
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
    profile.moves = {MoveCommand{0.02, 0.02, std::nullopt}, MoveCommand{-0.01, 0.02, std::nullopt},
                     MoveCommand{0.0, 0.02, std::nullopt}};
    schedule = SetpointSchedule(profile, config.trajectory);
    const double ts = config.loop.sample_time();
    session = std::make_unique<ServoSession>(config, profile);
    safety = std::make_unique<SafetyMonitor>(safety_limits_from_config(config));
    const auto node = static_cast<std::uint32_t>(config.can.node_id);
    loop_end = bus.open_endpoint({encoder_id(node)}, 64);
    drive_end = bus.open_endpoint({actuator_id(node)}, 64);
    EmulatorSettings es;
    es.node_id = config.can.node_id;
    es.fd = config.can.fd;
    es.scaling = FrameScaling{config.encoder.counts_per_meter, config.actuator.newton_per_count};
    es.sample_time = ts;
    es.lockstep = true;
    drive = std::make_unique<EmulatorCore>(plant, es);
    RtLoopSettings ls = rt_loop_settings(config, schedule.duration(), 0.05, true);
    loop = std::make_unique<RtLoop>(ls, session->loop(), *safety, *loop_end, ring, theta, stats);
    loop->rt_start();
  }

  // One lockstep round trip: drive sends sample k, the loop runs cycle k, the drive applies it.
  bool round_trip() {
    CanFrame frame;
    if (!drive->rt_encoder_frame(frame)) return false;
    drive_end->rt_send(frame);
    loop->rt_cycle();
    bool answered = false;
    while (drive_end->rt_receive(frame, 0) == RxStatus::kFrame) answered |= drive->rt_offer(frame);
    if (answered) drive->rt_step();
    RtSample sample;
    while (ring.pop(sample)) {
    }
    return answered;
  }
};

TEST(NoAlloc, SteadyStateRtCycleAllocatesNothing) {
  Rig rig;
  for (int i = 0; i < 200; ++i) ASSERT_TRUE(rig.round_trip());  // warm-up: first frame etc.
  std::uint64_t allocations = 0;
  int answered = 0;
  {
    CountScope scope;
    // Through both moves and their dwells: moving and standstill branches, θ publications.
    for (int i = 0; i < 8000; ++i) {
      if (i % 10 == 0) rig.theta.publish(Theta{0.0, 0.01 * i, 0.0, 1e-9});
      answered += rig.round_trip() ? 1 : 0;
    }
    allocations = scope.count();
  }
  EXPECT_EQ(allocations, 0u) << "the real-time cycle allocated";
  // Not vacuous: the loop closed every cycle, nothing tripped, samples went to the ring.
  EXPECT_EQ(answered, 8000);
  EXPECT_EQ(rig.stats.closed_cycles.load(), 8200u);
  EXPECT_FALSE(rig.safety->safe_state()) << safety_cause_name(rig.safety->latch().cause);
  EXPECT_EQ(rig.ring.pushed(), 8200u);
  EXPECT_GT(rig.drive->plant().true_position(), -0.02);
}

TEST(NoAlloc, SafeStateAndShutdownAllocateNothing) {
  Rig rig;
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(rig.round_trip());
  std::uint64_t allocations = 0;
  {
    CountScope scope;
    rig.drive->rt_activate_fault(EmulatorFault::kFaultBit);  // drive fault → safe state
    for (int i = 0; i < 500; ++i) rig.round_trip();
    rig.loop->rt_shutdown();
    allocations = scope.count();
  }
  EXPECT_EQ(allocations, 0u);
  EXPECT_TRUE(rig.safety->safe_state());
  EXPECT_EQ(rig.safety->latch().cause, SafetyCause::kDriveFault);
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
    rig.drive->rt_encoder_frame(frame);
    rig.drive_end->rt_send(frame);
    rig.loop->rt_cycle();
    while (rig.drive_end->rt_receive(frame, 0) == RxStatus::kFrame) rig.drive->rt_offer(frame);
    rig.drive->rt_step();
    RtSample s;
    while (rig.ring.pop(s)) samples.push_back(s);
  }
  ASSERT_GE(samples.size(), 4000u);
  std::uint64_t allocations = 0;
  {
    CountScope scope;
    for (const auto& s : samples) l.step(s.learning);
    allocations = scope.count();
  }
  EXPECT_EQ(allocations, 0u) << "Learner::step allocated";
  EXPECT_EQ(l.status().samples, samples.size());
}

// The counter is live: an allocation inside the counted region is seen. If this fails, the
// zero counts above prove nothing.
TEST(NoAlloc, CounterSeesAnAllocationInTheCountedRegion) {
  Rig rig;
  for (int i = 0; i < 50; ++i) rig.round_trip();
  std::vector<double> grows;
  std::uint64_t allocations = 0;
  {
    CountScope scope;
    for (int i = 0; i < 100; ++i) {
      rig.round_trip();
      grows.push_back(static_cast<double>(i));  // the deliberate allocation
    }
    allocations = scope.count();
  }
  EXPECT_GT(allocations, 0u);
  EXPECT_EQ(grows.size(), 100u);
  // And a counted region on another thread does not see this thread's allocations.
  std::uint64_t other = 1;
  std::thread([&] {
    CountScope scope;
    other = scope.count();
  }).join();
  EXPECT_EQ(other, 0u);
}

}  // namespace
}  // namespace stagectl
