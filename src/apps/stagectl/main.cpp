// stagectl: the engineer's command-line tool around the pure core.
//   stagectl plan    --config C.yaml --distance D [--csv FILE]
//   stagectl analyze --config C.yaml --plant P.yaml
//   stagectl sim     --config C.yaml --plant P.yaml --profile PROFILE.yaml [--trace out.csv]
//                    [--json] [--no-learning] [--theta-optimal] [--estimator window|lowpass]
//                    [--duration S] [--trace-decimation N]
// Exit status: 0 success, 1 unstable loop (analyze), 2 bad input (arguments or files).

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/loop_analysis.hpp"
#include "stagectl/io/cli.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/json.hpp"
#include "stagectl/io/summary_json.hpp"
#include "stagectl/sim/simulator.hpp"
#include "stagectl/trajectory/planner.hpp"

namespace {

using namespace stagectl;

constexpr int kExitBadInput = 2;

using UsageError = CliUsageError;

const char* kUsage =
    "usage:\n"
    "  stagectl plan    --config C.yaml --distance D [--csv FILE]\n"
    "  stagectl analyze --config C.yaml --plant P.yaml\n"
    "  stagectl sim     --config C.yaml --plant P.yaml --profile PROFILE.yaml [--json]\n"
    "                   [--trace out.csv] [--trace-decimation N] [--duration S]\n"
    "                   [--no-learning] [--theta-optimal] [--estimator window|lowpass]\n";

// Parses "--key value" and "--flag" arguments against the allowed sets.
class Args {
 public:
  Args(int argc, char** argv, int first, const std::set<std::string>& options,
       const std::set<std::string>& flags) {
    for (int i = first; i < argc; ++i) {
      const std::string arg = argv[i];
      if (flags.count(arg)) {
        flags_.insert(arg);
      } else if (options.count(arg)) {
        if (i + 1 >= argc) throw UsageError(arg + " needs a value");
        values_[arg] = argv[++i];
      } else {
        std::string allowed;
        for (const auto& o : options) allowed += " " + o;
        for (const auto& f : flags) allowed += " " + f;
        throw UsageError("unknown argument '" + arg + "' (allowed:" + allowed + ")");
      }
    }
  }
  std::string required(const std::string& key) const {
    auto it = values_.find(key);
    if (it == values_.end()) throw UsageError("missing " + key);
    return it->second;
  }
  std::optional<std::string> optional(const std::string& key) const {
    auto it = values_.find(key);
    if (it == values_.end()) return std::nullopt;
    return it->second;
  }
  bool flag(const std::string& f) const { return flags_.count(f) > 0; }
  static double parse_number(const std::string& key, const std::string& text) {
    return parse_cli_number(key, text);
  }

