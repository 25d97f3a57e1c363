#include "client.hpp"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/config/config.hpp"
#include "stagectl/io/cli.hpp"
#include "stagectl/io/config_socket.hpp"
#include "stagectl/io/control_protocol.hpp"
#include "stagectl/os/control_socket.hpp"

namespace stagectl {

namespace {

using Json = nlohmann::ordered_json;

constexpr int kExitDaemonError = 1;
constexpr int kExitNoDaemon = 3;
// The default path: control.socket's default (config/config.hpp), where systemd's
// RuntimeDirectory=stagectl puts it.
std::string default_socket() {
  return ControlParams{}.socket;
}

// The socket options every client command takes.
struct Target {
  std::string socket;
  std::string config;
};

struct NoDaemon : std::runtime_error {
  using std::runtime_error::runtime_error;
};
struct DaemonError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Where the daemon is: --socket, else $STAGECTL_SOCKET, else --config's control.socket (that
// key alone: a mistake elsewhere in the file must not keep an operator from the daemon), else
// the default.
std::string socket_of(const Target& t) {
  if (!t.socket.empty()) return t.socket;
  if (const char* env = std::getenv("STAGECTL_SOCKET"); env != nullptr && *env != '\0') {
    return env;
  }
  if (!t.config.empty()) return read_control_socket(t.config);
  return default_socket();
}

// One request, its reply's data; throws NoDaemon / DaemonError.
Json request(const std::string& socket, std::string_view cmd, const Json& args) {
  static int next_id = 1;
  const int id = next_id++;
  std::string reply;
  try {
    reply = control_request(socket, format_control_request(id, cmd, args));
  } catch (const ControlConnectError& e) {
    throw NoDaemon(std::string(e.what()) +
                   " (is stagectld running? --socket PATH, or --config C for its control.socket)");
  } catch (const ControlSocketError& e) {
    throw NoDaemon(e.what());
  }
  const Json j = Json::parse(reply, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("ok")) {
    throw DaemonError("not a control reply from '" + socket + "': " + reply.substr(0, 200));
  }
  if (!j.at("ok").get<bool>()) {
    throw DaemonError(j.value("error", std::string("(no message)")));
  }
  return j.value("data", Json::object());
}

// A reply's data: a text or YAML payload as it is, anything else as JSON.
void print_data(const Json& data) {
  for (const char* key : {"text", "yaml"}) {
    if (data.size() == 1 && data.contains(key) && data.at(key).is_string()) {
      const std::string& s = data.at(key).get_ref<const std::string&>();
      std::cout << s;
      if (!s.empty() && s.back() != '\n') std::cout << '\n';
      return;
    }
  }
  std::cout << data.dump(2) << std::endl;
}

std::string absolute(const std::string& path) {
  return std::filesystem::absolute(path).lexically_normal().string();
}

std::atomic<bool> g_interrupted{false};
extern "C" void on_interrupt(int) {
  g_interrupted.store(true);
}

std::string fmt_seconds(double ns) {
  char buf[32];
  if (ns >= 1e6) {
    std::snprintf(buf, sizeof buf, "%.2fms", ns * 1e-6);
  } else {
    std::snprintf(buf, sizeof buf, "%.1fus", ns * 1e-3);
  }
  return buf;
}

// The one-line view of a status reply.
std::string watch_line(const Json& s) {
  auto num = [](const Json& j, const char* a, const char* b) -> Json {
    if (!j.contains(a) || !j.at(a).contains(b)) return Json();
    return j.at(a).at(b);
  };
  std::string line = "state=" + s.value("state", std::string("?"));
  line += " cycle=" + s.value("cycle", Json(-1)).dump();
  const Json fault = s.value("fault", Json());
  line += " fault=" + (fault.is_string() ? fault.get<std::string>() : std::string("-"));
  line += " trips=" + num(s, "safety", "trips").dump();
  const Json wake = num(s, "histograms", "wake_latency_ns");
  if (wake.is_object()) {
    line += " wake_p99=" + fmt_seconds(wake.value("p99", 0.0)) +
            " wake_max=" + fmt_seconds(wake.value("max", 0.0));
  }
  line += " overruns=" + num(s, "loop", "overruns").dump();
  line += " missed=" + num(s, "loop", "missed_cycles").dump();
  if (s.contains("can")) line += " link=" + s.at("can").value("link_state", std::string("?"));
  if (s.contains("clock_sync")) {
    line += " pll=" + s.at("clock_sync").value("state", std::string("?"));
  }
  return line;
}

}  // namespace

class ClientCommands {
 public:
  struct Simple {
    CLI::App* app;
    std::string cmd;
  };
  std::vector<Simple> simple;
  std::vector<std::unique_ptr<Target>> targets;
  CLI::App* move = nullptr;
  double move_to = 0.0;
  double move_velocity = 0.0;
  CLI::Option* velocity_option = nullptr;
  CLI::App* profile = nullptr;
  std::string profile_file;
  CLI::App* params = nullptr;
  bool params_yaml = false;
  CLI::App* trace_start = nullptr;
  CLI::App* trace_stop = nullptr;
  CLI::App* trace_trigger = nullptr;
  std::string trace_file;
  std::int64_t trace_decimate = 1;
  CLI::App* watch = nullptr;
  double watch_interval = 0.25;
  std::int64_t watch_count = 0;
  std::string chosen;  // the chosen command's name, for messages

