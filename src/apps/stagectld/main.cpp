// stagectld: the stage-controller daemon (docs/daemon.md).
//   stagectld --config C.yaml [--profile P.yaml] [--plant P.yaml] [--run-forever]
//             [--no-realtime] [--tail S] [--fault-after-cycles K --fault
//             stop|corrupt|fault-bit|jitter|drop] [--socket PATH] [--state-dir DIR]
//             [--json] [--summary FILE] [--trace FILE [--trace-decimation N]]
//             [--pace fast|realtime]
//   stagectld --help, stagectld --version
// Plays the profile once enabled, then exits and prints its summary on stdout (also on
// SIGTERM/SIGINT, after zero-force enable = 0 frames): the JSON summary, or on a terminal
// without --json a report of at most 20 lines (io/summary_report.hpp). Without a profile
// (--profile none, or --run-forever without --profile) it holds where the stage is once
// enabled, until stopped. `--plant` (and the fault options) are for `can.interface: virtual`,
// where the emulator runs as a thread on an in-process bus. Diagnostics go to the log: the
// journal under systemd, else stderr (os/logging.hpp). SIGHUP does not stop it: it reloads the
// configuration file (docs/reload.md).
// Exit status (docs/service.md; systemd/stagectld@.service keys its restart policy on it):
//   0  the run ended normally: profile done, or stopped by SIGTERM/SIGINT or a stop command
//      (after the controlled stop); the JSON tells the safety state
//   1  internal error (an exception the daemon did not expect)
//   2  bad arguments, configuration or start-up failure (message in the log): a restart
//      cannot fix it
//   3  the run ended in a fault (stop_reason "fault"): a human must look at it and clear it;
//      a restart would come up disabled anyway
//   4  the CAN device went away (stop_reason "device_lost", e.g. an adapter unplugged):
//      restartable, the unit waits for the device to come back

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "stagectl/config/derived.hpp"
#include "stagectl/io/cli.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/summary_report.hpp"
#include "stagectl/os/logging.hpp"
#include "stagectl/os/signals.hpp"
#include "stagectl/runtime/daemon.hpp"

namespace {

using namespace stagectl;

constexpr int kExitInternalError = 1;
constexpr int kExitFault = 3;
constexpr int kExitDeviceLost = 4;

// The exit status for how the run ended (DaemonSummary::stop_reason). An unknown reason is an
// internal error: a new stop reason must be given its status here.
int exit_status_for(const std::string& stop_reason) {
  if (stop_reason == "profile_done" || stop_reason == "stopped") return 0;
  if (stop_reason == "fault") return kExitFault;
  if (stop_reason == "device_lost") return kExitDeviceLost;
  spdlog::error("internal error: unknown stop reason '{}'", stop_reason);
  return kExitInternalError;
}

// A fault name the emulator knows (its parser holds the list), as a CLI11 check.
std::string check_fault_name(const std::string& name) {
  try {
    parse_emulator_fault(name);
    return {};
  } catch (const std::exception& e) {
    return e.what();
  }
}

// The real-time set-up report, from the supervisor thread before the loop starts: every step
// that worked at info, every failure at error with its fix.
void log_realtime_report(const RealtimeReport& report) {
  for (const auto& step : report.steps) {
    if (step.ok) {
      spdlog::info("real-time set-up: {}: ok", step.what);
    } else {
      spdlog::error("real-time set-up FAILED: {} ({}); fix: {}", step.what, step.message, step.fix);
    }
  }
}

// How the summary leaves: the JSON or the report on stdout, a copy of the JSON in a file, and
// a trace of the whole run (the `trace start` command's, from the first cycle on).
struct SummaryOutput {
  bool json = false;
  std::string summary_file;
  std::string trace_file;
  int trace_decimation = 1;
};

void add_summary_options(CLI::App& app, SummaryOutput& out) {
  app.add_flag("--json", out.json,
               "Print the JSON summary even on a terminal (default there: a report)");
  app.add_option("--summary", out.summary_file, "Also write the JSON summary to this file");
  CLI::Option* trace =
      app.add_option("--trace", out.trace_file,
                     "Trace every N-th cycle into this CSV from the start (docs/traces.md)");
  app.add_option("--trace-decimation", out.trace_decimation, "Keep every N-th cycle in --trace")
      ->transform(cli_number(1.0, 1e9, true))
      ->needs(trace);
}

// Before the loop runs: the trace starts, so that it begins at the first cycle, and the
// summary's file is created, so that a path that cannot be written is refused at start, not
// found at the end. Throws std::runtime_error when either cannot be written.
void start_outputs(Daemon& daemon, const SummaryOutput& out) {
  if (!out.summary_file.empty() && !std::ofstream(out.summary_file, std::ios::app)) {
    throw std::runtime_error("--summary: cannot write '" + out.summary_file + "'");
  }
  if (out.trace_file.empty()) return;
  const ControlOutcome started = daemon.request(
      "trace", {{"action", "start"}, {"file", out.trace_file}, {"decimate", out.trace_decimation}});
  if (!started.ok) throw std::runtime_error("--trace: " + started.error);
}

// The JSON on stdout (and into --summary), or the report on a terminal without --json.
void print_summary(const DaemonSummary& summary, const DaemonOptions& options,
                   const SummaryOutput& out, const std::string& plant_path) {
  const std::string json = daemon_summary_json(summary, options.config);
  if (!out.summary_file.empty()) {
    std::ofstream file(out.summary_file);
    file << json << '\n';
    if (!file) spdlog::error("--summary: cannot write '{}'", out.summary_file);
  }
  if (out.json || isatty(STDOUT_FILENO) == 0) {
    std::cout << json << std::endl;
    return;
  }
  SummaryReportRun run;
  run.program = "stagectld";
  run.plant = options.config.can.interface == "virtual" ? plant_path : std::string();
  run.profile = options.profile_source;
  run.written = {out.summary_file, out.trace_file};
  std::cout << summary_report(nlohmann::ordered_json::parse(json), options.config, run)
            << std::flush;
}

}  // namespace

