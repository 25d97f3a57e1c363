#include "client.hpp"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <initializer_list>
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

// A following error's scale: nm below 1 µm, µm below 1 mm, else mm; one per line, so that the
// columns of a window compare at a glance.
struct LengthUnit {
  const char* name;
  double per_meter;
  const char* format;
};
LengthUnit error_unit(double largest_m) {
  if (!(largest_m < 1e-6)) {
    return largest_m < 1e-3 ? LengthUnit{"um", 1e6, "%.3f"} : LengthUnit{"mm", 1e3, "%.4f"};
  }
  return {"nm", 1e9, "%.1f"};
}

// A value of a reply that may be null (no closed cycle yet, an infinite peak): "-" then.
std::string fmt_scaled(const Json& v, double scale, const char* format, const char* unit) {
  if (!v.is_number()) return "-";
  char buf[48];
  std::snprintf(buf, sizeof buf, format, v.get<double>() * scale);
  return std::string(buf) + unit;
}

double abs_or_zero(const Json& v) {
  return v.is_number() ? std::abs(v.get<double>()) : 0.0;
}

// The servo part of a status reply, scaled for a person: position and set-point in mm; the
// following error in nm, µm or mm; the force in N; last value, then peak and RMS of the window.
struct ServoText {
  std::string setpoint, position, error, error_peak, error_rms, force, force_peak, force_rms;
  bool window_empty = true;
};
ServoText servo_text(const Json& status) {
  ServoText t;
  const Json servo = status.value("servo", Json::object());
  const Json window = servo.value("window", Json::object());
  t.window_empty = window.value("cycles", 0) == 0;
  t.setpoint = fmt_scaled(servo.value("setpoint_m", Json()), 1e3, "%.6f", "mm");
  t.position = fmt_scaled(servo.value("position_m", Json()), 1e3, "%.6f", "mm");
  const Json peak = window.value("error_peak_m", Json());
  const LengthUnit u =
      error_unit(std::max(abs_or_zero(servo.value("error_m", Json())), abs_or_zero(peak)));
  t.error = fmt_scaled(servo.value("error_m", Json()), u.per_meter, u.format, u.name);
  const auto windowed = [&](const char* key, double scale, const char* format, const char* unit) {
    return t.window_empty ? std::string("-")
                          : fmt_scaled(window.value(key, Json()), scale, format, unit);
  };
  t.error_peak = windowed("error_peak_m", u.per_meter, u.format, u.name);
  t.error_rms = windowed("error_rms_m", u.per_meter, u.format, u.name);
  t.force = fmt_scaled(servo.value("force_n", Json()), 1.0, "%.3f", "N");
  t.force_peak = windowed("force_peak_n", 1.0, "%.3f", "N");
  t.force_rms = windowed("force_rms_n", 1.0, "%.3f", "N");
  return t;
}

// The one-line view of a status reply: the servo over the window since the previous line
// (its peak and RMS), then the loop's health.
std::string watch_line(const Json& s) {
  auto num = [](const Json& j, const char* a, const char* b) -> Json {
    if (!j.contains(a) || !j.at(a).contains(b)) return Json();
    return j.at(a).at(b);
  };
  std::string line = "state=" + s.value("state", std::string("?"));
  line += " cycle=" + s.value("cycle", Json(-1)).dump();
  const ServoText t = servo_text(s);
  line += " sp=" + t.setpoint + " pos=" + t.position;
  line += " err=" + t.error + " err_pk=" + t.error_peak + " err_rms=" + t.error_rms;
  line += " F=" + t.force + " F_pk=" + t.force_peak + " F_rms=" + t.force_rms;
  const Json fault = s.value("fault", Json());
  line += " fault=" + (fault.is_string() ? fault.get<std::string>() : std::string("-"));
  line += " trips=" + num(s, "safety", "trips").dump();
  const Json wake = num(s, "histograms", "wake_latency_ns");
  if (wake.is_object()) line += " wake_p99=" + fmt_seconds(wake.value("p99", 0.0));
  line += " over=" + num(s, "loop", "overruns").dump();
  line += " missed=" + num(s, "loop", "missed_cycles").dump();
  if (s.contains("can")) line += " link=" + s.at("can").value("link_state", std::string("?"));
  if (s.contains("clock_sync")) {
    line += " pll=" + s.at("clock_sync").value("state", std::string("?"));
  }
  return line;
}

