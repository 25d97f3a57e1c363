// stagectl: the engineer's command-line tool around the pure core.
//   stagectl plan         --config C.yaml --distance D [--csv FILE]
//   stagectl analyze      --config C.yaml --plant P.yaml
//   stagectl sim          --config C.yaml --plant P.yaml --profile PROFILE.yaml [--trace out.csv]
//                         [--json] [--no-learning] [--theta-optimal] [--no-transport-delay]
//                         [--estimator window|lowpass] [--duration S] [--trace-decimation N]
//                         (refuses a profile whose targets or controlled stops leave
//                         limits.position)
//   stagectl check-config FILE
//   stagectl busload      --config C.yaml [--json]
//   stagectl status|enable|disable|clear-fault|stop|move|profile|params|reset-learning|
//            freeze-learning|save|config|reload|trace|watch|metrics [--socket PATH]
//                         (stagectld's control socket: client.cpp, docs/control.md)
//   stagectl [COMMAND] --help, stagectl --version
// Exit status: 0 success, 1 unstable loop (analyze, with or without the transport delay) or
// warnings only (check-config) or the daemon answered an error (client commands), 2 bad
// input (arguments or files; check-config: errors), 3 the daemon's socket cannot be reached
// (client commands) or the run ended in a fault (sim: stop_reason "fault").
// sim prints its JSON summary with --json or when stdout is not a terminal, else a report of at
// most 20 lines (io/summary_report.hpp).
// Results go to stdout, diagnostics to the log (stderr, or the journal under systemd).

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "client.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/control/feedback.hpp"
#include "stagectl/control/loop_analysis.hpp"
#include "stagectl/io/cli.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/config_report.hpp"
#include "stagectl/io/summary_json.hpp"
#include "stagectl/io/summary_report.hpp"
#include "stagectl/io/travel_check.hpp"
#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/os/logging.hpp"
#include "stagectl/session/theta_optimal.hpp"
#include "stagectl/sim/simulator.hpp"
#include "stagectl/trajectory/planner.hpp"

