#include "stagectl/os/control_socket.hpp"

#include <fcntl.h>
#include <grp.h>
#include <poll.h>
#include <pthread.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <mutex>
#include <thread>
#include <vector>

#include "stagectl/os/signals.hpp"

namespace stagectl {

namespace {

using Clock = std::chrono::steady_clock;

std::string errno_text(int error) {
  return std::strerror(error);
}

sockaddr_un socket_address(const std::string& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof(addr.sun_path)) {
    throw ControlSocketError("control socket path '" + path + "': must be 1 to " +
                             std::to_string(sizeof(addr.sun_path) - 1) + " bytes long");
  }
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  return addr;
}

std::string parent_dir(const std::string& path) {
  const auto slash = path.rfind('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

// True when a server accepts on `path` now (a live socket, not a stale file).
bool someone_listens(const sockaddr_un& addr) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (fd < 0) return false;
  const int rc = ::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr));
  const int error = errno;
  ::close(fd);
  // EAGAIN: a listener whose backlog is full is still a listener.
  return rc == 0 || error == EAGAIN;
}

gid_t group_id(const std::string& group) {
  std::vector<char> buffer(16 * 1024);
  struct group entry {};
  struct group* found = nullptr;
  const int rc = ::getgrnam_r(group.c_str(), &entry, buffer.data(), buffer.size(), &found);
  if (rc != 0 || found == nullptr) {
    throw ControlSocketError("control socket group '" + group + "': no such group" +
                             (rc != 0 ? " (" + errno_text(rc) + ")" : std::string()));
  }
  return found->gr_gid;
}

// The connecting process's credentials (Linux SO_PEERCRED); unset where the kernel refuses.
ControlPeer peer_of(int fd) {
  ControlPeer peer;
  struct ucred cred {};
  socklen_t length = sizeof cred;
  if (::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &length) == 0 && length == sizeof cred) {
    peer.uid = static_cast<std::uint32_t>(cred.uid);
    peer.gid = static_cast<std::uint32_t>(cred.gid);
    peer.pid = static_cast<std::int64_t>(cred.pid);
  }
  return peer;
}

struct Client {
  int fd = -1;
  ControlPeer peer;
  std::string in;
  std::string out;
  std::size_t out_offset = 0;
  Clock::time_point last_activity;
  bool closing = false;  // close once `out` is sent (EOF seen, or a refused line)
};

}  // namespace

struct ControlServer::Impl {
  ControlServerOptions options;
  Handler handler;
  int listen_fd = -1;
  int wake_fd = -1;
  ino_t inode = 0;
  dev_t device = 0;
  std::thread thread;
  std::atomic<bool> stopping{false};
  std::vector<Client> clients;
  std::atomic<int> client_count{0};
  mutable std::mutex stats_mutex;  // the serving thread writes, any thread reads; never the loop
  ControlServerStats stats;

  void count(std::uint64_t ControlServerStats::*field) {
    const std::lock_guard<std::mutex> lock(stats_mutex);
    ++(stats.*field);
  }