  Target& target_of(CLI::App* app) {
    for (std::size_t i = 0; i < apps_.size(); ++i) {
      if (apps_[i] == app) return *targets[i];
    }
    throw std::logic_error("no target");
  }

  // A subcommand with --socket and --config; its help from the command table.
  CLI::App* add(CLI::App& parent, const std::string& name, std::string_view table_cmd,
                const std::string& extra_doc = "") {
    const ControlCommandSpec* spec = find_control_command(table_cmd);
    std::string doc = extra_doc.empty() && spec ? std::string(spec->doc) : extra_doc;
    CLI::App* app = parent.add_subcommand(name, "Daemon: " + doc);
    auto target = std::make_unique<Target>();
    app->add_option("--socket", target->socket,
                    std::string("The daemon's control socket (default: $STAGECTL_SOCKET, else "
                                "control.socket of --config, else ") +
                        default_socket() + ")");
    app->add_option("--config", target->config,
                    "Controller configuration (YAML) whose control.socket to use (only that "
                    "key is read)");
    targets.push_back(std::move(target));
    apps_.push_back(app);
    return app;
  }

  std::string arg_doc(std::string_view cmd, std::string_view arg) const {
    const ControlCommandSpec* spec = find_control_command(cmd);
    for (const auto& a : spec->args) {
      if (a.name == arg) return std::string(a.doc);
    }
    return {};
  }

