// Tests of profile expansion and the timed set-point schedule (docs/planner.md, §8-§9).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <random>
#include <stdexcept>
#include <vector>

#include "stagectl/trajectory/profile.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

constexpr MotionBounds kThreeBody{1.0, 20.0, 2000.0, 5.0e5};

// The three-body profile of the issue: 60 moves of 1 mm to 200 mm within ±0.15 m.
RandomProfileSpec three_body_random(std::uint64_t seed) {
  RandomProfileSpec r;
  r.count = 60;
  r.min_distance = 0.001;
  r.max_distance = 0.2;
  r.min_dwell = 0.01;
  r.max_dwell = 0.05;
  r.seed = seed;
  r.limit = 0.15;
  return r;
}

ProfileSpec random_spec(const RandomProfileSpec& r, int repeat = 1, double start = 0.0) {
  ProfileSpec spec;
  spec.random = r;
  spec.repeat = repeat;
  spec.start_position = start;
  return spec;
}

TEST(Profile, RandomIsDeterministicForTheSeed) {
  const auto a = expand_profile(random_spec(three_body_random(1)));
  const auto b = expand_profile(random_spec(three_body_random(1)));
  const auto c = expand_profile(random_spec(three_body_random(2)));
  ASSERT_EQ(a.size(), 60u);
  ASSERT_EQ(b.size(), a.size());
  ASSERT_EQ(c.size(), a.size());
  int differ = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].target, b[i].target);
    EXPECT_EQ(a[i].dwell, b[i].dwell);
    EXPECT_FALSE(a[i].bounds.has_value());
    differ += a[i].target != c[i].target ? 1 : 0;
  }
  EXPECT_GT(differ, 50);
}

TEST(Profile, RandomUsesThePortableMappingOfMt19937_64) {
  // The first move, recomputed independently from the documented recipe: three raw draws
  // (distance, sign bit, dwell), each word w mapped to (w >> 11) * 2^-53.
  RandomProfileSpec r = three_body_random(12345);
  r.limit = 10.0;  // no flip or clip
  const auto moves = expand_profile(random_spec(r));
  std::mt19937_64 rng(12345);
  const double u = static_cast<double>(rng() >> 11) * 0x1.0p-53;
  const bool negative = (rng() >> 63) != 0;
  const double w = static_cast<double>(rng() >> 11) * 0x1.0p-53;
  const double distance = r.min_distance + (r.max_distance - r.min_distance) * u;
  EXPECT_EQ(moves[0].target, negative ? -distance : distance);
  EXPECT_EQ(moves[0].dwell, r.min_dwell + (r.max_dwell - r.min_dwell) * w);
}

TEST(Profile, TargetsStayWithinLimitAndDistancesInRange) {
  for (std::uint64_t seed = 1; seed <= 50; ++seed) {
    // max_distance <= limit: a sign flip always suffices, so every distance is as drawn.
    const RandomProfileSpec r = three_body_random(seed);
    const auto moves = expand_profile(random_spec(r, 1, 0.05));
    double prev = 0.05;
    int positive = 0, negative = 0;
    for (const MoveCommand& m : moves) {
      EXPECT_LE(std::abs(m.target), r.limit);
      const double dist = std::abs(m.target - prev);
      EXPECT_GE(dist, r.min_distance * (1.0 - 1e-12));
      EXPECT_LE(dist, r.max_distance * (1.0 + 1e-12));
      EXPECT_GE(m.dwell, r.min_dwell);
      EXPECT_LE(m.dwell, r.max_dwell);
      (m.target > prev ? positive : negative)++;
      prev = m.target;
    }
    EXPECT_GT(positive, 5);
    EXPECT_GT(negative, 5);
  }
  // max_distance > limit: some draws fit in neither direction and are clipped to ±limit.
  RandomProfileSpec tight = three_body_random(3);
  tight.count = 2000;
  tight.limit = 0.06;
  const auto moves = expand_profile(random_spec(tight));
  int clipped = 0;
  double prev = 0.0;
  for (const MoveCommand& m : moves) {
    EXPECT_LE(std::abs(m.target), tight.limit);
    EXPECT_LE(std::abs(m.target - prev), tight.max_distance * (1.0 + 1e-12));
    clipped += std::abs(m.target) == tight.limit ? 1 : 0;
    prev = m.target;
  }
  EXPECT_GT(clipped, 100);
}

