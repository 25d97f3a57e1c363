// The codec's side of the DBC test (tests/install/test_dbc.py): decodes a candump -l log with
// the project's own codec (decode_encoder / decode_actuator, counts_to_meters /
// counts_to_newtons at the default scales), or writes one from random messages encoded by it,
// so that tools/dbc-decode reading config/stagectl.dbc can be checked against the code that
// sends the frames.
//
//   codec_candump decode LOG      one JSON object per frame the codec accepts on node 1
//   codec_candump encode N SEED   N random encoder and actuator frames (extremes included),
//                                 as candump -l lines, each followed by "# " and the JSON of
//                                 the message it encodes

#include <cstdint>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>

#include "stagectl/protocol/codec.hpp"
#include "stagectl/protocol/scaling.hpp"

namespace {

using namespace stagectl;
constexpr std::uint32_t kNode = 1;  // the DBC describes node 1
// The defaults of encoder.counts_per_meter and actuator.newton_per_count, the DBC's factors.
constexpr FrameScaling kScaling{};

nlohmann::ordered_json encoder_json(const EncoderMessage& m) {
  return {{"message", "Encoder"},
          {"raw",
           {{"Position", m.position_counts},
            {"Sequence", m.sequence},
            {"EncoderFault", (m.status & EncoderStatus::kEncoderFault) ? 1 : 0},
            {"DriveFault", (m.status & EncoderStatus::kDriveFault) ? 1 : 0},
            {"DriveEnabled", (m.status & EncoderStatus::kDriveEnabled) ? 1 : 0}}},
          {"position_m", counts_to_meters(m.position_counts, kScaling.counts_per_meter)}};
}

nlohmann::ordered_json actuator_json(const ActuatorMessage& m) {
  return {
      {"message", "Actuator"},
      {"raw", {{"Force", m.force_counts}, {"Sequence", m.sequence}, {"Enable", m.enable ? 1 : 0}}},
      {"force_n", counts_to_newtons(m.force_counts, kScaling.newton_per_count)}};
}

// A candump -l line: "(t) iface ID#DATA" (classic) or "(t) iface ID##<flags>DATA" (FD).
bool parse_line(const std::string& line, CanFrame& frame) {
  const auto close = line.find(')');
  if (line.empty() || line[0] != '(' || close == std::string::npos) return false;
  std::istringstream rest(line.substr(close + 1));
  std::string iface, body;
  if (!(rest >> iface >> body)) return false;
  const auto hash = body.find('#');
  if (hash == std::string::npos || hash > 3) return false;  // 11-bit identifiers only
  frame = CanFrame{};
  frame.id = static_cast<std::uint32_t>(std::stoul(body.substr(0, hash), nullptr, 16));
  std::string data = body.substr(hash + 1);
  if (!data.empty() && data[0] == '#') {
    frame.fd = true;
    frame.bit_rate_switch = data.size() > 1 && (std::stoi(data.substr(1, 1), nullptr, 16) & 1);
    data = data.substr(2);
  }
  if (data.size() % 2 != 0 || data.size() / 2 > sizeof(frame.data)) return false;
  frame.length = static_cast<std::uint8_t>(data.size() / 2);
  for (std::size_t i = 0; i < frame.length; ++i) {
    frame.data[i] = static_cast<std::uint8_t>(std::stoul(data.substr(2 * i, 2), nullptr, 16));
  }
  return true;
}

std::string candump_line(double t, const CanFrame& f) {
  std::ostringstream s;
  s << '(' << std::fixed << std::setprecision(6) << t << ") vcan0 " << std::hex << std::uppercase
    << std::setw(3) << std::setfill('0') << f.id << (f.fd ? "##1" : "#");
  for (std::size_t i = 0; i < f.length; ++i) {
    s << std::setw(2) << static_cast<unsigned>(f.data[i]);
  }
  return s.str();
}

int decode(const char* path) {
  std::ifstream in(path);
  if (!in) {
    std::cerr << "codec_candump: cannot read " << path << '\n';
    return 2;
  }
  std::string line;
  while (std::getline(in, line)) {
    CanFrame frame;
    if (!parse_line(line, frame)) continue;
    EncoderMessage e;
    ActuatorMessage a;
    if (decode_encoder(frame, kNode, e) == DecodeStatus::kOk) {
      std::cout << encoder_json(e).dump() << '\n';
    } else if (decode_actuator(frame, kNode, a) == DecodeStatus::kOk) {
      std::cout << actuator_json(a).dump() << '\n';
    }
  }
  return 0;
}

int encode(int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<std::int64_t> position(kPositionMin, kPositionMax);
  std::uniform_int_distribution<std::int32_t> force(std::numeric_limits<std::int32_t>::min(),
                                                    std::numeric_limits<std::int32_t>::max());
  std::uniform_int_distribution<int> u16(0, 65535), bits(0, 7), coin(0, 1);
  for (int i = 0; i < n; ++i) {
    const bool fd = coin(rng) == 1;
    const double t = 1765990000.0 + 1e-4 * i;
    if (i % 2 == 0) {
      EncoderMessage m;
      // The extremes first, then random values over the whole 40-bit range.
      m.position_counts = i == 0 ? kPositionMin : i == 2 ? kPositionMax : position(rng);
      m.sequence = static_cast<std::uint16_t>(u16(rng));
      m.status = static_cast<std::uint8_t>(bits(rng));
      std::cout << candump_line(t, encode_encoder(m, kNode, fd)) << " # " << encoder_json(m).dump()
                << '\n';
    } else {
      ActuatorMessage m;
      m.force_counts = i == 1   ? std::numeric_limits<std::int32_t>::min()
                       : i == 3 ? std::numeric_limits<std::int32_t>::max()
                                : force(rng);
      m.sequence = static_cast<std::uint16_t>(u16(rng));
      m.enable = coin(rng) == 1;
      std::cout << candump_line(t, encode_actuator(m, kNode, fd)) << " # "
                << actuator_json(m).dump() << '\n';
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string usage = "usage: codec_candump decode LOG | encode N SEED\n";
  if (argc == 3 && std::string(argv[1]) == "decode") return decode(argv[2]);
  if (argc == 4 && std::string(argv[1]) == "encode") {
    return encode(std::stoi(argv[2]), static_cast<unsigned>(std::stoul(argv[3])));
  }
  std::cerr << usage;
  return 2;
}
