#pragma once
// Logging for the programs' non-real-time threads (start-up, the real-time set-up report,
// errors) through spdlog's default logger. The loop thread never logs: a record formats into
// the heap and takes the sink's lock. Results (JSON) go to stdout, never through the log.

#include <string>

namespace stagectl {

enum class LogDestination { kStderr, kJournal };

// Where the records of a process go, from what systemd hands its services (systemd.exec(5)):
// the journal when JOURNAL_STREAM ("device:inode") names the file `stderr_fd` is open on,
// which systemd sets exactly when a unit's stderr is connected to the journal; also when
// INVOCATION_ID is set (a unit) and `stderr_fd` is neither a terminal, a pipe nor a regular
// file, i.e. nobody reads stderr directly. Otherwise stderr: INVOCATION_ID alone is inherited
// by every child of a unit (a CI runner, a shell), whose stderr someone does read.
// `journal_stream` and `invocation_id` are the variables' values, nullptr when unset.
LogDestination log_destination(const char* journal_stream, const char* invocation_id,
                               int stderr_fd);

// Makes spdlog's default logger for program `name`, at level info: under systemd (see
// log_destination, from this process's environment and stderr) spdlog's systemd sink, so each
// record reaches the journal with its priority and SYSLOG_IDENTIFIER=name (a record the
// journal refuses with an error is written to stderr instead, marked "[journal unavailable]");
// otherwise stderr, one line per record, "name: level: message". Call first in main, before
// any thread starts. Returns the destination chosen.
LogDestination set_up_logging(const std::string& name);

}  // namespace stagectl
