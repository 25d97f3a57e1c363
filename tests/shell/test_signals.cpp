// Process signals (stagectl/os/signals.hpp): SIGHUP is counted and does nothing else (its
// default action would end the process), while SIGTERM/SIGINT still request the stop.

#include <gtest/gtest.h>
#include <pthread.h>

#include <csignal>
#include <cstdint>

#include "stagectl/os/signals.hpp"

namespace stagectl {
namespace {

TEST(Signals, HangUpIsCountedAndDoesNotStopOrKill) {
  install_signal_handlers();
  reset_stop_flag();
  const std::uint32_t before = hup_count();
  // Without the handler this raise would terminate the test program.
  ASSERT_EQ(std::raise(SIGHUP), 0);
  EXPECT_EQ(hup_count(), before + 1);
  ASSERT_EQ(std::raise(SIGHUP), 0);
  ASSERT_EQ(std::raise(SIGHUP), 0);
  EXPECT_EQ(hup_count(), before + 3);
  EXPECT_FALSE(stop_requested());
  EXPECT_EQ(stop_signal(), 0);
  // The stop signals still stop, and do not count as hang-ups.
  ASSERT_EQ(std::raise(SIGTERM), 0);
  EXPECT_TRUE(stop_requested());
  EXPECT_EQ(stop_signal(), SIGTERM);
  EXPECT_EQ(hup_count(), before + 3);
  reset_stop_flag();
  ASSERT_EQ(std::raise(SIGINT), 0);
  EXPECT_TRUE(stop_requested());
  EXPECT_EQ(stop_signal(), SIGINT);
  reset_stop_flag();
}

TEST(Signals, HangUpIsBlockedInWorkerThreads) {
  sigset_t current;
  {
    SignalBlock block;
    ASSERT_EQ(pthread_sigmask(SIG_BLOCK, nullptr, &current), 0);
    EXPECT_EQ(sigismember(&current, SIGHUP), 1);
    EXPECT_EQ(sigismember(&current, SIGTERM), 1);
  }
  ASSERT_EQ(pthread_sigmask(SIG_BLOCK, nullptr, &current), 0);
  EXPECT_EQ(sigismember(&current, SIGHUP), 0);
}

}  // namespace
}  // namespace stagectl
