// libFuzzer harness of the receive path: the bytes are a stream of CAN frames as the socket
// layer hands them to the core (flags, identifier, length, payload), classified by the
// encoder-side classifier the loop uses and decoded by the drive's actuator classifier and
// the error-frame decoder. Beyond "no crash, no sanitizer report", it checks what the codec
// promises (include/stagectl/protocol/codec.hpp):
//   - every frame is counted in exactly one counter (total() = frames seen);
//   - a frame that decodes re-encodes to the same bytes (the codec is a bijection on valid
//     frames), and one that does not decode leaves the message untouched;
//   - the sequence tracker's gap is never larger than the half range.
// Record layout (7 + n bytes): flags (bit 0 FD, 1 BRS, 2 extended, 3 remote, 4 error),
// identifier (2 bytes, little-endian, masked to 11 bits), length (0..64; lengths a frame
// cannot carry are skipped as the transports refuse them), then `length` payload bytes.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "stagectl/can/frame.hpp"
#include "stagectl/protocol/codec.hpp"

namespace {

constexpr int kNodeId = 1;

// A broken promise: libFuzzer reports the abort as a crash and saves the input.
[[noreturn]] void fail(const char* what) {
  std::fputs(what, stderr);
  std::fputc('\n', stderr);
  std::abort();
}

bool same_bytes(const stagectl::CanFrame& a, const stagectl::CanFrame& b) {
  return a.length == b.length && std::memcmp(a.data, b.data, a.length) == 0;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace stagectl;
  // Fresh classifiers per input, so that an input's result does not depend on earlier ones.
  EncoderFrameClassifier encoder(kNodeId);
  ActuatorFrameClassifier actuator(kNodeId);

  std::uint64_t frames = 0;
  std::size_t pos = 0;
  while (size - pos >= 4) {
    CanFrame frame;
    const std::uint8_t flags = data[pos];
    frame.fd = (flags & 0x01) != 0;
    frame.bit_rate_switch = (flags & 0x02) != 0;
    frame.extended = (flags & 0x04) != 0;
    frame.remote = (flags & 0x08) != 0;
    frame.error = (flags & 0x10) != 0;
    frame.id = static_cast<std::uint32_t>(data[pos + 1] | (data[pos + 2] << 8)) & 0x7FFu;
    frame.length = static_cast<std::uint8_t>(data[pos + 3] % 65);
    pos += 4;
    if (size - pos < frame.length) break;
    std::memcpy(frame.data, data + pos, frame.length);
    pos += frame.length;
    if (!valid_payload_length(frame.length, frame.fd)) continue;

    (void)decode_error_frame(frame);

    // The loop's path: frames on other identifiers are counted too (kOtherId).
    EncoderMessage untouched{123, 456, 7};
    EncoderMessage message = untouched;
    const FrameKind kind = encoder.rt_classify(frame, message);
    ++frames;
    const bool decoded = kind == FrameKind::kOk || kind == FrameKind::kSequenceJump ||
                         kind == FrameKind::kDuplicate || kind == FrameKind::kBehind;
    if (decoded) {
      const CanFrame again = encode_encoder(message, static_cast<std::uint32_t>(kNodeId), frame.fd);
      if (again.id != frame.id || !same_bytes(again, frame)) fail("encoder frame not re-encoded");
    } else if (message.position_counts != untouched.position_counts ||
               message.sequence != untouched.sequence || message.status != untouched.status) {
      fail("a refused encoder frame wrote the message");
    }
    if (encoder.sequence().last_gap() >= SequenceTracker::kHalfRange) fail("gap past half range");
    if (encoder.counters().total() != frames) fail("encoder counters do not add up");

    ActuatorMessage command;
    if (actuator.drive_classify(frame, command) == FrameKind::kOk) {
      const CanFrame again =
          encode_actuator(command, static_cast<std::uint32_t>(kNodeId), frame.fd);
      if (again.id != frame.id || !same_bytes(again, frame)) fail("actuator frame not re-encoded");
    }
    if (actuator.counters().total() != frames) fail("actuator counters do not add up");
  }
  return 0;
}
