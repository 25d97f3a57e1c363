// stagectl-emu: the plant emulator on the frame protocol over SocketCAN (docs/daemon.md).
//   stagectl-emu --plant P.yaml [--interface vcan0] [--lockstep] [--config C.yaml]
//                [--node-id N] [--classic] [--counts-per-meter X] [--newton-per-count X]
//                [--rate-hz R] [--cycles N] [--resend-timeout-ms T] [--max-rate-hz R]
//                [--fault-after-cycles K --fault stop|corrupt|fault-bit|jitter] [--jitter-us J]
// --config takes node ID, FD mode, scaling and rate from a controller configuration; explicit
// options override it. SIGUSR1 injects the configured fault (stop by default) at once;
// SIGTERM/SIGINT stop. At exit a JSON summary goes to stdout.
// Exit status: 0 done, 2 bad arguments, files or CAN interface.

#include <atomic>
#include <cstdio>
#include <exception>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>

#include "stagectl/can/linux/socketcan.hpp"
#include "stagectl/io/cli.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/json.hpp"
#include "stagectl/emulator/emulator.hpp"
#include "stagectl/os/realtime.hpp"
#include "stagectl/os/signals.hpp"

namespace {

using namespace stagectl;

const char* kUsage =
    "usage: stagectl-emu --plant P.yaml [--interface vcan0] [--lockstep] [--config C.yaml]\n"
    "                    [--node-id N] [--classic] [--counts-per-meter X] [--newton-per-count X]\n"
    "                    [--rate-hz R] [--cycles N] [--resend-timeout-ms T] [--max-rate-hz R]\n"
    "                    [--fault-after-cycles K --fault stop|corrupt|fault-bit|jitter]\n"
    "                    [--jitter-us J]\n";

using UsageError = CliUsageError;

// A finite number in [min, max] (whole where a count is expected), else exit 2 naming the option.
double number(const std::map<std::string, std::string>& v, const std::string& key,
              double min = -1e300, double max = 1e300, bool whole = false) {
  return parse_cli_number(key, v.at(key), min, max, whole);
}

}  // namespace

