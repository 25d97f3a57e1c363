// The control protocol's request validator against its command table: every parse error case
// names what is wrong (and the path of the argument), every command's arguments are checked
// by type, requirement and range, replies round-trip, and docs/control.md carries the table
// the code generates.

#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "stagectl/io/control_protocol.hpp"

namespace stagectl {
namespace {

using Json = nlohmann::ordered_json;

std::string error_of(const std::string& line) {
  const ControlParseResult r = parse_control_request(line);
  EXPECT_FALSE(r.request) << line;
  return r.error;
}

ControlRequest ok(const std::string& line) {
  const ControlParseResult r = parse_control_request(line);
  EXPECT_TRUE(r.request) << line << ": " << r.error;
  return r.request.value_or(ControlRequest{});
}

// A value of the argument's type, and one of another type.
Json good_value(const ControlArgSpec& a) {
  switch (a.type) {
    case ControlArgType::kNumber:
      return 0.5;
    case ControlArgType::kInteger:
      return 3;
    case ControlArgType::kString:
      return "x.yaml";
    case ControlArgType::kBool:
      return true;
    case ControlArgType::kChoice:
      return std::string(a.choices.substr(0, a.choices.find('|')));
  }
  return nullptr;
}
Json bad_value(const ControlArgSpec& a) {
  return a.type == ControlArgType::kString || a.type == ControlArgType::kChoice ? Json(12)
                                                                                : Json("12");
}

TEST(ControlProtocol, MalformedJsonIsRefusedWithTheParsersPosition) {
  EXPECT_NE(error_of("{\"cmd\": \"status\"").find("malformed JSON"), std::string::npos);
  EXPECT_NE(error_of("not json").find("malformed JSON"), std::string::npos);
  EXPECT_NE(error_of("").find("malformed JSON"), std::string::npos);
  EXPECT_NE(error_of("{\"cmd\": \"status\"} trailing").find("malformed JSON"), std::string::npos);
  // A number beyond a double is the parser's out_of_range error (found by fuzz_control_request).
  EXPECT_NE(error_of("{\"id\": 1e400, \"cmd\": \"status\"}").find("number overflow"),
            std::string::npos);
  EXPECT_NE(error_of("{\"cmd\": \"move\", \"args\": {\"to\": -1e999}}").find("malformed JSON"),
            std::string::npos);
}

TEST(ControlProtocol, ARequestIsAnObject) {
  for (const char* line : {"[1, 2]", "42", "\"status\"", "null", "true"}) {
    EXPECT_NE(error_of(line).find("a request is a JSON object"), std::string::npos) << line;
  }
}

TEST(ControlProtocol, CmdIsARequiredStringOfTheTable) {
  EXPECT_NE(error_of(R"({"id": 1})").find("cmd: required"), std::string::npos);
  EXPECT_NE(error_of(R"({"cmd": 7})").find("cmd: must be a string"), std::string::npos);
  const std::string unknown = error_of(R"({"id": 3, "cmd": "explode"})");
  EXPECT_NE(unknown.find("unknown command 'explode'"), std::string::npos);
  // The message lists every allowed command.
  for (const ControlCommandSpec& c : control_commands()) {
    EXPECT_NE(unknown.find(std::string(c.name)), std::string::npos) << c.name;
  }
  EXPECT_NE(error_of(R"({"cmd": "status", "extra": 1})").find("extra: unknown key"),
            std::string::npos);
}

TEST(ControlProtocol, TheIdIsKeptForTheErrorReplyAndMustBeAScalar) {
  const ControlParseResult r = parse_control_request(R"({"id": "abc", "cmd": "explode"})");
  EXPECT_EQ(r.id, "abc");
  EXPECT_EQ(parse_control_request(R"({"id": 17, "cmd": "nope"})").id, 17);
  EXPECT_TRUE(parse_control_request(R"({"cmd": "nope"})").id.is_null());
  EXPECT_NE(error_of(R"({"id": [1], "cmd": "status"})").find("id: must be a JSON scalar"),
            std::string::npos);
  EXPECT_EQ(ok(R"({"id": 2.5, "cmd": "status"})").id, 2.5);
}

TEST(ControlProtocol, ArgsIsAnObject) {
  EXPECT_NE(error_of(R"({"cmd": "status", "args": [1]})").find("args: must be an object"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"cmd": "status", "args": "x"})").find("args: must be an object"),
            std::string::npos);
  ok(R"({"cmd": "status", "args": null})");
  ok(R"({"cmd": "status", "args": {}})");
}

TEST(ControlProtocol, EveryCommandsArgumentsAreChecked) {
  ASSERT_EQ(control_commands().size(), 17u);
  for (const ControlCommandSpec& c : control_commands()) {
    const std::string name(c.name);
    SCOPED_TRACE(name);
    // All arguments given with their type: accepted ("file" is what trace start needs).
    Json all = Json::object();
    for (const ControlArgSpec& a : c.args) all[std::string(a.name)] = good_value(a);
    const ControlRequest r = ok(format_control_request(1, name, all));
    EXPECT_EQ(r.cmd, name);
    // An argument the command does not have: refused with its path.
    Json extra = all;
    extra["bogus"] = 1;
    const std::string unknown = error_of(format_control_request(1, name, extra));
    EXPECT_NE(unknown.find("args.bogus: unknown argument of '" + name + "'"), std::string::npos)
        << unknown;
    for (const ControlArgSpec& a : c.args) {
      const std::string path = "args." + std::string(a.name);
      // Wrong type.
      Json wrong = all;
      wrong[std::string(a.name)] = bad_value(a);
      const std::string e = error_of(format_control_request(1, name, wrong));
      EXPECT_EQ(e.rfind(path + ": must be", 0), 0u) << e;
      // Left out: refused when required, accepted when optional.
      Json without = all;
      without.erase(std::string(a.name));
      const ControlParseResult p = parse_control_request(format_control_request(1, name, without));
      const bool conditional = name == "trace" && a.name == "file";  // required by start only
      if (a.required || conditional) {
        EXPECT_FALSE(p.request) << path;
        EXPECT_EQ(p.error.rfind(path + ": required by '" + name + "'", 0), 0u) << p.error;
      } else {
        EXPECT_TRUE(p.request) << path << ": " << p.error;
      }
    }
  }
}

TEST(ControlProtocol, RangesAndChoices) {
  ok(R"({"cmd": "move", "args": {"to": -0.01, "velocity": 0.1}})");
  EXPECT_NE(error_of(R"({"cmd": "move", "args": {"to": 0.01, "velocity": -1}})")
                .find("args.velocity: must be number ≥ 0"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"cmd": "move", "args": {"to": true}})").find("args.to: must be number"),
            std::string::npos);
  ok(R"({"cmd": "trace", "args": {"action": "stop"}})");
  ok(R"({"cmd": "trace", "args": {"action": "start", "file": "t.csv", "decimate": 10}})");
  ok(R"({"cmd": "trace", "args": {"action": "start", "file": "t.csv", "decimate": 10.0}})");
  EXPECT_NE(error_of(R"({"cmd": "trace", "args": {"action": "start", "file": "t", "decimate": 0}})")
                .find("args.decimate: must be integer ≥ 1"),
            std::string::npos);
  EXPECT_NE(
      error_of(R"({"cmd": "trace", "args": {"action": "start", "file": "t", "decimate": 2.5}})")
          .find("args.decimate: must be integer"),
      std::string::npos);
  const std::string choice = error_of(R"({"cmd": "trace", "args": {"action": "pause"}})");
  EXPECT_NE(choice.find("args.action: must be one of \"start\", \"stop\""), std::string::npos)
      << choice;
  EXPECT_NE(error_of(R"({"cmd": "trace", "args": {"action": "start"}})")
                .find("args.file: required by 'trace' when action is \"start\""),
            std::string::npos);
  EXPECT_NE(error_of(R"({"cmd": "params", "args": {"yaml": 1}})").find("args.yaml: must be bool"),
            std::string::npos);
  ok(R"({"cmd": "params", "args": {"yaml": false}})");
}

