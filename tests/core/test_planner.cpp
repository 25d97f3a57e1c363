// Tests of the 4th-order planner against its analytic properties (docs/planner.md).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "stagectl/trajectory/planner.hpp"

namespace stagectl {
namespace {

// The learning paper's three-body case study bounds (config/three-body.yaml).
constexpr MotionBounds kThreeBody{1.0, 20.0, 2000.0, 5.0e5};
// A wafer-stage-like set: jerk-limited snap phase, shorter and stiffer.
constexpr MotionBounds kWafer{0.5, 30.0, 5.0e3, 2.0e6};
// Jerk- and velocity-limited, acceleration never reached (case 3).
constexpr MotionBounds kSlow{0.1, 20.0, 2000.0, 5.0e5};
// j̄² > ā d̄: the jerk bound is unreachable (cases 5, 6).
constexpr MotionBounds kJerkFree{1.0, 20.0, 1.0e4, 5.0e5};
// v̄ reached before ā and j̄ (case 7).
constexpr MotionBounds kCreep{0.01, 20.0, 2000.0, 5.0e5};

double rel_err(double value, double reference) {
  return std::abs(value - reference) / std::max(std::abs(reference), 1e-300);
}

// Uniform [0, 1) from a raw 64-bit word (portable, unlike std distributions).
double unit(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

// Switch times reconstructed from the public timing (independent of the planner's tables).
std::array<double, 16> switch_times(const MoveTiming& m) {
  const double dur[15] = {m.t_d, m.t_j, m.t_d, m.t_a, m.t_d, m.t_j, m.t_d, m.t_v,
                          m.t_d, m.t_j, m.t_d, m.t_a, m.t_d, m.t_j, m.t_d};
  std::array<double, 16> t{};
  for (int k = 0; k < 15; ++k)
    t[static_cast<std::size_t>(k + 1)] = t[static_cast<std::size_t>(k)] + dur[k];
  return t;
}

// Case code: bit 0 = t_j > 0, bit 1 = t_a > 0, bit 2 = t_v > 0 (docs/planner.md, §6).
int case_code(const MoveTiming& m) {
  return (m.t_j > 0.0 ? 1 : 0) | (m.t_a > 0.0 ? 2 : 0) | (m.t_v > 0.0 ? 4 : 0);
}

// Distance and duration of the symmetric profile with phases (D, J, A) and snap d for a move
// over x, with t_v solved from the distance. Returns false if infeasible for the bounds.
bool alternative_duration(double D, double J, double A, double x, const MotionBounds& b,
                          double* duration) {
  const double jp = b.snap * D;
  const double ap = jp * (D + J);
  const double vp = ap * (2.0 * D + J + A);
  if (jp > b.jerk || ap > b.acceleration || vp > b.velocity) return false;
  const double half = 4.0 * D + 2.0 * J + A;
  const double V = x / vp - half;  // x = vp (4D + 2J + A + V)
  if (V < 0.0) return false;
  *duration = 8.0 * D + 4.0 * J + 2.0 * A + V;
  return true;
}

// Every property that must hold for any planned move; returns the case code.
int check_move(const Move& m, double start, double x, const MotionBounds& b, int dense) {
  const MoveTiming& tm = m.timing();
  const double T = m.duration();
  const double tol = 1e-9;
  // Position tolerance: 1e-12 of the distance plus the rounding of start + offset.
  const double ptol =
      1e-12 * std::abs(x) + 4.0 * std::numeric_limits<double>::epsilon() * std::abs(start);
  EXPECT_GE(tm.t_d, 0.0);
  EXPECT_GE(tm.t_j, 0.0);
  EXPECT_GE(tm.t_a, 0.0);
  EXPECT_GE(tm.t_v, 0.0);
  EXPECT_LE(rel_err(T, 8.0 * tm.t_d + 4.0 * tm.t_j + 2.0 * tm.t_a + tm.t_v), 1e-12);

  const MotionBounds pk = m.peaks();
  EXPECT_LE(pk.velocity, b.velocity * (1.0 + tol));
  EXPECT_LE(pk.acceleration, b.acceleration * (1.0 + tol));
  EXPECT_LE(pk.jerk, b.jerk * (1.0 + tol));
  EXPECT_LE(pk.snap, b.snap * (1.0 + tol));
  // The snap bound is always used (shrinking t_d would otherwise shorten the move), and a
  // non-vanished plateau phase means its bound is reached (docs/planner.md, §7).
  EXPECT_LE(rel_err(pk.snap, b.snap), tol);
  if (tm.t_j > 0.0) {
    EXPECT_LE(rel_err(pk.jerk, b.jerk), tol);
  }
  if (tm.t_a > 0.0) {
    EXPECT_LE(rel_err(pk.acceleration, b.acceleration), tol);
  }
  if (tm.t_v > 0.0) {
    EXPECT_LE(rel_err(pk.velocity, b.velocity), tol);
  }
  // Distance identity of the family: x = vp (4 t_d + 2 t_j + t_a + t_v).
  EXPECT_LE(rel_err(pk.velocity * (4.0 * tm.t_d + 2.0 * tm.t_j + tm.t_a + tm.t_v), std::abs(x)),
            1e-12);

  // End exact: rest at end() from duration on, and the left limit at T is within 1e-12.
  const SetpointSample e = m.sample(T);
  EXPECT_EQ(e.position, start + x);
  EXPECT_EQ(e.velocity, 0.0);
  const SetpointSample el = m.sample(std::nextafter(T, 0.0));
  EXPECT_LE(std::abs(el.position - (start + x)), ptol);
  EXPECT_LE(std::abs(el.velocity), 1e-9 * pk.velocity);
  EXPECT_LE(std::abs(el.acceleration), 1e-9 * pk.acceleration);
  EXPECT_LE(std::abs(el.jerk), 1e-9 * pk.jerk);
  const SetpointSample s0 = m.sample(0.0);
  EXPECT_EQ(s0.position, start);
  EXPECT_EQ(s0.velocity, 0.0);

  // Continuity of position..jerk at every switch time: left limit vs value at the switch.
  const std::array<double, 16> ts = switch_times(tm);
  std::array<double, 4> maxima{0.0, 0.0, 0.0, 0.0};
  for (std::size_t k = 1; k + 1 < ts.size(); ++k) {
    const double tk = ts[k];
    const SetpointSample r = m.sample(tk);
    const SetpointSample l = m.sample(std::nextafter(tk, -1.0));
    EXPECT_LE(std::abs(r.position - l.position), ptol);
    EXPECT_LE(std::abs(r.velocity - l.velocity), tol * pk.velocity);
    EXPECT_LE(std::abs(r.acceleration - l.acceleration), tol * pk.acceleration);
    EXPECT_LE(std::abs(r.jerk - l.jerk), tol * pk.jerk);
    for (const SetpointSample& s : {l, r}) {
      maxima[0] = std::max(maxima[0], std::abs(s.velocity));
      maxima[1] = std::max(maxima[1], std::abs(s.acceleration));
      maxima[2] = std::max(maxima[2], std::abs(s.jerk));
      maxima[3] = std::max(maxima[3], std::abs(s.snap));
    }
  }

  // Dense sampling: no bound exceeded, monotone position, symmetry about the midpoint.
  const double dir = x < 0.0 ? -1.0 : 1.0;
  for (int i = 1; i < dense; ++i) {
    const double t = T * static_cast<double>(i) / static_cast<double>(dense);
    const SetpointSample s = m.sample(t);
    EXPECT_LE(std::abs(s.velocity), b.velocity * (1.0 + tol));
    EXPECT_LE(std::abs(s.acceleration), b.acceleration * (1.0 + tol));
    EXPECT_LE(std::abs(s.jerk), b.jerk * (1.0 + tol));
    EXPECT_LE(std::abs(s.snap), b.snap * (1.0 + tol));
    EXPECT_GE(dir * s.velocity, -tol * pk.velocity);  // never moves backwards
    maxima[0] = std::max(maxima[0], std::abs(s.velocity));
    maxima[1] = std::max(maxima[1], std::abs(s.acceleration));
    maxima[2] = std::max(maxima[2], std::abs(s.jerk));
    const SetpointSample q = m.sample(T - t);
    EXPECT_LE(std::abs((s.position - start) - (x - (q.position - start))), 2.0 * ptol);
    EXPECT_LE(std::abs(s.velocity - q.velocity), tol * pk.velocity);
    EXPECT_LE(std::abs(s.acceleration + q.acceleration), tol * pk.acceleration);
    EXPECT_LE(std::abs(s.jerk - q.jerk), tol * pk.jerk);
  }
  // The analytic peaks are attained (all extrema lie at switch times, docs/planner.md, §2).
  EXPECT_LE(rel_err(maxima[0], pk.velocity), tol);
  EXPECT_LE(rel_err(maxima[1], pk.acceleration), tol);
  EXPECT_LE(rel_err(maxima[2], pk.jerk), tol);
  EXPECT_LE(rel_err(maxima[3], pk.snap), tol);
  return case_code(tm);
}

TEST(Planner, FullCaseMatchesPaperEquations18To22) {
  for (const MotionBounds& b : {kThreeBody, kWafer}) {
    for (double x : {0.3, 1.0, -0.7}) {
      const Move m = Move::plan(0.0, x, b);
      // van Keulen et al., eqs. (18)-(20).
      const double td = b.jerk / b.snap;
      const double tj = b.acceleration / b.jerk - td;
      const double d = b.snap;
      const double ta =
          (b.velocity - 2.0 * d * td * td * td - 3.0 * d * td * td * tj - d * td * tj * tj) /
          (d * td * td + d * td * tj);
      // Eq. (21) with the typo corrected (docs/planner.md, §2): d t_d t_j t_a^2, not
      // d t_d t_j^2 t_a.
      const double xa =
          8 * d * std::pow(td, 4) + 16 * d * std::pow(td, 3) * tj + 10 * d * td * td * tj * tj +
          2 * d * td * std::pow(tj, 3) + d * td * td * ta * ta + d * td * tj * ta * ta +
          6 * d * std::pow(td, 3) * ta + 9 * d * td * td * tj * ta + 3 * d * td * tj * tj * ta;
      const double tv = (std::abs(x) - xa) / b.velocity;  // eq. (22)
      ASSERT_GT(tj, 0.0);
      ASSERT_GT(ta, 0.0);
      ASSERT_GT(tv, 0.0);
      EXPECT_LE(rel_err(m.timing().t_d, td), 1e-12);
      EXPECT_LE(rel_err(m.timing().t_j, tj), 1e-12);
      EXPECT_LE(rel_err(m.timing().t_a, ta), 1e-12);
      EXPECT_LE(rel_err(m.timing().t_v, tv), 1e-9);
      EXPECT_LE(rel_err(m.duration(), 8 * td + 4 * tj + 2 * ta + tv), 1e-12);
      EXPECT_EQ(case_code(m.timing()), 7);
      check_move(m, 0.0, x, b, 2000);
    }
  }
}

TEST(Planner, PrintedEquation21DisagreesWithIntegration) {
  // x_a is the distance of the move without constant-velocity phase: the integral of the
  // sampled velocity over the whole move. The printed eq. (21) has d t_d t_j^2 t_a where the
  // integration gives d t_d t_j t_a^2; the difference is d t_d t_j t_a (t_a - t_j) != 0 here.
  const MotionBounds b = kThreeBody;
  const double d = b.snap;
  const double td = b.jerk / d;
  const double tj = b.acceleration / b.jerk - td;
  const double ta = b.velocity / b.acceleration - 2.0 * td - tj;  // eq. (20) simplified
  const double printed =
      8 * d * std::pow(td, 4) + 16 * d * std::pow(td, 3) * tj + 10 * d * td * td * tj * tj +
      2 * d * td * std::pow(tj, 3) + d * td * td * ta * ta + d * td * tj * tj * ta +
      6 * d * std::pow(td, 3) * ta + 9 * d * td * td * tj * ta + 3 * d * td * tj * tj * ta;
  // Plan a long move, then integrate its velocity over the acceleration half (Simpson on
  // each constant-snap segment, exact for the cubic velocity).
  const Move m = Move::plan(0.0, 1.0, b);
  const std::array<double, 16> ts = switch_times(m.timing());
  double half = 0.0;
  for (std::size_t k = 0; k < 7; ++k) {
    const double a = ts[k], c = ts[k + 1];
    if (c <= a) continue;
    const double fa = m.sample(a).velocity;
    const double fm = m.sample(0.5 * (a + c)).velocity;
    const double fc = m.sample(std::nextafter(c, a)).velocity;
    half += (c - a) / 6.0 * (fa + 4.0 * fm + fc);
  }
  const double integrated = 2.0 * half;
  const double corrected = printed - d * td * tj * tj * ta + d * td * tj * ta * ta;
  EXPECT_LE(rel_err(integrated, corrected), 1e-9);
  EXPECT_GT(rel_err(printed, integrated), 1e-3);
  // And the planner's t_v is eq. (22) with the corrected x_a.
  EXPECT_LE(rel_err(m.timing().t_v, (1.0 - corrected) / b.velocity), 1e-9);
}

struct CaseExample {
  MotionBounds bounds;
  double distance;
  int code;             // expected case code
  bool vel, acc, jerk;  // which bounds are reached
};

TEST(Planner, EveryReducedCaseIsReachedWithItsActiveBounds) {
  // One example per case of docs/planner.md, §6 (case number = table row).
  const CaseExample cases[] = {
      {kThreeBody, 0.5, 7, true, true, true},      // 1: all bounds (eqs. 18-22)
      {kThreeBody, 0.02, 3, false, true, true},    // 2: velocity not reached
      {kSlow, 0.5, 5, true, false, true},          // 3: acceleration not reached
      {kThreeBody, 0.005, 1, false, false, true},  // 4: jerk only
      {kJerkFree, 0.5, 6, true, true, false},      // 5: jerk unreachable, a and v reached
      {kJerkFree, 0.02, 2, false, true, false},    // 6: acceleration only
      {kCreep, 0.5, 4, true, false, false},        // 7: velocity with snap only
      {kThreeBody, 1e-4, 0, false, false, false},  // 8: snap only
  };
  for (const CaseExample& c : cases) {
    for (double sign : {1.0, -1.0}) {
      const double x = sign * c.distance;
      const Move m = Move::plan(-0.01, x, c.bounds);
      const MoveTiming& tm = m.timing();
      EXPECT_EQ(case_code(tm), c.code) << "distance " << x;
      const MotionBounds pk = m.peaks();
      EXPECT_EQ(rel_err(pk.velocity, c.bounds.velocity) < 1e-9, c.vel) << x;
      EXPECT_EQ(rel_err(pk.acceleration, c.bounds.acceleration) < 1e-9, c.acc) << x;
      EXPECT_EQ(rel_err(pk.jerk, c.bounds.jerk) < 1e-9, c.jerk) << x;
      // Each case's defining closed-form relation (docs/planner.md, §3-§5).
      const double d = c.bounds.snap, D = tm.t_d, J = tm.t_j, A = tm.t_a;
      const double ax = std::abs(x);
      if (c.code == 0) {
        EXPECT_LE(rel_err(8.0 * d * std::pow(D, 4), ax), 1e-12);
      }
      if (c.code == 1) {
        EXPECT_LE(rel_err(2.0 * d * D * (D + J) * std::pow(2 * D + J, 2), ax), 1e-12);
      }
      if (c.code == 2 || c.code == 3) {
        EXPECT_LE(rel_err(d * D * (D + J) * (2 * D + J + A) * (4 * D + 2 * J + A), ax), 1e-12);
      }
      if (c.code == 4) {
        EXPECT_LE(rel_err(2.0 * d * D * D * D, c.bounds.velocity), 1e-12);
      }
      if (c.code == 5) {
        EXPECT_LE(rel_err(d * D * (D + J) * (2 * D + J), c.bounds.velocity), 1e-12);
      }
      check_move(m, -0.01, x, c.bounds, 4000);
    }
  }
}

TEST(Planner, RandomizedPropertiesOverTenThousandDistances) {
  // Fixed seed; log-uniform distances over [1 µm, 1 m], random sign, five bound sets that
  // together visit all eight cases.
  std::mt19937_64 rng(20240611u);
  const MotionBounds sets[] = {kThreeBody, kWafer, kSlow, kJerkFree, kCreep};
  std::array<int, 8> seen{};
  int planned = 0;
  for (const MotionBounds& b : sets) {
    for (int i = 0; i < 10000; ++i) {
      const double x = 1e-6 * std::pow(1e6, unit(rng)) * ((rng() >> 63) != 0 ? -1.0 : 1.0);
      const double start = 0.2 * (unit(rng) - 0.5);
      const Move m = Move::plan(start, x, b);
      const int code = check_move(m, start, x, b, 200);
      seen[static_cast<std::size_t>(code)]++;
      ++planned;
      if (::testing::Test::HasFailure()) {
        ADD_FAILURE() << "first failure at distance " << x;
        return;
      }
    }
  }
  EXPECT_EQ(planned, 50000);
  for (int c = 0; c < 8; ++c) EXPECT_GT(seen[static_cast<std::size_t>(c)], 50) << "case " << c;
}

TEST(Planner, PeaksMatchDenseSamplingOfTheMove) {
  // Move::peaks() comes from the segment timing alone (docs/planner.md, §1); `stagectl plan`
  // prints it instead of sampling. Here it is compared with the maxima of |v|, |a|, |j| over a
  // uniform grid that does not contain the switch times (offset by half a step), at the loop
  // period 1e-4 s or finer. Tolerance: sampling never exceeds a peak beyond rounding (1e-9
  // relative, as in check_move); and the grid point nearest to where a peak is attained lies
  // within h/2 of it, where every lower derivative vanishes (jerk 0 at the edges of the
  // acceleration plateau, acceleration and jerk 0 at the velocity peak) and |snap| <= d̄, so
  // by Taylor the sampled maximum is at most d̄ (h/2)^m / m! below the peak, m = 1 for jerk,
  // 2 for acceleration, 3 for velocity.
  std::mt19937_64 rng(31u);
  const MotionBounds sets[] = {kThreeBody, kWafer, kSlow, kJerkFree, kCreep};
  std::array<int, 8> seen{};
  for (const MotionBounds& b : sets) {
    for (int i = 0; i < 200; ++i) {
      const double x = 1e-6 * std::pow(1e6, unit(rng)) * ((rng() >> 63) != 0 ? -1.0 : 1.0);
      const Move m = Move::plan(0.0, x, b);
      const MoveTiming& tm = m.timing();
      const MotionBounds pk = m.peaks();
      seen[static_cast<std::size_t>(case_code(tm))]++;
      // Fine enough to resolve the shortest phase, coarse enough for long creeping moves.
      const double h = std::max(std::min(1e-4, tm.t_d / 50.0), m.duration() / 2e5);
      const auto n = static_cast<std::int64_t>(m.duration() / h);
      double v = 0.0, a = 0.0, j = 0.0;
      for (std::int64_t k = 0; k < n; ++k) {
        const SetpointSample s = m.sample((static_cast<double>(k) + 0.5) * h);
        v = std::max(v, std::abs(s.velocity));
        a = std::max(a, std::abs(s.acceleration));
        j = std::max(j, std::abs(s.jerk));
      }
      const double r = h / 2.0;
      const double rounding = 1e-9;
      EXPECT_LE(v, pk.velocity * (1.0 + rounding)) << "x " << x;
      EXPECT_LE(a, pk.acceleration * (1.0 + rounding)) << "x " << x;
      EXPECT_LE(j, pk.jerk * (1.0 + rounding)) << "x " << x;
      EXPECT_GE(v, pk.velocity * (1.0 - rounding) - b.snap * r * r * r / 6.0) << "x " << x;
      EXPECT_GE(a, pk.acceleration * (1.0 - rounding) - b.snap * r * r / 2.0) << "x " << x;
      EXPECT_GE(j, pk.jerk * (1.0 - rounding) - b.snap * r) << "x " << x;
      if (::testing::Test::HasFailure()) return;
    }
  }
  // The comparison covers every case of the planner (docs/planner.md, §6).
  for (int c = 0; c < 8; ++c) EXPECT_GT(seen[static_cast<std::size_t>(c)], 0) << "case " << c;
}

TEST(Planner, NoShorterMoveInTheFamilySatisfiesTheBounds) {
  // Optimality: perturb (t_d, t_j, t_a) locally and sample them globally; every profile of the
  // 16-segment family that respects the bounds and reaches x must last at least as long. The
  // problem is convex (docs/planner.md, §7), so local and global checks together are strong.
  std::mt19937_64 rng(7u);
  const MotionBounds sets[] = {kThreeBody, kWafer, kSlow, kJerkFree, kCreep};
  int feasible = 0;
  for (const MotionBounds& b : sets) {
    const double Dmax = std::min({b.jerk / b.snap, std::sqrt(b.acceleration / b.snap),
                                  std::cbrt(b.velocity / (2.0 * b.snap))});
    for (int i = 0; i < 400; ++i) {
      const double x = 1e-6 * std::pow(1e6, unit(rng));
      const Move m = Move::plan(0.0, x, b);
      const MoveTiming& tm = m.timing();
      const double T = m.duration();
      for (int k = 0; k < 200; ++k) {
        double D, J, A;
        if (k % 2 == 0) {
          const double r = std::pow(10.0, -1.0 - 5.0 * unit(rng));  // 1e-6 .. 1e-1
          D = tm.t_d * (1.0 + r * (2.0 * unit(rng) - 1.0));
          J = std::max(0.0, tm.t_j + r * tm.t_d * (2.0 * unit(rng) - 1.0));
          A = std::max(0.0, tm.t_a + r * tm.t_d * (2.0 * unit(rng) - 1.0));
        } else {
          D = Dmax * unit(rng);
          J = (b.acceleration / b.jerk) * unit(rng);
          A = (b.velocity / b.acceleration) * unit(rng);
        }
        double alt = 0.0;
        if (D > 0.0 && alternative_duration(D, J, A, x, b, &alt)) {
          ++feasible;
          ASSERT_GE(alt, T * (1.0 - 1e-9)) << "x " << x << " D " << D << " J " << J << " A " << A;
        }
      }
    }
  }
  EXPECT_GT(feasible, 10000);
}

TEST(Planner, DerivativesIntegrateToEachOther) {
  // A check only (the planner is analytic): midpoint-rule integration of snap, jerk,
  // acceleration and velocity over dense samples reproduces jerk, acceleration, velocity and
  // position. Each constant-snap segment is integrated on its own grid so snap jumps fall on
  // grid points.
  for (const MotionBounds& b : {kThreeBody, kJerkFree, kCreep}) {
    for (double x : {2e-4, 0.004, 0.03, 0.3}) {
      const Move m = Move::plan(0.1, x, b);
      const MotionBounds pk = m.peaks();
      const std::array<double, 16> ts = switch_times(m.timing());
      double j = 0.0, a = 0.0, v = 0.0, p = 0.1;
      double ej = 0.0, ea = 0.0, ev = 0.0, ep = 0.0;
      const int n = 2000;
      for (std::size_t k = 0; k + 1 < ts.size(); ++k) {
        const double t0 = ts[k], t1 = ts[k + 1];
        if (t1 <= t0) continue;
        // Midpoint rule: never samples a switch time, where the one-sided values differ.
        const double h = (t1 - t0) / n;
        for (int i = 0; i < n; ++i) {
          const SetpointSample s = m.sample(t0 + h * (i + 0.5));
          j += h * s.snap;
          a += h * s.jerk;
          v += h * s.acceleration;
          p += h * s.velocity;
        }
        const SetpointSample ref = m.sample(t1);
        ej = std::max(ej, std::abs(j - ref.jerk) / pk.jerk);
        ea = std::max(ea, std::abs(a - ref.acceleration) / pk.acceleration);
        ev = std::max(ev, std::abs(v - ref.velocity) / pk.velocity);
        ep = std::max(ep, std::abs(p - ref.position) / x);
      }
      EXPECT_LT(ej, 1e-6) << x;
      EXPECT_LT(ea, 1e-6) << x;
      EXPECT_LT(ev, 1e-6) << x;
      EXPECT_LT(ep, 1e-6) << x;
    }
  }
}

TEST(Planner, NegativeDistanceMirrorsPositive) {
  const Move up = Move::plan(0.05, 0.037, kWafer);
  const Move down = Move::plan(0.05, -0.037, kWafer);
  EXPECT_EQ(up.duration(), down.duration());
  for (int i = 0; i <= 100; ++i) {
    const double t = up.duration() * i / 100.0;
    const SetpointSample a = up.sample(t), c = down.sample(t);
    EXPECT_NEAR(a.position - 0.05, -(c.position - 0.05), 1e-15);
    EXPECT_EQ(a.velocity, -c.velocity);
    EXPECT_EQ(a.acceleration, -c.acceleration);
    EXPECT_EQ(a.jerk, -c.jerk);
    EXPECT_EQ(a.snap, -c.snap);
  }
}

TEST(Planner, ZeroDistanceIsAnEmptyMoveAndRestsOutside) {
  const Move z = Move::plan(0.25, 0.0, kThreeBody);
  EXPECT_EQ(z.duration(), 0.0);
  EXPECT_EQ(z.sample(0.0).position, 0.25);
  EXPECT_EQ(z.sample(1.0).velocity, 0.0);
  const Move m = Move::plan(0.25, 0.1, kThreeBody);
  const SetpointSample before = m.sample(-1.0);
  EXPECT_EQ(before.position, 0.25);
  EXPECT_EQ(before.snap, 0.0);
  const SetpointSample after = m.sample(m.duration() + 5.0);
  EXPECT_EQ(after.position, m.end());
  EXPECT_EQ(after.snap, 0.0);
}

TEST(Planner, RejectsInvalidInput) {
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (double bad : {0.0, -1.0, inf, nan}) {
    MotionBounds b = kThreeBody;
    b.velocity = bad;
    EXPECT_THROW(Move::plan(0.0, 0.1, b), std::invalid_argument);
    b = kThreeBody;
    b.acceleration = bad;
    EXPECT_THROW(Move::plan(0.0, 0.1, b), std::invalid_argument);
    b = kThreeBody;
    b.jerk = bad;
    EXPECT_THROW(Move::plan(0.0, 0.1, b), std::invalid_argument);
    b = kThreeBody;
    b.snap = bad;
    EXPECT_THROW(Move::plan(0.0, 0.1, b), std::invalid_argument);
  }
  EXPECT_THROW(Move::plan(0.0, nan, kThreeBody), std::invalid_argument);
  EXPECT_THROW(Move::plan(0.0, inf, kThreeBody), std::invalid_argument);
  EXPECT_THROW(Move::plan(nan, 0.1, kThreeBody), std::invalid_argument);
}

}  // namespace
}  // namespace stagectl
