// libFuzzer harness of the YAML configuration loader (parse_controller_config): any text, and
// the loader either returns a configuration or throws ConfigError, whose message starts with
// the source name, a line and a column (include/stagectl/io/config_loader.hpp). Any other
// exception, a crash or a sanitizer report is a finding. The same text is also read as a plant
// and as a profile, the two other files the loader takes, and as the profile of a machine of one
// axis and of two (stagectl/io/machine_profile_loader.hpp).

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/machine_profile_loader.hpp"

namespace {

constexpr const char* kSource = "fuzz.yaml";

[[noreturn]] void fail(const char* what, const char* detail) {
  std::fprintf(stderr, "%s: %s\n", what, detail);
  std::abort();
}

// "fuzz.yaml:LINE:COLUMN: ..." (a message without a place is a finding too), or, for a
// document with no node to point at (empty, or only comments), "fuzz.yaml: (document): ..."
// (docs/configuration.md).
void expect_placed(const stagectl::ConfigError& e) {
  const std::string message = e.what();
  if (message.rfind(std::string(kSource) + ": (document): ", 0) == 0) return;
  const std::string prefix = std::string(kSource) + ":";
  if (message.rfind(prefix, 0) != 0) fail("ConfigError without its file", e.what());
  std::size_t pos = prefix.size();
  for (int field = 0; field < 2; ++field) {
    const std::size_t digits = message.find_first_not_of("0123456789", pos);
    if (digits == pos || digits == std::string::npos || message[digits] != ':') {
      fail("ConfigError without line and column", e.what());
    }
    pos = digits + 1;
  }
}

template <typename Parse>
void parse_or_config_error(Parse&& parse) {
  try {
    parse();
  } catch (const stagectl::ConfigError& e) {
    expect_placed(e);
  } catch (const std::exception& e) {
    fail("not a ConfigError", e.what());
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  parse_or_config_error([&] { (void)stagectl::parse_controller_config(text, kSource); });
  parse_or_config_error([&] { (void)stagectl::parse_plant_config(text, kSource); });
  parse_or_config_error([&] { (void)stagectl::parse_profile(text, kSource); });
  static const std::vector<std::string> one{"x"};
  static const std::vector<std::string> two{"x", "y"};
  parse_or_config_error([&] { (void)stagectl::parse_machine_profile(text, one, kSource); });
  parse_or_config_error([&] { (void)stagectl::parse_machine_profile(text, two, kSource); });
  return 0;
}
