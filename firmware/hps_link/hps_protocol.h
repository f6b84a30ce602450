// Wire protocol v2, board side. docs/protocol.md is the authority; this file
// and hpsctl/core/protocol.py both pass tests/vectors/protocol_v2.json.
//
// Portable C++11: fixed-width types, no Arduino headers, no heap, no exceptions.
#ifndef HPS_PROTOCOL_H
#define HPS_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

namespace hps {

const uint8_t kProtocolVersion = 2;
const size_t kMaxFrameBytes = 244;  // ATT_MTU 247 minus the notification header
const size_t kMaxSamplesPerFrame = 16;
const size_t kImuFirstBytes = 20;
const size_t kImuNextBytes = 14;
const size_t kTagBytes = 8;
const int16_t kCdegLimit = 9000;  // beyond +-90.00 deg a command is malformed
const size_t kHelloBytes = 38;    // + kTagBytes with a key
const size_t kStatusBytes = 20;   // + kTagBytes with a key
const size_t kHealthBytes = 18;   // + kTagBytes with a key
const uint16_t kPassStepMs = 4;   // HEALTH's pass_max unit: 255 steps (1020 ms) outlast the 1 s watchdog
const size_t kCommandBytes = 12;  // + kTagBytes with AUTH
const size_t kOpenBytes = 10;     // + 4 (counter) + kTagBytes with AUTH
const size_t kMaxHelloBytes = kHelloBytes + kTagBytes;
const uint32_t kCommandAgeMaxUs = 0xFFFFul * 10ul;
const uint32_t kBatchFlushUs = 15000;  // a batched sample never waits longer than this
// COBS adds one byte per 254 plus one, and the stream adds the 0x00 delimiter.
const size_t kMaxEncodedBytes = kMaxFrameBytes + kMaxFrameBytes / 254 + 2;

enum FrameType { kHello = 0x01, kImu = 0x02, kStatus = 0x03, kHealth = 0x04, kCommand = 0x10, kOpen = 0x11 };
enum HelloFlag {
  kHelloAuthRequired = 0x01,
  kHelloOverrideInput = 0x02,
  kHelloKeyError = 0x04,
  kHelloBusy = 0x08,
  kHelloOpened = 0x40,  // the recipient holds the session (bits 4-5 of the byte are the transport)
  kHelloNonceRandom = 0x80  // the session nonce holds the ATECC608A's random bits, not the boot counter's alone
};
const uint8_t kHelloFlagBits = 0xCF;
enum TransportKind { kTransportUsb = 0, kTransportUdp = 1, kTransportBle = 2 };
enum StatusFlag {
  kStatusFailsafe = 0x01,
  kStatusOverride = 0x02,
  kStatusImuFault = 0x04,
  kStatusSession = 0x08,
  kStatusCommanded = 0x10
};
// Why the board last refused a host frame: STATUS flags bits 5-7.
enum Refusal {
  kRefusalNone = 0,
  kRefusalCrc = 1,
  kRefusalMalformed = 2,
  kRefusalVersion = 3,
  kRefusalAuth = 4,
  kRefusalStale = 5,
  kRefusalRange = 6,
  kRefusalNoSession = 7
};
enum CommandFlag { kCommandNeutral = 0x01, kCommandClose = 0x02, kCommandAuth = 0x80 };
// OPEN's flags: AUTH is kCommandAuth's bit. A board without HEALTH frames ignores kOpenHealth.
enum OpenFlag { kOpenHealth = 0x01 };
// SAMD21 PM.RCAUSE bits, as HELLO reports them.
enum ResetCause {
  kResetPowerOn = 0x01,
  kResetBrownOut12 = 0x02,
  kResetBrownOut33 = 0x04,
  kResetPin = 0x10,
  kResetWatchdog = 0x20,
  kResetSoftware = 0x40
};

enum FrameError { kOk = 0, kTruncated, kOversize, kCrc, kUnknownType, kBadLength, kVersion };
const char* frame_error_name(FrameError e);

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR.
uint16_t crc16(const uint8_t* data, size_t n);

// A link key; a null pointer means "no key".
struct Key {
  const uint8_t* bytes;
  size_t length;
};
struct HmacPads;  // hps_sha256.h: a key with its HMAC pads absorbed (CommandGate makes them at boot)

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
  uint8_t reset_cause;    // ResetCause bits
  uint32_t last_counter;  // the highest host counter accepted this boot
  uint32_t challenge;     // of the OPEN this HELLO answers
  uint32_t t_us;          // board time when it was made
  uint16_t epoch;         // wraps of board time since boot, at t_us
};

struct ImuSample {
  uint8_t seq;
  uint32_t t_us;
  int16_t gyro[3];
  int16_t accel[3];
};

