// The lockstep θ handover (RtLoop::set_lockstep_handover): in the encoder clock the θ a cycle
// applies is a function of the sample count alone, whatever the learning thread's timing. The
// loop and the embedded drive core run on the test thread over the in-process bus; a stand-in
// learning thread consumes the samples at an irregular pace and publishes θ tagged with the
// count it followed. Every sample must carry the θ of the last multiple of the publication
// interval before it (what `stagectl sim` applies); a ring smaller than the interval never
// overflows; a learning side that never consumes is the learning_stalled fault, not a hang.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <thread>

#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/emulator/emulator.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/rt_loop.hpp"

namespace stagectl {
namespace {

std::string source(const std::string& relative) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + relative;
}

// θ's first component carries the publication's tag, scaled far below anything the servo
// notices (1e-12 N·s/m per sample).
constexpr double kTagScale = 1e-12;

// The three-body case in lockstep with a short profile; the loop and the drive core on the
// calling thread.
struct Rig {
  ControllerConfig config = load_controller_config(source("config/three-body.yaml"));
  PlantParams plant = load_plant_config(source("config/plant/three-body.yaml"));
  ProfileSpec profile;
  std::unique_ptr<ServoSession> session;
  SpscRing<LoopRequest> commands{16};
  std::unique_ptr<SpscRing<RtSample>> ring;
  TripleBuffer<ThetaTarget> theta;
  RtStats stats;
  VirtualBus bus;
  std::unique_ptr<CanTransport> loop_end, drive_end;
  std::unique_ptr<EmulatorCore> drive;
  std::unique_ptr<RtLoop> loop;
  std::atomic<std::uint64_t> consumed{0};

  Rig(std::size_t ring_capacity, std::int64_t publish_every, std::int64_t wait_timeout_ns) {
    config.loop.clock = LoopParams::Clock::kEncoder;
    config.loop.priority = 0;
    config.start.enable = StartParams::Enable::kOnStart;
    profile.moves = {MoveCommand{0.02, 0.02, std::nullopt}, MoveCommand{0.0, 0.02, std::nullopt}};
    session = std::make_unique<ServoSession>(config, profile);
    ring = std::make_unique<SpscRing<RtSample>>(ring_capacity);
    const auto node = static_cast<std::uint32_t>(config.can.node_id);
    loop_end = bus.open_endpoint({encoder_id(node)}, 64);
    drive_end = bus.open_endpoint({actuator_id(node)}, 64);
    EmulatorSettings es;
    es.node_id = config.can.node_id;
    es.fd = config.can.fd;
    es.scaling = FrameScaling{config.encoder.counts_per_meter, config.actuator.newton_per_count};
    es.sample_time = config.loop.sample_time();
    es.lockstep = true;
    drive = std::make_unique<EmulatorCore>(plant, es);
    RtLoopSettings ls = rt_loop_settings(config);
    ls.learner_wait_timeout_ns = wait_timeout_ns;
    loop = std::make_unique<RtLoop>(ls, session->loop(), *loop_end, *ring, theta, commands, stats);
    loop->set_lockstep_handover(&consumed, publish_every);
    loop->rt_start();
  }

  // One lockstep round trip: the drive sends sample k, the loop runs cycle k, the drive applies
  // the answer.
  void round_trip() {
    CanFrame frame;
    ASSERT_TRUE(drive->drive_encoder_frame(frame));
    drive_end->rt_send(frame);
    loop->rt_cycle();
    bool answered = false;
    while (drive_end->rt_receive(frame, 0) == RxStatus::kFrame) {
      answered |= drive->drive_offer(frame);
    }
    if (answered) drive->drive_step();
  }
};

// A learning thread at an irregular pace (random pauses up to 0.3 ms, now and then), as a
// descheduled or batching one is. It checks each sample's θ (the loop's θ in that cycle)
// against the rule and publishes every `publish_every` samples; `every` 0: never.
struct StandInLearner {
  Rig& rig;
  std::int64_t publish_every;
  std::atomic<bool> done{false};
  std::uint64_t seen = 0;
  std::uint64_t wrong_theta = 0;
  std::uint64_t out_of_order = 0;
  std::thread thread;