  void bind_socket() {
    const sockaddr_un addr = socket_address(options.path);
    const std::string dir = parent_dir(options.path);
    struct stat st {};
    if (::stat(dir.c_str(), &st) != 0) {
      if (errno != ENOENT || ::mkdir(dir.c_str(), 0755) != 0) {
        throw ControlSocketError("control socket directory '" + dir +
                                 "': cannot create it: " + errno_text(errno));
      }
    }
    if (::lstat(options.path.c_str(), &st) == 0) {
      if (!S_ISSOCK(st.st_mode)) {
        throw ControlSocketError(
            "control socket '" + options.path +
            "': exists and is not a socket (remove it or choose another path)");
      }
      if (someone_listens(addr)) {
        throw ControlSocketError("control socket '" + options.path +
                                 "': another server answers on it (is a stagectld already "
                                 "running with this socket?)");
      }
      ::unlink(options.path.c_str());  // stale: left by a process that died
    }
    listen_fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (listen_fd < 0) throw ControlSocketError("socket(AF_UNIX): " + errno_text(errno));
    if (::bind(listen_fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)) != 0) {
      const int error = errno;
      close_all();
      throw ControlSocketError("control socket '" + options.path +
                               "': bind failed: " + errno_text(error));
    }
    if (::stat(options.path.c_str(), &st) == 0) {
      inode = st.st_ino;
      device = st.st_dev;
    }
    // Before listen: nobody can connect before the mode and group are right (the default
    // umask leaves a socket without group or other write permission, which connect needs).
    if (::chmod(options.path.c_str(), static_cast<mode_t>(options.mode)) != 0) {
      const int error = errno;
      remove_socket();
      throw ControlSocketError("control socket '" + options.path +
                               "': chmod failed: " + errno_text(error));
    }
    if (!options.group.empty()) {
      gid_t gid = 0;
      try {
        gid = group_id(options.group);
      } catch (...) {
        remove_socket();
        throw;
      }
      if (::chown(options.path.c_str(), static_cast<uid_t>(-1), gid) != 0) {
        const int error = errno;
        remove_socket();
        throw ControlSocketError("control socket '" + options.path + "': chown to group '" +
                                 options.group + "' failed: " + errno_text(error));
      }
    }
    if (::listen(listen_fd, 128) != 0) {
      const int error = errno;
      remove_socket();
      throw ControlSocketError("control socket '" + options.path +
                               "': listen failed: " + errno_text(error));
    }
    wake_fd = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (wake_fd < 0) {
      const int error = errno;
      remove_socket();
      throw ControlSocketError("eventfd: " + errno_text(error));
    }
  }

  // Removes the socket file if it is still the one this server bound (a successor may have
  // replaced it).
  void remove_socket() {
    struct stat st {};
    if (inode != 0 && ::lstat(options.path.c_str(), &st) == 0 && st.st_ino == inode &&
        st.st_dev == device) {
      ::unlink(options.path.c_str());
    }
    inode = 0;
    close_all();
  }

  void close_all() {
    for (Client& c : clients) ::close(c.fd);
    clients.clear();
    client_count.store(0, std::memory_order_relaxed);
    if (listen_fd >= 0) ::close(listen_fd);
    if (wake_fd >= 0) ::close(wake_fd);
    listen_fd = wake_fd = -1;
  }

  void accept_clients(Clock::time_point now) {
    for (;;) {
      const int fd = ::accept4(listen_fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) return;  // EAGAIN, or a transient error (EMFILE: the next poll retries)
      if (static_cast<int>(clients.size()) >= options.max_clients) {
        // Counted first: the client may read the reply and the close, then the statistics.
        count(&ControlServerStats::refused_busy);
        // Best effort, never waits: a fresh socket's buffer takes one short line.
        const std::string line = options.busy_reply + "\n";
        (void)::send(fd, line.data(), line.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
        ::close(fd);
        continue;
      }
      Client c;
      c.fd = fd;
      c.peer = peer_of(fd);
      c.last_activity = now;
      clients.push_back(std::move(c));
      client_count.store(static_cast<int>(clients.size()), std::memory_order_relaxed);
      count(&ControlServerStats::accepted);
    }
  }

  void answer(Client& c, std::string_view line) {
    count(&ControlServerStats::requests);
    std::string reply;
    try {
      reply = handler(line, c.peer);
    } catch (const std::exception&) {
      reply = options.failed_reply;  // the handler must not throw; a reply nonetheless
    }
    c.out += reply;
    c.out += '\n';
  }

  // False: drop the client now.
  bool read_client(Client& c, Clock::time_point now) {
    char buffer[16 * 1024];
    for (;;) {
      const ssize_t n = ::recv(c.fd, buffer, sizeof buffer, 0);
      if (n > 0) {
        c.last_activity = now;
        c.in.append(buffer, static_cast<std::size_t>(n));
        if (!take_lines(c)) return true;  // refused: stop reading, send the refusal
        continue;
      }
      if (n == 0) {
        // The peer finished sending: a last line without its newline is still a request.
        if (!c.in.empty()) {
          std::string last = std::move(c.in);
          c.in.clear();
          answer(c, last);
        }
        c.closing = true;
        return true;
      }
      if (errno == EAGAIN || errno == EWOULDBLOCK) return true;
      if (errno == EINTR) continue;
      // ECONNRESET and the like: gone, perhaps with a reply half sent.
      if (c.out_offset < c.out.size()) count(&ControlServerStats::send_failures);
      return false;
    }
  }

  // Answers every complete line; false once the client is refused (an over-long line).
  bool take_lines(Client& c) {
    std::size_t start = 0;
    for (;;) {
      const std::size_t nl = c.in.find('\n', start);
      if (nl == std::string::npos) break;
      std::string_view line(c.in.data() + start, nl - start);
      if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
      if (line.size() > options.max_line_bytes) return refuse_overlong(c);
      if (!line.empty()) answer(c, line);
      start = nl + 1;
    }
    c.in.erase(0, start);
    if (c.in.size() > options.max_line_bytes) return refuse_overlong(c);
    return true;
  }

  bool refuse_overlong(Client& c) {
    count(&ControlServerStats::overlong);
    c.in.clear();
    c.out += options.overlong_reply;
    c.out += '\n';
    c.closing = true;
    return false;
  }

  // False: drop the client (gone, or too far behind).
  bool write_client(Client& c, Clock::time_point now) {
    while (c.out_offset < c.out.size()) {
      const ssize_t n = ::send(c.fd, c.out.data() + c.out_offset, c.out.size() - c.out_offset,
                               MSG_NOSIGNAL | MSG_DONTWAIT);
      if (n > 0) {
        c.out_offset += static_cast<std::size_t>(n);
        c.last_activity = now;
        continue;
      }
      if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
      if (n < 0 && errno == EINTR) continue;
      count(&ControlServerStats::send_failures);
      return false;
    }
    if (c.out_offset == c.out.size()) {
      c.out.clear();
      c.out_offset = 0;
    } else if (c.out_offset > 64 * 1024) {
      c.out.erase(0, c.out_offset);
      c.out_offset = 0;
    }
    if (c.out.size() - c.out_offset > options.max_output_bytes) {
      count(&ControlServerStats::output_overflows);
      return false;
    }
    return true;
  }

  void serve() {
    std::vector<pollfd> fds;
    while (!stopping.load(std::memory_order_acquire)) {
      auto now = Clock::now();
      // Wake at the earliest idle deadline (a hung client), at most once a second.
      auto wait = std::chrono::milliseconds(1000);
      for (const Client& c : clients) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
            c.last_activity + options.idle_timeout - now);
        wait = std::clamp(left + std::chrono::milliseconds(1), std::chrono::milliseconds(0), wait);
      }
      fds.clear();
      fds.push_back({wake_fd, POLLIN, 0});
      fds.push_back({listen_fd, POLLIN, 0});
      for (const Client& c : clients) {
        short events = c.closing ? 0 : POLLIN;
        if (c.out_offset < c.out.size()) events |= POLLOUT;
        fds.push_back({c.fd, events, 0});
      }
      const int rc = ::poll(fds.data(), fds.size(), static_cast<int>(wait.count()));
      if (rc < 0 && errno != EINTR) break;
      now = Clock::now();
      if (stopping.load(std::memory_order_acquire)) break;
      // Clients first (their indices match fds), then new ones.
      std::vector<Client> kept;
      kept.reserve(clients.size());
      for (std::size_t i = 0; i < clients.size(); ++i) {
        Client& c = clients[i];
        const short revents = fds[i + 2].revents;
        bool keep = true;
        if (revents & (POLLIN | POLLHUP | POLLERR)) keep = read_client(c, now);
        if (keep && c.out_offset < c.out.size()) keep = write_client(c, now);
        if (keep && c.closing && c.out_offset >= c.out.size()) keep = false;
        if (keep && now - c.last_activity > options.idle_timeout) {
          count(&ControlServerStats::timed_out);
          keep = false;
        }
        if (keep) {
          kept.push_back(std::move(c));
        } else {
          ::close(c.fd);
        }
      }
      clients = std::move(kept);
      client_count.store(static_cast<int>(clients.size()), std::memory_order_relaxed);
      if (fds[1].revents & POLLIN) accept_clients(now);
    }
  }
};

