// Learning from the production moves (docs/learning.md, "Learning from the production moves",
// and 4.2 "Excitation"), on the repository's three-body case:
//  - one 12 cm move after converged learning keeps θa at θa* (the excursion that made
//    learning.from_commanded_motion opt-in: the first windows of a move fitted their few
//    samples exactly and drove θ at the estimate bound);
//  - a basis the profile does not excite is held at its initial θ while the others converge,
//    and the summary says so;
//  - a run-forever daemon told over its control socket to make a few hundred random moves of
//    1–200 mm, with profiles in between, learns θ as well as the start-up profile does; every θ
//    the loop applied stays in the trust region; the persisted θ is one the loop applied.
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/control_protocol.hpp"
#include "stagectl/io/summary_json.hpp"
#include "stagectl/io/theta_store.hpp"
#include "stagectl/os/control_socket.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/sim/simulator.hpp"
#include "support/daemon_fixture.hpp"
#include "support/socket_client.hpp"

namespace stagectl {
namespace {

using Json = nlohmann::json;
using namespace std::chrono_literals;

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);
constexpr std::size_t kD = static_cast<std::size_t>(Basis::kSnap);

std::string repo(const std::string& rel) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + rel;
}

struct Case {
  ControllerConfig config;
  PlantParams plant;
  ProfileSpec profile;
};

Case three_body() {
  return {load_controller_config(repo("config/three-body.yaml")),
          load_plant_config(repo("config/plant/three-body.yaml")),
          load_profile(repo("config/profiles/three-body.yaml"))};
}

ProfileSpec one_move(double target, double velocity, const MotionBounds& bounds) {
  ProfileSpec p;
  MoveCommand m;
  m.target = target;
  m.dwell = 0.2;
  MotionBounds b = bounds;
  b.velocity = velocity;
  m.bounds = b;
  p.moves.push_back(m);
  return p;
}

// The largest |θa − θa*| over every sample of one 12 cm move, started from the θ the start-up
// profile converged to.
double excursion_after_convergence(EstimatorKind estimator, double velocity, double& theta_star) {
  Case c = three_body();
  c.config.learning.estimator = estimator;
  const SimResult converged = simulate(c.config, c.plant, c.profile);
  theta_star = converged.theta_optimal[kA];
  c.config.feedforward.theta = converged.theta_final;
  double worst = std::fabs(converged.theta_final[kA] - theta_star);
  SimOptions o;
  o.trace = [&](const TraceRow& row) {
    worst = std::max(worst, std::fabs(row.theta[kA] - theta_star));
  };
  const ProfileSpec move = one_move(0.12, velocity, c.config.trajectory);
  // The lowpass estimator's gain C comes from the nominal profile: the start-up one.
  if (estimator == EstimatorKind::kLowpass) c.config.learning.lowpass_gain.clear();
  simulate(c.config, c.plant, move, o);
  return worst;
}

// Before the fix, one 12 cm move at 1 m/s from the converged θ took θa from −0.0800 to
// −0.0842 in `stagectl sim` (−0.0863 in the daemon, resumed), 5–8 % of θa*, within the
// move's first millisecond; now it stays within 0.02 %. The bound is 0.5 % of θa*.
TEST(ProductionLearning, TwelveCentimetreMoveAfterConvergenceKeepsThetaA) {
  for (const double velocity : {1.0, 0.1}) {
    double theta_star = 0.0;
    const double worst = excursion_after_convergence(EstimatorKind::kWindow, velocity, theta_star);
    std::printf("12 cm at %.1f m/s: max |θa − θa*| %.3g kg (θa* %.4g)\n", velocity, worst,
                theta_star);
    EXPECT_LE(worst, 0.005 * std::fabs(theta_star)) << "at " << velocity << " m/s";
  }
}

