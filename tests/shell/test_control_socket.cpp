// The control socket server against a fake handler (the protocol's validator answering with
// the command's name): bad input gets its error reply, an over-long line is refused and the
// connection closed, a hung client is dropped after the idle timeout while others are served,
// 100 clients at once are all answered, a client that vanishes mid-reply costs the server
// nothing (no SIGPIPE: this process would die), a client beyond max_clients is told so. And
// the socket file's life: mode 0660, group, stale file replaced, live one refused, removed at
// stop; the client's connect error and timeout.

#include <grp.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/io/control_protocol.hpp"
#include "stagectl/os/control_socket.hpp"

namespace stagectl {
namespace {

using Json = nlohmann::json;
using namespace std::chrono_literals;

struct TempDir {
  std::string path;
  TempDir() {
    char tmpl[] = "/tmp/stagectl-ctl-XXXXXX";
    path = ::mkdtemp(tmpl);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
};

// The fake daemon: validates like the daemon, answers {"cmd": name}, for "status" with the
// peer's credentials as the server handed them over; the big reply comes from "metrics".
std::string fake_handler(std::string_view line, const ControlPeer& peer) {
  const ControlParseResult r = parse_control_request(line);
  if (!r.request) return format_control_error(r.id, r.error);
  if (r.request->cmd == "metrics") {
    return format_control_ok(r.id, {{"text", std::string(2 * 1024 * 1024, 'm')}});
  }
  nlohmann::ordered_json data = {{"cmd", r.request->cmd}};
  if (r.request->cmd == "status") {
    data["uid"] = peer.uid ? nlohmann::ordered_json(*peer.uid) : nlohmann::ordered_json();
    data["pid"] = peer.pid ? nlohmann::ordered_json(*peer.pid) : nlohmann::ordered_json();
  }
  return format_control_ok(r.id, data);
}

ControlServerOptions options_for(const std::string& path) {
  ControlServerOptions o;
  o.path = path;
  o.idle_timeout = 300ms;
  o.overlong_reply = format_control_error(nullptr, "request line too long");
  o.busy_reply = format_control_error(nullptr, "too many clients");
  return o;
}

int raw_connect(const std::string& path) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", path.c_str());
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

void send_all(int fd, const std::string& data) {
  std::size_t sent = 0;
  while (sent < data.size()) {
    const ssize_t n = ::send(fd, data.data() + sent, data.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) return;
    sent += static_cast<std::size_t>(n);
  }
}

// Reads up to a newline (or EOF, or the timeout): the line, and whether EOF followed.
std::string read_line(int fd, std::chrono::milliseconds timeout = 2000ms) {
  std::string in;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  char c;
  while (std::chrono::steady_clock::now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 50) <= 0) continue;
    const ssize_t n = ::recv(fd, &c, 1, 0);
    if (n <= 0) break;
    if (c == '\n') return in;
    in += c;
  }
  return in;
}

// True when the peer closed the connection within the timeout.
bool sees_eof(int fd, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  char buffer[4096];
  while (std::chrono::steady_clock::now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 20) <= 0) continue;
    const ssize_t n = ::recv(fd, buffer, sizeof buffer, 0);
    if (n == 0) return true;
    if (n < 0 && errno == ECONNRESET) return true;
  }
  return false;
}

Json ask(const std::string& path, const std::string& line) {
  return Json::parse(control_request(path, line, 2000ms));
}

class ControlSocket : public ::testing::Test {
 protected:
  void SetUp() override {
    // The default disposition: a SIGPIPE would end this test program.
    std::signal(SIGPIPE, SIG_DFL);
    path = dir.path + "/control.sock";
    server = std::make_unique<ControlServer>(options_for(path), fake_handler);
    server->start();
  }
  TempDir dir;
  std::string path;
  std::unique_ptr<ControlServer> server;
};