TEST(Profile, UniformAndLogUniformDistanceStatistics) {
  RandomProfileSpec r = three_body_random(9);
  r.count = 20000;
  r.limit = 1e3;  // never flips or clips
  auto moves = expand_profile(random_spec(r));
  double sum = 0.0, prev = 0.0;
  for (const MoveCommand& m : moves) {
    sum += std::abs(m.target - prev);
    prev = m.target;
  }
  // Uniform: mean (min+max)/2, standard error (max-min)/sqrt(12 n) ≈ 4e-4 m; allow 5 sigma.
  EXPECT_NEAR(sum / r.count, 0.5 * (r.min_distance + r.max_distance), 2e-3);

  r.log_uniform = true;
  moves = expand_profile(random_spec(r));
  const double geometric_mean = std::sqrt(r.min_distance * r.max_distance);
  int below = 0;
  prev = 0.0;
  for (const MoveCommand& m : moves) {
    const double dist = std::abs(m.target - prev);
    EXPECT_GE(dist, r.min_distance * (1.0 - 1e-12));
    EXPECT_LE(dist, r.max_distance * (1.0 + 1e-12));
    below += dist < geometric_mean ? 1 : 0;
    prev = m.target;
  }
  // Log-uniform: half the draws below the geometric mean, binomial sigma ≈ 0.0035.
  EXPECT_NEAR(static_cast<double>(below) / r.count, 0.5, 0.02);
}

TEST(Profile, RepeatRepeatsTheListAsIs) {
  ProfileSpec spec = random_spec(three_body_random(4), 3);
  const auto moves = expand_profile(spec);
  ASSERT_EQ(moves.size(), 180u);
  for (std::size_t i = 0; i < 60; ++i) {
    EXPECT_EQ(moves[i].target, moves[i + 60].target);
    EXPECT_EQ(moves[i].target, moves[i + 120].target);
    EXPECT_EQ(moves[i].dwell, moves[i + 120].dwell);
  }
  ProfileSpec explicit_spec;
  explicit_spec.moves = {{0.1, 0.02, std::nullopt}, {-0.05, 0.03, std::nullopt}};
  explicit_spec.repeat = 2;
  const auto e = expand_profile(explicit_spec);
  ASSERT_EQ(e.size(), 4u);
  EXPECT_EQ(e[2].target, 0.1);
  EXPECT_EQ(e[3].dwell, 0.03);
}

TEST(Profile, RejectsInvalidSpecs) {
  ProfileSpec both = random_spec(three_body_random(1));
  both.moves = {{0.1, 0.0, std::nullopt}};
  EXPECT_THROW(expand_profile(both), std::invalid_argument);
  ProfileSpec s = random_spec(three_body_random(1), 0);
  EXPECT_THROW(expand_profile(s), std::invalid_argument);
  RandomProfileSpec r = three_body_random(1);
  r.limit = 0.0;
  EXPECT_THROW(expand_profile(random_spec(r)), std::invalid_argument);
  r = three_body_random(1);
  r.min_distance = 0.3;
  EXPECT_THROW(expand_profile(random_spec(r)), std::invalid_argument);
  r = three_body_random(1);
  r.min_dwell = -1.0;
  EXPECT_THROW(expand_profile(random_spec(r)), std::invalid_argument);
  r = three_body_random(1);
  EXPECT_THROW(expand_profile(random_spec(r, 1, 0.2)), std::invalid_argument);  // start > limit
  ProfileSpec bad_dwell;
  bad_dwell.moves = {{0.1, -0.01, std::nullopt}};
  EXPECT_THROW(expand_profile(bad_dwell), std::invalid_argument);
  ProfileSpec bad_bounds;
  bad_bounds.moves = {{0.1, 0.0, MotionBounds{1.0, 0.0, 1.0, 1.0}}};
  EXPECT_THROW(SetpointSchedule(bad_bounds, kThreeBody), std::invalid_argument);
}

TEST(Schedule, TimesChainAndSampleMatchesMove) {
  ProfileSpec spec = random_spec(three_body_random(5), 2, 0.01);
  spec.initial_dwell = 0.1;
  const SetpointSchedule sched(spec, kThreeBody);
  const auto& moves = sched.moves();
  ASSERT_EQ(moves.size(), 120u);
  const auto cmds = expand_profile(spec);
  double t = spec.initial_dwell;
  double pos = spec.start_position;
  for (std::size_t i = 0; i < moves.size(); ++i) {
    EXPECT_EQ(moves[i].start_time, t);
    EXPECT_EQ(moves[i].move.start(), pos);
    EXPECT_NEAR(moves[i].move.end(), cmds[i].target, 1e-15);
    EXPECT_EQ(moves[i].dwell, cmds[i].dwell);
    t += moves[i].move.duration() + moves[i].dwell;
    pos = moves[i].move.end();
  }
  EXPECT_EQ(sched.duration(), t);

  // Before the first move: rest at the start position.
  EXPECT_EQ(sched.sample(0.05).position, 0.01);
  EXPECT_EQ(sched.sample(-1.0).velocity, 0.0);
  EXPECT_EQ(sched.move_index_at(0.05), -1);
  EXPECT_FALSE(sched.moving_at(0.05));
  // After the end: hold the final position.
  EXPECT_EQ(sched.sample(sched.duration() + 1.0).position, moves.back().move.end());
  EXPECT_EQ(sched.move_index_at(sched.duration() + 1.0), 119);

  // Dense sampling: sample() equals the active move's own sample, moving_at/move_index_at
  // agree with the start times, and the set-point is continuous across moves.
  const int n = 200000;
  SetpointSample prev = sched.sample(0.0);
  const double h = sched.duration() / n;
  for (int k = 1; k <= n; ++k) {
    const double tk = h * k;
    const int i = sched.move_index_at(tk);
    if (i < 0) {  // the initial dwell
      ASSERT_LT(tk, moves[0].start_time);
      ASSERT_EQ(sched.sample(tk).position, spec.start_position);
      continue;
    }
    const ScheduledMove& m = moves[static_cast<std::size_t>(i)];
    ASSERT_LE(m.start_time, tk);
    if (static_cast<std::size_t>(i) + 1 < moves.size()) {
      ASSERT_LT(tk, moves[static_cast<std::size_t>(i) + 1].start_time);
    }
    const SetpointSample s = sched.sample(tk);
    const SetpointSample ref = m.move.sample(tk - m.start_time);
    ASSERT_EQ(s.position, ref.position);
    ASSERT_EQ(s.velocity, ref.velocity);
    ASSERT_EQ(s.acceleration, ref.acceleration);
    ASSERT_EQ(s.jerk, ref.jerk);
    ASSERT_EQ(s.snap, ref.snap);
    EXPECT_EQ(sched.moving_at(tk), tk - m.start_time < m.move.duration());
    // |Δp| ≤ v̄ h, |Δv| ≤ ā h: continuity across move boundaries too.
    ASSERT_LE(std::abs(s.position - prev.position), kThreeBody.velocity * h * (1 + 1e-9));
    ASSERT_LE(std::abs(s.velocity - prev.velocity), kThreeBody.acceleration * h * (1 + 1e-9));
    ASSERT_LE(std::abs(s.acceleration - prev.acceleration), kThreeBody.jerk * h * (1 + 1e-9));
    prev = s;
  }
}