// A basis the profile leaves unexcited: snap on a very slow profile is held at its initial θ
// while acceleration learns as it would alone. With 1 nm measurement noise, so that the noise,
// not the floor, sets what is excited. Before the excitation rule the same run drove θd from
// −1e-7 to +3.8e-7 (θd* = −2.5e-7): noise and floor, not information.
TEST(ProductionLearning, AnUnexcitedParameterIsHeldWhileTheOthersConverge) {
  Case c = three_body();
  c.plant.noise_rms = 1e-9;
  // A very slow profile: snap and jerk limits three decades below the case's, so that the snap
  // regressor's energy is ~1e-10 of the acceleration's, far below what the noise resolves.
  c.config.trajectory.snap = 5.0e2;
  c.config.trajectory.jerk = 50.0;
  c.config.trajectory.acceleration = 2.0;
  c.config.trajectory.velocity = 0.2;
  c.profile.random->count = 24;
  const double theta_d0 = -1.0e-7;  // away from θd* and from 0, to see that it is kept
  c.config.feedforward.theta[kD] = theta_d0;
  const SimResult r = simulate(c.config, c.plant, c.profile);
  const Theta star = r.theta_optimal;
  std::printf("θa %.6g (θa* %.6g), θd %.6g (start %.3g, θd* %.3g)\n", r.theta_final[kA], star[kA],
              r.theta_final[kD], theta_d0, star[kD]);
  const auto held = held_throughout(r.learner_status, c.config.learning.learn);
  ASSERT_EQ(held.size(), 1u);
  EXPECT_EQ(held[0], kD);
  // A held parameter moves only in windows that excite it: none here, so θd is its initial θ
  // to within the bound any update could have had (the rule's standard error, limit /
  // significance, in units of θ^IV), and in fact exactly.
  const double bound = c.config.learning.estimate_limit / c.config.learning.significance *
                       std::fabs(c.config.learning.instruments[kD]);
  EXPECT_LE(std::fabs(r.theta_final[kD] - theta_d0), bound);
  EXPECT_EQ(r.theta_final[kD], theta_d0);
  // The others learn as if the held parameter were not learned at all: θa equals the θa of the
  // same run learning acceleration alone. On this slow profile with noise that is 1.6 % from
  // θa* after 24 moves (the same with or without snap), so the bound on θa − θa* is 2.5 %.
  Case alone = c;
  alone.config.learning.learn[kD] = false;
  const SimResult a = simulate(alone.config, alone.plant, alone.profile);
  std::printf("θa learning acceleration alone %.6g\n", a.theta_final[kA]);
  EXPECT_NEAR(r.theta_final[kA], a.theta_final[kA], 0.002 * std::fabs(star[kA]));
  EXPECT_NEAR(r.theta_final[kA], star[kA], 0.025 * std::fabs(star[kA]));
  // The summary names it.
  const Json j = Json::parse(sim_summary_json(r, c.config, 0.0));
  const Json& ex = j.at("learning").at("excitation");
  EXPECT_EQ(ex.at("held"), Json::array({"snap"}));
  EXPECT_EQ(ex.at("held_share").at("snap"), 1.0);
  EXPECT_LT(ex.at("held_share").at("acceleration").get<double>(), 0.9);
}

// --- The daemon, over its control socket. ---

using test::Running;
using test::TempDir;

// Every θ the loop applied (the trace's θ columns, every cycle) and the last one.
struct AppliedTheta {
  std::size_t rows = 0;
  std::size_t outside = 0;  // rows with a θ outside the trust region
  std::vector<Theta> distinct;
};

AppliedTheta read_applied(const std::string& path, const LearningParams& learning) {
  AppliedTheta out;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  const std::vector<std::string> header = test::csv_cells(line);
  // A basis not in use has no column (listed_bases) and is 0.
  constexpr std::size_t kNoColumn = ~std::size_t{0};
  std::vector<std::size_t> column(kBasisCount, kNoColumn);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    for (std::size_t c = 0; c < header.size(); ++c) {
      if (header[c] == "theta_" + std::string(kBasisNames[i])) column[i] = c;
    }
  }
  while (std::getline(in, line)) {
    const std::vector<std::string> cells = test::csv_cells(line);
    Theta t{};
    for (std::size_t i = 0; i < kBasisCount; ++i)
      if (column[i] != kNoColumn) t[i] = std::stod(cells.at(column[i]));
    ++out.rows;
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      if (!learning.learn[i]) continue;
      if (t[i] < learning.theta_min[i] || t[i] > learning.theta_max[i]) ++out.outside;
    }
    if (out.distinct.empty() || out.distinct.back() != t) out.distinct.push_back(t);
  }
  return out;
}

struct ProductionRun {
  Theta theta{};
  Theta star{};
  AppliedTheta applied;
  Theta persisted{};
  int moves = 0;
  int profiles = 0;
};

