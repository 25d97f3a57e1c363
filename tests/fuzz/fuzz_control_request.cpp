// libFuzzer harness of the control-socket request parser (parse_control_request): any line,
// and the parser either returns a request that the command table validates or an error
// message; never an exception, a crash or a sanitizer report. What it promises
// (include/stagectl/io/control_protocol.hpp), checked:
//   - exactly one of request and error;
//   - a request names a command of the table, and the line a client would send for it
//     (format_control_request) parses back to the same command, arguments and id;
//   - both reply forms are one line of JSON that parses.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "stagectl/io/control_protocol.hpp"

namespace {

[[noreturn]] void fail(const char* what) {
  std::fputs(what, stderr);
  std::fputc('\n', stderr);
  std::abort();
}

void expect_one_json_line(const std::string& reply) {
  if (reply.find('\n') != std::string::npos) fail("a reply spans lines");
  if (!nlohmann::json::accept(reply)) fail("a reply is not JSON");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace stagectl;
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  ControlParseResult parsed;
  try {
    parsed = parse_control_request(line);
  } catch (const std::exception& e) {
    fail(e.what());
  }
  if (parsed.request.has_value() == !parsed.error.empty())
    fail("not exactly one of request and error");
  if (!parsed.request) {
    expect_one_json_line(format_control_error(parsed.id, parsed.error));
    return 0;
  }
  const ControlRequest& request = *parsed.request;
  if (find_control_command(request.cmd) == nullptr) fail("a request names no command of the table");
  const std::string again = format_control_request(request.id, request.cmd, request.args);
  const ControlParseResult reparsed = parse_control_request(again);
  if (!reparsed.request) fail("the client's line for a valid request does not parse");
  if (reparsed.request->cmd != request.cmd || reparsed.request->args != request.args ||
      reparsed.request->id != request.id) {
    fail("the client's line parses to another request");
  }
  expect_one_json_line(format_control_ok(request.id, nlohmann::ordered_json::object()));
  expect_one_json_line(format_control_error(request.id, "refused"));
  return 0;
}