// `stagectl status` on a terminal: a dozen lines for a person (--json: the whole reply).
std::string status_text(const Json& s) {
  auto at = [](const Json& j, std::initializer_list<const char*> path) -> Json {
    const Json* p = &j;
    for (const char* key : path) {
      if (!p->is_object() || !p->contains(key)) return Json();
      p = &p->at(key);
    }
    return *p;
  };
  auto text = [&](const Json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); };
  char buf[256];
  std::string out;
  // Labels padded to 10 columns by characters, not bytes (θ is two bytes of UTF-8).
  auto row = [&](std::string_view label, const std::string& value) {
    std::size_t width = 0;
    for (const char ch : label) width += (static_cast<unsigned char>(ch) & 0xC0U) != 0x80U;
    out += std::string(label) + std::string(width < 10 ? 11 - width : 1, ' ') + value + '\n';
  };
  row("state", text(at(s, {"state"})) + " (motion " + text(at(s, {"motion", "state"})) +
                   "), cycle " + text(at(s, {"cycle"})));
  const Json fault = at(s, {"fault"});
  row("fault", (fault.is_string() ? fault.get<std::string>() + " at cycle " +
                                        text(at(s, {"safety", "trip_cycle"})) + " (value " +
                                        text(at(s, {"safety", "trip_value"})) + " " +
                                        text(at(s, {"safety", "trip_value_unit"})) + ")"
                                  : std::string("none")) +
                   ", " + text(at(s, {"safety", "trips"})) + " trips since the start");
  const ServoText t = servo_text(s);
  const std::string window = fmt_scaled(at(s, {"servo", "window", "seconds"}), 1.0, "%.2f", " s");
  row("set-point", t.setpoint);
  row("position", t.position + " (measured: " +
                      fmt_scaled(at(s, {"motion", "measured_position_m"}), 1e3, "%.6f", "mm") +
                      ")");
  row("error", t.error + "   last " + window + ": rms " + t.error_rms + ", peak " + t.error_peak);
  row("force", t.force + "   last " + window + ": rms " + t.force_rms + ", peak " + t.force_peak);
  std::string theta;
  const Json applied = at(s, {"theta", "applied"});
  if (applied.is_object()) {
    for (const auto& [name, value] : applied.items()) {
      std::snprintf(buf, sizeof buf, "%s%s=%.6g", theta.empty() ? "" : " ", name.c_str(),
                    value.is_number() ? value.get<double>() : 0.0);
      theta += buf;
    }
  }
  row("θ applied", theta);
  const bool learning = at(s, {"theta", "learning"}) == true;
  const bool diverged = at(s, {"theta", "learning_diverged"}) == true;
  row("learning", std::string(diverged   ? "diverged (θ held)"
                              : learning ? "on"
                                         : "off") +
                      ", " + text(at(s, {"theta", "publications"})) + " publications, " +
                      text(at(s, {"theta", "ring_overflows"})) + " ring overflows");
  const Json wake = at(s, {"histograms", "wake_latency_ns"});
  row("loop", "wake p99 " + fmt_seconds(wake.value("p99", 0.0)) + " max " +
                  fmt_seconds(wake.value("max", 0.0)) + ", overruns " +
                  text(at(s, {"loop", "overruns"})) + ", missed " +
                  text(at(s, {"loop", "missed_cycles"})) + ", lost samples " +
                  text(at(s, {"loop", "lost_samples"})));
  row("link", text(at(s, {"can", "interface"})) + " " + text(at(s, {"can", "link_state"})) +
                  ", tx errors " + text(at(s, {"can", "transport", "tx_errors"})) + ", rx errors " +
                  text(at(s, {"can", "transport", "rx_errors"})));
  const std::string mode = text(at(s, {"clock_sync", "mode"}));
  const Json phase = at(s, {"clock_sync", "phase_error_ns"});
  row("pll", mode == "pll"
                 ? text(at(s, {"clock_sync", "state"})) + ", phase error " +
                       fmt_seconds(abs_or_zero(phase)) + ", period " +
                       fmt_scaled(at(s, {"clock_sync", "period_ppm"}), 1.0, "%+.2f", " ppm")
                 : "off (" + mode + " clock)");
  return out;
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
  CLI::App* status = nullptr;  // one of `simple`, answered by run_status
  bool status_json = false;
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
  for (const auto& s : c->simple) {
    if (s.cmd == "status") c->status = s.app;
  }
  c->status->add_flag("--json", c->status_json,
                      "The whole reply as JSON (the default when stdout is not a terminal)");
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

// On a terminal (and without --json) the short form, else the reply as JSON, as scripts read it.
int run_status(ClientCommands& c) {
  const Json data = request(socket_of(c.target_of(c.status)), "status", Json::object());
  if (c.status_json || ::isatty(STDOUT_FILENO) == 0) {
    print_data(data);
  } else {
    std::cout << status_text(data) << std::flush;
  }
  return 0;
}

int run_watch(ClientCommands& c, const std::string& socket) {
  std::signal(SIGINT, on_interrupt);
  std::signal(SIGTERM, on_interrupt);
  // Each line's window starts where the previous reply's ended (its servo.window.next_since):
  // peak and RMS since the previous line, whoever else asks the daemon meanwhile.
  Json since;
  for (std::int64_t n = 0; c.watch_count == 0 || n < c.watch_count; ++n) {
    if (g_interrupted.load()) break;
    const Json args = since.is_number() ? Json{{"since", since}} : Json::object();
    const Json reply = request(socket, "status", args);
    if (reply.contains("servo") && reply.at("servo").contains("window")) {
      since = reply.at("servo").at("window").value("next_since", Json());
    }
    const std::string line = watch_line(reply);
    // One line per refresh, on a terminal too: each line's peak and RMS are since the one
    // above it, which stays in view (and a line wider than the terminal could not be redrawn
    // in place).
    std::cout << line << std::endl;
    if (c.watch_count != 0 && n + 1 >= c.watch_count) break;
    const auto until = std::chrono::steady_clock::now() +
                       std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                           std::chrono::duration<double>(c.watch_interval));
    while (!g_interrupted.load() && std::chrono::steady_clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  return 0;
}

int run_chosen(ClientCommands& c) {
  if (*c.status) {
    c.chosen = "status";
    return run_status(c);
  }
  for (const auto& s : c.simple) {
    if (*s.app) {
      c.chosen = s.cmd;
      const Json data = request(socket_of(c.target_of(s.app)), s.cmd, Json::object());
      // config: the YAML alone, a file that loads back (its comments carry the reload notes).
      const bool yaml_only = s.cmd == "config" && data.contains("yaml");
      print_data(yaml_only ? Json{{"yaml", data.at("yaml")}} : data);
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
