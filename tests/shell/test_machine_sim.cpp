// The machine in simulation (stagectl/sim/simulator.hpp, simulate_machine) on the XY table of
// config/machine/: two uncoupled three-body axes (van Keulen, Oomen, Heemels, section 4). Each
// axis learns exactly what a single-axis run of its own moves learns, and a fault on one axis
// stops both.

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/machine_loader.hpp"
#include "stagectl/sim/simulator.hpp"

namespace stagectl {
namespace {

const std::string kRoot = STAGECTL_SOURCE_DIR;
constexpr std::size_t kA = static_cast<std::size_t>(Basis::kAcceleration);
constexpr std::size_t kS = static_cast<std::size_t>(Basis::kSnap);

struct Xy {
  MachineConfig machine = load_machine_config(kRoot + "/config/machine/xy-table.yaml");
  std::vector<PlantParams> plants =
      load_machine_plant(kRoot + "/config/machine/plant/xy-table.yaml", machine);
  // Different moves per axis; y's take longer, so x holds at its end for a while.
  std::vector<ProfileSpec> profiles = {moves({0.05, -0.02, 0.03, 0.0}, 0.03),
                                       moves({-0.04, 0.06, 0.01, -0.03, 0.0}, 0.04)};

  static ProfileSpec moves(const std::vector<double>& targets, double dwell) {
    ProfileSpec p;
    for (const double to : targets) p.moves.push_back(MoveCommand{to, dwell, std::nullopt});
    return p;
  }
  std::vector<SetpointSchedule> schedules() const {
    std::vector<SetpointSchedule> s;
    for (std::size_t i = 0; i < 2; ++i) {
      s.emplace_back(profiles[i], axis_config(machine, i).trajectory);
    }
    return s;
  }
};

void expect_relative(double machine, double single, double tolerance, const std::string& what) {
  EXPECT_LE(std::abs(machine - single), tolerance * std::abs(single)) << what;
}

TEST(MachineSim, XyAxesEqualTheirSingleAxisRuns) {
  const Xy xy;
  const std::vector<SetpointSchedule> schedules = xy.schedules();
  const double duration = std::max(schedules[0].duration(), schedules[1].duration()) + 0.05;
  MachineSimOptions options;
  options.common.duration = duration;
  const MachineSimResult machine = simulate_machine(xy.machine, xy.plants, schedules, options);
  ASSERT_EQ(machine.axes.size(), 2u);
  EXPECT_EQ(machine.run_end, RunEnd::kProfileDone);
  EXPECT_FALSE(machine.fault.any());
  for (std::size_t i = 0; i < 2; ++i) {
    SimOptions single_options;
    single_options.duration = duration;
    const SimResult single =
        simulate(axis_config(xy.machine, i), xy.plants[i], xy.profiles[i], single_options);
    const SimResult& axis = machine.axes[i];
    const std::string name = xy.machine.axes[i].name;
    // It learned: θa moved well away from 0 towards θa* ≈ −0.08 kg.
    EXPECT_LT(single.theta_final[kA], -0.01) << name;
    for (const std::size_t b : {kA, kS}) {
      expect_relative(axis.theta_final[b], single.theta_final[b], 1e-12, name + " θ");
    }
    expect_relative(axis.metrics.all_moves.rms, single.metrics.all_moves.rms, 1e-12, name + " rms");
    expect_relative(axis.metrics.all_moves.peak, single.metrics.all_moves.peak, 1e-12,
                    name + " peak");
    expect_relative(axis.metrics.last10.rms, single.metrics.last10.rms, 1e-12, name + " last10");
    EXPECT_EQ(axis.metrics.moves, single.metrics.moves) << name;
    EXPECT_EQ(axis.metrics.all_moves.samples, single.metrics.all_moves.samples) << name;
    EXPECT_EQ(axis.learning_stats.samples, single.learning_stats.samples) << name;
  }
  // The axes did different things: the comparison is not of one run with itself.
  EXPECT_NE(machine.axes[0].theta_final[kA], machine.axes[1].theta_final[kA]);
}

TEST(MachineSim, EndStopOnOneAxisStopsBoth) {
  Xy xy;
  // y's end stop inside its first move (to −40 mm): the drive's limit switch, its fault bit.
  xy.plants[1].travel_min = -0.02;
  const MachineSimResult r = simulate_machine(xy.machine, xy.plants, xy.schedules());
  EXPECT_EQ(r.run_end, RunEnd::kFault);
  ASSERT_TRUE(r.fault.any());
  EXPECT_EQ(r.axis_names[r.fault.axis], "y");
  EXPECT_EQ(r.fault.latch.cause, SafetyCause::kDriveFault);
  EXPECT_GE(r.axes[1].end_stop_hits, 1u);
  // x, moving when y hit its stop, was tripped by it in the next cycle (category 0, as y's
  // cause): its force went off with y's in the cycle of the trip.
  EXPECT_EQ(r.axes[0].run_end, RunEnd::kFault);
  EXPECT_EQ(r.axes[0].fault.cause, SafetyCause::kOtherAxisTrip);
  EXPECT_EQ(r.axes[0].fault.value, 1.0);
  EXPECT_EQ(r.axes[0].fault.cycle, r.fault.latch.cycle + 1);
  EXPECT_EQ(r.axes[0].end_stop_hits, 0u);
}

}  // namespace
}  // namespace stagectl
