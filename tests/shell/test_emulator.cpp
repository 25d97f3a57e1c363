// The drive side of the safety features (docs/protocol.md, "Drive command watchdog" and
// "Disable confirmation"; docs/plant.md, "End stops"): the emulator disables itself when the
// controller goes silent, in real-time and lockstep mode over the in-process virtual bus;
// enable = 0 clears the enabled bit in the next frame; the plant's end stops raise the drive
// fault bit; the plant file's travel interval is read, checked and written to JSON.

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/emulator/emulator.hpp"
#include "stagectl/io/config_json.hpp"
#include "stagectl/io/config_loader.hpp"

namespace stagectl {
namespace {

// A rigid 1 kg body: the encoder's second difference is F Ts² / m per sample under force F, 0
// without (the ZOH of a double integrator is exact; the counts add at most ±2 of rounding).
PlantParams rigid_body() {
  PlantParams p;
  p.masses = {1.0};
  return p;
}

bool enabled_bit(const EncoderMessage& m) {
  return (m.status & EncoderStatus::kDriveEnabled) != 0;
}

EncoderMessage decoded(const CanFrame& f) {
  EncoderMessage m;
  EXPECT_EQ(decode_encoder(f, 1, m), DecodeStatus::kOk);
  return m;
}

// A real-time drive at 1 ms periods (slow enough for a test thread to answer within a period),
// ticking a quarter period before the grid, with the given command timeout.
EmulatorSettings realtime_drive(int command_timeout_cycles) {
  EmulatorSettings s;
  s.lockstep = false;
  s.sample_time = 1e-3;
  s.phase_offset_s = -0.25e-3;
  s.command_timeout_cycles = command_timeout_cycles;
  return s;
}

// ---- EmulatorCore, deterministic --------------------------------------------------------

TEST(DriveWatchdog, CoreDisablesAfterTheTimeoutAndZeroesTheForce) {
  EmulatorSettings s;
  s.lockstep = false;
  s.sample_time = 1e-3;
  s.command_timeout_cycles = 3;
  EmulatorCore core(rigid_body(), s);
  CanFrame enc;
  // Five commanded periods at 1 N.
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(core.drive_encoder_frame(enc));
    ASSERT_TRUE(core.drive_offer(encode_actuator({1000000, core.sequence(), true}, 1, true)));
    core.drive_watchdog_period();
    core.drive_step();
  }
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  EXPECT_TRUE(enabled_bit(decoded(enc)));
  // Silence: the last force is held for two periods, the third disables the drive before its
  // step, so the velocity grows twice by F Ts / m and then stays.
  std::vector<double> v;
  for (int k = 0; k < 6; ++k) {
    core.drive_watchdog_period();
    core.drive_step();
    v.push_back(core.plant().velocity_of(0));
    ASSERT_TRUE(core.drive_encoder_frame(enc));
    EXPECT_EQ(enabled_bit(decoded(enc)), k < 2) << k;
    EXPECT_EQ(core.drive_enabled(), k < 2) << k;
  }
  EXPECT_NEAR(v[1] - v[0], 1.0 * 1e-3, 1e-12);
  for (int k = 2; k < 6; ++k) EXPECT_EQ(v[static_cast<std::size_t>(k)], v[1]) << k;
  EXPECT_EQ(core.counters().watchdog_trips, 1u);
  // A frame with enable = 0 does not re-enable it; a new one with enable = 1 does.
  ASSERT_TRUE(core.drive_offer(encode_actuator({1000000, core.sequence(), false}, 1, true)));
  EXPECT_FALSE(core.drive_enabled());
  ASSERT_TRUE(core.drive_offer(encode_actuator({1000000, core.sequence(), true}, 1, true)));
  EXPECT_TRUE(core.drive_enabled());
  core.drive_watchdog_period();
  core.drive_step();
  EXPECT_NEAR(core.plant().velocity_of(0) - v[5], 1e-3, 1e-12);
  EXPECT_EQ(core.counters().watchdog_trips, 1u);  // edges, not periods

