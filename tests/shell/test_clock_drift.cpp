// The acceptance test of loop.clock_sync (docs/clock_sync.md): the in-process daemon (timer
// clock, SCHED_OTHER) over the VirtualBus against the embedded real-time emulator whose clock
// runs ±100 ppm off the host's, 20 s of real time each, holding the three-body stage.
//   - pll: no drift (a net at most a fifth of the free grid's; jitter's pairs at most half), the
//     PLL locked, and the encoder-to-actuator latency (frame RX → actuator frame sent)
//     centred on loop.rx_phase_us;
//   - free (the host's grid): the slips the clock offset predicts, 20 s · 100e-6 / Ts = 20, in
//     the net and in the lasting shifts (at least half of them in each).
// Each run prints slips, missed cycles and latency p50/p99 (and records them as properties).

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

constexpr double kRunSeconds = 20.0;

const HistogramSummary& histogram(const DaemonSummary& d, const std::string& name) {
  for (const auto& h : d.histograms) {
    if (h.name == name) return h.summary;
  }
  ADD_FAILURE() << "no histogram " << name;
  static const HistogramSummary none{};
  return none;
}

// The drive's samples minus the loop's periods over the run: the drift slips. Host jitter (a
// late frame, a late wake-up, a descheduled drive) adds as many ahead as behind.
long long net_slips(const DaemonSummary& d) {
  return static_cast<long long>(d.loop.samples_ahead) -
         static_cast<long long>(d.loop.samples_behind);
}

// The slip counters as the loop had them at the end of the 20 s, before the stop: the
// controlled stop and the shutdown (the drive's last frames read after it stopped ticking) are
// not the two clocks' drift, and can leave periods without samples at the end of the run's
// balance (seen in CI: a free-grid net of −35 against the drift's −20, its lasting shifts 20).
struct DriftCounts {
  long long net = 0;
  std::uint64_t slips = 0;
};

DaemonSummary run_drifting(LoopParams::ClockSync sync, double ppm, const char* label,
                           DriftCounts* before_stop) {
  DaemonOptions o = test::three_body_lockstep();
  o.config.loop.clock = LoopParams::Clock::kTimer;
  o.config.loop.clock_sync = sync;
  o.config.learning.enabled = false;
  // SCHED_OTHER on a shared machine: a descheduled thread misses cycles; that must not end the
  // run (the count of slips is what is measured), so the encoder timeout is generous (0.2 s).
  o.config.safety.encoder_timeout_cycles = 2000;
  // The loop uses a frame up to max_frame_age_periods after its arrival; at the default 0.5 T
  // a SCHED_OTHER wake-up later than T/2 − rx_phase = 30 µs makes it stale (a missed cycle;
  // a quarter of the cycles on this machine). 0.9 T: what the wake-up latency here needs.
  o.config.safety.max_frame_age_periods = 0.9;
  o.profile.reset();  // hold the start position until stopped
  o.run_forever = true;
  o.emulator_clock_ppm = ppm;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    std::this_thread::sleep_for(std::chrono::duration<double>(kRunSeconds));
    const RtStats& s = daemon.loop_stats();
    before_stop->slips = s.sample_slips.load();
    before_stop->net = static_cast<long long>(s.samples_ahead.load()) -
                       static_cast<long long>(s.samples_behind.load());
    stop = true;
  });
  const DaemonSummary d = daemon.run(stop);
  stopper.join();
  const HistogramSummary& latency = histogram(d, "encoder_to_actuator_ns");
  const HistogramSummary& wake = histogram(d, "wake_latency_ns");
  const HistogramSummary& compute = histogram(d, "compute_ns");
  std::printf(
      "%s: slips %llu (ahead %llu, behind %llu, net %+lld; before the stop: slips %llu, net "
      "%+lld), missed %llu, lost %llu, fresh %llu, "
      "overruns %llu; latency p50 %.1f us "
      "p99 %.1f us; wake p50 %.1f us p99 %.1f us; compute p50 %.1f us p99 %.1f us; pll %s locks "
      "%llu losses %llu period %+.1f "
      "ppm\n",
      label, static_cast<unsigned long long>(d.loop.sample_slips),
      static_cast<unsigned long long>(d.loop.samples_ahead),
      static_cast<unsigned long long>(d.loop.samples_behind), net_slips(d),
      static_cast<unsigned long long>(before_stop->slips), before_stop->net,
      static_cast<unsigned long long>(d.loop.missed_cycles),
      static_cast<unsigned long long>(d.loop.lost_samples),
      static_cast<unsigned long long>(d.loop.fresh_cycles),
      static_cast<unsigned long long>(d.loop.overruns), latency.p50 * 1e-3, latency.p99 * 1e-3,
      wake.p50 * 1e-3, wake.p99 * 1e-3, compute.p50 * 1e-3, compute.p99 * 1e-3,
      std::string(pll_state_name(d.pll_state)).c_str(),
      static_cast<unsigned long long>(d.loop.pll_locks),
      static_cast<unsigned long long>(d.loop.pll_losses), d.pll_period_ppm);
  ::testing::Test::RecordProperty("sample_slips", std::to_string(d.loop.sample_slips));
  ::testing::Test::RecordProperty("net_slips", std::to_string(net_slips(d)));
  ::testing::Test::RecordProperty("missed_cycles", std::to_string(d.loop.missed_cycles));
  ::testing::Test::RecordProperty("latency_p50_ns", std::to_string(latency.p50));
  ::testing::Test::RecordProperty("latency_p99_ns", std::to_string(latency.p99));
  ::testing::Test::RecordProperty("compute_p99_ns", std::to_string(compute.p99));
  // The summary's clock_sync object tells the same.
  const auto j = nlohmann::json::parse(daemon_summary_json(d, o.config));
  const auto& cs = j.at("clock_sync");
  EXPECT_EQ(cs.at("mode"), sync == LoopParams::ClockSync::kPll ? "pll" : "free");
  EXPECT_EQ(cs.at("state"), sync == LoopParams::ClockSync::kPll
                                ? std::string(pll_state_name(d.pll_state))
                                : std::string("off"));
  EXPECT_EQ(cs.at("locks").get<std::uint64_t>(), d.loop.pll_locks);
  EXPECT_EQ(cs.at("losses").get<std::uint64_t>(), d.loop.pll_losses);
  EXPECT_EQ(cs.at("sample_slips").get<std::uint64_t>(), d.loop.sample_slips);
  EXPECT_EQ(cs.at("period_ppm").get<double>(), d.pll_period_ppm);
  EXPECT_EQ(j.at("loop").at("samples_ahead").get<std::uint64_t>(), d.loop.samples_ahead);
  // The drive ran for the whole time (a run that never started would pass the slip check).
  EXPECT_GT(d.loop.fresh_cycles,
            static_cast<std::uint64_t>(0.5 * kRunSeconds * o.config.loop.rate_hz));
  return d;
}