TEST_F(ControlSocket, AnswersRequestsAndBadInputWithAnError) {
  Json r = ask(path, R"({"id": 1, "cmd": "status"})");
  EXPECT_EQ(r.at("id"), 1);
  EXPECT_EQ(r.at("ok"), true);
  EXPECT_EQ(r.at("data").at("cmd"), "status");
  r = ask(path, R"({"id": 2, "cmd": "status")");
  EXPECT_EQ(r.at("ok"), false);
  EXPECT_NE(r.at("error").get<std::string>().find("malformed JSON"), std::string::npos);
  r = ask(path, R"({"id": 3, "cmd": "launch"})");
  EXPECT_EQ(r.at("id"), 3);
  EXPECT_NE(r.at("error").get<std::string>().find("unknown command 'launch'"), std::string::npos);
  r = ask(path, R"({"id": 4, "cmd": "move", "args": {"to": "far"}})");
  EXPECT_NE(r.at("error").get<std::string>().find("args.to: must be number"), std::string::npos);
}

// The handler learns who connected from the kernel (SO_PEERCRED): this process.
TEST_F(ControlSocket, TheHandlerSeesThePeersUidAndPid) {
  const Json r = ask(path, R"({"id": 1, "cmd": "status"})");
  ASSERT_EQ(r.at("ok"), true);
  EXPECT_EQ(r.at("data").at("uid"), static_cast<std::uint32_t>(::getuid()));
  EXPECT_EQ(r.at("data").at("pid"), static_cast<std::int64_t>(::getpid()));
}

TEST_F(ControlSocket, SeveralRequestsOnOneConnectionInOrder) {
  const int fd = raw_connect(path);
  ASSERT_GE(fd, 0);
  send_all(fd, "{\"id\": 1, \"cmd\": \"enable\"}\r\n\n{\"id\": 2, \"cmd\": \"disable\"}\n");
  EXPECT_EQ(Json::parse(read_line(fd)).at("data").at("cmd"), "enable");
  EXPECT_EQ(Json::parse(read_line(fd)).at("data").at("cmd"), "disable");
  // The last request without its newline, then the write side closed: still answered.
  send_all(fd, R"({"id": 3, "cmd": "save"})");
  ::shutdown(fd, SHUT_WR);
  EXPECT_EQ(Json::parse(read_line(fd)).at("id"), 3);
  EXPECT_TRUE(sees_eof(fd, 1000ms));
  ::close(fd);
}

TEST_F(ControlSocket, AnOverlongLineIsRefusedAndTheConnectionClosed) {
  const int fd = raw_connect(path);
  ASSERT_GE(fd, 0);
  // No newline at all: the server must not buffer it without bound.
  std::thread writer([&] { send_all(fd, std::string(kControlMaxLineBytes + 1000, 'x')); });
  const Json r = Json::parse(read_line(fd));
  writer.join();
  EXPECT_EQ(r.at("ok"), false);
  EXPECT_NE(r.at("error").get<std::string>().find("too long"), std::string::npos);
  EXPECT_TRUE(sees_eof(fd, 1000ms));
  ::close(fd);
  EXPECT_EQ(server->stats().overlong, 1u);
  // And the server serves on.
  EXPECT_EQ(ask(path, R"({"cmd": "status"})").at("ok"), true);
}

TEST_F(ControlSocket, AHungClientIsDroppedAfterTheTimeoutWhileOthersAreServed) {
  const auto connected = std::chrono::steady_clock::now();
  const int silent = raw_connect(path);
  const int partial = raw_connect(path);  // half a request, then nothing
  ASSERT_GE(silent, 0);
  ASSERT_GE(partial, 0);
  send_all(partial, R"({"id": 1, "cmd": "sta)");
  // Meanwhile: others are answered at once.
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 20; ++i) EXPECT_EQ(ask(path, R"({"cmd": "status"})").at("ok"), true);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 1000ms);
  // The hung ones are closed by the server after its idle timeout (300 ms), not before: open
  // until 250 ms after the connect (however long the requests above took on a busy machine).
  const auto open_left = std::chrono::duration_cast<std::chrono::milliseconds>(
      connected + 250ms - std::chrono::steady_clock::now());
  if (open_left > 0ms) {
    EXPECT_FALSE(sees_eof(silent, open_left));
  }
  EXPECT_TRUE(sees_eof(silent, 2000ms));
  EXPECT_TRUE(sees_eof(partial, 2000ms));
  EXPECT_GE(server->stats().timed_out, 2u);
  ::close(silent);
  ::close(partial);
}