ControlServer::ControlServer(ControlServerOptions options, Handler handler)
    : impl_(std::make_unique<Impl>()) {
  impl_->options = std::move(options);
  impl_->handler = std::move(handler);
  impl_->bind_socket();
}

ControlServer::~ControlServer() {
  stop();
}

void ControlServer::start() {
  if (impl_->thread.joinable() || impl_->listen_fd < 0) return;
  SignalBlock block;  // SIGTERM and friends stay with the supervising thread
  impl_->thread = std::thread([this] {
    pthread_setname_np(pthread_self(), "stagectl-ctl");
    impl_->serve();
  });
}

void ControlServer::stop() {
  if (!impl_) return;
  impl_->stopping.store(true, std::memory_order_release);
  if (impl_->wake_fd >= 0) {
    const std::uint64_t one = 1;
    (void)!::write(impl_->wake_fd, &one, sizeof one);
  }
  if (impl_->thread.joinable()) impl_->thread.join();
  impl_->remove_socket();
}

const std::string& ControlServer::path() const {
  return impl_->options.path;
}

ControlServerStats ControlServer::stats() const {
  const std::lock_guard<std::mutex> lock(impl_->stats_mutex);
  return impl_->stats;
}

int ControlServer::clients() const {
  return impl_->client_count.load(std::memory_order_relaxed);
}