  StandInLearner(Rig& r, std::int64_t every) : rig(r), publish_every(every) {
    thread = std::thread([this] { run(); });
  }
  ~StandInLearner() {
    done = true;
    if (thread.joinable()) thread.join();
  }
  void stop() {
    done = true;
    thread.join();
  }
  void run() {
    std::mt19937_64 rng(7);
    std::uniform_int_distribution<int> pause_us(0, 300);
    std::uniform_int_distribution<int> coin(0, 9);
    RtSample s;
    while (true) {
      const bool finishing = done.load();
      if (!rig.ring->pop(s)) {
        if (finishing) return;
        std::this_thread::sleep_for(std::chrono::microseconds(50));
        continue;
      }
      if (s.push_sequence != seen) ++out_of_order;
      // Samples handed over before this one: s.push_sequence. The θ of its cycle must be the
      // publication after the last multiple of the interval up to there (0: none yet).
      const std::uint64_t every = publish_every > 0 ? static_cast<std::uint64_t>(publish_every) : 0;
      const std::uint64_t tag = every > 0 ? s.push_sequence / every * every : 0;
      if (s.learning.theta_applied[0] != static_cast<double>(tag) * kTagScale) ++wrong_theta;
      ++seen;
      if (every > 0 && seen % every == 0) {
        rig.theta.publish(
            ThetaTarget{Theta{static_cast<double>(seen) * kTagScale, 0.0, 0.0, 0.0}, 0});
      }
      rig.consumed.store(seen, std::memory_order_release);  // after the publication
      if (coin(rng) == 0) std::this_thread::sleep_for(std::chrono::microseconds(pause_us(rng)));
    }
  }
};

TEST(LockstepHandover, EveryCycleAppliesThePublicationOfItsSampleCount) {
  constexpr std::int64_t kEvery = 10;
  Rig rig(1 << 16, kEvery, 5'000'000'000);
  StandInLearner learner(rig, kEvery);
  for (int i = 0; i < 6000; ++i) rig.round_trip();
  learner.stop();
  EXPECT_FALSE(rig.loop->session().safety().latched())
      << safety_cause_name(rig.loop->session().safety().latch().cause);
  const std::uint64_t pushed = rig.stats.learning_samples.load();
  ASSERT_GT(pushed, 5000u);
  EXPECT_EQ(learner.seen, pushed);
  EXPECT_EQ(learner.out_of_order, 0u);
  EXPECT_EQ(learner.wrong_theta, 0u) << "of " << learner.seen << " samples";
  // Not vacuous: the stand-in's pauses made the loop wait for it.
  EXPECT_GT(rig.stats.learner_waits.load(), 0u);
}

TEST(LockstepHandover, ARingSmallerThanTheIntervalNeverOverflows) {
  // Learning off (no publications): the handover only keeps the ring from filling, so that no
  // sample, and no error metric, is lost to a slow learning thread.
  Rig rig(64, 0, 5'000'000'000);
  StandInLearner learner(rig, 0);
  for (int i = 0; i < 3000; ++i) rig.round_trip();
  learner.stop();
  EXPECT_EQ(rig.ring->overflows(), 0u);
  EXPECT_EQ(learner.seen, rig.stats.learning_samples.load());
  EXPECT_EQ(learner.wrong_theta, 0u);
  EXPECT_GT(rig.stats.learner_waits.load(), 0u);
}

TEST(LockstepHandover, ADeadLearningSideIsAFaultNotAHang) {
  constexpr std::int64_t kEvery = 10;
  constexpr std::int64_t kTimeoutNs = 50'000'000;
  Rig rig(1 << 16, kEvery, kTimeoutNs);  // nothing ever consumes
  for (int i = 0; i < 400; ++i) rig.round_trip();
  const SafetyMonitor& safety = rig.loop->session().safety();
  ASSERT_TRUE(safety.latched());
  EXPECT_EQ(safety.latch().cause, SafetyCause::kLearningStalled);
  EXPECT_EQ(stop_category(SafetyCause::kLearningStalled), StopCategory::kControlled);
  EXPECT_GE(safety.latch().value, 1e-9 * static_cast<double>(kTimeoutNs));
  // One wait, at the first publication due; then the loop runs on without waiting.
  EXPECT_EQ(rig.stats.learner_waits.load(), 1u);
  EXPECT_GE(rig.stats.learning_samples.load(), static_cast<std::uint64_t>(kEvery));
  EXPECT_LE(rig.stats.learning_samples.load(), static_cast<std::uint64_t>(kEvery) + 1);
}

}  // namespace
}  // namespace stagectl
