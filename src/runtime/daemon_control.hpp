#pragma once
// The daemon's control socket (JSON lines, docs/control.md) and the metrics text file.
// Thread contract: constructed at the end of Daemon's constructor (start-up: binds the socket,
// may throw, exit 2); begin() starts the socket thread and tick() writes metrics.textfile, both
// on the supervising thread (run()); end() stops the socket thread first, after every other
// thread stopped. The socket thread reaches the loop only through Daemon::command and the
// loop's publications (RtStats atomics, the lock-free histograms, the transport's and the
// classifier's relaxed counters): it never blocks the loop and never waits on a client.

#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "daemon_impl.hpp"
#include "stagectl/io/control_protocol.hpp"
#include "stagectl/os/control_socket.hpp"

namespace stagectl {

class DaemonControl {
 public:
  DaemonControl(Daemon& daemon, Daemon::Impl& impl);
  ~DaemonControl();
  DaemonControl(const DaemonControl&) = delete;
  DaemonControl& operator=(const DaemonControl&) = delete;

  void begin();                                          // before the loop starts
  void tick(std::chrono::steady_clock::time_point now);  // every supervisor poll
  void end(DaemonSummary& summary);                      // after the threads stopped

  // One request line → one reply line (the socket thread; any thread in tests). A command the
  // table marks audit is logged with the peer's uid and its outcome.
  std::string handle(std::string_view line, const ControlPeer& peer = {});
  // A validated request → its feature's handler (Daemon::Impl::handlers); a handler's exception
  // is an "internal error" outcome.
  ControlOutcome run(const ControlRequest& request);
  const std::string& socket_path() const { return socket_path_; }

 private:
  // The commands of the machine's state and views: the status view, enable, disable (a
  // controlled stop, then the drive disabled), clear-fault, and the Prometheus text of the
  // counters and histograms. status: its "servo" window merges the blocks from `since` (a
  // previous reply's servo.window.next_since) to now; without it, the last second
  // (docs/control.md).
  ControlOutcome status(std::optional<std::uint64_t> since) const;
  ControlOutcome enable();
  ControlOutcome disable();
  ControlOutcome clear_fault();
  std::string metrics_text() const;
  void write_textfile();
  static void audit(const ControlRequest& request, const ControlPeer& peer,
                    const ControlOutcome& outcome);

  Daemon& daemon_;
  Daemon::Impl& d_;
  std::string socket_path_;  // "" : no socket
  std::unique_ptr<ControlServer> server_;
  std::chrono::steady_clock::time_point next_textfile_{};
  bool textfile_failed_ = false;  // logged once until it works again
};

}  // namespace stagectl
