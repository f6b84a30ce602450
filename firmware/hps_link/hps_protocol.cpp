#include "hps_protocol.h"

#include <string.h>

#include "hps_sha256.h"

namespace hps {

namespace {

// Explicit little-endian packing: the same bytes on the M0+ and on x86-64.
void put16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
void put32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
uint16_t get16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
int16_t geti16(const uint8_t* p) { return static_cast<int16_t>(get16(p)); }
uint32_t get32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}

void put_raw(uint8_t* p, const ImuSample& s) {
  for (int i = 0; i < 3; i++) put16(p + 2 * i, static_cast<uint16_t>(s.gyro[i]));
  for (int i = 0; i < 3; i++) put16(p + 6 + 2 * i, static_cast<uint16_t>(s.accel[i]));
}

void get_raw(const uint8_t* p, ImuSample& s) {
  for (int i = 0; i < 3; i++) s.gyro[i] = geti16(p + 2 * i);
  for (int i = 0; i < 3; i++) s.accel[i] = geti16(p + 6 + 2 * i);
}

FrameError expect(size_t n, size_t want) {
  if (n < want) return kTruncated;
  if (n > want) return kOversize;
  return kOk;
}

// A board frame is `plain` bytes, or `plain` + a tag.
FrameError board_length(size_t n, size_t plain, bool& tagged) {
  tagged = n == plain + kTagBytes;
  if (n == plain || tagged) return kOk;
  if (n < plain) return kTruncated;
  if (n > plain + kTagBytes) return kOversize;
  return kBadLength;
}

void take_tag(const uint8_t* d, size_t n, bool tagged, Decoded& out) {
  out.has_tag = tagged;
  out.signed_length = tagged ? n - 2 - kTagBytes : n - 2;
  if (tagged) memcpy(out.tag, d + n - 2 - kTagBytes, kTagBytes);
}

}  // namespace

const char* frame_error_name(FrameError e) {
  switch (e) {
    case kOk: return "ok";
    case kTruncated: return "truncated";
    case kOversize: return "oversize";
    case kCrc: return "crc";
    case kUnknownType: return "unknown_type";
    case kBadLength: return "bad_length";
    case kVersion: return "version";
  }
  return "?";
}

uint16_t crc16(const uint8_t* data, size_t n) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < n; i++) {
    crc ^= static_cast<uint16_t>(data[i] << 8);
    for (int b = 0; b < 8; b++) {
      crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
    }
  }
  return crc;
}

namespace {

// One of `pads` (the board's, made at boot) or `key` (absorbed again) signs.
void tag_of(const uint8_t* frame, size_t signed_length, const HmacPads* pads, const Key* key, const uint8_t* prefix,
            size_t prefix_length, uint8_t tag[kTagBytes]) {
  uint8_t mac[32];
  if (pads != 0) {
    hmac_sha256(*pads, prefix, prefix_length, frame, signed_length, mac);
  } else {
    hmac_sha256(key->bytes, key->length, prefix, prefix_length, frame, signed_length, mac);
  }
  memcpy(tag, mac, kTagBytes);
}

void tag_telemetry(const uint8_t* frame, size_t signed_length, const HmacPads* pads, const Key* key, uint32_t nonce,
                   uint16_t epoch, uint8_t tag[kTagBytes]) {
  uint8_t prefix[6];
  put32(prefix, nonce);
  put16(prefix + 4, epoch);
  tag_of(frame, signed_length, pads, key, prefix, 6, tag);
}

void tag_frame(const uint8_t* frame, size_t signed_length, const HmacPads* pads, const Key* key, uint32_t nonce,
               uint8_t tag[kTagBytes]) {
  uint8_t prefix[4];
  put32(prefix, nonce);
  tag_of(frame, signed_length, pads, key, prefix, 4, tag);
}

size_t finish(uint8_t* out, size_t body) {
  put16(out + body, crc16(out, body));
  return body + 2;
}

// The tag (when there is a key: `pads`, or `key` with bytes) and the CRC after a body.
size_t seal_any(uint8_t* out, size_t body, const HmacPads* pads, const Key* key, uint32_t nonce, bool telemetry,
                uint16_t epoch) {
  if (body == 0) return 0;
  if (key != 0 && key->bytes == 0) key = 0;
  if (pads != 0 || key != 0) {
    if (telemetry) {
      tag_telemetry(out, body, pads, key, nonce, epoch, out + body);
    } else {
      tag_frame(out, body, pads, key, nonce, out + body);
    }
    body += kTagBytes;
  }
  return finish(out, body);
}

}  // namespace