 private:
  std::map<std::string, std::string> values_;
  std::set<std::string> flags_;
};

int cmd_plan(int argc, char** argv) {
  const Args args(argc, argv, 2, {"--config", "--distance", "--csv"}, {});
  const ControllerConfig config = load_controller_config(args.required("--config"));
  const double distance = Args::parse_number("--distance", args.required("--distance"));
  if (distance == 0.0) throw UsageError("--distance must be non-zero");
  const Move move = Move::plan(0.0, distance, config.trajectory);
  const MoveTiming& t = move.timing();
  JsonWriter json;
  json.begin_object()
      .value("distance", distance)
      .value("duration", t.duration)
      .value("t_d", t.t_d)
      .value("t_j", t.t_j)
      .value("t_a", t.t_a)
      .value("t_v", t.t_v);
  // Peak values actually reached: engineers check which bounds are active.
  double peak_v = 0, peak_a = 0, peak_j = 0;
  const double ts = config.loop.sample_time();
  const auto n = static_cast<std::int64_t>(std::ceil(t.duration / ts));
  std::ofstream csv;
  if (auto path = args.optional("--csv")) {
    csv.open(*path);
    if (!csv) throw UsageError("--csv: cannot write '" + *path + "'");
    csv << "t,position,velocity,acceleration,jerk,snap\n";
    csv.precision(17);
  }
  for (std::int64_t k = 0; k <= n; ++k) {
    const double time = static_cast<double>(k) * ts;
    const SetpointSample s = move.sample(time);
    peak_v = std::max(peak_v, std::abs(s.velocity));
    peak_a = std::max(peak_a, std::abs(s.acceleration));
    peak_j = std::max(peak_j, std::abs(s.jerk));
    if (csv.is_open()) {
      csv << time << ',' << s.position << ',' << s.velocity << ',' << s.acceleration << ','
          << s.jerk << ',' << s.snap << '\n';
    }
  }
  json.begin_object("peak")
      .value("velocity", peak_v)
      .value("acceleration", peak_a)
      .value("jerk", peak_j)
      .end_object();
  json.end_object();
  std::cout << json.str() << '\n';
  return 0;
}

int cmd_analyze(int argc, char** argv) {
  const Args args(argc, argv, 2, {"--config", "--plant"}, {});
  // Loading checks stability against the controller's own rigid-body model; here the
  // question is the real plant, so the plant check reports instead of refusing.
  const ControllerConfig config = load_controller_config(args.required("--config"));
  const PlantParams plant_params = load_plant_config(args.required("--plant"));
  const double ts = config.loop.sample_time();
  const FeedbackController controller(config.feedback, ts);
  const ChainPlant plant(plant_params, ts);
  // The plant's fractional actuator delay is part of its exact sampled model.
  const LoopAnalysis a = analyze_loop(controller, plant.delayed_discrete_state_space(), 0);
  JsonWriter json;
  json.begin_object()
      .value("stable", a.stable)
      .value("max_pole_magnitude", a.max_pole_magnitude)
      .value("bandwidth_hz", a.bandwidth_hz)
      .value("modulus_margin", a.modulus_margin)
      .value("gain_margin_db", a.gain_margin_db)
      .value("phase_margin_deg", a.phase_margin_deg)
      .value("gain_crossover_hz", a.gain_crossover_hz)
      .value("phase_crossover_hz", a.phase_crossover_hz)
      .end_object();
  std::cout << json.str() << '\n';
  if (!a.stable) {
    std::cerr << "stagectl analyze: the closed loop is UNSTABLE with this plant (largest pole "
                 "magnitude "
              << a.max_pole_magnitude << " >= 1)\n";
    return 1;
  }
  return 0;
}

int cmd_sim(int argc, char** argv) {
  const Args args(argc, argv, 2,
                  {"--config", "--plant", "--profile", "--trace", "--trace-decimation",
                   "--duration", "--estimator"},
                  {"--json", "--no-learning", "--theta-optimal"});
  ControllerConfig config = load_controller_config(args.required("--config"));
  const std::string plant_path = args.required("--plant");
  const PlantParams plant = load_plant_config(plant_path);
  check_loop_stable(config, plant, plant_path);
  const ProfileSpec profile = load_profile(args.required("--profile"));
  if (auto estimator = args.optional("--estimator")) {
    if (*estimator == "window") {
      config.learning.estimator = EstimatorKind::kWindow;
    } else if (*estimator == "lowpass") {
      config.learning.estimator = EstimatorKind::kLowpass;
    } else {
      throw UsageError("--estimator: '" + *estimator + "' (allowed: window, lowpass)");
    }
  }

  SimOptions options;
  if (auto d = args.optional("--duration")) {
    options.duration = parse_cli_number("--duration", *d, 0.0, 1e7);
  }
  if (args.optional("--trace-decimation") && !args.optional("--trace")) {
    throw UsageError("--trace-decimation needs --trace");
  }
  if (args.flag("--no-learning")) options.learning_enabled = false;
  if (args.flag("--theta-optimal")) {
    options.fixed_theta = theta_optimal(plant, config.feedforward.mass, config.feedforward.damping,
                                        config.loop.sample_time());
  }
  std::ofstream trace;
  if (auto path = args.optional("--trace")) {
    trace.open(*path);
    if (!trace) throw UsageError("--trace: cannot write '" + *path + "'");
    trace.precision(12);
    trace << "t,r,y,e,u,u_ff,theta_velocity,theta_acceleration,theta_jerk,theta_snap\n";
    const double decimation =
        args.optional("--trace-decimation")
            ? parse_cli_number("--trace-decimation", *args.optional("--trace-decimation"), 1.0, 1e9,
                               true)
            : 1.0;
    options.trace_decimation = static_cast<int>(decimation);
    options.trace = [&trace](const TraceRow& row) {
      trace << row.t << ',' << row.r << ',' << row.y << ',' << row.e << ',' << row.u << ','
            << row.u_ff << ',' << row.theta[0] << ',' << row.theta[1] << ',' << row.theta[2] << ','
            << row.theta[3] << '\n';
    };
  }

  const auto wall_start = std::chrono::steady_clock::now();
  const SimResult r = simulate(config, plant, profile, options);
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();

  if (args.flag("--json")) {
    std::cout << sim_summary_json(r, config, wall) << '\n';
  } else {
    std::printf("stagectl sim: %s\n", config.source.c_str());
    std::printf("  simulated %.3f s in %.3f s wall (%.0fx real time), %d moves\n", r.simulated_s,
                wall, wall > 0 ? r.simulated_s / wall : 0.0, r.metrics.moves);
    std::printf("  %-26s %14s %14s\n", "true error during moves", "RMS [m]", "peak [m]");
    std::printf("  %-26s %14.4e %14.4e\n", "first 10 moves", r.metrics.first10.rms,
                r.metrics.first10.peak);
    std::printf("  %-26s %14.4e %14.4e\n", "last 10 moves", r.metrics.last10.rms,
                r.metrics.last10.peak);
    std::printf("  settling [5,15] ms, median of last %d moves: p2p %.4e m, |MA(5ms)| %.4e m\n",
                r.metrics.settle_windows, r.metrics.settle_p2p_last100,
                r.metrics.settle_ma5ms_last100);
    const Theta& opt = r.theta_optimal;
    std::printf("  %-14s %14s %14s %14s\n", "parameter", "initial", "final", "optimal");
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      std::printf("  %-14s %14.6e %14.6e %14.6e\n", std::string(kBasisNames[i]).c_str(),
                  r.theta_initial[i], r.theta_final[i], opt[i]);
    }
    if (r.learning_enabled) {
      std::size_t freezes = 0;
      for (const auto& e : r.learning_events) {
        if (e.event != LearnerEvent::kWindowRestarted) ++freezes;
      }
      std::printf("  learning converged after %.3f s; %zu freeze event(s)\n", r.converged_s,
                  freezes);
      for (const auto& e : r.learning_events) {
        if (e.event == LearnerEvent::kWindowRestarted) continue;
        std::printf("    t = %.4f s: %s\n", e.t, std::string(learner_event_name(e.event)).c_str());
      }
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << kUsage;
    return kExitBadInput;
  }
  const std::string command = argv[1];
  try {
    if (command == "plan") return cmd_plan(argc, argv);
    if (command == "analyze") return cmd_analyze(argc, argv);
    if (command == "sim") return cmd_sim(argc, argv);
    if (command == "--help" || command == "-h" || command == "help") {
      std::cout << kUsage;
      return 0;
    }
    std::cerr << "stagectl: unknown command '" << command << "' (allowed: plan, analyze, sim)\n"
              << kUsage;
    return kExitBadInput;
  } catch (const UsageError& e) {
    std::cerr << "stagectl " << command << ": " << e.what() << '\n' << kUsage;
    return kExitBadInput;
  } catch (const ConfigError& e) {
    std::cerr << "stagectl " << command << ": " << e.what() << '\n';
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << "stagectl " << command << ": " << e.what() << '\n';
    return kExitBadInput;
  }
}
