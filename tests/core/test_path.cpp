// Coordinated straight-line moves (stagectl/trajectory/path.hpp): all axes start and arrive in
// the same sample, no axis exceeds its bounds, the limiting axis reaches its bound, the
// set-points lie on the line, a one-axis move is today's Move bit for bit, an axis not named
// holds exactly. Expected values come from the bounds and the geometry, not from a run.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "stagectl/trajectory/path.hpp"
#include "stagectl/trajectory/planner.hpp"
#include "support/alloc_guard.hpp"

namespace stagectl {
namespace {

// The repository's three-body bounds (config/three-body.yaml).
constexpr MotionBounds kFast{1.0, 20.0, 2000.0, 5.0e5};
// A slower second axis: its acceleration bound binds a diagonal move that x's velocity binds.
constexpr MotionBounds kHeavy{1.0, 5.0, 2000.0, 5.0e5};
constexpr double kSampleTime = 1e-4;  // 10 kHz, the loop rate of the repository's configs

double rel_err(double a, double b) {
  return std::abs(a - b) / std::max(std::abs(b), 1e-300);
}

double component(const SetpointSample& s, int k) {
  switch (k) {
    case 0:
      return s.velocity;
    case 1:
      return s.acceleration;
    case 2:
      return s.jerk;
    default:
      return s.snap;
  }
}

double bound_of(const MotionBounds& b, int k) {
  switch (k) {
    case 0:
      return b.velocity;
    case 1:
      return b.acceleration;
    case 2:
      return b.jerk;
    default:
      return b.snap;
  }
}

CoordinatedMove plan2(std::array<double, 2> start, std::array<double, 2> target,
                      std::array<MotionBounds, 2> bounds) {
  return CoordinatedMove::plan(start, target, bounds);
}

// First and last loop sample k (t = k·Ts) in which the axis's set-point is off its start, and
// off its target, as the loop sees them.
struct MovingSamples {
  long first_off_start = -1;
  long last_off_target = -1;
};

MovingSamples moving_samples(const Move& m, long samples) {
  MovingSamples out;
  for (long k = 0; k <= samples; ++k) {
    const double p = m.sample(static_cast<double>(k) * kSampleTime).position;
    if (out.first_off_start < 0 && p != m.start()) out.first_off_start = k;
    if (p != m.end()) out.last_off_target = k;
  }
  return out;
}

// A diagonal move long enough that every path bound is reached (case 1 of docs/planner.md,
// §6): x's velocity and y's acceleration bind, and both start and arrive in the same sample.
TEST(Path, DiagonalMoveStartsAndArrivesInTheSameSample) {
  const std::array<double, 2> start{-0.1, 0.02};
  const std::array<double, 2> target{0.2, 0.12};
  const CoordinatedMove m = plan2(start, target, {kFast, kHeavy});
  const double dx = target[0] - start[0], dy = target[1] - start[1];
  const double length = std::hypot(dx, dy);
  EXPECT_LE(rel_err(m.length(), length), 1e-15);
  const double cx = dx / length, cy = dy / length;
  EXPECT_LE(std::abs(m.cosine(0) - cx), 1e-15);
  EXPECT_LE(std::abs(m.cosine(1) - cy), 1e-15);

  // Identical timing: the axes' moves are the path's, switch times and all.
  for (std::size_t i = 0; i < 2; ++i) {
    const MoveTiming& a = m.axis_move(i).timing();
    const MoveTiming& p = m.path().timing();
    EXPECT_EQ(a.t_d, p.t_d);
    EXPECT_EQ(a.t_j, p.t_j);
    EXPECT_EQ(a.t_a, p.t_a);
    EXPECT_EQ(a.t_v, p.t_v);
    EXPECT_EQ(m.axis_move(i).duration(), m.duration());
  }
  const long samples = static_cast<long>(std::ceil(m.duration() / kSampleTime)) + 10;
  const MovingSamples x = moving_samples(m.axis_move(0), samples);
  const MovingSamples y = moving_samples(m.axis_move(1), samples);
  EXPECT_EQ(x.first_off_start, 1);  // t = 0 rests at the start; t = Ts has moved (snap > 0)
  EXPECT_EQ(x.first_off_start, y.first_off_start);
  EXPECT_EQ(x.last_off_target, y.last_off_target);
  EXPECT_EQ(x.last_off_target, static_cast<long>(std::ceil(m.duration() / kSampleTime)) - 1);
  // The targets exactly, from the end of the move on.
  EXPECT_EQ(m.axis_move(0).sample(m.duration()).position, start[0] + dx);
  EXPECT_EQ(m.axis_move(1).sample(m.duration()).position, start[1] + dy);
}

TEST(Path, NoAxisExceedsItsBoundsAndTheLimitingAxisReachesIt) {
  const CoordinatedMove m = plan2({-0.1, 0.02}, {0.2, 0.12}, {kFast, kHeavy});
  const std::array<MotionBounds, 2> bounds{kFast, kHeavy};
  const MoveTiming& t = m.path().timing();
  ASSERT_GT(t.t_j, 0.0);
  ASSERT_GT(t.t_a, 0.0);
  ASSERT_GT(t.t_v, 0.0);  // every bound of the path reached
  // The limiting axis per derivative: argmin b_i/|c_i|. Velocity: x (1/0.95 < 1/0.32);
  // acceleration: y (5/0.32 = 15.8 < 20/0.95 = 21.1); jerk and snap: x.
  const std::array<std::size_t, 4> limiting{0, 1, 0, 0};
  for (int k = 0; k < 4; ++k) {
    const double ratio0 = bound_of(bounds[0], k) / std::abs(m.cosine(0));
    const double ratio1 = bound_of(bounds[1], k) / std::abs(m.cosine(1));
    EXPECT_EQ(ratio0 <= ratio1 ? 0u : 1u, limiting[static_cast<std::size_t>(k)]) << k;
  }
  for (std::size_t i = 0; i < 2; ++i) {
    const MotionBounds pk = m.axis_move(i).peaks();
    for (int k = 0; k < 4; ++k) {
      // Analytic peaks: within the bound as written (not to rounding) ...
      EXPECT_LE(bound_of(pk, k), bound_of(bounds[i], k)) << "axis " << i << " derivative " << k;
      // ... and equal to it on the limiting axis.
      if (limiting[static_cast<std::size_t>(k)] == i) {
        EXPECT_LE(rel_err(bound_of(pk, k), bound_of(bounds[i], k)), 1e-12) << i << " " << k;
      } else {
        EXPECT_LT(bound_of(pk, k), bound_of(bounds[i], k) * (1.0 - 1e-3)) << i << " " << k;
      }
    }
  }
  // Sampled: no sample of either axis beyond its bound (rounding of the set-point polynomial
  // allowed), the limiting axis's sampled maximum at its bound.
  std::array<std::array<double, 4>, 2> maxima{};
  const double h = 1e-5;
  for (double time = 0.0; time <= m.duration(); time += h) {
    for (std::size_t i = 0; i < 2; ++i) {
      const SetpointSample s = m.axis_move(i).sample(time);
      for (int k = 0; k < 4; ++k) {
        const double v = std::abs(component(s, k));
        EXPECT_LE(v, bound_of(bounds[i], k) * (1.0 + 1e-12)) << i << " " << k << " t " << time;
        maxima[i][static_cast<std::size_t>(k)] =
            std::max(maxima[i][static_cast<std::size_t>(k)], v);
      }
    }
  }
  // Velocity and acceleration plateaus are sampled exactly; jerk and snap at their plateaus too.
  for (int k = 0; k < 4; ++k) {
    const std::size_t i = limiting[static_cast<std::size_t>(k)];
    EXPECT_LE(rel_err(maxima[i][static_cast<std::size_t>(k)], bound_of(bounds[i], k)), 1e-9) << k;
  }
}

TEST(Path, SetPointsLieOnTheLine) {
  const std::array<double, 2> start{0.05, -0.03};
  const std::array<double, 2> target{-0.15, 0.09};
  const CoordinatedMove m = plan2(start, target, {kFast, kHeavy});
  const double dx = target[0] - start[0], dy = target[1] - start[1];
  const double length = m.length();
  for (double time = 0.0; time <= m.duration() + 1e-3; time += 1e-5) {
    const SetpointSample x = m.axis_move(0).sample(time);
    const SetpointSample y = m.axis_move(1).sample(time);
    const SetpointSample s = m.path().sample(time);
    // The cross product of the offset from the start with the direction: 0 on the line.
    const double off = ((x.position - start[0]) * dy - (y.position - start[1]) * dx) / length;
    EXPECT_LE(std::abs(off), 4.0 * std::numeric_limits<double>::epsilon() * length) << time;
    // Each axis is the path scaled by its cosine (exact multiplication up to one rounding).
    for (int k = 0; k < 4; ++k) {
      const double scale = std::max(std::abs(component(s, k)), 1e-300);
      EXPECT_LE(std::abs(component(x, k) - m.cosine(0) * component(s, k)), 1e-15 * scale);
      EXPECT_LE(std::abs(component(y, k) - m.cosine(1) * component(s, k)), 1e-15 * scale);
    }
  }
}

void expect_same_sample(const SetpointSample& a, const SetpointSample& b, double t) {
  EXPECT_EQ(a.position, b.position) << t;
  EXPECT_EQ(a.velocity, b.velocity) << t;
  EXPECT_EQ(a.acceleration, b.acceleration) << t;
  EXPECT_EQ(a.jerk, b.jerk) << t;
  EXPECT_EQ(a.snap, b.snap) << t;
}

void expect_same_move(const Move& a, const Move& b) {
  EXPECT_EQ(a.start(), b.start());
  EXPECT_EQ(a.distance(), b.distance());
  EXPECT_EQ(a.end(), b.end());
  EXPECT_EQ(a.duration(), b.duration());
  EXPECT_EQ(a.timing().t_d, b.timing().t_d);
  EXPECT_EQ(a.timing().t_j, b.timing().t_j);
  EXPECT_EQ(a.timing().t_a, b.timing().t_a);
  EXPECT_EQ(a.timing().t_v, b.timing().t_v);
  for (int k = 0; k < 4; ++k) {
    EXPECT_EQ(bound_of(a.peaks(), k), bound_of(b.peaks(), k));
    EXPECT_EQ(bound_of(a.bounds(), k), bound_of(b.bounds(), k));
  }
  const int n = 2000;
  for (int i = -5; i <= n + 5; ++i) {
    const double t = a.duration() * i / n;
    expect_same_sample(a.sample(t), b.sample(t), t);
  }
}

// A move of one axis, alone or among held axes, is today's single-axis Move bit for bit, over
// random starts, distances (both signs, 1 µm to 1 m) and bound sets of every reduced case.
TEST(Path, OneAxisMoveIsTheSingleAxisMoveExactly) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const double start = (unit(rng) - 0.5) * 0.4;
    const double distance = (unit(rng) < 0.5 ? -1.0 : 1.0) * std::pow(10.0, -6.0 + 6.0 * unit(rng));
    const MotionBounds b{std::pow(10.0, -1.0 + unit(rng)), std::pow(10.0, 2.0 * unit(rng)),
                         std::pow(10.0, 2.0 + 2.0 * unit(rng)),
                         std::pow(10.0, 4.0 + 2.0 * unit(rng))};
    // As SetpointSchedule plans it: to an absolute target, over target − start.
    const double target = start + distance;
    const Move single = Move::plan(start, target - start, b);
    const std::array<double, 1> s1{start};
    const std::array<double, 1> t1{target};
    const std::array<MotionBounds, 1> b1{b};
    const CoordinatedMove one = CoordinatedMove::plan(s1, t1, b1);
    EXPECT_EQ(one.cosine(0), single.distance() < 0.0 ? -1.0 : 1.0);
    expect_same_move(one.axis_move(0), single);
    // Three axes, the middle one moving: it is the single-axis move; the others hold exactly.
    const std::array<double, 3> s3{0.01, start, -0.02};
    const std::array<double, 3> t3{0.01, target, -0.02};
    const std::array<MotionBounds, 3> b3{kHeavy, b, kFast};
    const CoordinatedMove three = CoordinatedMove::plan(s3, t3, b3);
    expect_same_move(three.axis_move(1), single);
    for (std::size_t i : {std::size_t{0}, std::size_t{2}}) {
      EXPECT_EQ(three.cosine(i), 0.0);
      for (int k = -2; k <= 102; ++k) {
        const double t = three.duration() * k / 100;
        const SetpointSample h = three.axis_move(i).sample(t);
        EXPECT_EQ(h.position, s3[i]);
        EXPECT_EQ(h.velocity, 0.0);
        EXPECT_EQ(h.acceleration, 0.0);
        EXPECT_EQ(h.jerk, 0.0);
      }
      // A held axis's move lasts as long as the path's: every axis moves in the same samples.
      EXPECT_EQ(three.axis_move(i).duration(), three.duration());
    }
  }
}