void frame_tag(const uint8_t* frame, size_t signed_length, const Key& key, uint32_t nonce, uint8_t tag[kTagBytes]) {
  tag_frame(frame, signed_length, 0, &key, nonce, tag);
}

void frame_tag(const uint8_t* frame, size_t signed_length, const HmacPads& pads, uint32_t nonce,
               uint8_t tag[kTagBytes]) {
  tag_frame(frame, signed_length, &pads, 0, nonce, tag);
}

void telemetry_tag(const uint8_t* frame, size_t signed_length, const Key& key, uint32_t nonce, uint16_t epoch,
                   uint8_t tag[kTagBytes]) {
  tag_telemetry(frame, signed_length, 0, &key, nonce, epoch, tag);
}

size_t seal(uint8_t* out, size_t body, const Key* key, uint32_t nonce) {
  return seal_any(out, body, 0, key, nonce, false, 0);
}

size_t seal_telemetry(uint8_t* out, size_t body, const Key* key, uint32_t nonce, uint16_t epoch) {
  return seal_any(out, body, 0, key, nonce, true, epoch);
}

size_t seal_with_pads(uint8_t* out, size_t body, const HmacPads* pads, uint32_t nonce) {
  return seal_any(out, body, pads, 0, nonce, false, 0);
}

size_t seal_telemetry_with_pads(uint8_t* out, size_t body, const HmacPads* pads, uint32_t nonce, uint16_t epoch) {
  return seal_any(out, body, pads, 0, nonce, true, epoch);
}

size_t hello_body(const Hello& h, uint8_t* out) {
  out[0] = kHello;
  out[1] = h.protocol_version;
  memcpy(out + 2, h.firmware_version, 3);
  out[5] = h.whoami;
  out[6] = h.accel_fs_code;
  out[7] = h.gyro_fs_code;
  out[8] = h.odr_code;
  put32(out + 9, h.board_uid);
  put16(out + 13, h.failsafe_ms);
  out[15] = h.max_samples_per_frame;
  out[16] = static_cast<uint8_t>((h.flags & kHelloFlagBits) | ((h.transport & 0x03) << 4));
  put32(out + 17, h.session_nonce);
  out[21] = h.reset_cause;
  put32(out + 22, h.last_counter);
  put32(out + 26, h.challenge);
  put32(out + 30, h.t_us);
  put16(out + 34, h.epoch);
  return 36;
}

size_t imu_body(const ImuSample* s, size_t n, uint8_t* out) {
  if (n == 0 || n > kMaxSamplesPerFrame) return 0;
  out[0] = kImu;
  out[1] = s[0].seq;
  put32(out + 2, s[0].t_us);
  put_raw(out + 6, s[0]);
  size_t at = 18;
  for (size_t k = 1; k < n; k++) {
    uint32_t dt = s[k].t_us - s[k - 1].t_us;
    if (dt > 0xFFFF || s[k].seq != static_cast<uint8_t>(s[k - 1].seq + 1)) return 0;
    put16(out + at, static_cast<uint16_t>(dt));
    put_raw(out + at + 2, s[k]);
    at += kImuNextBytes;
  }
  return at;
}

size_t status_body(const Status& s, uint8_t* out) {
  uint32_t age = s.command_age_us < kCommandAgeMaxUs ? s.command_age_us : kCommandAgeMaxUs;
  out[0] = kStatus;
  out[1] = s.flags;
  put32(out + 2, s.t_us);
  put16(out + 6, s.last_command);
  put16(out + 8, static_cast<uint16_t>(age / 10));
  put16(out + 10, static_cast<uint16_t>(s.port_cdeg));
  put16(out + 12, static_cast<uint16_t>(s.starboard_cdeg));
  put16(out + 14, s.crc_errors);
  put16(out + 16, s.commands_rejected);
  return 18;
}

