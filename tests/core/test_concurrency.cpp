// SPSC ring, triple buffer and histogram: two-thread stress tests with checks that
// fail on a lost, duplicated, reordered or torn element.

#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <random>
#include <thread>
#include <vector>

#include "stagectl/concurrency/histogram.hpp"
#include "stagectl/concurrency/spsc_ring.hpp"
#include "stagectl/concurrency/triple_buffer.hpp"

namespace stagectl {
namespace {

struct Sample {
  std::uint64_t sequence;
  std::uint64_t check;  // a function of sequence: detects a torn element
  double payload[4];
};

Sample make_sample(std::uint64_t n) {
  Sample s{n, n * 0x9E3779B97F4A7C15ull, {}};
  for (int i = 0; i < 4; ++i) s.payload[i] = static_cast<double>(n) + i;
  return s;
}

TEST(SpscRing, RoundsCapacityAndRefusesZero) {
  EXPECT_EQ(SpscRing<int>(1000).capacity(), 1024u);
  EXPECT_EQ(SpscRing<int>(1).capacity(), 1u);
  EXPECT_THROW(SpscRing<int>(0), std::invalid_argument);
}

TEST(SpscRing, FullRingCountsOverflowAndKeepsOrder) {
  SpscRing<int> ring(4);
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(ring.rt_push(i));
  EXPECT_FALSE(ring.rt_push(99));
  EXPECT_FALSE(ring.rt_push(100));
  EXPECT_EQ(ring.overflows(), 2u);
  int v = -1;
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(ring.pop(v));
    EXPECT_EQ(v, i);
  }
  EXPECT_FALSE(ring.pop(v));
  EXPECT_TRUE(ring.rt_push(5));
  ASSERT_TRUE(ring.pop(v));
  EXPECT_EQ(v, 5);
}

// Two threads; the producer pushes 2 M sequenced samples as fast as it can, the consumer pops
// them. Every accepted sample must arrive exactly once, in order, untorn; the refused ones are
// exactly the counted overflows.
TEST(SpscRing, TwoThreadStressSequenceAndOverflowAccounting) {
  constexpr std::uint64_t kCount = 2'000'000;
  SpscRing<Sample> ring(256);
  std::atomic<bool> done{false};
  std::uint64_t accepted = 0;
  std::thread producer([&] {
    for (std::uint64_t n = 0; n < kCount; ++n) {
      if (ring.rt_push(make_sample(n))) ++accepted;
    }
    done.store(true, std::memory_order_release);
  });
  std::uint64_t received = 0, torn = 0, out_of_order = 0;
  std::int64_t last = -1;
  Sample s{};
  while (true) {
    if (ring.pop(s)) {
      ++received;
      if (s.check != s.sequence * 0x9E3779B97F4A7C15ull ||
          s.payload[3] != static_cast<double>(s.sequence) + 3)
        ++torn;
      if (static_cast<std::int64_t>(s.sequence) <= last) ++out_of_order;
      last = static_cast<std::int64_t>(s.sequence);
    } else if (done.load(std::memory_order_acquire) && ring.size_approx() == 0) {
      break;
    }
  }
  producer.join();
  EXPECT_EQ(torn, 0u);
  EXPECT_EQ(out_of_order, 0u);
  EXPECT_EQ(received, accepted);
  EXPECT_EQ(accepted + ring.overflows(), kCount);
}

// A consumer that keeps up (large ring, consumer fast) loses nothing: no overflow, gap-free.
TEST(SpscRing, GapFreeWhenConsumerKeepsUp) {
  constexpr std::uint64_t kCount = 200'000;
  SpscRing<Sample> ring(kCount);
  std::thread producer([&] {
    for (std::uint64_t n = 0; n < kCount; ++n) ASSERT_TRUE(ring.rt_push(make_sample(n)));
  });
  std::uint64_t expected = 0;
  Sample s{};
  while (expected < kCount) {
    if (ring.pop(s)) {
      ASSERT_EQ(s.sequence, expected);
      ++expected;
    }
  }
  producer.join();
  EXPECT_EQ(ring.overflows(), 0u);
}

struct Published {
  std::uint64_t version;
  std::array<double, 4> theta;  // all four equal version·k: a torn read mixes versions
  std::uint64_t check;
};

Published make_published(std::uint64_t v) {
  return Published{v,
                   {static_cast<double>(v), 2.0 * static_cast<double>(v),
                    3.0 * static_cast<double>(v), 4.0 * static_cast<double>(v)},
                   ~v};
}

bool consistent(const Published& p) {
  const double v = static_cast<double>(p.version);
  return p.theta[0] == v && p.theta[1] == 2 * v && p.theta[2] == 3 * v && p.theta[3] == 4 * v &&
         p.check == ~p.version;
}

TEST(TripleBuffer, TwoThreadsNoTornReadAndMonotoneVersions) {
  TripleBuffer<Published> buffer(make_published(0));
  constexpr std::uint64_t kVersions = 1'000'000;
  std::atomic<bool> done{false};
  std::atomic<bool> reading{false};
  std::thread writer([&] {
    // Not before the reader runs: on a loaded machine the writer can otherwise finish all its
    // publications before the reader's first read, and nothing would race.
    while (!reading.load(std::memory_order_acquire)) std::this_thread::yield();
    for (std::uint64_t v = 1; v <= kVersions; ++v) buffer.publish(make_published(v));
    done.store(true, std::memory_order_release);
  });
  std::uint64_t torn = 0, backwards = 0, reads = 0, fresh = 0, last = 0;
  Published p{};
  reading.store(true, std::memory_order_release);
  while (!done.load(std::memory_order_acquire)) {
    if (buffer.rt_read(p)) ++fresh;
    ++reads;
    if (!consistent(p)) ++torn;
    if (p.version < last) ++backwards;
    last = p.version;
  }
  writer.join();
  // The last publication is new to the reader unless it already read it inside the loop.
  if (buffer.rt_read(p)) ++fresh;
  EXPECT_TRUE(consistent(p));
  EXPECT_EQ(torn, 0u);
  EXPECT_EQ(backwards, 0u);
  EXPECT_EQ(p.version, kVersions) << "the last publication must be visible";
  EXPECT_GT(fresh, 0u);
  EXPECT_EQ(buffer.publications(), kVersions);
  EXPECT_FALSE(buffer.rt_read(p)) << "no new publication: not fresh";
}

TEST(TripleBuffer, InitialValueAndFreshness) {
  TripleBuffer<int> buffer(7);
  int v = 0;
  EXPECT_FALSE(buffer.rt_read(v));
  EXPECT_EQ(v, 7);
  buffer.publish(8);
  buffer.publish(9);
  EXPECT_TRUE(buffer.rt_read(v));
  EXPECT_EQ(v, 9);  // only the newest
  EXPECT_FALSE(buffer.rt_read(v));
  EXPECT_EQ(v, 9);
}

TEST(LogHistogram, PercentilesOfUniformDistributionWithinBinResolution) {
  // 20 bins per decade: relative resolution 10^(1/20) − 1 = 12.2 %.
  LogHistogram h(1.0, 1e6, 20);
  const double resolution = std::pow(10.0, 1.0 / 20.0);
  for (int i = 1; i <= 10000; ++i) h.record(static_cast<double>(i));
  EXPECT_EQ(h.count(), 10000u);
  EXPECT_DOUBLE_EQ(h.max(), 10000.0);
  EXPECT_DOUBLE_EQ(h.min(), 1.0);
  EXPECT_NEAR(h.mean(), 5000.5, 1e-9);
  // The exact quantiles of 1..10000 are 5000, 9900 and 9990: the bin's upper edge is at least
  // the value and at most one bin width above.
  for (const auto& [p, exact] : {std::pair{0.5, 5000.0}, {0.99, 9900.0}, {0.1, 1000.0}}) {
    const double q = h.percentile(p);
    EXPECT_GE(q, exact) << p;
    EXPECT_LE(q, exact * resolution) << p;
  }
  EXPECT_DOUBLE_EQ(h.percentile(1.0), 10000.0);  // clamped to the observed max
}

TEST(LogHistogram, UnderflowOverflowAndEmpty) {
  LogHistogram h(10.0, 1000.0, 10);
  EXPECT_EQ(h.percentile(0.5), 0.0);
  EXPECT_EQ(h.max(), 0.0);
  h.record(0.0);
  h.record(3.0);
  h.record(5e6);
  h.record(std::nan(""));
  EXPECT_EQ(h.count(), 4u);
  EXPECT_EQ(h.bin_value(0), 2u);
  EXPECT_EQ(h.bin_value(h.bin_count() - 1), 2u);
  EXPECT_DOUBLE_EQ(h.max(), 5e6);
  EXPECT_DOUBLE_EQ(h.percentile(0.25), 10.0);  // the underflow bin's upper edge
  EXPECT_DOUBLE_EQ(h.percentile(0.75), 5e6);   // overflow bin: the observed max
  EXPECT_THROW(LogHistogram(0.0, 1.0), std::invalid_argument);
  EXPECT_THROW(LogHistogram(2.0, 1.0), std::invalid_argument);
}

TEST(LogHistogram, BinEdgesAreConsistent) {
  LogHistogram h(1.0, 1e4, 20);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> exponent(0.0, 4.0);
  for (int i = 0; i < 10000; ++i) {
    const double v = std::pow(10.0, exponent(rng));
    const std::size_t b = h.bin_of(v);
    ASSERT_GE(b, 1u);
    EXPECT_LE(v, h.upper_edge(b) * (1 + 1e-12));
    EXPECT_GE(v, h.upper_edge(b - 1) * (1 - 1e-12));
  }
}

TEST(LogHistogram, ConcurrentWritersLoseNoCount) {
  LogHistogram h(1.0, 1e6, 20);
  constexpr int kPerThread = 200'000;
  std::thread a([&] {
    for (int i = 0; i < kPerThread; ++i) h.record(10.0);
  });
  std::thread b([&] {
    for (int i = 0; i < kPerThread; ++i) h.record(1000.0);
  });
  while (h.count() < 2u * kPerThread) (void)h.percentile(0.99);  // concurrent reader
  a.join();
  b.join();
  EXPECT_EQ(h.count(), 2u * kPerThread);
  EXPECT_DOUBLE_EQ(h.max(), 1000.0);
  EXPECT_NEAR(h.mean(), 505.0, 1e-9);
  EXPECT_LE(h.percentile(0.25), 10.0 * std::pow(10.0, 1.0 / 20.0) * (1 + 1e-9));
  EXPECT_GE(h.percentile(0.75), 1000.0);
}

}  // namespace
}  // namespace stagectl
