// stagectl-emu: the plant emulator on the frame protocol over SocketCAN (docs/daemon.md).
//   stagectl-emu --plant P.yaml [--interface vcan0] [--tx-interface IF --rx-interface IF]
//                [--lockstep] [--config C.yaml]
//                [--node-id N] [--classic] [--counts-per-meter X] [--newton-per-count X]
//                [--rate-hz R] [--cycles N] [--resend-timeout-ms T] [--max-rate-hz R]
//                [--fault-after-cycles K] [--fault F[,F...]] [--burst-frames N] [--jitter-us J]
//                [--command-timeout-cycles N] [--clock-ppm X]
// F: stop, corrupt, fault-bit, jitter or drop.
// --config takes node ID, FD mode, scaling and rate from a controller configuration (explicit
// options override it) and adds its bus's transport delay to the plant's actuator delay, as
// `stagectl sim` does (docs/bus.md; 0 on vcan). Two buses: named from the emulator's side,
// --tx-interface is where it sends encoder frames (the controller's can.rx_interface) and
// --rx-interface where it receives actuator frames (the controller's can.tx_interface); --config
// supplies both that way round. The emulator does not check bit timing (a test drive; the daemon
// does). SIGUSR1 injects the next fault of the --fault list at once (the first at the first
// SIGUSR1, then in turn, from the start again after the last; stop without --fault), SIGUSR2 is
// the drive's fault reset (the active fault ends), SIGTERM/SIGINT stop. At exit a JSON summary
// goes to stdout; diagnostics go to the log.
//   stagectl-emu --help, stagectl-emu --version
// Exit status: 0 done, 2 bad arguments, files or CAN interface.

#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <exception>
#include <iostream>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/can/linux/socketcan.hpp"
#include "stagectl/can/linux/split_transport.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/emulator/emulator.hpp"
#include "stagectl/io/cli.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/os/logging.hpp"
#include "stagectl/os/realtime.hpp"
#include "stagectl/os/signals.hpp"

namespace {

using namespace stagectl;

// A fault name the emulator knows (its parser holds the list), as a CLI11 check.
std::string check_fault_name(const std::string& name) {
  try {
    parse_emulator_fault(name);
    return {};
  } catch (const std::exception& e) {
    return e.what();
  }
}

}  // namespace

