#include "stagectl/os/signals.hpp"

#include <pthread.h>

#include <cstring>

namespace stagectl {

namespace {

std::atomic<bool> g_stop{false};
std::atomic<int> g_stop_signal{0};
std::atomic<std::uint32_t> g_usr1{0};
std::atomic<std::uint32_t> g_usr2{0};
std::atomic<std::uint32_t> g_hup{0};
static_assert(std::atomic<bool>::is_always_lock_free && std::atomic<int>::is_always_lock_free &&
                  std::atomic<std::uint32_t>::is_always_lock_free,
              "signal handlers need lock-free atomics");

extern "C" void on_signal(int signal_number) {
  if (signal_number == SIGUSR1) {
    g_usr1.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  if (signal_number == SIGUSR2) {
    g_usr2.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  if (signal_number == SIGHUP) {
    g_hup.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  g_stop_signal.store(signal_number, std::memory_order_relaxed);
  g_stop.store(true, std::memory_order_relaxed);
}

sigset_t handled_signals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGUSR1);
  sigaddset(&set, SIGUSR2);
  sigaddset(&set, SIGHUP);
  return set;
}

}  // namespace

void install_signal_handlers() {
  struct sigaction action;
  std::memset(&action, 0, sizeof(action));
  action.sa_handler = on_signal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;
  sigaction(SIGTERM, &action, nullptr);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGUSR1, &action, nullptr);
  sigaction(SIGUSR2, &action, nullptr);
  sigaction(SIGHUP, &action, nullptr);
}

std::atomic<bool>& stop_flag() noexcept {
  return g_stop;
}
int stop_signal() noexcept {
  return g_stop_signal.load(std::memory_order_relaxed);
}
std::uint32_t usr1_count() noexcept {
  return g_usr1.load(std::memory_order_relaxed);
}
std::uint32_t usr2_count() noexcept {
  return g_usr2.load(std::memory_order_relaxed);
}
std::uint32_t hup_count() noexcept {
  return g_hup.load(std::memory_order_relaxed);
}

void reset_stop_flag() noexcept {
  g_stop.store(false, std::memory_order_relaxed);
  g_stop_signal.store(0, std::memory_order_relaxed);
}

SignalBlock::SignalBlock() {
  const sigset_t set = handled_signals();
  pthread_sigmask(SIG_BLOCK, &set, &previous_);
}

SignalBlock::~SignalBlock() {
  pthread_sigmask(SIG_SETMASK, &previous_, nullptr);
}

}  // namespace stagectl
