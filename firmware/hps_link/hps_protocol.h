// Wire protocol v1, board side. docs/protocol.md is the authority; this file
// and hpsctl/protocol.py both pass tests/vectors/protocol_v2.json.
//
// Portable C++11: fixed-width types, no Arduino headers, no heap, no exceptions.
#ifndef HPS_PROTOCOL_H
#define HPS_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

namespace hps {

const uint8_t kProtocolVersion = 1;
const size_t kMaxFrameBytes = 244;  // ATT_MTU 247 minus the notification header
const size_t kMaxSamplesPerFrame = 16;
const size_t kImuFirstBytes = 20;
const size_t kImuNextBytes = 14;
const size_t kAuthTagBytes = 8;
const size_t kAuthBytes = 4 + kAuthTagBytes;
const int16_t kCdegLimit = 9000;  // beyond +-90.00 deg a command is malformed
const size_t kHelloBytes = 23;
const size_t kStatusBytes = 20;
const size_t kCommandBytes = 10;
const size_t kOpenBytes = 5;
const uint32_t kCommandAgeMaxUs = 0xFFFFul * 10ul;
// COBS adds one byte per 254 plus one, and the stream adds the 0x00 delimiter.
const size_t kMaxEncodedBytes = kMaxFrameBytes + kMaxFrameBytes / 254 + 2;

enum FrameType { kHello = 0x01, kImu = 0x02, kStatus = 0x03, kCommand = 0x10, kOpen = 0x11 };
enum HelloFlag { kHelloAuthRequired = 0x01, kHelloOverrideInput = 0x02 };
enum TransportKind { kTransportUsb = 0, kTransportUdp = 1, kTransportBle = 2 };
enum StatusFlag {
  kStatusFailsafe = 0x01,
  kStatusOverride = 0x02,
  kStatusImuFault = 0x04,
  kStatusSession = 0x08,
  kStatusCommanded = 0x10
};
enum CommandFlag { kCommandNeutral = 0x01, kCommandAuth = 0x80 };

enum FrameError { kOk = 0, kTruncated, kOversize, kCrc, kUnknownType, kBadLength };
const char* frame_error_name(FrameError e);

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR.
uint16_t crc16(const uint8_t* data, size_t n);

struct Hello {
  uint8_t protocol_version;
  uint8_t firmware_version[3];
  uint8_t whoami;
  uint8_t accel_fs_code;
  uint8_t gyro_fs_code;
  uint8_t odr_code;
  uint32_t board_uid;
  uint16_t failsafe_ms;
  uint8_t max_samples_per_frame;
  uint8_t flags;      // HelloFlag bits
  uint8_t transport;  // TransportKind
  uint32_t session_nonce;
};

struct ImuSample {
  uint8_t seq;
  uint32_t t_us;
  int16_t gyro[3];
  int16_t accel[3];
};

struct Status {
  uint8_t flags;
  uint32_t t_us;
  uint16_t last_command_seq;
  uint32_t command_age_us;  // sent in 10 us steps, saturating
  int16_t port_cdeg;
  int16_t starboard_cdeg;
  uint16_t crc_errors;
  uint16_t commands_rejected;
};

struct Auth {
  bool present;
  uint32_t counter;
  uint8_t tag[kAuthTagBytes];
};

struct Command {
  uint16_t seq;
  int16_t port_cdeg;
  int16_t starboard_cdeg;
  uint8_t flags;
  Auth auth;
};

struct Open {
  uint8_t flags;
  uint8_t max_frame_bytes;
  Auth auth;
};

// Everything decode() can produce; `type` says which member is valid.
struct Decoded {
  uint8_t type;
  Hello hello;
  Status status;
  Command command;
  Open open;
  size_t n_samples;
  ImuSample samples[kMaxSamplesPerFrame];
};

// Encoders write one bare frame (CRC included) and return its length;
// `out` must hold kMaxFrameBytes. encode_imu returns 0 for a batch that
// cannot be one frame (empty, too many, not consecutive, or gaps over 65 ms).
size_t encode_hello(const Hello& h, uint8_t* out);
size_t encode_imu(const ImuSample* samples, size_t n, uint8_t* out);
size_t encode_status(const Status& s, uint8_t* out);
// Command and Open carry `auth` as given (the board never signs; tests do).
size_t encode_command(const Command& c, uint8_t* out);
size_t encode_open(const Open& o, uint8_t* out);

// Validates one bare frame: length limits, CRC, type, exact length.
FrameError decode(const uint8_t* data, size_t n, Decoded& out);

// The bytes an authentication tag covers: from the type through auth_counter.
inline size_t auth_signed_length(size_t frame_length) { return frame_length - 2 - kAuthTagBytes; }

// COBS: encode `n` bytes plus the trailing 0x00 into `out` (room for
// n + n/254 + 2); returns the bytes written.
size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out);
// Decode one delimiter-free chunk; returns the decoded length, 0 if invalid.
size_t cobs_decode(const uint8_t* in, size_t n, uint8_t* out);

// Byte stream -> bare frames, resynchronising at the next 0x00 after garbage.
class StreamDecoder {
 public:
  StreamDecoder();
  // Returns true when `byte` completed a frame, then available in frame().
  bool push(uint8_t byte);
  const uint8_t* frame() const { return frame_; }
  size_t frame_length() const { return frame_length_; }
  uint32_t resyncs() const { return resyncs_; }

 private:
  uint8_t buf_[kMaxEncodedBytes];
  size_t length_;
  bool discarding_;
  uint8_t frame_[kMaxFrameBytes];
  size_t frame_length_;
  uint32_t resyncs_;
};

}  // namespace hps

#endif  // HPS_PROTOCOL_H
