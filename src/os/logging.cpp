#include "stagectl/os/logging.hpp"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/sinks/systemd_sink.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <utility>

namespace stagectl {
namespace {

// spdlog's systemd sink, with stderr for the records sd_journal_send refuses, so that an error
// message is not lost. (With no journald listening at all, sd_journal_send drops records
// silently and reports success; JOURNAL_STREAM naming stderr means journald opened it.)
class JournalSink final : public spdlog::sinks::systemd_sink<std::mutex> {
 public:
  explicit JournalSink(std::string ident)
      : spdlog::sinks::systemd_sink<std::mutex>(std::move(ident), false),
        fallback_(std::make_shared<spdlog::sinks::stderr_sink_mt>()) {
    fallback_->set_pattern("%n: %l: %v [journal unavailable]");
  }

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    try {
      spdlog::sinks::systemd_sink<std::mutex>::sink_it_(msg);
    } catch (const spdlog::spdlog_ex&) {
      fallback_->log(msg);
    }
  }

 private:
  std::shared_ptr<spdlog::sinks::stderr_sink_mt> fallback_;
};

}  // namespace

LogDestination log_destination(const char* journal_stream, const char* invocation_id,
                               int stderr_fd) {
  struct stat st {};
  if (fstat(stderr_fd, &st) != 0) {
    // Closed stderr: only the journal can take the records, if this is a unit at all.
    return invocation_id != nullptr ? LogDestination::kJournal : LogDestination::kStderr;
  }
  if (journal_stream != nullptr) {
    unsigned long long device = 0;
    unsigned long long inode = 0;
    char tail = 0;
    if (std::sscanf(journal_stream, "%llu:%llu%c", &device, &inode, &tail) == 2 &&
        device == static_cast<unsigned long long>(st.st_dev) &&
        inode == static_cast<unsigned long long>(st.st_ino)) {
      return LogDestination::kJournal;
    }
  }
  const bool read_directly = isatty(stderr_fd) != 0 || S_ISFIFO(st.st_mode) || S_ISREG(st.st_mode);
  if (invocation_id != nullptr && !read_directly) return LogDestination::kJournal;
  return LogDestination::kStderr;
}

LogDestination set_up_logging(const std::string& name) {
  const LogDestination destination =
      log_destination(std::getenv("JOURNAL_STREAM"), std::getenv("INVOCATION_ID"), STDERR_FILENO);
  std::shared_ptr<spdlog::logger> logger;
  if (destination == LogDestination::kJournal) {
    logger = std::make_shared<spdlog::logger>(name, std::make_shared<JournalSink>(name));
  } else {
    auto sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
    sink->set_pattern("%n: %^%l%$: %v");
    logger = std::make_shared<spdlog::logger>(name, std::move(sink));
  }
  logger->set_level(spdlog::level::info);
  spdlog::set_default_logger(std::move(logger));
  return destination;
}

}  // namespace stagectl