namespace {

using namespace stagectl;
using Json = nlohmann::ordered_json;

// Version of the JSON that plan, analyze and busload print; raised when a key changes meaning
// or goes (analyze's transport-delay keys are additions).
constexpr int kJsonSchemaVersion = 1;

struct PlanArgs {
  std::string config;
  double distance = 0.0;
  std::string csv;
};

int cmd_plan(const PlanArgs& args) {
  const ControllerConfig config = load_controller_config(args.config);
  if (args.distance == 0.0) throw CliUsageError("--distance must be non-zero");
  // A move the stage cannot make is refused before planning: its duration grows only as the
  // fourth root of the distance, but --csv would write one row per loop sample.
  const double travel = config.limits.position_max - config.limits.position_min;
  if (std::abs(args.distance) > travel) {
    throw CliUsageError(fmt::format(
        "--distance: {} m is beyond the travel range of {} m (limits.position: [{}, {}] in {})",
        args.distance, travel, config.limits.position_min, config.limits.position_max,
        config.source));
  }
  const Move move = Move::plan(0.0, args.distance, config.trajectory);
  const MoveTiming& t = move.timing();
  // Peaks from the closed-form segment timing (docs/planner.md, §1): engineers check which
  // bounds are active without sampling the move.
  const MotionBounds peak = move.peaks();
  const Json json = {{"schema_version", kJsonSchemaVersion},
                     {"distance_m", args.distance},
                     {"duration_s", t.duration},
                     {"t_d_s", t.t_d},
                     {"t_j_s", t.t_j},
                     {"t_a_s", t.t_a},
                     {"t_v_s", t.t_v},
                     {"peak",
                      {{"velocity_m_per_s", peak.velocity},
                       {"acceleration_m_per_s2", peak.acceleration},
                       {"jerk_m_per_s3", peak.jerk},
                       {"snap_m_per_s4", peak.snap}}}};
  if (!args.csv.empty()) {
    std::ofstream csv(args.csv);
    if (!csv) throw CliUsageError("--csv: cannot write '" + args.csv + "'");
    csv << "t,position,velocity,acceleration,jerk,snap\n";
    csv.precision(17);
    const double ts = config.loop.sample_time();
    const auto n = static_cast<std::int64_t>(std::ceil(t.duration / ts));
    for (std::int64_t k = 0; k <= n; ++k) {
      const double time = static_cast<double>(k) * ts;
      const SetpointSample s = move.sample(time);
      csv << time << ',' << s.position << ',' << s.velocity << ',' << s.acceleration << ','
          << s.jerk << ',' << s.snap << '\n';
    }
    if (!csv) throw std::runtime_error("--csv: writing '" + args.csv + "' failed");
  }
  std::cout << json.dump(2) << '\n';
  return 0;
}

struct AnalyzeArgs {
  std::string config;
  std::string plant;
};

// The margins of one analysis. JSON has no inf or NaN (an absent crossover, an infinite
// margin): those print as null.
Json margins_json(const LoopAnalysis& a) {
  return {{"stable", a.stable},
          {"max_pole_magnitude", a.max_pole_magnitude},
          {"bandwidth_hz", a.bandwidth_hz},
          {"modulus_margin", a.modulus_margin},
          {"gain_margin_db", a.gain_margin_db},
          {"phase_margin_deg", a.phase_margin_deg},
          {"gain_crossover_hz", a.gain_crossover_hz},
          {"phase_crossover_hz", a.phase_crossover_hz}};
}

int cmd_analyze(const AnalyzeArgs& args) {
  // Loading checks stability against the controller's own rigid-body model; here the
  // question is the real plant, so the plant check reports instead of refusing.
  const ControllerConfig config = load_controller_config(args.config);
  const PlantParams plant_params = load_plant_config(args.plant);
  const double ts = config.loop.sample_time();
  const FeedbackController controller(config.feedback, ts);
  // The plant's fractional actuator delay is part of its exact sampled model; the second
  // analysis adds the bus's transport delay to it (config/derived.hpp, docs/bus.md).
  const ChainPlant plant(plant_params, ts);
  const LoopAnalysis a = analyze_loop(controller, plant.delayed_discrete_state_space(), 0);
  const double transport_delay = transport_delay_s(config);
  const ChainPlant delayed(with_transport_delay(plant_params, config), ts);
  const LoopAnalysis b = analyze_loop(controller, delayed.delayed_discrete_state_space(), 0);
  // The top-level margins are those without the transport delay.
  Json json = {{"schema_version", kJsonSchemaVersion}};
  json.update(margins_json(a));
  json["transport_delay_s"] = transport_delay;
  json["transport_delay_samples"] = transport_delay / ts;
  json["with_transport_delay"] = margins_json(b);
  std::cout << json.dump(2) << '\n';
  if (!a.stable) {
    spdlog::error(
        "analyze: the closed loop is UNSTABLE with this plant (largest pole magnitude {} >= 1)",
        a.max_pole_magnitude);
    return 1;
  }
  if (!b.stable) {
    spdlog::error(
        "analyze: the closed loop is UNSTABLE with the transport delay of {} us over {} (largest "
        "pole magnitude {} >= 1)",
        transport_delay * 1e6, rx_interface(config.can), b.max_pole_magnitude);
    return 1;
  }
  return 0;
}

struct BusloadArgs {
  std::string config;
  bool json = false;
};

const char* verdict(const BusBudget& b) {
  if (b.load_worst > kBusLoadLimit) return "refused";
  return b.load_worst > kBusLoadWarning ? "warning" : "ok";
}

Json bits_json(const FrameBits& bits, double time_s) {
  return {{"nominal_bits", bits.nominal}, {"data_bits", bits.data}, {"time_s", time_s}};
}

void print_busload_text(const ControllerConfig& config, const std::vector<BusBudget>& buses,
                        double transport_delay) {
  const CanParams& can = config.can;
  std::printf("stagectl busload: %s\n", config.source.c_str());
  std::printf(
      "  loop.rate_hz %g Hz (cycle %g us); can.fd %s, can.brs %s, can.bitrate %lld bit/s, "
      "can.data_bitrate %lld bit/s\n",
      config.loop.rate_hz, config.loop.sample_time() * 1e6, can.fd ? "true" : "false",
      can.brs ? "true" : "false", static_cast<long long>(can.bitrate),
      static_cast<long long>(can.data_bitrate));
  std::printf("  worst-case load: warning above %g %%, refused above %g %%\n",
              kBusLoadWarning * 100.0, kBusLoadLimit * 100.0);
  for (const BusBudget& b : buses) {
    std::printf(
        "  bus %s (%s)%s\n", b.interface.c_str(), b.key.c_str(),
        zero_time_interface(b.interface) ? ": zero-time interface, no transport delay" : "");
    std::printf("    %-9s %7s  %-10s %12s %9s %10s\n", "frame", "payload", "stuffing",
                "nominal bits", "data bits", "time [us]");
    for (const BusFrame& f : b.frames) {
      std::printf("    %-9s %5d B  %-10s %12d %9d %10.3f\n", f.name.c_str(), f.payload_bytes,
                  "none", f.bits.nominal, f.bits.data, f.time_s * 1e6);
      std::printf("    %-9s %5d B  %-10s %12d %9d %10.3f\n", f.name.c_str(), f.payload_bytes,
                  "worst case", f.bits_worst.nominal, f.bits_worst.data, f.time_worst_s * 1e6);
    }
    std::printf("    load per cycle: %.2f %% without stuffing, %.2f %% worst case: %s\n",
                b.load * 100.0, b.load_worst * 100.0, verdict(b));
  }
  std::printf(
      "  transport delay (encoder frame + loop.rx_phase_us on the timer clock + actuator "
      "frame, worst case): %.3f us = %.4f samples\n",
      transport_delay * 1e6, transport_delay * config.loop.rate_hz);
}

// Loading refuses a bus above 100 % with the same numbers in its message; a config that
// loads gets the table.
int cmd_busload(const BusloadArgs& args) {
  const ControllerConfig config = load_controller_config(args.config);
  const std::vector<BusBudget> buses = bus_budgets(config);
  const double transport_delay = transport_delay_s(config);
  if (!args.json) {
    print_busload_text(config, buses, transport_delay);
    return 0;
  }
  Json list = Json::array();
  for (const BusBudget& b : buses) {
    Json frames = Json::array();
    for (const BusFrame& f : b.frames) {
      Json frame = {{"name", f.name}, {"payload_bytes", f.payload_bytes}};
      frame.update(bits_json(f.bits, f.time_s));
      frame["worst_case"] = bits_json(f.bits_worst, f.time_worst_s);
      frames.push_back(frame);
    }
    list.push_back({{"interface", b.interface},
                    {"key", b.key},
                    {"zero_time", zero_time_interface(b.interface)},
                    {"frames", frames},
                    {"load", b.load},
                    {"load_worst_case", b.load_worst},
                    {"verdict", verdict(b)}});
  }
  const Json json = {{"schema_version", kJsonSchemaVersion},
                     {"config", config.source},
                     {"rate_hz", config.loop.rate_hz},
                     {"fd", config.can.fd},
                     {"brs", config.can.brs},
                     {"bitrate", config.can.bitrate},
                     {"data_bitrate", config.can.data_bitrate},
                     {"warning_load", kBusLoadWarning},
                     {"limit_load", kBusLoadLimit},
                     {"buses", list},
                     {"transport_delay_s", transport_delay}};
  std::cout << json.dump(2) << '\n';
  return 0;
}

struct SimArgs {
  std::string config;
  std::string plant;
  std::string profile;
  std::string trace;
  std::string estimator;
  double duration = 0.0;
  int trace_decimation = 1;
  bool json = false;
  bool no_learning = false;
  bool theta_optimal = false;
  bool no_transport_delay = false;
};

// The run ended at a fault (stop_reason "fault"), as stagectld's exit status 3.
constexpr int kExitSimFault = 3;

int cmd_sim(const SimArgs& args) {
  ControllerConfig config = load_controller_config(args.config);
  const PlantParams plant = load_plant_config(args.plant);
  check_loop_stable(config, plant, args.plant);
  const ProfileSpec profile = load_profile(args.profile);
  // The same refusal as the daemon's: a target or a controlled stop outside limits.position.
  check_profile_travel(config, SetpointSchedule(profile, config.trajectory), args.profile);
  if (args.estimator == "window") {
    config.learning.estimator = EstimatorKind::kWindow;
  } else if (args.estimator == "lowpass") {
    config.learning.estimator = EstimatorKind::kLowpass;
  }

  SimOptions options;
  options.duration = args.duration;
  options.transport_delay = !args.no_transport_delay;
  if (args.no_learning) options.learning_enabled = false;
  if (args.theta_optimal) {
    // θ* of the plant the run sees: its transport delay included.
    const PlantParams seen = options.transport_delay ? with_transport_delay(plant, config) : plant;
    options.fixed_theta = basis_theta_optimal(seen, config.feedforward, config.loop.sample_time());
  }
  std::ofstream trace;
  if (!args.trace.empty()) {
    trace.open(args.trace);
    if (!trace) throw CliUsageError("--trace: cannot write '" + args.trace + "'");
    trace.precision(12);
    // The θ columns of the bases this run lists (listed_bases), as the daemon's trace has them.
    const BasisVector<bool> listed =
        listed_bases(config.learning.learn, options.fixed_theta.value_or(config.feedforward.theta));
    trace << "t,r,y,e,u,u_ff";
    for (std::size_t i = 0; i < kBasisCount; ++i)
      if (listed[i]) trace << ",theta_" << kBasisNames[i];
    trace << '\n';
    options.trace_decimation = args.trace_decimation;
    options.trace = [&trace, listed](const TraceRow& row) {
      trace << row.t << ',' << row.r << ',' << row.y << ',' << row.e << ',' << row.u << ','
            << row.u_ff;
      for (std::size_t i = 0; i < kBasisCount; ++i)
        if (listed[i]) trace << ',' << row.theta[i];
      trace << '\n';
    };
  }

  const auto wall_start = std::chrono::steady_clock::now();
  const SimResult r = simulate(config, plant, profile, options);
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();

  const std::string json = sim_summary_json(r, config, wall);
  if (args.json || isatty(STDOUT_FILENO) == 0) {
    std::cout << json << '\n';
  } else {
    SummaryReportRun run;
    run.program = "stagectl sim";
    run.plant = args.plant;
    run.profile = args.profile;
    run.written = {args.trace};
    std::cout << summary_report(Json::parse(json), config, run);
  }
  if (r.run_end == RunEnd::kFault) {
    spdlog::error("sim: the run ended in a fault: {} (exit status {})",
                  safety_cause_name(r.fault.cause), kExitSimFault);
    return kExitSimFault;
  }
  return 0;
}

// Prints every diagnostic on stdout (the command's result), then a summary line; the exit
// status says the worst severity.
int cmd_check_config(const std::string& path) {
  const ConfigCheckReport report = check_config_file(path);
  int errors = 0;
  int warnings = 0;
  for (const ConfigDiagnostic& d : report.diagnostics) {
    const bool error = d.severity == ConfigDiagnostic::Severity::kError;
    (error ? errors : warnings) += 1;
    std::cout << (error ? "error: " : "warning: ") << d.message << '\n';
  }
  if (report.diagnostics.empty()) {
    std::cout << path << ": OK\n";
  } else {
    std::cout << path << ": " << errors << " error(s), " << warnings << " warning(s)\n";
  }
  return report.exit_code();
}

}  // namespace