TEST(Path, PathBoundsNeverLetAnAxisExceedItsBoundByRounding) {
  // fl(|c|·fl(b/|c|)) exceeds b for some c: the path bound is lowered until it does not.
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  int lowered = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    const std::array<double, 2> c{0.1 + 0.9 * unit(rng), 0.1 + 0.9 * unit(rng)};
    const std::array<MotionBounds, 2> b{
        MotionBounds{unit(rng) + 0.1, unit(rng) + 0.1, unit(rng) + 0.1, unit(rng) + 0.1},
        MotionBounds{unit(rng) + 0.1, unit(rng) + 0.1, unit(rng) + 0.1, unit(rng) + 0.1}};
    const MotionBounds p = bounds_along_path(c, b);
    for (std::size_t i = 0; i < 2; ++i) {
      for (int k = 0; k < 4; ++k) {
        EXPECT_LE(c[i] * bound_of(p, k), bound_of(b[i], k));
        const double naive = std::min(bound_of(b[0], k) / c[0], bound_of(b[1], k) / c[1]);
        EXPECT_LE(rel_err(bound_of(p, k), naive), 4.0 * std::numeric_limits<double>::epsilon());
        if (i == 0 && bound_of(p, k) != naive) ++lowered;
      }
    }
  }
  EXPECT_GT(lowered, 0);  // the rounding case does occur, so the test above can fail
}