int main(int argc, char** argv) {
  const std::set<std::string> options = {"--plant",
                                         "--interface",
                                         "--config",
                                         "--node-id",
                                         "--counts-per-meter",
                                         "--newton-per-count",
                                         "--rate-hz",
                                         "--cycles",
                                         "--resend-timeout-ms",
                                         "--fault-after-cycles",
                                         "--fault",
                                         "--jitter-us",
                                         "--max-rate-hz"};
  const std::set<std::string> known_flags = {"--lockstep", "--classic", "--help"};
  std::map<std::string, std::string> values;
  std::set<std::string> flags;
  PlantParams plant;
  EmulatorSettings settings;
  std::string interface = "vcan0";
  std::unique_ptr<SocketCanTransport> transport;
  std::unique_ptr<EmulatorCore> core;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string arg = argv[i];
      if (known_flags.count(arg)) {
        flags.insert(arg);
      } else if (options.count(arg)) {
        if (i + 1 >= argc) throw UsageError(arg + " needs a value");
        values[arg] = argv[++i];
      } else {
        throw UsageError("unknown argument '" + arg + "'");
      }
    }
    if (flags.count("--help")) {
      std::cout << kUsage;
      return 0;
    }
    if (!values.count("--plant")) throw UsageError("--plant is required");
    plant = load_plant_config(values.at("--plant"));
    double rate_hz = 10000.0;
    if (values.count("--config")) {
      const ControllerConfig c = load_controller_config(values.at("--config"));
      settings.node_id = c.can.node_id;
      settings.fd = c.can.fd;
      settings.scaling = FrameScaling{c.encoder.counts_per_meter, c.actuator.newton_per_count};
      rate_hz = c.loop.rate_hz;
      if (c.can.interface != "virtual") interface = c.can.interface;
    }
    if (values.count("--interface")) interface = values.at("--interface");
    if (values.count("--node-id"))
      settings.node_id = static_cast<int>(number(values, "--node-id", 0, 127, true));
    if (flags.count("--classic")) settings.fd = false;
    if (values.count("--counts-per-meter")) {
      settings.scaling.counts_per_meter = number(values, "--counts-per-meter", 1e-300);
    }
    if (values.count("--newton-per-count")) {
      settings.scaling.newton_per_count = number(values, "--newton-per-count", 1e-300);
    }
    if (values.count("--rate-hz")) rate_hz = number(values, "--rate-hz", 1.0, 1e6);
    if (!(rate_hz > 0.0)) throw UsageError("--rate-hz must be > 0");
    settings.sample_time = 1.0 / rate_hz;
    settings.lockstep = flags.count("--lockstep") > 0;
    if (values.count("--cycles")) {
      settings.max_cycles = static_cast<std::int64_t>(number(values, "--cycles", 1, 1e15, true));
    }
    if (values.count("--resend-timeout-ms")) {
      settings.resend_timeout_s = number(values, "--resend-timeout-ms", 0.01, 60000) * 1e-3;
    }
    if (values.count("--fault-after-cycles")) {
      settings.fault_after_cycles =
          static_cast<std::int64_t>(number(values, "--fault-after-cycles", 0, 1e15, true));
      settings.fault = EmulatorFault::kStop;
    }
    if (values.count("--fault")) settings.fault = parse_emulator_fault(values.at("--fault"));
    if (values.count("--jitter-us")) settings.jitter_us = number(values, "--jitter-us", 0, 1e6);
    if (values.count("--max-rate-hz")) {
      settings.lockstep_max_rate_hz = number(values, "--max-rate-hz", 0, 1e7);
    }

    core = std::make_unique<EmulatorCore>(plant, settings);
    SocketCanOptions so;
    so.interface = interface;
    so.fd = settings.fd;
    so.receive_ids = {actuator_id(checked_node_id(settings.node_id))};
    transport = std::make_unique<SocketCanTransport>(so);
  } catch (const UsageError& e) {
    std::cerr << "stagectl-emu: " << e.what() << "\n" << kUsage;
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "stagectl-emu: " << e.what() << "\n";
    return 2;
  }

  install_signal_handlers();
  EmulatorRunner runner(*core, *transport);
  std::thread worker;
  std::atomic<bool> done{false};
  {
    SignalBlock block;  // signals land on this thread, which forwards them
    worker = std::thread([&] {
      runner.run(&stop_flag());
      done.store(true, std::memory_order_release);
    });
  }
  // SIGUSR1 → the configured fault, handed to the runner through its atomic request.
  std::uint32_t usr1_seen = usr1_count();
  while (!done.load(std::memory_order_acquire)) {
    if (usr1_count() != usr1_seen) {
      usr1_seen = usr1_count();
      runner.request_fault();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  worker.join();

  const EmulatorCounters c = runner.counters();
  const TransportCounters t = transport->counters();
  JsonWriter json;
  auto u = [](std::uint64_t v) { return static_cast<unsigned long long>(v); };
  json.begin_object()
      .value("interface", interface)
      .value("lockstep", settings.lockstep)
      .value("cycles", u(c.cycles))
      .value("simulated_s", static_cast<double>(c.cycles) * settings.sample_time)
      .value("position", core->plant().true_position())
      .value("encoder_frames", u(c.encoder_frames))
      .value("actuator_frames", u(c.actuator_frames))
      .value("actuator_stale", u(c.actuator_stale))
      .value("actuator_rejected", u(c.actuator_rejected))
      .value("resends", u(c.resends))
      .value("tx_failures", u(c.tx_failures))
      .value("disabled_cycles", u(c.disabled_cycles))
      .value("faults_injected", u(c.faults_injected))
      .value("active_fault", emulator_fault_name(core->active_fault()))
      .value("last_force_counts", static_cast<long long>(c.last_force_counts))
      .value("last_enable", c.last_enable)
      .begin_object("transport")
      .value("tx_frames", u(t.tx_frames))
      .value("rx_frames", u(t.rx_frames))
      .value("rx_dropped", u(t.rx_dropped))
      .value("tx_queue_full", u(t.tx_queue_full))
      .end_object()
      .end_object();
  std::cout << json.str() << std::endl;
  return 0;
}