int main(int argc, char** argv) {
  set_up_logging("stagectl");
  CLI::App app{
      "stagectl: plan moves, analyse the servo loop, simulate learning, check configs, "
      "and command a running stagectld",
      "stagectl"};
  app.set_version_flag("--version", STAGECTL_VERSION);
  app.require_subcommand(1, 1);

  PlanArgs plan_args;
  CLI::App* plan = app.add_subcommand("plan", "Plan one move: phase durations and peaks as JSON");
  plan->add_option("--config", plan_args.config, "Controller configuration (YAML)")->required();
  plan->add_option("--distance", plan_args.distance,
                   "Signed distance [m], non-zero, within the travel range limits.position")
      ->required()
      ->transform(cli_number());
  plan->add_option("--csv", plan_args.csv, "Also write the move sampled at the loop rate (CSV)");

  AnalyzeArgs analyze_args;
  CLI::App* analyze =
      app.add_subcommand("analyze", "Analyse the sampled loop with a plant: margins as JSON");
  analyze->add_option("--config", analyze_args.config, "Controller configuration (YAML)")
      ->required();
  analyze->add_option("--plant", analyze_args.plant, "Plant model (YAML)")->required();

  SimArgs sim_args;
  CLI::App* sim =
      app.add_subcommand("sim", "Simulate the loop with learning over a profile of moves");
  sim->add_option("--config", sim_args.config, "Controller configuration (YAML)")->required();
  sim->add_option("--plant", sim_args.plant, "Plant model (YAML)")->required();
  sim->add_option("--profile", sim_args.profile, "Move profile (YAML)")->required();
  sim->add_flag("--json", sim_args.json,
                "Print the JSON summary even on a terminal (default there: a report)");
  CLI::Option* trace =
      sim->add_option("--trace", sim_args.trace, "Write every sample (decimated) to a CSV file");
  sim->add_option("--trace-decimation", sim_args.trace_decimation,
                  "Keep every N-th sample in the trace")
      ->transform(cli_number(1.0, 1e9, true))
      ->needs(trace);
  sim->add_option("--duration", sim_args.duration,
                  "Simulated time [s]; 0: the profile's duration plus a settling tail")
      ->transform(cli_number(0.0, 1e7));
  sim->add_flag("--no-learning", sim_args.no_learning, "Fixed feedforward: learning disabled");
  sim->add_flag("--no-transport-delay", sim_args.no_transport_delay,
                "Leave out the bus's transport delay (the papers' loop; docs/bus.md)");
  sim->add_flag("--theta-optimal", sim_args.theta_optimal,
                "Feedforward fixed at the plant model's optimal θ*");
  sim->add_option("--estimator", sim_args.estimator, "Override learning.estimator")
      ->check(CLI::IsMember({"window", "lowpass"}));

  BusloadArgs busload_args;
  CLI::App* busload = app.add_subcommand(
      "busload", "The CAN bus load per loop cycle, per bus and frame, and the transport delay");
  busload->add_option("--config", busload_args.config, "Controller configuration (YAML)")
      ->required();
  busload->add_flag("--json", busload_args.json, "Print the table as JSON");

  std::string check_path;
  CLI::App* check = app.add_subcommand(
      "check-config", "Check a controller configuration (and the plant and profile it names)");
  check->add_option("FILE", check_path, "Controller configuration (YAML)")->required();

  // The running daemon's commands (its control socket).
  const auto client = register_client_commands(app);

  // A first word that is neither an option nor a command: say so, with the commands.
  if (argc >= 2 && argv[1][0] != '-') {
    bool known = false;
    std::string allowed;
    for (const CLI::App* c :
         std::as_const(app).get_subcommands([](const CLI::App*) { return true; })) {
      known = known || c->get_name() == argv[1];
      allowed += (allowed.empty() ? "" : ", ") + c->get_name();
    }
    if (!known) {
      spdlog::error("unknown command '{}' (allowed: {}; run 'stagectl --help')", argv[1], allowed);
      return kExitBadInput;
    }
  }
  if (auto status = cli_parse(app, argc, argv)) return *status;
  if (auto status = run_client_command(*client)) return *status;

  const std::string command = app.get_subcommands().front()->get_name();
  try {
    if (*plan) return cmd_plan(plan_args);
    if (*analyze) return cmd_analyze(analyze_args);
    if (*sim) return cmd_sim(sim_args);
    if (*busload) return cmd_busload(busload_args);
    return cmd_check_config(check_path);
  } catch (const CliUsageError& e) {
    spdlog::error("{}: {} (run 'stagectl {} --help' for the options)", command, e.what(), command);
    return kExitBadInput;
  } catch (const std::exception& e) {
    spdlog::error("{}: {}", command, e.what());
    return kExitBadInput;
  }
}