int main(int argc, char** argv) {
  set_up_logging("stagectld");
  CLI::App app{"stagectld: the stage-controller daemon (10 kHz servo loop over SocketCAN)",
               "stagectld"};
  app.set_version_flag("--version", STAGECTL_VERSION);
  std::string config_path;
  std::string profile_path;
  std::string plant_path;
  double tail_s = 0.0;
  std::int64_t fault_after_cycles = 0;
  std::string fault;
  bool run_forever = false;
  bool no_realtime = false;
  app.add_option("--config", config_path, "Controller configuration (YAML)")->required();
  CLI::Option* profile =
      app.add_option("--profile", profile_path,
                     "Move profile to play once enabled (none or \"\": hold; default: the "
                     "config's run.profile, but none with --run-forever)");
  app.add_option("--plant", plant_path,
                 "Plant model for the embedded emulator (can.interface: virtual; default: the "
                 "config's run.plant)");
  app.add_flag("--run-forever", run_forever,
               "Run until stopped (a service): hold once enabled, or after --profile's end");
  app.add_flag("--no-realtime", no_realtime, "Skip SCHED_FIFO, CPU affinity and mlockall");
  CLI::Option* tail = app.add_option("--tail", tail_s, "Seconds to run on after the profile")
                          ->transform(cli_number(0.0, 3600.0));
  CLI::Option* fault_after =
      app.add_option("--fault-after-cycles", fault_after_cycles,
                     "Embedded emulator: inject the fault (default stop) after K cycles")
          ->transform(cli_number(0.0, 1e12, true));
  CLI::Option* fault_kind =
      app.add_option("--fault", fault, "Fault to inject: stop, corrupt, fault-bit, jitter or drop")
          ->check(CLI::Validator(check_fault_name, "FAULT"));
  double emulator_clock_ppm = 0.0;
  CLI::Option* clock_ppm =
      app.add_option("--emulator-clock-ppm", emulator_clock_ppm,
                     "Embedded emulator, timer clock: the drive's clock error [ppm]")
          ->transform(cli_number(-1e5, 1e5));
  std::string pace = "fast";
  app.add_option("--pace", pace,
                 "Embedded emulator in lockstep (can.interface: virtual, loop.clock: encoder): "
                 "fast (as fast as the machine allows) or realtime (the drive samples at "
                 "loop.rate_hz against the wall clock, the threads sleep between cycles: for "
                 "operating it through the socket)")
      ->check(CLI::IsMember({"fast", "realtime"}));
  std::string socket_path;
  CLI::Option* socket =
      app.add_option("--socket", socket_path,
                     "Control socket (overrides control.socket; \"\": none; docs/control.md)");
  std::string state_dir;
  CLI::Option* state_dir_option = app.add_option(
      "--state-dir", state_dir, "Where the learned state is kept (overrides state_dir)");
  SummaryOutput summary_output;
  add_summary_options(app, summary_output);
  if (auto status = cli_parse(app, argc, argv)) return *status;

  DaemonOptions options;
  std::unique_ptr<Daemon> daemon;
  try {
    options.config = load_controller_config(config_path);
    // Loading refused a bus above 100 %; check-config's 70 % warning is logged at every start.
    for (const BusBudget& b : bus_budgets(options.config)) {
      const std::string warning = bus_load_warning(b, options.config);
      if (!warning.empty()) spdlog::warn("{}: {}", options.config.source, warning);
    }
    // The command line wins over the config's run: section; a run-forever service plays
    // nothing it was not told to (choose_run_profile).
    const RunProfileChoice choice = choose_run_profile(
        profile->count() > 0 ? std::optional<std::string>(profile_path) : std::nullopt,
        options.config.run_profile, run_forever);
    if (!choice.play.empty()) {
      options.profile = load_profile(choice.play);
      options.profile_source = choice.play;
    } else if (!choice.nominal.empty()) {
      options.nominal_profile = load_profile(choice.nominal);
    }
    if (plant_path.empty() && !options.config.run_plant.empty() &&
        options.config.can.interface == "virtual") {
      plant_path = options.config.run_plant;
    }
    if (!plant_path.empty()) {
      options.plant = load_plant_config(plant_path);
      check_loop_stable(options.config, *options.plant, plant_path);
      if (options.config.can.interface != "virtual") {
        spdlog::warn("--plant is used only with can.interface: virtual");
      }
    }
    if (tail->count() > 0) options.tail_s = tail_s;
    if (fault_after->count() > 0) {
      options.emulator_fault_after_cycles = fault_after_cycles;
      options.emulator_fault = EmulatorFault::kStop;
    }
    if (fault_kind->count() > 0) options.emulator_fault = parse_emulator_fault(fault);
    if (clock_ppm->count() > 0) options.emulator_clock_ppm = emulator_clock_ppm;
    if (pace == "realtime") options.emulator_lockstep_rate_hz = options.config.loop.rate_hz;
    if (socket->count() > 0) options.control_socket = socket_path;
    if (state_dir_option->count() > 0) options.state_dir = state_dir;
    options.run_forever = run_forever;
    options.apply_realtime = !no_realtime;
    options.on_realtime_report = log_realtime_report;
    install_signal_handlers();
    spdlog::info("version {}: config {}, interface {}, {}", STAGECTL_VERSION, options.config.source,
                 options.config.can.interface,
                 options.profile ? "playing " + options.profile_source + " once enabled"
                                 : std::string("holding where the stage is once enabled"));
    // A restart must never re-enable a drive (docs/service.md, "Exit status and restart
    // policy"): as a Type=notify systemd service (INVOCATION_ID and NOTIFY_SOCKET set) the drive
    // is enabled only by the enable command.
    if (std::getenv("INVOCATION_ID") != nullptr && std::getenv("NOTIFY_SOCKET") != nullptr &&
        options.config.start.enable == StartParams::Enable::kOnStart) {
      throw std::invalid_argument(
          "start.enable: on_start under systemd would enable the drive at every restart; set "
          "start.enable: command and enable with `stagectl enable` (docs/service.md)");
    }
    daemon = std::make_unique<Daemon>(options);
    start_outputs(*daemon, summary_output);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return kExitBadInput;
  }

  try {
    const DaemonSummary summary = daemon->run(stop_flag());
    print_summary(summary, options, summary_output, plant_path);
    if (summary.safety_trips > 0) {
      spdlog::error("safe state entered at cycle {}, cause {}", summary.safety_trip_cycle,
                    safety_cause_name(summary.safety_cause));
    }
    const int status = exit_status_for(summary.stop_reason);
    if (status != 0) spdlog::error("run ended: {} (exit status {})", summary.stop_reason, status);
    return status;
  } catch (const RealtimeError& e) {
    spdlog::error("{}", e.what());
    return kExitBadInput;
  } catch (const std::exception& e) {
    spdlog::error("internal error: {}", e.what());
    return kExitInternalError;
  } catch (...) {
    spdlog::error("internal error: unknown exception");
    return kExitInternalError;
  }
}