TEST(ControlProtocol, AnOverlongLineIsRefused) {
  std::string line = R"({"cmd": "profile", "args": {"file": ")";
  line += std::string(kControlMaxLineBytes, 'a');
  line += "\"}}";
  EXPECT_NE(error_of(line).find("longer than 65536 bytes"), std::string::npos);
  // Just inside the limit: accepted.
  std::string inside = R"({"cmd": "profile", "args": {"file": ")";
  inside += std::string(kControlMaxLineBytes - inside.size() - 3, 'b');
  inside += "\"}}";
  ASSERT_EQ(inside.size(), kControlMaxLineBytes);
  ok(inside);
}

TEST(ControlProtocol, RepliesRoundTrip) {
  const Json ok_reply = Json::parse(format_control_ok("r1", {{"state", "enabled"}}));
  EXPECT_EQ(ok_reply.at("id"), "r1");
  EXPECT_EQ(ok_reply.at("ok"), true);
  EXPECT_EQ(ok_reply.at("data").at("state"), "enabled");
  const std::string error_line = format_control_error(5, "queue full\nsecond line");
  EXPECT_EQ(error_line.find('\n'), std::string::npos);  // one line, whatever the message
  const Json error_reply = Json::parse(error_line);
  EXPECT_EQ(error_reply.at("id"), 5);
  EXPECT_EQ(error_reply.at("ok"), false);
  EXPECT_EQ(error_reply.at("error"), "queue full\nsecond line");
  // Invalid UTF-8 in data is replaced, not thrown on.
  EXPECT_NO_THROW(format_control_ok(1, {{"file", std::string("\xff\xfe")}}));
  const Json request = Json::parse(format_control_request(9, "move", {{"to", 0.01}}));
  EXPECT_EQ(request.at("cmd"), "move");
  EXPECT_EQ(request.at("args").at("to"), 0.01);
  EXPECT_FALSE(Json::parse(format_control_request(9, "status", Json::object())).contains("args"));
}

TEST(ControlProtocol, DocsCarryTheGeneratedCommandTable) {
  std::ifstream in(std::string(STAGECTL_SOURCE_DIR) + "/docs/control.md");
  ASSERT_TRUE(in) << "docs/control.md";
  std::stringstream text;
  text << in.rdbuf();
  const std::string table = control_commands_markdown();
  EXPECT_NE(text.str().find(table), std::string::npos)
      << "docs/control.md's command table differs from the code's; replace it with:\n"
      << table;
}

}  // namespace
}  // namespace stagectl