  s.command_timeout_cycles = 0;
  EXPECT_THROW(EmulatorCore(rigid_body(), s), std::invalid_argument);
  s.command_timeout_cycles = 1000001;
  EXPECT_THROW(EmulatorCore(rigid_body(), s), std::invalid_argument);
}

TEST(DisableConfirmation, EnableZeroClearsTheEnabledBitInTheNextFrame) {
  EmulatorSettings s;
  s.lockstep = true;
  EmulatorCore core(rigid_body(), s);
  CanFrame enc;
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  EXPECT_FALSE(enabled_bit(decoded(enc)));  // not enabled before the first command
  ASSERT_TRUE(core.drive_offer(encode_actuator({5, 0, true}, 1, true)));
  core.drive_step();
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  EXPECT_TRUE(enabled_bit(decoded(enc)));
  ASSERT_TRUE(core.drive_offer(encode_actuator({5, 1, false}, 1, true)));
  core.drive_step();
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  const EncoderMessage m = decoded(enc);
  EXPECT_EQ(m.sequence, 2);
  EXPECT_FALSE(enabled_bit(m));
  EXPECT_EQ(core.counters().watchdog_trips, 0u);
}

// The 16-bit sequence runs through the wrap in lockstep: sample 65536 goes out as 0 and its
// echo is accepted.
TEST(DriveSequence, WrapsAt65536) {
  EmulatorSettings s;
  s.lockstep = true;
  EmulatorCore core(rigid_body(), s);
  CanFrame enc;
  for (int k = 0; k < 65536 + 3; ++k) {
    ASSERT_TRUE(core.drive_encoder_frame(enc));
    const EncoderMessage m = decoded(enc);
    ASSERT_EQ(m.sequence, static_cast<std::uint16_t>(k)) << k;
    ASSERT_TRUE(core.drive_offer(encode_actuator({0, m.sequence, true}, 1, true))) << k;
    core.drive_step();
  }
  EXPECT_EQ(core.counters().actuator_stale, 0u);
}

// ---- End stops: the limit switch --------------------------------------------------------

TEST(DriveEndStop, FaultBitWhileAtTheStop) {
  PlantParams p = rigid_body();
  p.travel_min = -1e-4;
  p.travel_max = 1e-4;
  EmulatorSettings s;
  s.lockstep = true;
  s.sample_time = 1e-4;
  EmulatorCore core(p, s);
  CanFrame enc;
  auto cycle = [&](double newton) {
    EXPECT_TRUE(core.drive_encoder_frame(enc));
    const EncoderMessage m = decoded(enc);
    EXPECT_TRUE(core.drive_offer(
        encode_actuator({force_to_counts(newton, s.scaling), m.sequence, true}, 1, true)));
    core.drive_step();
  };
  // 10 N on 1 kg: 1e-4 m after sqrt(2e-5) s ≈ 45 samples.
  for (int k = 0; k < 40; ++k) cycle(10.0);
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  EXPECT_EQ(decoded(enc).status & EncoderStatus::kDriveFault, 0);
  for (int k = 0; k < 20; ++k) cycle(10.0);
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  EncoderMessage m = decoded(enc);
  EXPECT_NE(m.status & EncoderStatus::kDriveFault, 0);
  EXPECT_EQ(m.position_counts, position_to_counts(1e-4, s.scaling));
  EXPECT_EQ(core.counters().end_stop_hits, 1u);
  for (int k = 0; k < 3; ++k) cycle(-10.0);
  ASSERT_TRUE(core.drive_encoder_frame(enc));
  m = decoded(enc);
  EXPECT_EQ(m.status & EncoderStatus::kDriveFault, 0);
  EXPECT_LT(m.position_counts, position_to_counts(1e-4, s.scaling));
  EXPECT_EQ(core.counters().end_stop_hits, 1u);
}

// ---- EmulatorRunner over the virtual bus ----------------------------------------------------

// Real time, 1 ms periods, timeout 5 periods: a controller answers 100 samples with enable = 1
// and 1 N, then goes silent but keeps listening. The drive clears bit 2 within 5 periods (+1
// for the frame in flight) and applies no force from then on.
TEST(DriveWatchdog, RealTimeEmulatorDisablesWhenTheControllerGoesSilent) {
  constexpr int kTimeout = 5;
  constexpr int kAnswered = 100;
  VirtualBus bus;
  auto drive_port = bus.open_endpoint({actuator_id(1)});
  auto controller = bus.open_endpoint({encoder_id(1)});
  EmulatorCore core(rigid_body(), realtime_drive(kTimeout));
  EmulatorRunner runner(core, *drive_port);
  std::thread drive([&] { runner.run(); });

  std::vector<EncoderMessage> answered, silent;
  CanFrame f;
  while (answered.size() < kAnswered + 0u) {
    ASSERT_EQ(controller->rt_receive(f, 2'000'000'000), RxStatus::kFrame);
    answered.push_back(decoded(f));
    controller->rt_send(encode_actuator({1000000, answered.back().sequence, true}, 1, true));
  }
  while (silent.size() < kTimeout + 12u) {
    ASSERT_EQ(controller->rt_receive(f, 2'000'000'000), RxStatus::kFrame);
    silent.push_back(decoded(f));
  }
  runner.request_stop();
  drive.join();

  // Consecutive samples, none lost.
  for (std::size_t i = 1; i < silent.size(); ++i) {
    EXPECT_EQ(silent[i].sequence, static_cast<std::uint16_t>(silent[i - 1].sequence + 1));
  }
  EXPECT_TRUE(enabled_bit(answered.back()));
  // The first frame after the last command still reports enabled (the timeout is > 1 period);
  // then within kTimeout + 1 frames the bit is clear, and stays clear.
  EXPECT_TRUE(enabled_bit(silent.front()));
  std::size_t first_clear = silent.size();
  for (std::size_t i = 0; i < silent.size(); ++i) {
    if (!enabled_bit(silent[i])) {
      first_clear = i;
      break;
    }
  }
  ASSERT_LE(first_clear, static_cast<std::size_t>(kTimeout + 1));
  for (std::size_t i = first_clear; i < silent.size(); ++i) EXPECT_FALSE(enabled_bit(silent[i]));
  // Zero force after the trip: the encoder's second difference vanishes (it is F Ts² / m =
  // 1e-6 m = 10⁴ counts under force).
  auto second_difference = [](const std::vector<EncoderMessage>& m, std::size_t i) {
    return m[i].position_counts - 2 * m[i - 1].position_counts + m[i - 2].position_counts;
  };
  for (std::size_t i = first_clear + 2; i < silent.size(); ++i) {
    EXPECT_LE(std::llabs(second_difference(silent, i)), 2) << i;
  }
  bool pushed = false;
  for (std::size_t i = answered.size() - 10; i < answered.size(); ++i) {
    pushed = pushed || std::llabs(second_difference(answered, i) - 10000) <= 2;
  }
  EXPECT_TRUE(pushed) << "positive control: the force did act while commanded";
  const EmulatorCounters c = runner.counters();
  EXPECT_GE(c.watchdog_trips, 1u);
  EXPECT_FALSE(core.drive_enabled());
}

// Real-time mode steps at each tick with the force that answered the last sample, like a drive
// in synchronous mode: the force answering sample k acts over [k, k+1], whenever in the period it
// came. The controller answers with 1 N for every fourth sample and 0 otherwise; the encoder's
// second difference y(k+2) − 2y(k+1) + y(k) of the rigid body is then (Ts²/2m)(u(k) + u(k+1)) =
// 5000 counts per newton (the exact ZOH of a double integrator). A drive one period late would
// show u(k−1) + u(k) instead, which agrees with it at half of the samples only. A late answer
// (a descheduled test thread: 1 ms here) moves its sample, so 90 % must agree, not all.
TEST(DriveRealTime, TheAnswerToSampleKActsFromKToKPlusOne) {
  constexpr int kSamples = 400;
  VirtualBus bus;
  auto drive_port = bus.open_endpoint({actuator_id(1)});
  auto controller = bus.open_endpoint({encoder_id(1)});
  EmulatorCore core(rigid_body(), realtime_drive(1000));
  EmulatorRunner runner(core, *drive_port);
  std::thread drive([&] { runner.run(); });
  auto force_for = [](std::uint16_t sequence) { return sequence % 4 == 0 ? 1.0 : 0.0; };
  std::vector<EncoderMessage> samples;
  CanFrame f;
  while (samples.size() < kSamples + 0u) {
    ASSERT_EQ(controller->rt_receive(f, 2'000'000'000), RxStatus::kFrame);
    samples.push_back(decoded(f));
    const auto counts = static_cast<std::int32_t>(force_for(samples.back().sequence) * 1e6);
    controller->rt_send(encode_actuator({counts, samples.back().sequence, true}, 1, true));
  }
  runner.request_stop();
  drive.join();

  int exact = 0, late = 0, compared = 0;
  for (std::size_t i = 10; i + 2 < samples.size(); ++i) {
    ASSERT_EQ(samples[i + 2].sequence, static_cast<std::uint16_t>(samples[i].sequence + 2));
    const std::int64_t d2 = samples[i + 2].position_counts - 2 * samples[i + 1].position_counts +
                            samples[i].position_counts;
    const std::uint16_t k = samples[i].sequence;
    const double now = 5000.0 * (force_for(k) + force_for(static_cast<std::uint16_t>(k + 1)));
    const double one_late = 5000.0 * (force_for(static_cast<std::uint16_t>(k - 1)) + force_for(k));
    exact += std::fabs(static_cast<double>(d2) - now) <= 2.0 ? 1 : 0;
    late += std::fabs(static_cast<double>(d2) - one_late) <= 2.0 ? 1 : 0;
    ++compared;
  }
  EXPECT_GE(exact, compared * 9 / 10) << exact << " of " << compared;
  EXPECT_LE(late, compared * 6 / 10) << late << " of " << compared;
  EXPECT_EQ(runner.counters().watchdog_trips, 0u);
}

// Lockstep, 10 ms resend timeout, timeout 3: the controller answers 20 samples, then stops. The
// drive resends sample 20; the third timeout disables it, so the original and the first two
// resends report enabled, the later ones not. The plant does not advance meanwhile. A new
// answer with enable = 1 re-enables it and the drive goes on.
TEST(DriveWatchdog, LockstepEmulatorDisablesAfterTimeoutsWithoutAnswer) {
  constexpr int kTimeout = 3;
  constexpr std::uint16_t kAnswered = 20;
  VirtualBus bus;
  auto drive_port = bus.open_endpoint({actuator_id(1)});
  auto controller = bus.open_endpoint({encoder_id(1)});
  EmulatorSettings s;
  s.lockstep = true;
  s.resend_timeout_s = 10e-3;
  s.command_timeout_cycles = kTimeout;
  EmulatorCore core(rigid_body(), s);
  EmulatorRunner runner(core, *drive_port);
  std::thread drive([&] { runner.run(); });

  CanFrame f;
  EncoderMessage m;
  for (std::uint16_t k = 0; k < kAnswered;) {
    ASSERT_EQ(controller->rt_receive(f, 2'000'000'000), RxStatus::kFrame);
    m = decoded(f);
    if (m.sequence + 1 == k) continue;  // a resend overtaken by our answer (a slow machine)
    ASSERT_EQ(m.sequence, k);
    controller->rt_send(encode_actuator({1000000, m.sequence, true}, 1, true));
    ++k;
  }
  std::vector<EncoderMessage> waiting;  // sample 20 and its resends
  while (waiting.size() < kTimeout + 3u) {
    ASSERT_EQ(controller->rt_receive(f, 2'000'000'000), RxStatus::kFrame);
    m = decoded(f);
    if (m.sequence + 1 == kAnswered) continue;  // as above
    waiting.push_back(m);
  }
  const std::int64_t held = waiting.front().position_counts;
  for (std::size_t i = 0; i < waiting.size(); ++i) {
    EXPECT_EQ(waiting[i].sequence, kAnswered) << i;
    EXPECT_EQ(waiting[i].position_counts, held) << i;  // no step while waiting
    EXPECT_EQ(enabled_bit(waiting[i]), i < kTimeout) << i;
  }
  // The controller comes back: enable = 1 echoing sample 20 re-enables the drive.
  controller->rt_send(encode_actuator({1000000, kAnswered, true}, 1, true));
  do {
    ASSERT_EQ(controller->rt_receive(f, 2'000'000'000), RxStatus::kFrame);
    m = decoded(f);
  } while (m.sequence == kAnswered);
  EXPECT_EQ(m.sequence, kAnswered + 1);
  EXPECT_TRUE(enabled_bit(m));
  runner.request_stop();
  drive.join();
  const EmulatorCounters c = runner.counters();
  EXPECT_EQ(c.watchdog_trips, 1u);
  EXPECT_GE(c.resends, static_cast<std::uint64_t>(kTimeout + 2));
  EXPECT_EQ(c.cycles, kAnswered + 1u);
}

// ---- The plant file's travel ----------------------------------------------------------------

std::string plant_yaml(const std::string& travel_line) {
  return "masses: [1.0]\n" + travel_line;
}

std::string error_of(const std::string& text) {
  try {
    parse_plant_config(text, "p.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "accepted";
}

TEST(PlantTravel, ReadCheckedAndWritten) {
  const PlantParams none = parse_plant_config(plant_yaml(""), "p.yaml");
  EXPECT_TRUE(std::isinf(none.travel_min) && none.travel_min < 0);
  EXPECT_TRUE(std::isinf(none.travel_max) && none.travel_max > 0);
  EXPECT_TRUE(plant_to_json(none)["travel"].is_null());

  const PlantParams p = parse_plant_config(plant_yaml("travel: [-0.25, 0.5]\n"), "p.yaml");
  EXPECT_EQ(p.travel_min, -0.25);
  EXPECT_EQ(p.travel_max, 0.5);
  const nlohmann::json j = plant_to_json(p)["travel"];
  ASSERT_TRUE(j.is_array());
  EXPECT_EQ(j[0].get<double>(), -0.25);
  EXPECT_EQ(j[1].get<double>(), 0.5);

  // Refused with file:line:col and the key: reversed, equal, one number, not finite.
  const std::string reversed = error_of(plant_yaml("travel: [1, 0]\n"));
  EXPECT_NE(reversed.find("p.yaml:2:"), std::string::npos) << reversed;
  EXPECT_NE(reversed.find("travel: must be [min, max]"), std::string::npos) << reversed;
  for (const char* bad :
       {"travel: [0.1, 0.1]\n", "travel: [0.1]\n", "travel: [-.inf, 1]\n", "travel: 0.5\n"}) {
    const std::string e = error_of(plant_yaml(bad));
    EXPECT_NE(e.find("travel"), std::string::npos) << bad << ": " << e;
  }
}

TEST(PlantTravel, RepositoryPlantsHaveStopsBeyondTheControllerLimits) {
  for (const char* name : {"three-body", "wafer-stage"}) {
    const PlantParams p =
        load_plant_config(std::string(STAGECTL_SOURCE_DIR) + "/config/plant/" + name + ".yaml");
    const ControllerConfig c =
        load_controller_config(std::string(STAGECTL_SOURCE_DIR) + "/config/" + name + ".yaml");
    EXPECT_LT(p.travel_min, c.limits.position_min) << name;
    EXPECT_GT(p.travel_max, c.limits.position_max) << name;
  }
}

}  // namespace
}  // namespace stagectl
