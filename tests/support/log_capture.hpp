#pragma once
// Captures what the code under test logs through spdlog's default logger, for tests that
// assert a log line (an audit record, a warning). The lines still reach the previous logger's
// sinks, so a failing test's output shows them. Not thread-safe against a concurrent swap of
// the default logger (one capture at a time); logging itself may come from any thread.

#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>

#include <memory>
#include <string>
#include <vector>

namespace stagectl::test {

class LogCapture {
 public:
  explicit LogCapture(std::size_t lines = 4096)
      : ring_(std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(lines)),
        previous_(spdlog::default_logger()) {
    ring_->set_pattern("%l %v");  // the level and the message, nothing that varies
    std::vector<spdlog::sink_ptr> sinks{ring_};
    if (previous_) sinks.insert(sinks.end(), previous_->sinks().begin(), previous_->sinks().end());
    auto logger = std::make_shared<spdlog::logger>("capture", sinks.begin(), sinks.end());
    logger->set_level(spdlog::level::trace);
    spdlog::set_default_logger(std::move(logger));
  }
  ~LogCapture() { spdlog::set_default_logger(previous_); }
  LogCapture(const LogCapture&) = delete;
  LogCapture& operator=(const LogCapture&) = delete;

  // The captured lines ("<level> <message>"), oldest first.
  std::vector<std::string> lines() const { return ring_->last_formatted(); }
  // The first captured line that contains every one of `parts`, or "".
  std::string find(const std::vector<std::string>& parts) const {
    for (const std::string& line : lines()) {
      bool all = true;
      for (const std::string& p : parts) all = all && line.find(p) != std::string::npos;
      if (all) return line;
    }
    return {};
  }

 private:
  std::shared_ptr<spdlog::sinks::ringbuffer_sink_mt> ring_;
  std::shared_ptr<spdlog::logger> previous_;
};

}  // namespace stagectl::test