size_t health_body(const Health& h, uint8_t* out) {
  out[0] = kHealth;
  uint16_t steps = static_cast<uint16_t>(h.pass_max_ms / kPassStepMs);
  out[1] = static_cast<uint8_t>(steps < 255 ? steps : 255);
  put32(out + 2, h.t_us);
  put16(out + 6, h.queue_drops);
  put16(out + 8, h.stream_resyncs);
  put16(out + 10, h.tx_unsent);
  put16(out + 12, h.tx_failed);
  put16(out + 14, h.imu_restarts);
  return 16;
}

size_t command_body(const Command& c, bool authenticated, uint8_t* out) {
  out[0] = kCommand;
  out[1] = static_cast<uint8_t>(authenticated ? (c.flags | kCommandAuth) : (c.flags & ~kCommandAuth));
  put32(out + 2, c.counter);
  put16(out + 6, static_cast<uint16_t>(c.port_cdeg));
  put16(out + 8, static_cast<uint16_t>(c.starboard_cdeg));
  return 10;
}

size_t open_body(const Open& o, bool authenticated, uint8_t* out) {
  out[0] = kOpen;
  out[1] = static_cast<uint8_t>(authenticated ? (o.flags | kCommandAuth) : (o.flags & ~kCommandAuth));
  out[2] = o.protocol_version;
  out[3] = o.max_frame_bytes;
  put32(out + 4, o.challenge);
  if (!authenticated) return 8;
  put32(out + 8, o.counter);
  return 12;
}

FrameError decode(const uint8_t* d, size_t n, Decoded& out) {
  if (n > kMaxFrameBytes) return kOversize;
  if (n < 3) return kTruncated;
  if (get16(d + n - 2) != crc16(d, n - 2)) return kCrc;
  out.type = d[0];
  out.has_tag = false;
  out.n_samples = 0;
  FrameError e;
  bool tagged = false;
  switch (d[0]) {
    case kImu: {
      if (n < kImuFirstBytes) return kTruncated;
      size_t extra;
      if ((n - kImuFirstBytes) % kImuNextBytes == 0) {
        extra = (n - kImuFirstBytes) / kImuNextBytes;
      } else if (n >= kImuFirstBytes + kTagBytes && (n - kImuFirstBytes - kTagBytes) % kImuNextBytes == 0) {
        extra = (n - kImuFirstBytes - kTagBytes) / kImuNextBytes;
        tagged = true;
      } else {
        return kBadLength;
      }
      if (extra + 1 > kMaxSamplesPerFrame) return kOversize;  // a 244-byte frame has the shape of 17
      ImuSample* s = out.samples;
      s[0].seq = d[1];
      s[0].t_us = get32(d + 2);
      get_raw(d + 6, s[0]);
      for (size_t k = 1; k <= extra; k++) {
        const uint8_t* p = d + 18 + (k - 1) * kImuNextBytes;
        s[k].seq = static_cast<uint8_t>(s[k - 1].seq + 1);
        s[k].t_us = s[k - 1].t_us + get16(p);
        get_raw(p + 2, s[k]);
      }
      out.n_samples = extra + 1;
      take_tag(d, n, tagged, out);
      return kOk;
    }
    case kStatus: {
      if ((e = board_length(n, kStatusBytes, tagged)) != kOk) return e;
      Status& s = out.status;
      s.flags = d[1];
      s.t_us = get32(d + 2);
      s.last_command = get16(d + 6);
      s.command_age_us = static_cast<uint32_t>(get16(d + 8)) * 10u;
      s.port_cdeg = geti16(d + 10);
      s.starboard_cdeg = geti16(d + 12);
      s.crc_errors = get16(d + 14);
      s.commands_rejected = get16(d + 16);
      take_tag(d, n, tagged, out);
      return kOk;
    }
    case kHealth: {
      if ((e = board_length(n, kHealthBytes, tagged)) != kOk) return e;
      Health& h = out.health;
      h.pass_max_ms = static_cast<uint16_t>(d[1] * kPassStepMs);
      h.t_us = get32(d + 2);
      h.queue_drops = get16(d + 6);
      h.stream_resyncs = get16(d + 8);
      h.tx_unsent = get16(d + 10);
      h.tx_failed = get16(d + 12);
      h.imu_restarts = get16(d + 14);
      take_tag(d, n, tagged, out);
      return kOk;
    }
    case kHello: {
      if (n >= 4 && d[1] != kProtocolVersion) return kVersion;
      if ((e = board_length(n, kHelloBytes, tagged)) != kOk) return e;
      Hello& h = out.hello;
      h.protocol_version = d[1];
      memcpy(h.firmware_version, d + 2, 3);
      h.whoami = d[5];
      h.accel_fs_code = d[6];
      h.gyro_fs_code = d[7];
      h.odr_code = d[8];
      h.board_uid = get32(d + 9);
      h.failsafe_ms = get16(d + 13);
      h.max_samples_per_frame = d[15];
      h.flags = d[16] & kHelloFlagBits;
      h.transport = (d[16] >> 4) & 0x03;
      h.session_nonce = get32(d + 17);
      h.reset_cause = d[21];
      h.last_counter = get32(d + 22);
      h.challenge = get32(d + 26);
      h.t_us = get32(d + 30);
      h.epoch = get16(d + 34);
      take_tag(d, n, tagged, out);
      return kOk;
    }
    case kCommand: {
      if (n < kCommandBytes) return kTruncated;
      Command& c = out.command;
      c.flags = d[1];
      tagged = (c.flags & kCommandAuth) != 0;
      if ((e = expect(n, kCommandBytes + (tagged ? kTagBytes : 0))) != kOk) return e;
      c.counter = get32(d + 2);
      c.port_cdeg = geti16(d + 6);
      c.starboard_cdeg = geti16(d + 8);
      take_tag(d, n, tagged, out);
      return kOk;
    }
    case kOpen: {
      if (n >= 5 && d[2] != kProtocolVersion) return kVersion;
      if (n < kOpenBytes) return kTruncated;
      Open& o = out.open;
      o.flags = d[1];
      tagged = (o.flags & kCommandAuth) != 0;
      if ((e = expect(n, kOpenBytes + (tagged ? 4 + kTagBytes : 0))) != kOk) return e;
      o.protocol_version = d[2];
      o.max_frame_bytes = d[3];
      o.challenge = get32(d + 4);
      o.counter = tagged ? get32(d + 8) : 0;
      take_tag(d, n, tagged, out);
      return kOk;
    }
    default:
      return kUnknownType;
  }
}

