#include "hps_core.h"

#include "hps_sha256.h"

namespace hps {

const char* outcome_name(Outcome o) {
  switch (o) {
    case kApplied: return "applied";
    case kRejectedCrc: return "crc";
    case kRejectedTruncated: return "truncated";
    case kRejectedOversize: return "oversize";
    case kRejectedBadLength: return "bad_length";
    case kRejectedUnknownType: return "unknown_type";
    case kRejectedNotHostFrame: return "not a host frame";
    case kRejectedAuth: return "auth";
    case kRejectedRange: return "range";
    case kRejectedStale: return "stale";
    case kIgnoredOverride: return "override";
    case kOpened: return "opened";
    case kHelloOnly: return "hello only";
  }
  return "?";
}

namespace {

FrameResult result(Outcome o) {
  FrameResult r;
  r.outcome = o;
  r.reply_hello = false;
  r.open_session = false;
  r.max_frame_bytes = 0;
  return r;
}

Outcome from_error(FrameError e) {
  switch (e) {
    case kCrc: return kRejectedCrc;
    case kTruncated: return kRejectedTruncated;
    case kOversize: return kRejectedOversize;
    case kBadLength: return kRejectedBadLength;
    case kUnknownType: return kRejectedUnknownType;
    case kOk: break;
  }
  return kRejectedNotHostFrame;
}

int16_t clamp(int16_t v, int16_t lim) { return v < -lim ? static_cast<int16_t>(-lim) : v > lim ? lim : v; }

// decode() output is large; one static instance keeps it off the M0+'s small stack.
Decoded g_decoded;

}  // namespace

CommandGate::CommandGate(const GateConfig& config)
    : config_(config),
      port_cdeg_(0),
      starboard_cdeg_(0),
      have_seq_(false),
      last_seq_(0),
      applied_seq_(0),
      valid_(false),
      last_valid_us_(0),
      commanded_(false),
      override_(false),
      session_(false),
      auth_counter_(0),
      crc_errors_(0),
      rejected_(0) {}

bool CommandGate::fresh_auth(const Auth& auth, const uint8_t* raw, size_t n) {
  if (config_.key == 0) return true;
  if (!auth.present) return false;
  uint8_t nonce[4];
  for (int i = 0; i < 4; i++) nonce[i] = static_cast<uint8_t>(config_.session_nonce >> (8 * i));
  uint8_t mac[32];
  hmac_sha256(config_.key, config_.key_length, nonce, 4, raw, auth_signed_length(n), mac);
  if (!equal_constant_time(mac, auth.tag, kAuthTagBytes)) return false;
  if (auth.counter <= auth_counter_) return false;  // a replay, or out of order
  auth_counter_ = auth.counter;
  return true;
}

FrameResult CommandGate::on_frame(const uint8_t* raw, size_t n, uint32_t now_us) {
  Decoded& d = g_decoded;
  FrameError e = decode(raw, n, d);
  if (e != kOk) {
    if (e == kCrc) {
      crc_errors_++;
    } else {
      rejected_++;
    }
    return result(from_error(e));
  }
  if (d.type == kOpen) {
    if (config_.key != 0 && !d.open.auth.present) {
      FrameResult r = result(kHelloOnly);  // the host needs the nonce first
      r.reply_hello = true;
      return r;
    }
    if (!fresh_auth(d.open.auth, raw, n)) {
      rejected_++;
      return result(kRejectedAuth);
    }
    session_ = true;
    FrameResult r = result(kOpened);
    r.reply_hello = true;
    r.open_session = true;
    r.max_frame_bytes = d.open.max_frame_bytes;
    return r;
  }
  if (d.type != kCommand) {
    rejected_++;
    return result(kRejectedNotHostFrame);
  }
  const Command& c = d.command;
  if (!fresh_auth(c.auth, raw, n)) {
    rejected_++;
    return result(kRejectedAuth);
  }
  if (c.port_cdeg > kCdegLimit || c.port_cdeg < -kCdegLimit || c.starboard_cdeg > kCdegLimit ||
      c.starboard_cdeg < -kCdegLimit) {
    rejected_++;
    return result(kRejectedRange);
  }
  if (have_seq_ && !seq_newer(c.seq, last_seq_)) {
    rejected_++;
    return result(kRejectedStale);
  }
  if (override_) return result(kIgnoredOverride);
  if (c.flags & kCommandNeutral) {
    port_cdeg_ = starboard_cdeg_ = 0;
  } else {
    port_cdeg_ = clamp(c.port_cdeg, config_.fin_limit_cdeg);
    starboard_cdeg_ = clamp(c.starboard_cdeg, config_.fin_limit_cdeg);
  }
  have_seq_ = true;
  last_seq_ = applied_seq_ = c.seq;
  valid_ = true;
  last_valid_us_ = now_us;
  commanded_ = true;
  return result(kApplied);
}

void CommandGate::poll(uint32_t now_us) {
  if (valid_ && static_cast<uint32_t>(now_us - last_valid_us_) > config_.failsafe_us) {
    valid_ = false;
    have_seq_ = false;
    port_cdeg_ = starboard_cdeg_ = 0;
  }
}

void CommandGate::set_override(bool active) {
  override_ = active;
  if (active) port_cdeg_ = starboard_cdeg_ = 0;
}

Status CommandGate::status(uint32_t now_us, uint32_t t_us) const {
  Status s;
  s.flags = 0;
  if (!valid_) s.flags |= kStatusFailsafe;
  if (override_) s.flags |= kStatusOverride;
  if (session_) s.flags |= kStatusSession;
  if (commanded_) s.flags |= kStatusCommanded;
  s.t_us = t_us;
  s.last_command_seq = applied_seq_;
  s.command_age_us = valid_ ? static_cast<uint32_t>(now_us - last_valid_us_) : kCommandAgeMaxUs;
  s.port_cdeg = port_cdeg_;
  s.starboard_cdeg = starboard_cdeg_;
  s.crc_errors = crc_errors_;
  s.commands_rejected = rejected_;
  return s;
}

uint16_t fin_pulse_us(int16_t cdeg, const FinServo& servo) {
  int32_t offset = static_cast<int32_t>(cdeg) * servo.direction * servo.us_per_deg_x10;  // cdeg * 0.1 us/deg
  // cdeg * (us_per_deg_x10 / 10) / 100 = cdeg * us_per_deg_x10 / 1000, rounded half away from zero
  int32_t us = servo.center_us + (offset >= 0 ? (offset + 500) / 1000 : (offset - 500) / 1000);
  if (us < servo.min_us) us = servo.min_us;
  if (us > servo.max_us) us = servo.max_us;
  return static_cast<uint16_t>(us);
}

}  // namespace hps