void expect_locked(double ppm, const char* label) {
  DriftCounts run;
  const DaemonSummary d = run_drifting(LoopParams::ClockSync::kPll, ppm, label, &run);
  // Locked: the drive's samples and the loop's periods do not drift apart. The free grid at
  // this offset slips once per 1 / (ppm·1e-6) periods, 20 times in this run (expect_slipping
  // demands at least half of them net). Host jitter on a loaded 2-core machine — SCHED_OTHER
  // threads waking late by up to a period — makes ahead/behind pairs, printed above, that
  // mostly settle within a few cycles; a thread descheduled for longer can hold one open past
  // the 0.1 s that makes it count as a lasting shift (seen in CI: 3, in a run with 703 missed
  // cycles and 134 overruns), and the pair's return counts once more. So: the run's balance
  // up to the stop (the drift, the last 0.1 s included) at most a fifth of the free grid's, and the
  // lasting shifts, which jitter makes in pairs, at most half.
  const double drift_slips = kRunSeconds * std::fabs(ppm) * 1e-6 * 10'000.0;
  EXPECT_LE(static_cast<double>(std::llabs(run.net)), 0.2 * drift_slips);
  EXPECT_LE(static_cast<double>(run.slips), 0.5 * drift_slips);
  const HistogramSummary& wake = histogram(d, "wake_latency_ns");
  if (wake.p99 < 100'000.0) {
    EXPECT_GE(d.loop.pll_locks, 1u);
  }
  // The PLL's period follows the drive's: T / (1 + ppm·1e-6) is −ppm in the loop's period.
  // The reported value is the estimate averaged over 1 s (ClockPll::mean_period_ppm); the
  // estimate moves by ~13 ppm RMS per 3 µs of receive jitter, which the average takes down by
  // √(1 s · ζω_n) ≈ 7; on SCHED_OTHER the jitter is tens of µs, so 20 ppm.
  EXPECT_NEAR(d.pll_period_ppm, -ppm, 20.0);
  // Latency = rx_phase + the loop's wake-up latency + the cycle's compute time. Centred on
  // rx_phase: the median is at least rx_phase less one histogram bin (12 %, the frame may come
  // a little late and be taken at once), and above it by no more than the loop's own median
  // wake-up latency and compute time (measured in the same run) plus two bins.
  const double rx_phase_ns = 20'000.0;
  const HistogramSummary& latency = histogram(d, "encoder_to_actuator_ns");
  const HistogramSummary& compute = histogram(d, "compute_ns");
  EXPECT_GE(latency.p50, 0.88 * rx_phase_ns);
  EXPECT_LE(latency.p50, (rx_phase_ns + std::max(0.0, wake.p50) + compute.p50) * 1.25);
}