TEST(Schedule, ZeroDistanceMoveIsADwellAndOverridesApply) {
  const MotionBounds slow{0.1, 5.0, 500.0, 1e5};
  ProfileSpec spec;
  spec.start_position = 0.02;
  spec.moves = {{0.02, 0.05, std::nullopt},  // zero distance: just a dwell
                {0.12, 0.01, std::nullopt},
                {0.02, 0.0, slow}};  // per-move bounds override
  const SetpointSchedule sched(spec, kThreeBody);
  const auto& m = sched.moves();
  ASSERT_EQ(m.size(), 3u);
  EXPECT_EQ(m[0].move.duration(), 0.0);
  EXPECT_EQ(m[1].start_time, 0.05);
  EXPECT_FALSE(sched.moving_at(0.0));
  EXPECT_EQ(sched.move_index_at(0.0), 0);
  EXPECT_EQ(sched.move_index_at(0.049), 0);
  EXPECT_EQ(sched.sample(0.03).position, 0.02);
  EXPECT_TRUE(sched.moving_at(0.05));
  EXPECT_EQ(sched.move_index_at(0.05), 1);
  // The override plans against its own bounds: the same distance takes longer.
  EXPECT_EQ(m[2].move.bounds().velocity, slow.velocity);
  EXPECT_EQ(m[1].move.bounds().velocity, kThreeBody.velocity);
  EXPECT_GT(m[2].move.duration(), m[1].move.duration());
  EXPECT_EQ(m[2].move.duration(), Move::plan(0.12, m[2].move.distance(), slow).duration());
  const double mid = m[2].start_time + 0.5 * m[2].move.duration();
  EXPECT_LE(std::abs(sched.sample(mid).velocity), slow.velocity * (1 + 1e-9));
  EXPECT_NEAR(sched.sample(sched.duration()).position, 0.02, 1e-16);
}

TEST(Schedule, SamplingAllocatesNothing) {
  const SetpointSchedule sched(random_spec(three_body_random(6), 4), kThreeBody);
  double acc = 0.0;
  test_support::AllocGuard guard;
  for (int k = 0; k < 100000; ++k) {
    const double t = sched.duration() * k / 100000.0;
    acc += sched.sample(t).position + (sched.moving_at(t) ? 1.0 : 0.0) + sched.move_index_at(t);
  }
  EXPECT_EQ(guard.stop(), 0u);
  EXPECT_TRUE(std::isfinite(acc));
  // The guard does see allocations (so the check above can fail).
  test_support::AllocGuard control;
  const std::vector<double> probe(16, acc);
  EXPECT_EQ(control.stop(), 1u);
  EXPECT_EQ(probe.size(), 16u);
}

TEST(Schedule, EmptyProfileRestsAtStart) {
  ProfileSpec spec;
  spec.start_position = -0.03;
  spec.initial_dwell = 0.2;
  const SetpointSchedule sched(spec, kThreeBody);
  EXPECT_EQ(sched.duration(), 0.2);
  EXPECT_EQ(sched.sample(1.0).position, -0.03);
  EXPECT_EQ(sched.move_index_at(1.0), -1);
  const SetpointSchedule dflt;
  EXPECT_EQ(dflt.sample(0.0).position, 0.0);
}

}  // namespace
}  // namespace stagectl