std::string control_request(const std::string& path, std::string_view line,
                            std::chrono::milliseconds timeout) {
  sockaddr_un addr{};
  try {
    addr = socket_address(path);
  } catch (const ControlSocketError& e) {
    throw ControlConnectError(e.what());
  }
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (fd < 0) throw ControlSocketError("socket(AF_UNIX): " + errno_text(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  if (::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)) != 0) {
    throw ControlConnectError("cannot connect to the control socket '" + path +
                              "': " + errno_text(errno));
  }
  const auto deadline = Clock::now() + timeout;
  auto wait_for = [&](short events) {
    for (;;) {
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
      if (left.count() <= 0) {
        throw ControlSocketError("control socket '" + path + "': no reply within " +
                                 std::to_string(timeout.count()) + " ms");
      }
      pollfd p{fd, events, 0};
      const int rc = ::poll(&p, 1, static_cast<int>(left.count()));
      if (rc > 0) return;
      if (rc < 0 && errno != EINTR) {
        throw ControlSocketError("poll on '" + path + "': " + errno_text(errno));
      }
    }
  };
  std::string out(line);
  out += '\n';
  std::size_t sent = 0;
  while (sent < out.size()) {
    const ssize_t n = ::send(fd, out.data() + sent, out.size() - sent, MSG_NOSIGNAL);
    if (n > 0) {
      sent += static_cast<std::size_t>(n);
    } else if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      wait_for(POLLOUT);
    } else if (n < 0 && errno == EINTR) {
      continue;
    } else {
      throw ControlSocketError("control socket '" + path + "': send failed: " + errno_text(errno));
    }
  }
  std::string in;
  char buffer[16 * 1024];
  for (;;) {
    const auto nl = in.find('\n');
    if (nl != std::string::npos) return in.substr(0, nl);
    const ssize_t n = ::recv(fd, buffer, sizeof buffer, 0);
    if (n > 0) {
      in.append(buffer, static_cast<std::size_t>(n));
    } else if (n == 0) {
      if (!in.empty()) return in;
      throw ControlSocketError("control socket '" + path + "': closed before a reply");
    } else if (errno == EAGAIN || errno == EWOULDBLOCK) {
      wait_for(POLLIN);
    } else if (errno != EINTR) {
      throw ControlSocketError("control socket '" + path + "': recv failed: " + errno_text(errno));
    }
  }
}

}  // namespace stagectl
