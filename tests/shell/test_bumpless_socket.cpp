// Bumpless θ changes through the control socket (docs/learning.md, "Bumpless θ changes"): a
// running daemon (three-body case, embedded emulator in lockstep) told to reset-learning while
// it moves ramps the θ it applies over learning.handover_s instead of stepping it, so that the
// θ-caused force step per cycle stays within what the ramp implies.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/io/control_protocol.hpp"
#include "stagectl/os/control_socket.hpp"
#include "support/daemon_fixture.hpp"
#include "support/socket_client.hpp"

namespace stagectl {
namespace {

using Json = nlohmann::json;
using namespace std::chrono_literals;

constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);

TEST(BumplessSocket, ResetLearningRampsTheAppliedForce) {
  test::TempDir dir;
  DaemonOptions o = test::three_body_lockstep();
  o.profile.reset();
  o.run_forever = true;
  o.config.start.enable = StartParams::Enable::kCommand;
  o.control_socket = dir.path + "/control.sock";
  o.state_dir = dir.path + "/state";
  std::filesystem::create_directories(*o.state_dir);
  const std::string trace = dir.path + "/trace.csv";
  const double rate = o.config.loop.rate_hz;
  const double cycles = handover_s(o.config.learning) * rate;  // N of the ramp
  const double a_max = o.config.trajectory.acceleration;
  {
    test::Running running(o);
    const std::string& socket = *o.control_socket;
    ASSERT_TRUE(test::wait_until([&] {
      try {
        return test::control_call(socket, "status").at("ok").get<bool>();
      } catch (...) {
        return false;
      }
    }));
    const auto idle = [&] {
      const Json s = test::control_call(socket, "status").at("data");
      return s.at("state") == "enabled" && s.at("motion").at("state") == "idle";
    };
    ASSERT_EQ(test::control_call(socket, "enable").at("ok"), true);
    ASSERT_TRUE(test::wait_until(idle));
    // Learn θa away from feedforward.theta's 0 first.
    double at = 0.0;
    for (int m = 0; m < 16; ++m) {
      at = (m % 2 == 0) ? 0.1 : -0.1;
      ASSERT_EQ(test::control_call(socket, "move", {{"to", at}, {"velocity", 1.0}}).at("ok"), true);
      ASSERT_TRUE(test::wait_until(idle));
    }
    ASSERT_EQ(
        test::control_call(socket, "trace", {{"action", "start"}, {"file", trace}, {"decimate", 1}})
            .at("ok"),
        true);
    // A slow long move: the reset lands while the set-point moves (ψ ≠ 0).
    ASSERT_EQ(test::control_call(socket, "move", {{"to", -at}, {"velocity", 0.1}}).at("ok"), true);
    std::this_thread::sleep_for(50ms);
    const Json reset = test::control_call(socket, "reset-learning");
    ASSERT_EQ(reset.at("ok"), true) << reset.dump();
    ASSERT_TRUE(test::wait_until(idle));
    std::this_thread::sleep_for(200ms);
    ASSERT_EQ(test::control_call(socket, "trace", {{"action", "stop"}}).at("ok"), true);
    running.finish();
  }
  std::ifstream in(trace);
  std::string line;
  ASSERT_TRUE(std::getline(in, line));
  const std::vector<std::string> header = test::csv_cells(line);
  std::size_t column = 0;
  for (std::size_t c = 0; c < header.size(); ++c)
    if (header[c] == "theta_acceleration") column = c;
  ASSERT_GT(column, 0u);
  std::vector<double> theta;
  while (std::getline(in, line)) theta.push_back(std::stod(test::csv_cells(line).at(column)));
  ASSERT_GT(theta.size(), static_cast<std::size_t>(cycles));
  double largest_step = 0.0;
  for (std::size_t k = 1; k < theta.size(); ++k)
    largest_step = std::max(largest_step, std::fabs(theta[k] - theta[k - 1]));
  const double jump = std::fabs(theta.front());  // reset to feedforward.theta's 0
  // The ramp's share per cycle, |Δθ|/N, plus the adaptation's own per publication: at most
  // ω_F |θ − θ*| Ts per cycle, |θa − θa*| ≤ 0.08 kg here, over a publication interval.
  const double publish_every = std::round(rate / o.config.learning.publish_hz);
  const double adaptation =
      publish_every * o.config.learning.adaptation_rate[kA] * 0.08 / rate * 1.5;
  const double bound = jump / cycles + adaptation;
  std::printf(
      "θa before the reset %.5g; largest step %.3g kg/cycle (bound %.3g, ramp %.3g); "
      "θ-caused force step ≤ %.3g N at %.0f m/s²\n",
      theta.front(), largest_step, bound, jump / cycles, largest_step * a_max, a_max);
  EXPECT_GT(jump, 0.02) << "θa learned before the reset";
  EXPECT_LE(largest_step, bound);
  EXPECT_LT(largest_step, 0.05 * jump) << "a step, not a ramp";
  // The reset reached the loop: θa came down towards 0 (the fresh learner learns again from
  // there meanwhile, so it need not get there).
  double lowest = jump;
  for (const double t : theta) lowest = std::min(lowest, std::fabs(t));
  EXPECT_LT(lowest, 0.8 * jump);
}

}  // namespace
}  // namespace stagectl
