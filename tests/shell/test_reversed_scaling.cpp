// Reversed scalings and the encoder offset (docs/protocol.md, "Units and quantisation"):
// encoder.counts_per_meter and actuator.newton_per_count may be negative, zero is refused at its
// key, line and column; encoder.offset_m shifts the position. A run with both signs reversed
// reaches the default run's error bit for bit (`stagectl sim`), and with an offset too within
// the rounding of the offset's subtraction, in the simulator and in the daemon with its
// embedded emulator (which encodes with the same scaling).

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

#include "stagectl/config/derived.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/sim/simulator.hpp"
#include "support/daemon_fixture.hpp"
#include "support/text_match.hpp"

namespace stagectl {
namespace {

std::string read(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  if (at == std::string::npos) throw std::logic_error("not in the text: " + from);
  return text.replace(at, from.size(), to);
}

// "c.yaml:LINE:COL" of the first occurrence of `token` after `anchor`.
std::string place_of(const std::string& text, const std::string& anchor, const std::string& token) {
  const auto at = text.find(token, text.find(anchor));
  const auto line =
      1 + std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(at), '\n');
  const auto line_start = text.rfind('\n', at);
  const auto col = at - (line_start == std::string::npos ? 0 : line_start + 1) + 1;
  return "c.yaml:" + std::to_string(line) + ":" + std::to_string(col);
}

std::string error_of(const std::string& text) {
  try {
    parse_controller_config(text, "c.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "accepted";
}

const std::string kEncoder = "encoder: {counts_per_meter: 1.0e10}";
const std::string kActuator = "actuator: {newton_per_count: 1.0e-6}";

TEST(ReversedScalingConfig, ZeroIsRefusedAtItsKeyNegativeIsAccepted) {
  const std::string base = read(test::source("config/three-body.yaml"));
  const std::string zero_cpm = replaced(base, kEncoder, "encoder: {counts_per_meter: 0}");
  EXPECT_EQ(error_of(zero_cpm), place_of(zero_cpm, "encoder:", "0}") +
                                    ": encoder.counts_per_meter: must be a finite nonzero "
                                    "number (got 0)");
  const std::string zero_npc = replaced(base, kActuator, "actuator: {newton_per_count: 0.0}");
  EXPECT_EQ(error_of(zero_npc), place_of(zero_npc, "actuator:", "0.0}") +
                                    ": actuator.newton_per_count: must be a finite nonzero "
                                    "number (got 0)");

  const std::string reversed =
      replaced(replaced(base, kEncoder, "encoder: {counts_per_meter: -1.0e10, offset_m: -0.02}"),
               kActuator, "actuator: {newton_per_count: -1.0e-6}");
  const ControllerConfig c = parse_controller_config(reversed, "c.yaml");
  EXPECT_EQ(c.encoder.counts_per_meter, -1.0e10);
  EXPECT_EQ(c.encoder.offset_m, -0.02);
  EXPECT_EQ(c.actuator.newton_per_count, -1.0e-6);
  const FrameScaling s = frame_scaling(c);
  EXPECT_EQ(s.counts_per_meter, -1.0e10);
  EXPECT_EQ(s.offset_m, -0.02);
  EXPECT_EQ(s.newton_per_count, -1.0e-6);
  EXPECT_EQ(parse_controller_config(base, "c.yaml").encoder.offset_m, 0.0);  // the default
}

TEST(ReversedScalingConfig, FieldLimitsHoldForEitherSign) {
  const std::string base = read(test::source("config/three-body.yaml"));
  // ±0.5 m at |1e12| counts/m fits the 40-bit field (5e11 < 2^39 − 1 ≈ 5.5e11) in either sign;
  // an offset of 0.1 m makes the far end 0.6 m from count 0: 6e11 counts, refused at the
  // offset (without it the travel fits).
  const std::string big = replaced(base, kEncoder, "encoder: {counts_per_meter: -1.0e12}");
  EXPECT_EQ(error_of(big), "accepted");
  const std::string shifted =
      replaced(base, kEncoder, "encoder: {counts_per_meter: -1.0e12, offset_m: 0.1}");
  const std::string e = error_of(shifted);
  EXPECT_TRUE(test_support::starts_with_place(e, "c.yaml", "encoder.offset_m: |counts_per_meter|"))
      << e;
  EXPECT_NE(e.find("40-bit position field"), std::string::npos) << e;
  // The force limit (500 N) must fit 2^31 − 1 counts whatever the sign: |2e-7| N is too fine.
  const std::string fine = replaced(base, kActuator, "actuator: {newton_per_count: -2.0e-7}");
  const std::string f = error_of(fine);
  EXPECT_TRUE(test_support::starts_with_place(f, "c.yaml",
                                              "actuator.newton_per_count: "
                                              "must be nonzero with "
                                              "|newton_per_count| >="))
      << f;
}

ControllerConfig reversed(ControllerConfig c, double offset_m) {
  c.encoder.counts_per_meter = -c.encoder.counts_per_meter;
  c.actuator.newton_per_count = -c.actuator.newton_per_count;
  c.encoder.offset_m = offset_m;
  return c;
}

double relative(double a, double b) {
  return std::fabs(a - b) / std::max(std::fabs(b), 1e-300);
}

// The simulator quantises through the frames' scaling: a reversed sign gives the same
// quantised position and force, so the whole run is the same, bit for bit.
TEST(ReversedScalingRun, SimulatorReachesTheDefaultErrorBitForBit) {
  const ControllerConfig c = load_controller_config(test::source("config/three-body.yaml"));
  const PlantParams plant = load_plant_config(test::source("config/plant/three-body.yaml"));
  const ProfileSpec profile = test::short_profile();
  const SimResult plain = simulate(c, plant, profile);
  const SimResult flipped = simulate(reversed(c, 0.0), plant, profile);
  EXPECT_GT(plain.metrics.first10.rms, 0.0);
  EXPECT_EQ(flipped.metrics.first10.rms, plain.metrics.first10.rms);
  EXPECT_EQ(flipped.metrics.last10.rms, plain.metrics.last10.rms);
  EXPECT_EQ(flipped.metrics.last10.peak, plain.metrics.last10.peak);
  EXPECT_EQ(flipped.metrics.settle_p2p_last100, plain.metrics.settle_p2p_last100);
  EXPECT_EQ(flipped.theta_final, plain.theta_final);
  EXPECT_EQ(flipped.run_end, plain.run_end);

  // With an offset the encoder reads (y − offset) on the count grid: the readings differ from
  // the default's by the rounding of the subtraction (≤ 1e-16 m against the 1e-10 m count),
  // which moves a reading by a count only where y sits within that rounding of a half count.
  const SimResult shifted = simulate(reversed(c, 0.0123), plant, profile);
  std::printf("offset 0.0123 m: last10 rms %.6g m (default %.6g m), θa %.9g (default %.9g)\n",
              shifted.metrics.last10.rms, plain.metrics.last10.rms, shifted.theta_final[1],
              plain.theta_final[1]);
  EXPECT_LT(relative(shifted.metrics.first10.rms, plain.metrics.first10.rms), 1e-3);
  EXPECT_LT(relative(shifted.metrics.last10.rms, plain.metrics.last10.rms), 1e-3);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!c.learning.learn[i]) continue;
    EXPECT_LT(relative(shifted.theta_final[i], plain.theta_final[i]), 1e-3) << kBasisNames[i];
  }
  EXPECT_EQ(shifted.run_end, plain.run_end);
}

// The daemon with its embedded emulator, which encodes with the configuration's scaling: the
// reversed, offset run holds the same error and learns the same θ as the default one.
TEST(ReversedScalingRun, DaemonWithTheEmbeddedEmulatorReachesTheDefaultError) {
  const auto run = [](const ControllerConfig& config) {
    DaemonOptions o = test::three_body_lockstep();
    o.config = config;
    o.profile = test::short_profile();
    // Lockstep hands θ over at fixed sample counts, so both runs publish it at the same cycles.
    Daemon daemon(o);
    std::atomic<bool> stop{false};
    return daemon.run(stop);
  };
  const ControllerConfig base = test::three_body_lockstep().config;
  const DaemonSummary plain = run(base);
  const DaemonSummary flipped = run(reversed(base, 0.0123));
  std::printf("daemon: last10 rms %.6g m reversed+offset, %.6g m default\n",
              flipped.metrics.last10.rms, plain.metrics.last10.rms);
  EXPECT_EQ(plain.stop_reason, "profile_done");
  EXPECT_EQ(flipped.stop_reason, plain.stop_reason);
  EXPECT_EQ(flipped.safety_trips, 0u);
  EXPECT_EQ(flipped.learning.samples, plain.learning.samples);
  EXPECT_LT(relative(flipped.metrics.first10.rms, plain.metrics.first10.rms), 1e-3);
  EXPECT_LT(relative(flipped.metrics.last10.rms, plain.metrics.last10.rms), 1e-3);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!base.learning.learn[i]) continue;
    EXPECT_LT(relative(flipped.theta[i], plain.theta[i]), 1e-3) << kBasisNames[i];
  }
}

}  // namespace
}  // namespace stagectl