int main(int argc, char** argv) {
  set_up_logging("stagectl-emu");
  CLI::App app{"stagectl-emu: the plant emulator on the frame protocol over SocketCAN",
               "stagectl-emu"};
  app.set_version_flag("--version", STAGECTL_VERSION);
  std::string plant_path;
  std::string interface = "vcan0";
  std::string tx_interface;
  std::string rx_interface;
  std::string config_path;
  int node_id = 0;
  double counts_per_meter = 0.0;
  double newton_per_count = 0.0;
  double rate_hz = 10000.0;
  std::int64_t cycles = 0;
  double resend_timeout_ms = 0.0;
  std::int64_t fault_after_cycles = 0;
  std::vector<std::string> faults;
  std::vector<EmulatorFault> fault_list;  // faults, parsed once
  int burst_frames = 1;
  double jitter_us = 0.0;
  double max_rate_hz = 0.0;
  double clock_ppm = 0.0;
  int command_timeout_cycles = 3;
  bool lockstep = false;
  bool classic = false;
  app.add_option("--plant", plant_path, "Plant model (YAML)")->required();
  CLI::Option* interface_opt =
      app.add_option("--interface", interface, "SocketCAN interface (default vcan0)");
  app.add_option("--tx-interface", tx_interface,
                 "Two buses: where the emulator sends encoder frames (the controller's "
                 "can.rx_interface; default --interface)");
  app.add_option("--rx-interface", rx_interface,
                 "Two buses: where the emulator receives actuator frames (the controller's "
                 "can.tx_interface; default --interface)");
  app.add_option("--config", config_path,
                 "Controller configuration: node ID, FD mode, scaling, rate and interface "
                 "(explicit options override it)");
  CLI::Option* node_id_opt =
      app.add_option("--node-id", node_id, "CAN node ID")->transform(cli_number(0.0, 127.0, true));
  app.add_flag("--classic", classic, "Classic CAN frames (no FD)");
  // Nonzero, negative for a reversed sign: the emulator refuses zero (check_frame_scaling).
  CLI::Option* cpm = app.add_option("--counts-per-meter", counts_per_meter, "Encoder scaling")
                         ->transform(cli_number());
  CLI::Option* npc = app.add_option("--newton-per-count", newton_per_count, "Actuator scaling")
                         ->transform(cli_number());
  CLI::Option* rate = app.add_option("--rate-hz", rate_hz, "Sample rate [Hz] (default 10000)")
                          ->transform(cli_number(1.0, 1e6));
  app.add_flag("--lockstep", lockstep, "Step the plant once per actuator frame");
  CLI::Option* cycles_opt = app.add_option("--cycles", cycles, "Stop after N plant steps")
                                ->transform(cli_number(1.0, 1e15, true));
  CLI::Option* resend =
      app.add_option("--resend-timeout-ms", resend_timeout_ms,
                     "Lockstep: resend the encoder frame after T ms without an answer")
          ->transform(cli_number(0.01, 60000.0));
  CLI::Option* fault_after =
      app.add_option("--fault-after-cycles", fault_after_cycles,
                     "Inject the (first) fault, default stop, after K cycles")
          ->transform(cli_number(0.0, 1e15, true));
  app.add_option("--fault", faults,
                 "Faults to inject, comma-separated, in turn at each SIGUSR1: stop, corrupt, "
                 "fault-bit, jitter or drop")
      ->delimiter(',')
      ->check(CLI::Validator(check_fault_name, "FAULT"));
  CLI::Option* burst = app.add_option("--burst-frames", burst_frames,
                                      "Frames a corrupt or drop fault lasts (default 1)")
                           ->transform(cli_number(1.0, 65535.0, true));
  CLI::Option* jitter = app.add_option("--jitter-us", jitter_us, "Jitter fault amplitude [µs]")
                            ->transform(cli_number(0.0, 1e6));
  CLI::Option* clock_ppm_opt =
      app.add_option("--clock-ppm", clock_ppm,
                     "Real time: the drive's clock error [ppm] (its own period Ts / (1 + X·1e-6) "
                     "and phase, off the host's grid; default 0: on the host's grid)")
          ->transform(cli_number(-1e5, 1e5));
  CLI::Option* max_rate =
      app.add_option("--max-rate-hz", max_rate_hz,
                     "Lockstep: at most R samples per second of wall time (0: unpaced)")
          ->transform(cli_number(0.0, 1e7));
  CLI::Option* command_timeout =
      app.add_option("--command-timeout-cycles", command_timeout_cycles,
                     "Drive watchdog: disable after N periods (lockstep: resend timeouts) without "
                     "an actuator frame (default 3)")
          ->transform(cli_number(1.0, 1e6, true));
  if (auto status = cli_parse(app, argc, argv)) return *status;

  PlantParams plant;
  EmulatorSettings settings;
  std::unique_ptr<CanTransport> transport;
  std::unique_ptr<EmulatorCore> core;
  try {
    plant = load_plant_config(plant_path);
    double sample_rate_hz = 10000.0;
    std::string config_interface;
    std::string config_tx;  // the emulator's: the controller's rx side
    std::string config_rx;
    double transport_delay = 0.0;  // [s], the controller's bus (config/derived.hpp)
    if (!config_path.empty()) {
      const ControllerConfig c = load_controller_config(config_path);
      settings.node_id = c.can.node_id;
      settings.fd = c.can.fd;
      settings.scaling = frame_scaling(c);
      sample_rate_hz = c.loop.rate_hz;
      settings.command_timeout_cycles = c.drive.command_timeout_cycles;
      if (c.can.interface != "virtual") config_interface = c.can.interface;
      config_tx = c.can.rx_interface;
      config_rx = c.can.tx_interface;
      transport_delay = transport_delay_s(c);
    }
    if (interface_opt->count() == 0 && !config_interface.empty()) interface = config_interface;
    if (tx_interface.empty()) tx_interface = config_tx.empty() ? interface : config_tx;
    if (rx_interface.empty()) rx_interface = config_rx.empty() ? interface : config_rx;
    if (node_id_opt->count() > 0) settings.node_id = node_id;
    if (classic) settings.fd = false;
    if (cpm->count() > 0) settings.scaling.counts_per_meter = counts_per_meter;
    if (npc->count() > 0) settings.scaling.newton_per_count = newton_per_count;
    if (rate->count() > 0) sample_rate_hz = rate_hz;
    settings.sample_time = 1.0 / sample_rate_hz;
    // The delay the controller's bus adds between a sample and its force, as `stagectl sim`
    // applies it (with_transport_delay): 0 for vcan and the in-process bus.
    plant.delay_samples += transport_delay * sample_rate_hz;
    if (transport_delay > 0.0) {
      spdlog::info(
          "transport delay of the configured bus: {:.2f} µs added to the plant's "
          "actuator delay",
          transport_delay * 1e6);
    }
    settings.lockstep = lockstep;
    if (cycles_opt->count() > 0) settings.max_cycles = cycles;
    if (resend->count() > 0) settings.resend_timeout_s = resend_timeout_ms * 1e-3;
    if (fault_after->count() > 0) {
      settings.fault_after_cycles = fault_after_cycles;
      settings.fault = EmulatorFault::kStop;
    }
    for (const std::string& name : faults) fault_list.push_back(parse_emulator_fault(name));
    if (!fault_list.empty()) settings.fault = fault_list.front();
    if (burst->count() > 0) settings.burst_frames = burst_frames;
    if (jitter->count() > 0) settings.jitter_us = jitter_us;
    if (max_rate->count() > 0) settings.lockstep_max_rate_hz = max_rate_hz;
    if (clock_ppm_opt->count() > 0) settings.clock_ppm = clock_ppm;
    if (command_timeout->count() > 0) settings.command_timeout_cycles = command_timeout_cycles;

    core = std::make_unique<EmulatorCore>(plant, settings);
    SocketCanOptions so;
    so.interface = rx_interface;
    so.fd = settings.fd;
    so.receive_ids = {actuator_id(checked_node_id(settings.node_id))};
    if (tx_interface == rx_interface) {
      transport = std::make_unique<SocketCanTransport>(so);
    } else {
      SocketCanOptions tx_options = so;
      tx_options.interface = tx_interface;
      // Read only for error frames: its own identifier never comes back to it.
      tx_options.receive_ids = {encoder_id(checked_node_id(settings.node_id))};
      transport = std::make_unique<SplitTransport>(std::make_unique<SocketCanTransport>(tx_options),
                                                   std::make_unique<SocketCanTransport>(so));
    }
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return kExitBadInput;
  }
  spdlog::info("version {}: plant {} on {}, node {}, {}", STAGECTL_VERSION, plant_path,
               tx_interface == rx_interface ? tx_interface
                                            : "encoder frames out on " + tx_interface +
                                                  ", actuator frames in on " + rx_interface,
               settings.node_id, settings.lockstep ? "lockstep" : "real time");

  install_signal_handlers();
  EmulatorRunner runner(*core, *transport);
  std::thread worker;
  std::atomic<bool> done{false};
  {
    SignalBlock block;  // signals land on this thread, which forwards them
    worker = std::thread([&] {
      // SCHED_OTHER: a 1 ns timer slack, so that the drive's ticks are not 50 µs late.
      apply_thread_realtime(ThreadRealtimeRequest{0, -1, 64 * 1024, "stagectl-emu"});
      runner.run(&stop_flag());
      done.store(true, std::memory_order_release);
    });
  }
  // SIGUSR1 → the next fault of the list, SIGUSR2 → the fault reset, handed to the runner
  // through its atomic requests. Signals closer together than this 5 ms poll count once.
  std::uint32_t usr1_seen = usr1_count();
  std::uint32_t usr2_seen = usr2_count();
  std::size_t next_fault = 0;
  while (!done.load(std::memory_order_acquire)) {
    if (usr2_count() != usr2_seen) {
      usr2_seen = usr2_count();
      runner.request_clear();
    }
    if (usr1_count() != usr1_seen) {
      usr1_seen = usr1_count();
      if (fault_list.empty()) {
        runner.request_fault();
      } else {
        runner.request_fault(fault_list[next_fault]);
        next_fault = (next_fault + 1) % fault_list.size();
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  worker.join();

  const EmulatorCounters c = runner.counters();
  const TransportCounters t = transport->counters();
  nlohmann::ordered_json json = {
      {"interface", interface},
      {"tx_interface", tx_interface},
      {"rx_interface", rx_interface},
      {"lockstep", settings.lockstep},
      {"clock_ppm", settings.clock_ppm},
      {"simulated_s", static_cast<double>(c.cycles) * settings.sample_time},
      {"position", core->plant().true_position()},
      {"active_fault", emulator_fault_name(core->active_fault())}};
  // The counters under the names of their one table (stagectl/emulator/emulator.hpp).
  c.visit([&](const char* key, const auto& value) { json[key] = value; });
  json["transport"] = {{"tx_frames", t.tx_frames},
                       {"rx_frames", t.rx_frames},
                       {"rx_dropped", t.rx_dropped},
                       {"tx_queue_full", t.tx_queue_full}};
  std::cout << json.dump(2) << std::endl;
  return 0;
}