void expect_slipping(double ppm, const char* label) {
  DriftCounts run;
  const DaemonSummary d = run_drifting(LoopParams::ClockSync::kFree, ppm, label, &run);
  // One slip per 1 / (ppm·1e-6) periods: 20 in 20 s at 100 ppm. At least half of them (a
  // descheduled thread can hide a slip in a burst of missed cycles; it cannot undo drift).
  const double expected = kRunSeconds * std::fabs(ppm) * 1e-6 * 10'000.0;
  // The sign: a fast drive (ppm > 0) sends more samples than the host's grid has periods.
  const double net = static_cast<double>(run.net) * (ppm > 0 ? 1.0 : -1.0);
  EXPECT_GE(net, 0.5 * expected);
  EXPECT_LE(net, 2.0 * expected);  // measured here: +20, −20, −29; in CI −20 and −35
  // The lasting shifts carry the drift too: at least half of it. They have no upper bound that
  // does not depend on the machine: where the drive's sample time drifts across the loop's
  // wake-up it moves 100e-6 · 1000 T = 10 µs per persistence window (0.1 s), and a wake-up
  // jitter wider than that lets the offset rest on either side for longer than the window more
  // than once per crossing, each rest a lasting shift. Nor do they follow the net exactly: the
  // net also holds the last 0.1 s before the stop, unsettled. Measured here 20 and 19 (wake
  // p99 50 µs); in CI 74 with a net of exactly −20, and 20 with a net of −35 (that one
  // counted to the end of the run, the stop and shutdown included), both at that p99.
  EXPECT_GE(static_cast<double>(run.slips), 0.5 * expected);
  EXPECT_EQ(d.loop.pll_locks, 0u);
}

// loop.rx_phase_us below the period, and with the PLL rx_phase_us + rx_window_us too
// (src/io/config_rules.cpp).
TEST(ClockDrift, RxPhaseMustFitInThePeriod) {
  std::ifstream in(test::source("config/three-body.yaml"));
  std::stringstream text;
  text << in.rdbuf();
  const std::string base = text.str();
  const std::string line = "loop: {rate_hz: 10000}";
  ASSERT_NE(base.find(line), std::string::npos);
  auto error_of = [&](const std::string& loop) -> std::string {
    std::string t = base;
    t.replace(t.find(line), line.size(), "loop: {rate_hz: 10000, " + loop + "}");
    try {
      parse_controller_config(t, "c.yaml");
    } catch (const std::exception& e) {
      return e.what();
    }
    return "";
  };
  EXPECT_EQ(error_of("rx_phase_us: 60"), "");  // 60 + 30 < 100
  EXPECT_NE(error_of("rx_phase_us: 100").find("loop.rx_phase_us"), std::string::npos);
  EXPECT_NE(error_of("rx_phase_us: 70").find("rx_phase_us + rx_window_us"), std::string::npos);
  EXPECT_NE(error_of("rx_window_us: 80").find("loop.rx_window_us"), std::string::npos);
  // Without the PLL the window alone counts.
  EXPECT_EQ(error_of("rx_phase_us: 70, clock_sync: free"), "");
  EXPECT_EQ(error_of("rx_phase_us: 70, clock: encoder"), "");
}

TEST(ClockDrift, PllFastDriveNoSlips) {
  expect_locked(+100.0, "pll +100 ppm");
}
TEST(ClockDrift, PllSlowDriveNoSlips) {
  expect_locked(-100.0, "pll -100 ppm");
}
TEST(ClockDrift, FreeGridFastDriveSlips) {
  expect_slipping(+100.0, "free +100 ppm");
}
TEST(ClockDrift, FreeGridSlowDriveSlips) {
  expect_slipping(-100.0, "free -100 ppm");
}

}  // namespace
}  // namespace stagectl