size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out) {
  size_t code_at = 0, w = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < n; i++) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = w++;
      code = 1;
    } else {
      out[w++] = in[i];
      if (++code == 0xFF) {
        out[code_at] = code;
        code_at = w++;
        code = 1;
      }
    }
  }
  out[code_at] = code;
  out[w++] = 0;
  return w;
}

size_t cobs_decode(const uint8_t* in, size_t n, uint8_t* out, size_t capacity) {
  size_t r = 0, w = 0;
  while (r < n) {
    uint8_t code = in[r++];
    if (code == 0 || r + code - 1 > n) return 0;
    for (uint8_t i = 1; i < code; i++) {
      if (w == capacity) return 0;
      out[w++] = in[r++];
    }
    if (code != 0xFF && r < n) {
      if (w == capacity) return 0;
      out[w++] = 0;
    }
  }
  return w;
}

StreamDecoder::StreamDecoder() : length_(0), discarding_(false), frame_length_(0), resyncs_(0) {}

bool StreamDecoder::push(uint8_t byte) {
  if (byte != 0) {
    if (discarding_) return false;
    if (length_ == sizeof(buf_)) {  // longer than any frame: drop it up to the next 0x00
      discarding_ = true;
      length_ = 0;
      resyncs_++;
      return false;
    }
    buf_[length_++] = byte;
    return false;
  }
  if (discarding_) {
    discarding_ = false;
    return false;
  }
  size_t n = length_;
  length_ = 0;
  if (n == 0) return false;  // an empty chunk between delimiters
  if (n > kMaxFrameBytes + kMaxFrameBytes / 254 + 1) {
    resyncs_++;
    return false;
  }
  frame_length_ = cobs_decode(buf_, n, frame_, sizeof(frame_));
  if (frame_length_ == 0) {
    resyncs_++;
    return false;
  }
  return true;
}

}  // namespace hps