TEST_F(ControlSocket, AHundredClientsAtOnce) {
  constexpr int kClients = 100;
  std::vector<int> fds;
  for (int i = 0; i < kClients; ++i) {
    fds.push_back(raw_connect(path));
    ASSERT_GE(fds.back(), 0) << i;
  }
  for (int i = 0; i < kClients; ++i) {
    send_all(fds[static_cast<std::size_t>(i)],
             R"({"id": )" + std::to_string(i) + R"(, "cmd": "status"})" + "\n");
  }
  int answered = 0;
  for (int i = 0; i < kClients; ++i) {
    const Json r = Json::parse(read_line(fds[static_cast<std::size_t>(i)]));
    EXPECT_EQ(r.at("id"), i);
    answered += r.at("ok") == true ? 1 : 0;
    ::close(fds[static_cast<std::size_t>(i)]);
  }
  EXPECT_EQ(answered, kClients);
  // And from 100 threads, each its own client.
  std::atomic<int> ok{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < kClients; ++i) {
    threads.emplace_back([&, i] {
      const Json r = ask(path, R"({"id": )" + std::to_string(i) + R"(, "cmd": "status"})");
      if (r.at("id") == i && r.at("ok") == true) ok.fetch_add(1);
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok.load(), kClients);
}

TEST_F(ControlSocket, AClientThatVanishesMidReplyCostsNothing) {
  for (int round = 0; round < 5; ++round) {
    const int fd = raw_connect(path);
    ASSERT_GE(fd, 0);
    send_all(fd, "{\"id\": 1, \"cmd\": \"metrics\"}\n");  // a 2 MiB reply
    char some[1024];
    pollfd p{fd, POLLIN, 0};
    ASSERT_GT(::poll(&p, 1, 2000), 0);
    ASSERT_GT(::recv(fd, some, sizeof some, 0), 0);
    ::close(fd);  // gone, with most of the reply unsent
    // The server (in this process: a SIGPIPE would kill it) serves on.
    EXPECT_EQ(ask(path, R"({"cmd": "status"})").at("ok"), true);
  }
  const auto deadline = std::chrono::steady_clock::now() + 2s;
  // The last status client's close may not be seen yet: wait for both.
  while ((server->stats().send_failures < 5 || server->clients() > 0) &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(10ms);
  }
  EXPECT_EQ(server->stats().send_failures, 5u);
  EXPECT_EQ(server->clients(), 0);
}

TEST(ControlSocketLimits, AClientBeyondMaxClientsIsToldSo) {
  TempDir dir;
  ControlServerOptions o = options_for(dir.path + "/c.sock");
  o.max_clients = 2;
  o.idle_timeout = 5s;
  ControlServer server(o, fake_handler);
  server.start();
  const int a = raw_connect(o.path);
  const int b = raw_connect(o.path);
  // Both accepted before the third arrives.
  const auto deadline = std::chrono::steady_clock::now() + 2s;
  while (server.clients() < 2 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_EQ(server.clients(), 2);
  const int c = raw_connect(o.path);
  const Json r = Json::parse(read_line(c));
  EXPECT_EQ(r.at("ok"), false);
  EXPECT_EQ(r.at("error"), "too many clients");
  EXPECT_TRUE(sees_eof(c, 1000ms));
  EXPECT_EQ(server.stats().refused_busy, 1u);
  ::close(c);
  ::close(a);
  // A slot is free again.
  const auto free_by = std::chrono::steady_clock::now() + 2s;
  while (server.clients() > 1 && std::chrono::steady_clock::now() < free_by) {
    std::this_thread::sleep_for(5ms);
  }
  EXPECT_EQ(Json::parse(control_request(o.path, R"({"cmd": "status"})")).at("ok"), true);
  ::close(b);
}

TEST(ControlSocketFile, ModeStaleLiveNotASocketGroupAndRemoval) {
  TempDir dir;
  const std::string path = dir.path + "/run/control.sock";  // the directory is made
  {
    ControlServer server(options_for(path), fake_handler);
    struct stat st {};
    ASSERT_EQ(::stat(path.c_str(), &st), 0);
    EXPECT_TRUE(S_ISSOCK(st.st_mode));
    EXPECT_EQ(st.st_mode & 0777, 0660u);
    // A second server on a live socket is refused, naming it.
    try {
      ControlServer second(options_for(path), fake_handler);
      ADD_FAILURE() << "a second server bound a live socket";
    } catch (const ControlSocketError& e) {
      EXPECT_NE(std::string(e.what()).find("another server answers"), std::string::npos);
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
    }
    server.stop();
    EXPECT_NE(::access(path.c_str(), F_OK), 0) << "stop removes the socket file";
  }
  {
    // A stale socket file (its server died without removing it) is replaced.
    const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", path.c_str());
    ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    ::close(fd);
    ControlServer server(options_for(path), fake_handler);
    server.start();
    EXPECT_EQ(ask(path, R"({"cmd": "status"})").at("ok"), true);
  }
  {
    std::ofstream(dir.path + "/file") << "not a socket";
    EXPECT_THROW(ControlServer(options_for(dir.path + "/file"), fake_handler), ControlSocketError);
  }
  {
    ControlServerOptions o = options_for(dir.path + "/g.sock");
    o.group = "stagectl-no-such-group-xyz";
    try {
      ControlServer server(o, fake_handler);
      ADD_FAILURE() << "a missing group was accepted";
    } catch (const ControlSocketError& e) {
      EXPECT_NE(std::string(e.what()).find("no such group"), std::string::npos) << e.what();
    }
    EXPECT_NE(::access(o.path.c_str(), F_OK), 0) << "a failed start leaves no socket";
    // The process's own group exists: the socket gets it.
    const group* own = ::getgrgid(::getegid());
    ASSERT_NE(own, nullptr);
    o.group = own->gr_name;
    ControlServer server(o, fake_handler);
    struct stat st {};
    ASSERT_EQ(::stat(o.path.c_str(), &st), 0);
    EXPECT_EQ(st.st_gid, ::getegid());
  }
  {
    // A directory that cannot be made: the error names it.
    try {
      ControlServer server(options_for(dir.path + "/file/sub/c.sock"), fake_handler);
      ADD_FAILURE();
    } catch (const ControlSocketError& e) {
      EXPECT_NE(std::string(e.what()).find(dir.path + "/file/sub"), std::string::npos) << e.what();
    }
  }
}

TEST(ControlClient, ConnectErrorAndTimeout) {
  TempDir dir;
  try {
    control_request(dir.path + "/none.sock", R"({"cmd": "status"})");
    ADD_FAILURE();
  } catch (const ControlConnectError& e) {
    EXPECT_NE(std::string(e.what()).find(dir.path + "/none.sock"), std::string::npos);
  }
  // A listener that never answers: the client gives up at its timeout.
  const std::string path = dir.path + "/mute.sock";
  const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", path.c_str());
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  ASSERT_EQ(::listen(fd, 4), 0);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_THROW(control_request(path, R"({"cmd": "status"})", 200ms), ControlSocketError);
  const auto waited = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(waited, 190ms);
  EXPECT_LT(waited, 2000ms);
  ::close(fd);
}

}  // namespace
}  // namespace stagectl