 private:
  std::vector<CLI::App*> apps_;
};

std::shared_ptr<ClientCommands> register_client_commands(CLI::App& app) {
  auto c = std::make_shared<ClientCommands>();
  for (const char* name :
       {"status", "enable", "disable", "clear-fault", "stop", "reset-learning", "restore-learning",
        "freeze-learning", "resume-learning", "save", "config", "reload", "metrics"}) {
    c->simple.push_back({c->add(app, name, name), name});
  }
  c->move = c->add(app, "move", "move");
  c->move->add_option("--to", c->move_to, c->arg_doc("move", "to"))
      ->required()
      ->transform(cli_number());
  c->velocity_option =
      c->move->add_option("--velocity", c->move_velocity, c->arg_doc("move", "velocity"))
          ->transform(cli_number(0.0));
  c->profile = c->add(app, "profile", "profile");
  c->profile->add_option("FILE", c->profile_file, c->arg_doc("profile", "file"))->required();
  c->params = c->add(app, "params", "params");
  c->params->add_flag("--yaml", c->params_yaml, c->arg_doc("params", "yaml"));
  CLI::App* trace = app.add_subcommand("trace", "Daemon: start or stop a trace recording");
  trace->require_subcommand(1, 1);
  c->trace_start = c->add(*trace, "start", "trace", "start recording a trace into FILE");
  c->trace_start->add_option("FILE", c->trace_file, c->arg_doc("trace", "file"))->required();
  c->trace_start->add_option("--decimate", c->trace_decimate, c->arg_doc("trace", "decimate"))
      ->transform(cli_number(1.0, 1e9, true));
  c->trace_stop = c->add(*trace, "stop", "trace", "stop the trace recording");
  c->trace_trigger =
      c->add(*trace, "trigger", "trace",
             "capture trace.pre_trigger_s before and trace.post_trigger_s after now");
  c->watch = c->add(app, "watch", "status",
                    "a live one-line status view, refreshed until Ctrl-C (or --count)");
  c->watch->add_option("--interval", c->watch_interval, "Seconds between refreshes")
      ->transform(cli_number(0.05, 3600.0));
  c->watch->add_option("--count", c->watch_count, "Stop after N refreshes (0: until Ctrl-C)")
      ->transform(cli_number(0.0, 1e9, true));
  return c;
}

namespace {

int run_watch(ClientCommands& c, const std::string& socket) {
  std::signal(SIGINT, on_interrupt);
  std::signal(SIGTERM, on_interrupt);
  const bool tty = ::isatty(STDOUT_FILENO) != 0;
  std::size_t last_width = 0;
  for (std::int64_t n = 0; c.watch_count == 0 || n < c.watch_count; ++n) {
    if (g_interrupted.load()) break;
    const std::string line = watch_line(request(socket, "status", Json::object()));
    if (tty) {
      // Redraw in place, padding over a longer previous line.
      std::cout << '\r' << line
                << std::string(line.size() < last_width ? last_width - line.size() : 0, ' ')
                << std::flush;
      last_width = line.size();
    } else {
      std::cout << line << std::endl;
    }
    if (c.watch_count != 0 && n + 1 >= c.watch_count) break;
    const auto until = std::chrono::steady_clock::now() +
                       std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                           std::chrono::duration<double>(c.watch_interval));
    while (!g_interrupted.load() && std::chrono::steady_clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  if (tty) std::cout << std::endl;
  return 0;
}

int run_chosen(ClientCommands& c) {
  for (const auto& s : c.simple) {
    if (*s.app) {
      c.chosen = s.cmd;
      print_data(request(socket_of(c.target_of(s.app)), s.cmd, Json::object()));
      return 0;
    }
  }
  if (*c.move) {
    c.chosen = "move";
    Json args = {{"to", c.move_to}};
    if (c.velocity_option->count() > 0) args["velocity"] = c.move_velocity;
    print_data(request(socket_of(c.target_of(c.move)), "move", args));
    return 0;
  }
  if (*c.profile) {
    c.chosen = "profile";
    print_data(request(socket_of(c.target_of(c.profile)), "profile",
                       {{"file", absolute(c.profile_file)}}));
    return 0;
  }
  if (*c.params) {
    c.chosen = "params";
    Json args = Json::object();
    if (c.params_yaml) args["yaml"] = true;
    const Json data = request(socket_of(c.target_of(c.params)), "params", args);
    // --yaml: the snippet alone, ready to fold into the configuration (the rest is `params`).
    if (c.params_yaml && data.contains("yaml") && data.at("yaml").is_string()) {
      print_data(Json{{"yaml", data.at("yaml")}});
    } else {
      print_data(data);
    }
    return 0;
  }
  if (*c.trace_start) {
    c.chosen = "trace start";
    print_data(request(
        socket_of(c.target_of(c.trace_start)), "trace",
        {{"action", "start"}, {"file", absolute(c.trace_file)}, {"decimate", c.trace_decimate}}));
    return 0;
  }
  if (*c.trace_stop) {
    c.chosen = "trace stop";
    print_data(request(socket_of(c.target_of(c.trace_stop)), "trace", {{"action", "stop"}}));
    return 0;
  }
  if (*c.trace_trigger) {
    c.chosen = "trace trigger";
    print_data(request(socket_of(c.target_of(c.trace_trigger)), "trace", {{"action", "trigger"}}));
    return 0;
  }
  c.chosen = "watch";
  return run_watch(c, socket_of(c.target_of(c.watch)));
}

}  // namespace

std::optional<int> run_client_command(ClientCommands& c) {
  bool any = false;
  for (const auto& s : c.simple) any = any || *s.app;
  any = any || *c.move || *c.profile || *c.params || *c.trace_start || *c.trace_stop ||
        *c.trace_trigger || *c.watch;
  if (!any) return std::nullopt;
  try {
    return run_chosen(c);
  } catch (const CliUsageError& e) {
    spdlog::error("{}: {} (run 'stagectl {} --help' for the options)", c.chosen, e.what(),
                  c.chosen);
    return kExitBadInput;
  } catch (const NoDaemon& e) {
    spdlog::error("{}: {}", c.chosen, e.what());
    return kExitNoDaemon;
  } catch (const DaemonError& e) {
    spdlog::error("{}: the daemon answered: {}", c.chosen, e.what());
    return kExitDaemonError;
  } catch (const std::exception& e) {  // a --config whose control.socket cannot be read
    spdlog::error("{}: {}", c.chosen, e.what());
    return kExitBadInput;
  }
}

}  // namespace stagectl