struct Status {
  uint8_t flags;  // StatusFlag bits, and the Refusal code in bits 5-7
  uint32_t t_us;
  uint16_t last_command;    // low 16 bits of the counter of the last applied COMMAND
  uint32_t command_age_us;  // sent in 10 us steps, saturating
  int16_t port_cdeg;
  int16_t starboard_cdeg;
  uint16_t crc_errors;
  uint16_t commands_rejected;
};

// What the board itself lost (docs/protocol.md, HEALTH): running totals since boot, sent wrapping at 2^16.
struct Health {
  uint16_t pass_max_ms;  // the longest loop pass since the previous HEALTH; sent in kPassStepMs steps, rounded down
  uint32_t t_us;
  uint16_t queue_drops;     // host frames a transport's receive queue dropped, full (BLE)
  uint16_t stream_resyncs;  // USB: runs of bytes that were not a frame
  uint16_t tx_unsent;       // telemetry longer than the host takes, not sent
  uint16_t tx_failed;       // frames the medium did not take
  uint16_t imu_restarts;
};

struct Command {
  uint8_t flags;
  uint32_t counter;
  int16_t port_cdeg;
  int16_t starboard_cdeg;
};

struct Open {
  uint8_t flags;
  uint8_t protocol_version;
  uint8_t max_frame_bytes;
  uint32_t challenge;
  uint32_t counter;  // only with AUTH
};

// Everything decode() can produce; `type` says which member is valid.
struct Decoded {
  uint8_t type;
  Hello hello;
  Status status;
  Health health;
  Command command;
  Open open;
  bool has_tag;
  uint8_t tag[kTagBytes];
  size_t signed_length;  // the bytes a tag covers: from the type up to the tag
  size_t n_samples;      // never more than kMaxSamplesPerFrame
  ImuSample samples[kMaxSamplesPerFrame];  // last: an overrun would leave the object, where ASan sees it
};

// Frame bodies (no tag, no CRC) into `out`, which must hold kMaxFrameBytes; they return
// the body's length (hello_body, imu_body: 0 for a batch that cannot be one frame:
// empty, too many, not consecutive, or gaps over 65 ms).
size_t hello_body(const Hello& h, uint8_t* out);
size_t imu_body(const ImuSample* samples, size_t n, uint8_t* out);
size_t status_body(const Status& s, uint8_t* out);
size_t health_body(const Health& h, uint8_t* out);
size_t command_body(const Command& c, bool authenticated, uint8_t* out);
size_t open_body(const Open& o, bool authenticated, uint8_t* out);

// Ends a body: the tag (with a key: HMAC-SHA256(key, nonce_le32 || body)[:8]) and the CRC.
// Returns the frame's length; 0 for an empty body. For HELLO, OPEN, COMMAND.
size_t seal(uint8_t* out, size_t body_length, const Key* key, uint32_t nonce);
// The same for telemetry (IMU, STATUS, HEALTH), whose tag also covers the board-time epoch:
// HMAC-SHA256(key, nonce_le32 || epoch_le16 || body)[:8]. The epoch is not sent.
size_t seal_telemetry(uint8_t* out, size_t body_length, const Key* key, uint32_t nonce, uint16_t epoch);
// The tag a frame of `signed_length` bytes should carry, for checking one (telemetry: with its epoch).
void frame_tag(const uint8_t* frame, size_t signed_length, const Key& key, uint32_t nonce, uint8_t tag[kTagBytes]);
void telemetry_tag(const uint8_t* frame, size_t signed_length, const Key& key, uint32_t nonce, uint16_t epoch,
                   uint8_t tag[kTagBytes]);
// The same from a key's precomputed pads: two compressions a tag fewer (the board's own path).
size_t seal_with_pads(uint8_t* out, size_t body_length, const HmacPads* pads, uint32_t nonce);
size_t seal_telemetry_with_pads(uint8_t* out, size_t body_length, const HmacPads* pads, uint32_t nonce,
                                uint16_t epoch);
void frame_tag(const uint8_t* frame, size_t signed_length, const HmacPads& pads, uint32_t nonce,
               uint8_t tag[kTagBytes]);

// Validates one bare frame in the spec's order: length limits, CRC, type, version, exact length.
FrameError decode(const uint8_t* data, size_t n, Decoded& out);

// COBS: encode `n` bytes plus the trailing 0x00 into `out` (room for
// n + n/254 + 2); returns the bytes written.
size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out);
// Decode one delimiter-free chunk into `out` (room for `capacity`); returns the decoded
// length, 0 if invalid or too long.
size_t cobs_decode(const uint8_t* in, size_t n, uint8_t* out, size_t capacity);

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
