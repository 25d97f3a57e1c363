#pragma once
// A line-oriented Unix stream socket server and its client (the daemon's control socket,
// docs/control.md). The server knows lines, not JSON: the handler turns a request line into a
// reply line, and the refusal texts are given in the options.
//
// Server thread contract: start() runs on the caller (binds, may throw) and starts one thread,
// "stagectl-ctl", which serves every client with poll(2) on non-blocking sockets; the handler
// runs on that thread, one request at a time. Nothing waits on a client: a slow reader fills
// its own output buffer (bounded), a hung client is dropped after idle_timeout, a vanished one
// costs a failed send (MSG_NOSIGNAL: no SIGPIPE). stop() (or the destructor) wakes the thread,
// closes every connection and removes the socket file. From_non_rt only.

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace stagectl {

class ControlSocketError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ControlServerOptions {
  std::string path;
  std::string group;  // chown the socket to this group (empty: the process's); must exist
  unsigned mode = 0660;
  std::size_t max_line_bytes = 64 * 1024;          // a longer request: refused, then closed
  std::size_t max_output_bytes = 4 * 1024 * 1024;  // replies not yet read: above, dropped
  int max_clients = 128;
  std::chrono::milliseconds idle_timeout{10'000};  // no byte in or out for this long: dropped
  // The reply line to a request over max_line_bytes, and to a client beyond max_clients
  // (sent, then the connection is closed); and to a request whose handler threw (it must not).
  std::string overlong_reply = "request line too long";
  std::string busy_reply = "too many clients";
  std::string failed_reply = "the request failed";
};

struct ControlServerStats {
  std::uint64_t accepted = 0;
  std::uint64_t refused_busy = 0;
  std::uint64_t requests = 0;
  std::uint64_t overlong = 0;
  std::uint64_t timed_out = 0;
  std::uint64_t send_failures = 0;  // peers gone mid-reply (EPIPE, ECONNRESET)
  std::uint64_t output_overflows = 0;
};

// Who is at the other end of a connection, as the kernel tells it (SO_PEERCRED at accept: the
// credentials of the process that connected, which a client cannot forge). Unset when the
// kernel did not say.
struct ControlPeer {
  std::optional<std::uint32_t> uid;
  std::optional<std::uint32_t> gid;
  std::optional<std::int64_t> pid;
};

class ControlServer {
 public:
  using Handler = std::function<std::string(std::string_view line, const ControlPeer& peer)>;
  // Binds and listens: creates the socket's directory when it is missing (one level, 0755, as
  // systemd's RuntimeDirectory), replaces a stale socket file (one nobody accepts on), refuses
  // a path another server answers on or that is not a socket, sets mode and group. Throws
  // ControlSocketError naming the path, the failed call and the fix.
  ControlServer(ControlServerOptions options, Handler handler);
  ~ControlServer();
  ControlServer(const ControlServer&) = delete;
  ControlServer& operator=(const ControlServer&) = delete;

  void start();  // the serving thread (with the process's stop signals blocked)
  void stop();   // idempotent
  const std::string& path() const;
  ControlServerStats stats() const;  // any thread
  int clients() const;               // connected now; any thread

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class ControlConnectError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The client: connects to `path`, sends `line` and a newline, reads one reply line (without
// its newline). Throws ControlConnectError when nothing listens there (naming the path),
// ControlSocketError on a timeout or a connection closed before the reply.
std::string control_request(const std::string& path, std::string_view line,
                            std::chrono::milliseconds timeout = std::chrono::milliseconds(5000));

}  // namespace stagectl
