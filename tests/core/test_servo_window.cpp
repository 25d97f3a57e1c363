// The operator's servo windows (session/servo_window.hpp): blocks of closed cycles and windows
// merged from them, on signals whose RMS and peak are known in closed form. And the seqlock
// cell (concurrency/seqlock.hpp) the loop publishes them through: a reader never sees a torn
// value.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <numbers>
#include <thread>
#include <vector>

#include "stagectl/concurrency/seqlock.hpp"
#include "stagectl/session/servo_window.hpp"

namespace stagectl {
namespace {

constexpr std::uint64_t kBlock = 100;
constexpr double kAmplitude = 7e-9;  // m: a following error of a few nm
constexpr double kForceMean = 0.3;   // N
constexpr double kForceSwing = 0.4;  // N

// e_k = A sin(2πk/400): a period is four blocks; u_k = F0 ± F1, a square wave of period 50.
double error_at(std::uint64_t k) {
  return kAmplitude * std::sin(2.0 * std::numbers::pi * static_cast<double>(k) / 400.0);
}
double force_at(std::uint64_t k) {
  return kForceMean + ((k / 25) % 2 == 0 ? kForceSwing : -kForceSwing);
}

// Feeds cycles [0, n) and returns the completed blocks in order.
std::vector<ServoBlock> feed(ServoBlockAccumulator& acc, std::uint64_t n) {
  std::vector<ServoBlock> blocks;
  for (std::uint64_t k = 0; k < n; ++k) {
    if (acc.add(error_at(k), force_at(k))) blocks.push_back(acc.completed());
  }
  return blocks;
}

ServoWindowStats window_of(const std::vector<ServoBlock>& blocks, std::size_t first,
                           std::size_t end) {
  ServoBlock w;
  w.index = blocks.at(first).index;
  for (std::size_t i = first; i < end; ++i) merge_block(w, blocks.at(i));
  return window_stats(w);
}

TEST(ServoWindow, BlocksAreNumberedAndHoldTheirCycles) {
  ServoBlockAccumulator acc(kBlock);
  const std::vector<ServoBlock> blocks = feed(acc, 4 * kBlock + 30);
  ASSERT_EQ(blocks.size(), 4u);
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    EXPECT_EQ(blocks[i].index, i);
    EXPECT_EQ(blocks[i].cycles, kBlock);
  }
  EXPECT_EQ(acc.current().index, 4u);
  EXPECT_EQ(acc.current().cycles, 30u);
}

TEST(ServoWindow, RmsAndPeakOfASineAndASquareWaveOverWholePeriods) {
  ServoBlockAccumulator acc(kBlock);
  const std::vector<ServoBlock> blocks = feed(acc, 40 * kBlock);  // ten sine periods
  // Any whole number of periods: RMS A/√2, peak A (k = 100 is the crest, sin(π/2) = 1).
  for (const auto& [first, end] : {std::pair<std::size_t, std::size_t>{0, 4}, {8, 16}, {0, 40}}) {
    const ServoWindowStats s = window_of(blocks, first, end);
    EXPECT_EQ(s.cycles, (end - first) * kBlock);
    EXPECT_NEAR(s.error_rms, kAmplitude / std::sqrt(2.0), 1e-12 * kAmplitude);
    EXPECT_DOUBLE_EQ(s.error_peak, kAmplitude);
    // The square wave: u² is (F0 ± F1)², half the time each.
    EXPECT_NEAR(s.force_rms, std::sqrt(kForceMean * kForceMean + kForceSwing * kForceSwing), 1e-12);
    EXPECT_DOUBLE_EQ(s.force_peak, kForceMean + kForceSwing);
  }
  // A quarter period rising from 0: its peak is the last sample's, sin(2π·99/400), and its
  // mean square (1/n) Σ sin²(2πk/400) over k < 100.
  double sum_sq = 0.0;
  for (std::uint64_t k = 0; k < kBlock; ++k) sum_sq += error_at(k) * error_at(k);
  const ServoWindowStats quarter = window_of(blocks, 0, 1);
  EXPECT_NEAR(quarter.error_rms, std::sqrt(sum_sq / kBlock), 1e-12 * kAmplitude);
  EXPECT_DOUBLE_EQ(quarter.error_peak, error_at(99));
  EXPECT_LT(quarter.error_peak, kAmplitude);
}

TEST(ServoWindow, APeakIsSeenOnlyByTheWindowsThatHoldIt) {
  ServoBlockAccumulator acc(kBlock);
  std::vector<ServoBlock> blocks;
  for (std::uint64_t k = 0; k < 10 * kBlock; ++k) {
    const double e = k == 512 ? -5e-6 : 1e-9;  // one spike of −5 µm in block 5
    if (acc.add(e, 0.0)) blocks.push_back(acc.completed());
  }
  EXPECT_DOUBLE_EQ(window_of(blocks, 0, 5).error_peak, 1e-9);
  EXPECT_DOUBLE_EQ(window_of(blocks, 6, 10).error_peak, 1e-9);
  const ServoWindowStats with = window_of(blocks, 4, 7);
  EXPECT_DOUBLE_EQ(with.error_peak, 5e-6);
  EXPECT_NEAR(with.error_rms, std::sqrt((5e-6 * 5e-6 + 299 * 1e-18) / 300.0), 1e-20);
  EXPECT_EQ(with.force_rms, 0.0);
}

TEST(ServoWindow, AnEmptyWindowIsZeroAndANonFiniteValueIsAnInfinitePeak) {
  EXPECT_EQ(window_stats(ServoBlock{}).cycles, 0u);
  EXPECT_EQ(window_stats(ServoBlock{}).error_rms, 0.0);
  ServoBlockAccumulator acc(4);
  acc.add(2e-9, 1.0);
  acc.add(std::nan(""), 1.0);
  const ServoWindowStats s = window_stats(acc.current());
  EXPECT_EQ(s.cycles, 2u);
  EXPECT_TRUE(std::isinf(s.error_peak));
  EXPECT_TRUE(std::isfinite(s.error_rms));
  EXPECT_DOUBLE_EQ(s.force_rms, 1.0);
}

TEST(Seqlock, AReaderSeesWholeValuesWhileTheWriterStores) {
  // Every stored block has all its fields equal to one counter: a torn read would mix two.
  SeqlockCell<ServoBlock> cell;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (std::uint64_t i = 1; i <= 200'000; ++i) {
      const auto v = static_cast<double>(i);
      cell.store(ServoBlock{i, i, v, v, v, v});
    }
    done.store(true);
  });
  std::uint64_t reads = 0, last = 0;
  while (!done.load() || reads == 0) {
    const ServoBlock b = cell.load();
    const auto v = static_cast<double>(b.index);
    ASSERT_EQ(b.cycles, b.index);
    ASSERT_EQ(b.sum_error_sq, v);
    ASSERT_EQ(b.peak_force, v);
    ASSERT_GE(b.index, last) << "values go forward";
    last = b.index;
    ++reads;
  }
  writer.join();
  EXPECT_EQ(cell.load().index, 200'000u);
}

}  // namespace
}  // namespace stagectl