// A service (run-forever, no start-up profile, enabled by command, from_commanded_motion at its
// default) told to make `moves` random moves of 1–200 mm within ±0.25 m, at a random velocity
// of 0.1–1 m/s, with a 3-move profile after every 50th; a trace of every cycle throughout.
ProductionRun production_run(int moves) {
  TempDir dir;
  DaemonOptions o = test::three_body_lockstep();
  o.profile.reset();
  o.run_forever = true;
  o.config.start.enable = StartParams::Enable::kCommand;
  o.control_socket = dir.path + "/control.sock";
  o.state_dir = dir.path + "/state";
  std::filesystem::create_directories(*o.state_dir);
  EXPECT_TRUE(o.config.learning.from_commanded_motion) << "on by default";
  const std::string profile = dir.path + "/three.yaml";
  std::ofstream(profile)
      << "moves: [{to: 0.05, dwell: 0.02}, {to: -0.1, dwell: 0.03}, {to: 0.0}]\n";
  const std::string trace = dir.path + "/trace.csv";
  ProductionRun out;
  {
    Running running(o);
    const std::string& socket = *o.control_socket;
    EXPECT_TRUE(test::wait_until([&] {
      try {
        return test::control_call(socket, "status").at("ok").get<bool>();
      } catch (...) {
        return false;
      }
    }));
    EXPECT_EQ(
        test::control_call(socket, "trace", {{"action", "start"}, {"file", trace}, {"decimate", 1}})
            .at("ok"),
        true);
    EXPECT_EQ(test::control_call(socket, "enable").at("ok"), true);
    const auto idle = [&] {
      const Json s = test::control_call(socket, "status").at("data");
      return s.at("state") == "enabled" && s.at("motion").at("state") == "idle";
    };
    EXPECT_TRUE(test::wait_until(idle));
    std::mt19937_64 rng(20261225);
    std::uniform_real_distribution<double> distance(0.001, 0.2);
    std::uniform_real_distribution<double> speed(0.1, 1.0);
    double at = 0.0;
    for (int m = 0; m < moves; ++m) {
      const double d = distance(rng);
      double to = (rng() >> 63) ? at + d : at - d;
      if (std::fabs(to) > 0.25) to = at - (to - at);
      const Json r = test::control_call(socket, "move", {{"to", to}, {"velocity", speed(rng)}});
      EXPECT_EQ(r.at("ok"), true) << r.dump();
      at = to;
      ++out.moves;
      EXPECT_TRUE(test::wait_until(idle)) << "move " << m;
      if (m % 50 == 49) {
        const Json p = test::control_call(socket, "profile", {{"file", profile}});
        EXPECT_EQ(p.at("ok"), true) << p.dump();
        EXPECT_TRUE(test::wait_until(idle));
        at = 0.0;
        ++out.profiles;
      }
    }
    const Json params = test::control_call(socket, "params").at("data");
    // The trace runs on to the daemon's end (which writes every row the loop recorded): the
    // hold after the last move is learned from too, so θ goes on changing until the stop, and
    // the θ saved then must be among the traced ones (under ASan a trace stopped here missed it).
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      const std::string name(kBasisNames[i]);
      if (!params.at("theta").contains(name)) continue;  // not in use: 0 (listed_bases)
      out.theta[i] = params.at("theta").at(name).get<double>();
      out.star[i] = params.at("theta_optimal").at(name).get<double>();
    }
    running.finish();
  }
  out.applied = read_applied(trace, o.config.learning);
  std::ifstream in(*o.state_dir + "/theta.json");
  std::stringstream bytes;
  bytes << in.rdbuf();
  out.persisted = parse_theta_file(bytes.str()).theta;
  return out;
}

void expect_production_learning(int moves) {
  const ProductionRun r = production_run(moves);
  std::printf(
      "%d moves, %d profiles: θa %.6g (θa* %.6g), θd %.6g (θd* %.6g); %zu trace rows, "
      "%zu distinct θ\n",
      r.moves, r.profiles, r.theta[kA], r.star[kA], r.theta[kD], r.star[kD], r.applied.rows,
      r.applied.distinct.size());
  // As well as the start-up profile learns (tests/shell/test_sim_results.cpp, ThreeBody).
  EXPECT_NEAR(r.theta[kA], r.star[kA], 0.01 * std::fabs(r.star[kA]));
  EXPECT_NEAR(r.theta[kD], r.star[kD], 0.05 * std::fabs(r.star[kD]));
  ASSERT_GT(r.applied.rows, 0u);
  EXPECT_GT(r.applied.distinct.size(), 10u) << "θ moved";
  EXPECT_EQ(r.applied.outside, 0u) << "θ left its trust region";
  // The persisted θ is one the loop applied (the trace writes θ with 12 significant digits).
  Theta persisted = r.persisted;
  for (double& v : persisted) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.12g", v);
    v = std::stod(buf);
  }
  bool found = false;
  for (const Theta& t : r.applied.distinct) found = found || t == persisted;
  EXPECT_TRUE(found) << "theta.json holds a θ the loop never applied";
}

// The normal tiers' version: 100 moves and two profiles.
TEST(ProductionLearning, RandomCommandedMovesLearnAsTheStartupProfileDoes) {
  expect_production_learning(100);
}

// The soak tier's (label soak): 400 moves and eight profiles.
TEST(ProductionLearning, SoakRandomCommandedMovesLearnAsTheStartupProfileDoes) {
  expect_production_learning(400);
}

}  // namespace
}  // namespace stagectl