TEST(Path, NothingMovingIsAnEmptyMoveAtTheStart) {
  const CoordinatedMove m = plan2({0.1, -0.2}, {0.1, -0.2}, {kFast, kHeavy});
  EXPECT_EQ(m.duration(), 0.0);
  EXPECT_EQ(m.length(), 0.0);
  EXPECT_EQ(m.axis_move(0).sample(0.0).position, 0.1);
  EXPECT_EQ(m.axis_move(1).sample(1.0).position, -0.2);
}

TEST(Path, RefusesBadInput) {
  const std::array<double, 2> s{0.0, 0.0};
  const std::array<double, 3> t3{0.1, 0.1, 0.1};
  const std::array<MotionBounds, 2> b{kFast, kFast};
  EXPECT_THROW(CoordinatedMove::plan(s, t3, b), std::invalid_argument);
  const std::array<double, 2> nan_target{0.1, std::nan("")};
  EXPECT_THROW(CoordinatedMove::plan(s, nan_target, b), std::invalid_argument);
  const std::array<MotionBounds, 2> bad{kFast, MotionBounds{1.0, 0.0, 1.0, 1.0}};
  const std::array<double, 2> t2{0.1, 0.0};
  // The held axis's bounds are refused too: a config error is not hidden by the move.
  EXPECT_THROW(CoordinatedMove::plan(s, t2, bad), std::invalid_argument);
  std::vector<double> nine(kMaxAxes + 1, 0.0);
  std::vector<MotionBounds> nine_b(kMaxAxes + 1, kFast);
  EXPECT_THROW(CoordinatedMove::plan(nine, nine, nine_b), std::invalid_argument);
}

// A move commanded at run time may be planned on the loop thread.
TEST(Path, PlanningAndSamplingAllocateNothing) {
  const std::array<double, 3> s{0.0, 0.1, -0.1};
  const std::array<double, 3> t{0.2, -0.05, 0.0};
  const std::array<MotionBounds, 3> b{kFast, kHeavy, kFast};
  test_support::AllocGuard guard;
  const CoordinatedMove m = CoordinatedMove::plan(s, t, b);
  double sum = 0.0;
  for (int k = 0; k < 100; ++k) sum += m.axis_move(1).sample(k * 1e-3).position;
  const PathState st = m.state_at(0.01);
  EXPECT_EQ(guard.stop(), 0u);
  EXPECT_TRUE(std::isfinite(sum));
  EXPECT_GT(st.along.velocity, 0.0);
}

}  // namespace
}  // namespace stagectl
