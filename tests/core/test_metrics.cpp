// Settling-window metrics (van Keulen, Kleefstra, Beerens, eqs. (24)-(25)) and the per-move
// RMS/peak statistics on synthetic error signals whose answers are known in closed form.
#include <gtest/gtest.h>

#include <cmath>

#include "stagectl/session/metrics.hpp"

namespace stagectl {
namespace {

constexpr double kTs = 1e-4;

// One move from 0 to 0.1 s, dwell to 0.13 s; error during the move is a constant `during`,
// after it a ramp of slope `slope` from the move end.
void feed_move(MetricsCollector& m, int index, double start, double during, double slope) {
  const double end = start + 0.1;
  for (int k = 0; k < 1300; ++k) {
    const double t = start + k * kTs;
    const bool moving = t < end - 1e-12;
    const double e = moving ? during : slope * (t - end);
    m.add(t, index, moving, start, end, 0.01, e);
  }
}

TEST(Metrics, DuringMoveRmsAndPeak) {
  MetricsCollector m;
  feed_move(m, 0, 0.0, -3e-9, 0.0);
  const MetricsSummary s = m.summary();
  ASSERT_EQ(s.moves, 1);
  EXPECT_NEAR(s.first10.rms, 3e-9, 1e-21);
  EXPECT_NEAR(s.first10.peak, 3e-9, 1e-21);
  EXPECT_EQ(s.first10.samples, 1000u);
}

TEST(Metrics, SettlingWindowPeakToPeakAndMovingAverageOfARamp) {
  MetricsCollector m;
  const double slope = 1e-6;  // m/s
  feed_move(m, 0, 0.0, 0.0, slope);
  const MetricsSummary s = m.summary();
  ASSERT_EQ(s.settle_windows, 1);
  // Samples at 5.0 ... 14.9 ms after the end: p2p = slope · 9.9 ms, mean at 9.95 ms.
  EXPECT_NEAR(s.settle_p2p_last100, slope * 0.0099, 1e-15);
  EXPECT_NEAR(s.settle_ma5ms_last100, slope * 0.00995, 1e-15);
}

TEST(Metrics, LastTenAndMedianOverTheLastHundredMoves) {
  MetricsCollector m;
  for (int i = 0; i < 150; ++i) {
    // Errors grow with the move index: the last ten are moves 140..149.
    feed_move(m, i, 0.13 * i, 1e-9 * (i + 1), 1e-7 * (i + 1));
  }
  const MetricsSummary s = m.summary();
  EXPECT_EQ(s.moves, 150);
  EXPECT_NEAR(s.first10.peak, 10e-9, 1e-20);
  EXPECT_NEAR(s.last10.peak, 150e-9, 1e-20);
  double sum_sq = 0;
  for (int i = 141; i <= 150; ++i) sum_sq += (1e-9 * i) * (1e-9 * i);
  EXPECT_NEAR(s.last10.rms, std::sqrt(sum_sq / 10), 1e-18);
  EXPECT_EQ(s.settle_windows, 100);
  // Median of moves 51..150 (1-based slopes): slopes 100.5e-7 on average of the middle pair.
  EXPECT_NEAR(s.settle_p2p_last100, 100.5e-7 * 0.0099, 1e-15);
}

TEST(Metrics, IncompleteWindowIsNotCounted) {
  MetricsCollector m;
  // A dwell of 10 ms: the window [5, 15] ms is cut by the next move.
  for (int k = 0; k < 1100; ++k) {
    const double t = k * kTs;
    m.add(t, 0, t < 0.1 - 1e-12, 0.0, 0.1, 0.01, 1e-9);
  }
  for (int k = 0; k < 10; ++k) m.add(0.11 + k * kTs, 1, true, 0.11, 0.2, 0.01, 0.0);
  EXPECT_EQ(m.summary().settle_windows, 0);
}

TEST(Metrics, MedianOfEvenAndOddCounts) {
  EXPECT_DOUBLE_EQ(median({3.0, 1.0, 2.0}), 2.0);
  EXPECT_DOUBLE_EQ(median({4.0, 1.0, 2.0, 3.0}), 2.5);
  EXPECT_DOUBLE_EQ(median({}), 0.0);
}

}  // namespace
}  // namespace stagectl
