// Host tests of the firmware's portable core against the shared vectors, and of the
// main loop (hps::Board) over an in-memory HAL.
//   build/test_core ../tests/vectors/protocol_v2.json [TRACE]
// TRACE: where to write each board_rules step's outcome and gate state (make emulate compares them).
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "../hps_link/hps_board.h"
#include "../hps_link/hps_config.h"
#include "../hps_link/hps_core.h"
#include "../hps_link/hps_protocol.h"
#include "../hps_link/hps_sha256.h"
#include "check.h"
#include "host_clock.h"
#include "mini_json.h"

using json::Value;

namespace {

std::string name_of(const Value& v) { return v.has("name") ? v["name"].s() : "?"; }

void test_crc() { CHECK(hps::crc16(reinterpret_cast<const uint8_t*>("123456789"), 9) == 0x29B1); }

void test_sha256_and_hmac() {
  hps::Sha256 h;
  h.update(reinterpret_cast<const uint8_t*>("abc"), 3);
  uint8_t d[32];
  h.finish(d);
  CHECK(json::to_hex(d, 32) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  // RFC 4231 test case 2
  const char* key = "Jefe";
  const char* msg = "what do ya want for nothing?";
  uint8_t mac[32];
  hps::hmac_sha256(reinterpret_cast<const uint8_t*>(key), 4, reinterpret_cast<const uint8_t*>(msg), 10,
                   reinterpret_cast<const uint8_t*>(msg) + 10, strlen(msg) - 10, mac);
  CHECK(json::to_hex(mac, 32) == "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
  // a key longer than the block is hashed first (RFC 4231 test case 6)
  std::vector<uint8_t> long_key(131, 0xaa);
  const char* m6 = "Test Using Larger Than Block-Size Key - Hash Key First";
  hps::hmac_sha256(long_key.data(), long_key.size(), reinterpret_cast<const uint8_t*>(m6), strlen(m6), nullptr, 0,
                   mac);
  CHECK(json::to_hex(mac, 32) == "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54");
}

std::string tag_hex(const hps::Decoded& d) { return d.has_tag ? json::to_hex(d.tag, hps::kTagBytes) : ""; }
std::string want_tag(const Value& f) { return f["tag_hex"].is_null() ? "" : f["tag_hex"].s(); }

void test_frames(const Value& doc) {
  const Value& frames = doc["frames"];
  CHECK(frames.size() >= 15);
  std::vector<uint8_t> key = json::hex(doc["auth"]["key_hex"].s());
  uint32_t nonce = static_cast<uint32_t>(doc["auth"]["session_nonce"].i());
  hps::Key k = {key.data(), key.size()};
  for (const Value& v : frames.items) {
    std::string where = name_of(v);
    std::vector<uint8_t> raw = json::hex(v["hex"].s());
    hps::Decoded d;
    CHECK_MSG(hps::decode(raw.data(), raw.size(), d) == hps::kOk, where);
    const Value& f = v["fields"];
    CHECK_MSG(tag_hex(d) == want_tag(f), where + ": tag");
    uint8_t out[hps::kMaxFrameBytes];
    size_t body = 0;
    const std::string& type = v["type"].s();
    if (type == "HELLO") {
      const hps::Hello& h = d.hello;
      CHECK_MSG(h.protocol_version == f["protocol_version"].i() && h.whoami == f["whoami"].i() &&
                    h.accel_fs_code == f["accel_fs_code"].i() && h.gyro_fs_code == f["gyro_fs_code"].i() &&
                    h.odr_code == f["odr_code"].i() && h.board_uid == f["board_uid"].i() &&
                    h.failsafe_ms == f["failsafe_ms"].i() &&
                    h.max_samples_per_frame == f["max_samples_per_frame"].i() && h.flags == f["flags"].i() &&
                    h.transport == f["transport"].i() && h.session_nonce == f["session_nonce"].i() &&
                    h.reset_cause == f["reset_cause"].i() && h.last_counter == f["last_counter"].i() &&
                    h.challenge == f["challenge"].i() && h.t_us == static_cast<uint32_t>(f["t_us"].i()) &&
                    h.epoch == f["epoch"].i(),
                where);
      for (int i = 0; i < 3; i++) CHECK_MSG(h.firmware_version[i] == f["firmware_version"][i].i(), where);
      body = hps::hello_body(h, out);
    } else if (type == "IMU") {
      const Value& ss = f["samples"];
      CHECK_MSG(d.n_samples == ss.size(), where);
      for (size_t j = 0; j < d.n_samples && j < ss.size(); j++) {
        const hps::ImuSample& s = d.samples[j];
        const Value& e = ss[j];
        CHECK_MSG(s.seq == e["seq"].i() && s.t_us == static_cast<uint32_t>(e["t_us"].i()) &&
                      s.gyro[0] == e["gx"].i() && s.gyro[1] == e["gy"].i() && s.gyro[2] == e["gz"].i() &&
                      s.accel[0] == e["ax"].i() && s.accel[1] == e["ay"].i() && s.accel[2] == e["az"].i(),
                  where + " sample " + std::to_string(j));
      }
      body = hps::imu_body(d.samples, d.n_samples, out);
    } else if (type == "STATUS") {
      const hps::Status& s = d.status;
      CHECK_MSG(s.flags == f["flags"].i() && s.t_us == static_cast<uint32_t>(f["t_us"].i()) &&
                    s.last_command == f["last_command"].i() && s.port_cdeg == f["port_cdeg"].i() &&
                    s.starboard_cdeg == f["starboard_cdeg"].i() && s.crc_errors == f["crc_errors"].i() &&
                    s.commands_rejected == f["commands_rejected"].i() &&
                    s.command_age_us == static_cast<uint32_t>(f["command_age_us"].i()),
                where);
      body = hps::status_body(s, out);
    } else if (type == "HEALTH") {
      const hps::Health& h = d.health;
      CHECK_MSG(h.pass_max_ms == f["pass_max_ms"].i() && h.t_us == static_cast<uint32_t>(f["t_us"].i()) &&
                    h.queue_drops == f["queue_drops"].i() && h.stream_resyncs == f["stream_resyncs"].i() &&
                    h.tx_unsent == f["tx_unsent"].i() && h.tx_failed == f["tx_failed"].i() &&
                    h.imu_restarts == f["imu_restarts"].i(),
                where);
      body = hps::health_body(h, out);
    } else if (type == "COMMAND") {
      const hps::Command& c = d.command;
      CHECK_MSG(c.counter == static_cast<uint32_t>(f["counter"].i()) && c.port_cdeg == f["port_cdeg"].i() &&
                    c.starboard_cdeg == f["starboard_cdeg"].i() && c.flags == f["flags"].i(),
                where);
      body = hps::command_body(c, d.has_tag, out);
    } else if (type == "OPEN") {
      const hps::Open& o = d.open;
      CHECK_MSG(o.flags == f["flags"].i() && o.max_frame_bytes == f["max_frame_bytes"].i() &&
                    o.challenge == static_cast<uint32_t>(f["challenge"].i()) &&
                    o.counter == static_cast<uint32_t>(f["counter"].i()) &&
                    o.protocol_version == f["protocol_version"].i(),
                where);
      body = hps::open_body(o, d.has_tag, out);
    } else {
      CHECK_MSG(false, "unknown type " + type);
    }
    // Re-encoded, and signed with the vectors' key where the vector is signed: the same bytes.
    uint32_t frame_nonce = type == "HELLO" ? d.hello.session_nonce : nonce;
    bool telemetry = type == "IMU" || type == "STATUS" || type == "HEALTH";
    uint16_t epoch = v.has("epoch") ? static_cast<uint16_t>(v["epoch"].i()) : 0;
    size_t n = telemetry ? hps::seal_telemetry(out, body, d.has_tag ? &k : nullptr, frame_nonce, epoch)
                         : hps::seal(out, body, d.has_tag ? &k : nullptr, frame_nonce);
    CHECK_MSG(json::to_hex(out, n) == v["hex"].s(), where + ": re-encoded bytes differ");
    uint8_t enc[hps::kMaxEncodedBytes];
    size_t m = hps::cobs_encode(raw.data(), raw.size(), enc);
    CHECK_MSG(json::to_hex(enc, m) == v["cobs_hex"].s(), where + ": COBS differs");
    if (v.has("auth_valid")) {
      uint8_t tag[hps::kTagBytes];
      if (telemetry) {
        hps::telemetry_tag(raw.data(), d.signed_length, k, frame_nonce, epoch, tag);
        CHECK_MSG(memcmp(tag, d.tag, hps::kTagBytes) == 0, where + ": tag does not verify");
        hps::telemetry_tag(raw.data(), d.signed_length, k, frame_nonce, static_cast<uint16_t>(epoch + 1), tag);
        CHECK_MSG(memcmp(tag, d.tag, hps::kTagBytes) != 0, where + ": tag verifies in another epoch");
      } else {
        hps::frame_tag(raw.data(), d.signed_length, k, frame_nonce, tag);
        CHECK_MSG(memcmp(tag, d.tag, hps::kTagBytes) == 0, where + ": tag does not verify");
      }
      hps::frame_tag(raw.data(), d.signed_length, k, frame_nonce ^ 1u, tag);
      CHECK_MSG(memcmp(tag, d.tag, hps::kTagBytes) != 0, where + ": tag verifies with another nonce");
    }
  }
}

void test_errors(const Value& doc) {
  for (const Value& v : doc["errors"].items) {
    std::vector<uint8_t> raw = json::hex(v["hex"].s());
    hps::Decoded d;
    hps::FrameError e = hps::decode(raw.data(), raw.size(), d);
    CHECK_MSG(std::string(hps::frame_error_name(e)) == v["error"].s(),
              name_of(v) + ": got " + hps::frame_error_name(e));
    CHECK_MSG(d.n_samples <= hps::kMaxSamplesPerFrame, name_of(v));
  }
}

void test_streams(const Value& doc) {
  for (const Value& v : doc["streams"].items) {
    std::vector<uint8_t> data = json::hex(v["hex"].s());
    hps::StreamDecoder rx;
    std::vector<std::string> good;
    long long damaged = 0;
    for (uint8_t b : data) {
      if (!rx.push(b)) continue;
      hps::Decoded d;
      if (hps::decode(rx.frame(), rx.frame_length(), d) == hps::kOk) {
        good.push_back(json::to_hex(rx.frame(), rx.frame_length()));
      } else {
        damaged++;
      }
    }
    damaged += rx.resyncs();
    const Value& want = v["frames_hex"];
    CHECK_MSG(good.size() == want.size(), name_of(v));
    for (size_t i = 0; i < good.size() && i < want.size(); i++) CHECK_MSG(good[i] == want[i].s(), name_of(v));
    CHECK_MSG(damaged == v["damaged"].i(), name_of(v) + ": damaged " + std::to_string(damaged));
  }
}

const char* refusal_name(hps::Refusal r) {
  static const char* kNames[] = {"none", "crc", "malformed", "version", "auth", "stale", "range", "no_session"};
  return kNames[r];
}

const char* reply_name(hps::Reply r) { return r == hps::kReplyHello ? "hello" : r == hps::kReplyStatus ? "status" : "none"; }

// Each step's outcome and the gate's state after it, one line a step: make emulate holds the M0+ build's
// steps to these (test/emulate.py writes the same line from the emulated gate).
std::string trace_line(size_t case_index, size_t step_index, const std::string& outcome, hps::Reply reply, bool busy,
                       const hps::CommandGate& gate) {
  char line[256];
  std::snprintf(line, sizeof(line),
                "%zu %zu outcome=%s reply=%s busy=%d fins=%d,%d refusal=%s rejected=%u crc_errors=%u session=%d "
                "failsafe=%d override=%d last_counter=%u applied=%u challenge=%u\n",
                case_index, step_index, outcome.c_str(), reply == hps::kReplyHello ? "hello" : reply == hps::kReplyStatus ? "status" : "none",
                busy ? 1 : 0, gate.port_cdeg(), gate.starboard_cdeg(), refusal_name(gate.refusal()),
                static_cast<unsigned>(gate.rejected()), static_cast<unsigned>(gate.crc_errors()), gate.session() ? 1 : 0,
                gate.failsafe() ? 1 : 0, gate.override_active() ? 1 : 0, static_cast<unsigned>(gate.last_counter()),
                static_cast<unsigned>(gate.applied_counter()), static_cast<unsigned>(gate.challenge()));
  return line;
}

void test_board_rules(const Value& doc, std::string& trace) {
  size_t case_index = 0;
  for (const Value& c : doc["board_rules"].items) {
    size_t step_index = 0;
    std::vector<uint8_t> key;
    if (!c["key_hex"].is_null()) key = json::hex(c["key_hex"].s());
    hps::GateConfig g;
    g.fin_limit_cdeg = static_cast<int16_t>(c["fin_limit_cdeg"].i());
    g.failsafe_us = static_cast<uint32_t>(c["failsafe_ms"].i()) * 1000u;
    g.key.bytes = key.empty() ? nullptr : key.data();
    g.key.length = key.size();
    g.key_error = c.has("key_error") && c["key_error"].boolean;
    g.session_nonce = static_cast<uint32_t>(c["session_nonce"].i());
    uint32_t timeout = c.has("session_timeout_ms") ? static_cast<uint32_t>(c["session_timeout_ms"].i()) * 1000u : 0;
    hps::CommandGate gate(g);
    for (const Value& step : c["steps"].items) {
      uint32_t now = static_cast<uint32_t>(step["t_ms"].i()) * 1000u;
      std::string where = name_of(c) + " @ " + std::to_string(step["t_ms"].i()) + " ms";
      if (step.has("override")) gate.set_override(step["override"].boolean);
      bool ended = gate.poll(now, timeout);
      std::string outcome;
      hps::Reply reply = hps::kReplyNone;
      bool busy = false;
      if (!step["hex"].is_null()) {
        std::vector<uint8_t> raw = json::hex(step["hex"].s());
        hps::Origin origin = step.has("origin") ? static_cast<hps::Origin>(step["origin"].i()) : 0;
        hps::FrameResult r = gate.on_frame(raw.data(), raw.size(), now, origin);
        outcome = hps::outcome_name(r.outcome);
        reply = r.reply;
        busy = r.busy;
        if (step.has("max_frame_bytes")) CHECK_MSG(r.max_frame_bytes == step["max_frame_bytes"].i(), where);
      } else if (step.has("end_session") && step["end_session"].boolean) {
        gate.end_session();
        outcome = "session ended";
      } else {
        outcome = ended ? "session ended" : gate.failsafe() ? "failsafe" : gate.override_active() ? "override" : "none";
      }
      CHECK_MSG(outcome == step["outcome"].s(), where + ": got " + outcome);
      CHECK_MSG(gate.port_cdeg() == step["fins"][0].i() && gate.starboard_cdeg() == step["fins"][1].i(), where);
      CHECK_MSG(std::string(reply_name(reply)) == (step.has("reply") ? step["reply"].s() : "none"), where + ": reply");
      CHECK_MSG(busy == (step.has("busy") && step["busy"].boolean), where + ": busy");
      if (step.has("refusal")) CHECK_MSG(step["refusal"].s() == refusal_name(gate.refusal()), where + ": refusal");
      if (step.has("rejected")) CHECK_MSG(gate.rejected() == step["rejected"].i(), where + ": rejected");
      if (step.has("crc_errors")) CHECK_MSG(gate.crc_errors() == step["crc_errors"].i(), where + ": crc_errors");
      if (step.has("session")) CHECK_MSG(gate.session() == step["session"].boolean, where + ": session");
      if (step.has("failsafe")) CHECK_MSG(gate.failsafe() == step["failsafe"].boolean, where + ": failsafe");
      if (step.has("last_counter")) CHECK_MSG(gate.last_counter() == step["last_counter"].i(), where + ": counter");
      if (step.has("applied")) CHECK_MSG(gate.applied_counter() == step["applied"].i(), where + ": applied");
      if (step.has("challenge")) CHECK_MSG(gate.challenge() == step["challenge"].i(), where + ": challenge");
      trace += trace_line(case_index, step_index++, outcome, reply, busy, gate);
    }
    case_index++;
  }
}

void test_fin_pulses() {
  hps::FinServo s = {1500, 1, 111, 900, 2100};
  CHECK(hps::fin_pulse_us(0, s) == 1500);
  CHECK(hps::fin_pulse_us(4500, s) == 2000);  // 45 deg * 11.1 us/deg = 499.5 -> 500
  CHECK(hps::fin_pulse_us(-4500, s) == 1000);
  CHECK(hps::fin_pulse_us(9000, s) == 2100);  // clamped to the servo's travel
  s.direction = -1;
  s.center_us = 1520;                         // trim
  CHECK(hps::fin_pulse_us(1000, s) == 1409);  // 10 deg the other way: 1520 - 111
}

void test_key_checks() {
  static_assert(hps::key_hex_valid(""), "no key");
  static_assert(hps::key_hex_valid("000102030405060708090a0b0c0d0e0f"), "16 bytes");
  static_assert(!hps::key_hex_valid("000102030405060708090a0b0c0d0e0"), "odd");
  static_assert(!hps::key_hex_valid("000102030405060708090a0b0c0d0e"), "15 bytes");
  static_assert(!hps::key_hex_valid("000102030405060708090a0b0c0d0e0g"), "not hex");
  uint8_t k[32];
  CHECK(hps::parse_key_hex("000102030405060708090a0b0c0d0eFF", k, sizeof(k)) == 16 && k[15] == 0xFF);
  CHECK(hps::parse_key_hex("zz0102030405060708090a0b0c0d0eFF", k, sizeof(k)) == 0);
}

// --- the main loop over an in-memory HAL --------------------------------------------------

// Board time moves as on the Nano 33 IoT (host_clock.h): every micros() call, I2C read, send and
// SHA-256 block costs its time, so a pass ends later than it began.
struct FakeHal : hps::Hal, host_clock::Payer {
  uint32_t t = 0;
  uint8_t chip = 0x69;
  uint8_t cause = hps::kResetWatchdog;
  uint32_t next_sample = 0;
  uint32_t read_at = 0;  // when the last sample was read
  bool overridden = false;
  std::vector<std::pair<int, uint16_t>> pulses;
  std::vector<uint32_t> pulse_times;
  std::vector<std::string> lines;
  uint32_t micros() override {
    host_clock::pay_with(this);
    t += host_clock::kMicrosCallUs;
    return t;
  }
  void charge(uint32_t us) override { t += us; }
  bool imu_begin(uint8_t, uint8_t, uint8_t, uint8_t& whoami) override {
    whoami = chip;
    return true;
  }
  bool imu_read(int16_t g[3], int16_t a[3]) override {
    t += host_clock::kImuStatusReadUs;  // STATUS_REG: is a sample ready?
    if (static_cast<int32_t>(t - next_sample) < 0) return false;
    t += host_clock::kImuBurstReadUs;
    while (static_cast<int32_t>(t - next_sample) >= 0) next_sample += 9615;  // newer samples overwrite older
    read_at = t;
    g[0] = 1;
    g[1] = 2;
    g[2] = 3;
    a[0] = 0;
    a[1] = 0;
    a[2] = 16393;
    return true;
  }
  void servo_write_us(int fin, uint16_t us) override {
    pulses.push_back(std::make_pair(fin, us));
    pulse_times.push_back(t);
  }
  bool override_active() override { return overridden; }
  void led(bool) override {}
  void watchdog_kick() override {}
  void log_line(const char* text) override { lines.push_back(text); }
  uint8_t reset_cause() override { return cause; }
};

struct FakeTransport : hps::Transport {
  uint8_t kind_;
  size_t default_max;
  bool present = true;
  uint32_t stall_us = 0;  // each poll() takes this long, as a blocking radio would
  FakeHal* hal = nullptr;
  uint64_t from = 0, last_from = 0, bound = 0;
  bool has_session = false;
  struct In {
    std::vector<uint8_t> bytes;
    uint64_t sender;
  };
  std::vector<In> inbox;
  std::vector<std::vector<uint8_t>> sent, replies;
  explicit FakeTransport(uint8_t k, size_t max_frame = hps::kMaxFrameBytes) : kind_(k), default_max(max_frame) {}
  uint8_t kind() const override { return kind_; }
  void poll() override {
    if (hal) hal->t += stall_us;
  }
  size_t receive(uint8_t* frame, size_t cap) override {
    if (inbox.empty() || inbox.front().bytes.size() > cap) return 0;
    size_t n = inbox.front().bytes.size();
    memcpy(frame, inbox.front().bytes.data(), n);
    last_from = inbox.front().sender;
    inbox.erase(inbox.begin());
    return n;
  }
  uint64_t sender() const override { return last_from; }
  void send(const uint8_t* frame, size_t n) override {
    spend();
    if (kind_ != hps::kTransportUdp || has_session) sent.push_back(std::vector<uint8_t>(frame, frame + n));
  }
  void reply(const uint8_t* frame, size_t n) override {
    spend();
    replies.push_back(std::vector<uint8_t>(frame, frame + n));
  }
  void spend() {
    host_clock::charge(kind_ == hps::kTransportUdp   ? host_clock::kUdpSendUs
              : kind_ == hps::kTransportBle ? host_clock::kBleNotifyUs
                                            : host_clock::kUsbSendUs);
  }
  void bind_session() override {
    bound = last_from;
    has_session = true;
  }
  void unbind_session() override { has_session = false; }
  bool connected() override { return present; }
  size_t default_max_frame() const override { return default_max; }
  void push(const std::vector<uint8_t>& f, uint64_t who = 0) { inbox.push_back(In{f, who}); }
  size_t count(uint8_t type) const {
    size_t c = 0;
    for (const auto& f : sent) c += f[0] == type;
    return c;
  }
};

hps::BoardConfig board_config() {
  hps::BoardConfig c;
  c.firmware_version[0] = 0;
  c.firmware_version[1] = 2;
  c.firmware_version[2] = 0;
  c.accel_fs_code = 0;
  c.gyro_fs_code = 0;
  c.odr_code = 4;
  c.failsafe_ms = 300;
  c.fin_limit_cdeg = 4500;
  c.fins[0] = {1500, 1, 111, 900, 2100};
  c.fins[1] = {1500, -1, 111, 900, 2100};
  c.key.bytes = nullptr;
  c.key.length = 0;
  c.key_error = false;
  c.board_uid = 42;
  c.override_input = true;
  return c;
}

void run_for(hps::Board& b, FakeHal& hal, uint32_t us) {
  uint32_t end = hal.t + us;
  while (static_cast<int32_t>(end - hal.t) > 0) {
    hal.t += 500;  // loop() every 0.5 ms
    b.poll();
  }
}

const uint8_t kKey[16] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15};

hps::BoardConfig keyed_board_config() {
  hps::BoardConfig c = board_config();
  c.key.bytes = kKey;
  c.key.length = sizeof(kKey);
  return c;
}

std::vector<uint8_t> command(uint32_t counter, int16_t port, int16_t stbd, uint8_t flags = 0, uint32_t nonce = 0,
                             bool sign = false) {
  hps::Command c = {flags, counter, port, stbd};
  uint8_t out[hps::kMaxFrameBytes];
  hps::Key k = {kKey, sizeof(kKey)};
  size_t n = hps::seal(out, hps::command_body(c, sign, out), sign ? &k : nullptr, nonce);
  return std::vector<uint8_t>(out, out + n);
}

std::vector<uint8_t> open_frame(uint32_t challenge, uint8_t max_frame = 0, uint32_t counter = 0, uint32_t nonce = 0,
                                bool sign = false, uint8_t flags = 0) {
  hps::Open o = {flags, hps::kProtocolVersion, max_frame, challenge, counter};
  uint8_t out[hps::kMaxFrameBytes];
  hps::Key k = {kKey, sizeof(kKey)};
  size_t n = hps::seal(out, hps::open_body(o, sign, out), sign ? &k : nullptr, nonce);
  return std::vector<uint8_t>(out, out + n);
}

hps::Decoded decoded(const std::vector<uint8_t>& f) {
  hps::Decoded d;
  CHECK(hps::decode(f.data(), f.size(), d) == hps::kOk);
  return d;
}

void test_board_loop_usb() {
  FakeHal hal;
  FakeTransport usb(hps::kTransportUsb);
  hps::Board board(hal, board_config(), 0x1234);
  board.add_transport(usb, 1);
  CHECK(board.begin());
  CHECK(hal.pulses.size() == 2 && hal.pulses[0].second == 1500 && hal.pulses[1].second == 1500);  // neutral at boot
  run_for(board, hal, 1000000);
  CHECK(usb.count(hps::kImu) >= 103 && usb.count(hps::kImu) <= 105);  // 104 Hz, one sample a frame
  CHECK(usb.count(hps::kStatus) == 4 || usb.count(hps::kStatus) == 5);
  CHECK(usb.count(hps::kHello) >= 1);  // USB repeats HELLO
  usb.push(command(1, 1000, -1000));   // no session yet: refused
  run_for(board, hal, 20000);
  CHECK(board.gate().port_cdeg() == 0 && board.gate().refusal() == hps::kRefusalNoSession);
  usb.push(open_frame(77));
  run_for(board, hal, 2000);
  CHECK(!usb.replies.empty() && decoded(usb.replies.back()).hello.challenge == 77);
  CHECK(decoded(usb.replies.back()).hello.reset_cause == hps::kResetWatchdog);
  usb.push(command(2, 1000, -1000));
  run_for(board, hal, 20000);
  CHECK(board.gate().port_cdeg() == 1000);
  bool port_moved = false;
  for (const auto& p : hal.pulses) port_moved |= p.first == 0 && p.second == 1611;  // +10 deg * 11.1
  CHECK(port_moved);
  run_for(board, hal, 350000);  // no command for longer than the failsafe time
  CHECK(board.gate().failsafe() && hal.pulses[hal.pulses.size() - 1].second == 1500 &&
        hal.pulses[hal.pulses.size() - 2].second == 1500);
  usb.push(command(3, 1000, -1000));
  hal.overridden = true;
  for (int ms = 0; ms < 25; ms++) {  // the switch is read (and debounced) in the 1 kHz interrupt
    board.failsafe_interrupt();
    run_for(board, hal, 1000);
  }
  CHECK(board.gate().port_cdeg() == 0 && board.gate().override_active());
  hal.overridden = false;
  for (int ms = 0; ms < 25; ms++) board.failsafe_interrupt();
  usb.push(command(4, 500, -500));
  run_for(board, hal, 2000);
  CHECK(board.gate().port_cdeg() == 500);
  size_t replies = usb.replies.size();
  usb.push(command(5, 0, 0, hps::kCommandClose));  // the host leaves: neutral and STATUS at once
  run_for(board, hal, 1000);
  CHECK(board.gate().port_cdeg() == 0 && !board.gate().session());
  CHECK(usb.replies.size() == replies + 1 && usb.replies.back()[0] == hps::kStatus);
  CHECK(decoded(usb.replies.back()).status.last_command == 5);
  usb.push(open_frame(1));
  run_for(board, hal, 2000);
  CHECK(board.gate().session());
  usb.present = false;  // the host closed the port
  run_for(board, hal, 2000);
  CHECK(!board.gate().session());  // no DTR: the session ends
}

// What one BLE packet carries (docs/protocol.md, "BLE"): the board's frame sizes against the vectors'.
void test_ble_packet_sizes(const Value& doc) {
  const Value& b = doc["ble_packets"];
  const Value& f = b["frame_bytes"];
  CHECK(f["imu_one_sample"].i() == static_cast<long long>(hps::kImuFirstBytes));
  CHECK(f["imu_one_sample_keyed"].i() == static_cast<long long>(hps::kImuFirstBytes + hps::kTagBytes));
  CHECK(f["imu_next_sample"].i() == static_cast<long long>(hps::kImuNextBytes));
  CHECK(f["status"].i() == static_cast<long long>(hps::kStatusBytes));
  CHECK(f["status_keyed"].i() == static_cast<long long>(hps::kStatusBytes + hps::kTagBytes));
  CHECK(f["health"].i() == static_cast<long long>(hps::kHealthBytes));
  CHECK(f["health_keyed"].i() == static_cast<long long>(hps::kHealthBytes + hps::kTagBytes));
  CHECK(f["hello"].i() == static_cast<long long>(hps::kHelloBytes));
  CHECK(f["hello_keyed"].i() == static_cast<long long>(hps::kMaxHelloBytes));
  CHECK(f["command"].i() == static_cast<long long>(hps::kCommandBytes));
  CHECK(f["command_keyed"].i() == static_cast<long long>(hps::kCommandBytes + hps::kTagBytes));
  CHECK(f["open"].i() == static_cast<long long>(hps::kOpenBytes));
  CHECK(f["open_keyed"].i() == static_cast<long long>(hps::kOpenBytes + 4 + hps::kTagBytes));
  CHECK(b["default_payload"].i() == 20 && b["default_mtu"].i() - b["att_header_bytes"].i() == 20);
  CHECK(b["keyed_min_payload"].i() == static_cast<long long>(hps::kImuFirstBytes + hps::kTagBytes));
  CHECK(static_cast<long long>(hps::kMaxFrameBytes) == 247 - b["att_header_bytes"].i());
}

// The BLE transport's receive() is a FrameQueue filled by ArduinoBLE's written handler: an OPEN and
// the tick's COMMAND written in one BLE.poll() must both reach the board, in order.
// The sketch's BleTransport is hps::QueuedTransport<4, 32> with ArduinoBLE's calls: this is it without them.
struct QueuedTransport : hps::QueuedTransport<4, 32> {
  hps::FrameQueue<4, 32>& queue = queue_;
  std::vector<std::vector<uint8_t>> sent;
  uint8_t kind() const override { return hps::kTransportBle; }
  void send(const uint8_t* frame, size_t n) override { sent.push_back(std::vector<uint8_t>(frame, frame + n)); }
  bool connected() override { return true; }
  size_t default_max_frame() const override { return 20; }
  void write(const std::vector<uint8_t>& f) { written(f.data(), f.size()); }
};

void test_writes_in_one_radio_poll_all_reach_the_board_in_order() {
  FakeHal hal;
  QueuedTransport ble;
  hps::Board board(hal, board_config(), 0x1234);
  board.add_transport(ble, 16);
  CHECK(board.begin());
  run_for(board, hal, 10000);
  ble.write(open_frame(5, 244));
  ble.write(command(1, 700, -700));  // the same connection event
  run_for(board, hal, 2000);
  CHECK(board.gate().session() && board.gate().port_cdeg() == 700);
  for (uint32_t c = 2; c <= 7; c++) ble.write(command(c, static_cast<int16_t>(110 * c), 0));  // 6 > depth 4
  CHECK(ble.queue.dropped() == 2);
  run_for(board, hal, 2000);
  CHECK(board.gate().port_cdeg() == 770 && board.gate().refusal() == hps::kRefusalNone);  // the newest four, in order
  uint8_t out[8];
  std::vector<uint8_t> long_frame(40, 0xAB);
  ble.queue.push(long_frame.data(), 40);  // cut to the value's 32 bytes, as ArduinoBLE does
  CHECK(ble.queue.pop(out, sizeof(out)) == sizeof(out) + 1);  // longer than the reader takes: oversize
  CHECK(ble.queue.pop(out, sizeof(out)) == 0);
  ble.queue.push(long_frame.data(), 0);  // an empty write is not a frame: it must not hide the next one
  ble.queue.push(long_frame.data(), 5);
  CHECK(ble.queue.pop(out, sizeof(out)) == 5);
}

std::vector<hps::Health> healths(const std::vector<std::vector<uint8_t>>& sent) {
  std::vector<hps::Health> out;
  for (const auto& f : sent) {
    if (f[0] == hps::kHealth) out.push_back(decoded(f).health);
  }
  return out;
}

// HEALTH goes once a second, only to a host whose opening OPEN asked for it (an older host never does),
// and stops when that host goes; the next host says in its own OPEN.
void test_health_goes_only_to_a_host_that_asked() {
  FakeHal hal;
  FakeTransport usb(hps::kTransportUsb);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(usb, 1);
  CHECK(board.begin());
  usb.push(open_frame(1, 0));  // an OPEN of a host that predates HEALTH
  run_for(board, hal, 3000000);
  CHECK(board.gate().session() && usb.count(hps::kHealth) == 0);
  usb.push(open_frame(2, 0, 0, 0, false, hps::kOpenHealth));
  usb.sent.clear();
  run_for(board, hal, 3050000);
  std::vector<hps::Health> h = healths(usb.sent);
  CHECK_MSG(h.size() >= 3 && h.size() <= 4, "HEALTH frames in 3.05 s: " + std::to_string(h.size()));
  for (size_t k = 1; k < h.size(); k++) CHECK(h[k].t_us - h[k - 1].t_us >= 999000 && h[k].t_us - h[k - 1].t_us <= 1001000);
  for (const auto& f : usb.sent) CHECK(f[0] != hps::kHealth || f.size() == hps::kHealthBytes);
  usb.present = false;  // the host closed the port
  run_for(board, hal, 1000000);
  usb.present = true;  // another host, which has not asked
  usb.sent.clear();
  run_for(board, hal, 2500000);
  CHECK(usb.count(hps::kImu) > 100 && usb.count(hps::kHealth) == 0);
}

// A USB stream whose host stops reading: writes time out and take fewer bytes than the frame.
struct ShortStream : hps::ByteStream {
  std::vector<uint8_t> in;
  size_t at = 0;
  bool full = false;
  size_t written = 0;
  int read_byte() override { return at < in.size() ? in[at++] : -1; }
  size_t write_bytes(const uint8_t*, size_t n) override {
    written += full ? 0 : n;
    return full ? n / 2 : n;
  }
  bool host_present() override { return true; }
  void push(const std::vector<uint8_t>& bytes) { in.insert(in.end(), bytes.begin(), bytes.end()); }
  void push_frame(const std::vector<uint8_t>& f) {
    uint8_t enc[hps::kMaxEncodedBytes];
    size_t n = hps::cobs_encode(f.data(), f.size(), enc);
    push(std::vector<uint8_t>(enc, enc + n));
  }
};

struct QueuedTransport;
void write_commands(QueuedTransport& ble, uint32_t first, uint32_t last);

// The board's own losses reach the host in HEALTH: the BLE queue's drops, a USB stream's garbage and its
// writes that timed out, telemetry too long for the host, the IMU's restarts, and the longest loop pass.
void test_health_counts_what_the_board_lost();

void test_board_batches_to_the_hosts_frame_size() {
  FakeHal hal;
  FakeTransport radio(hps::kTransportBle, 20);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(radio, 16);
  board.begin();
  run_for(board, hal, 200000);
  for (const auto& f : radio.sent) CHECK(f.size() <= 20);  // default MTU: one sample each
  CHECK(radio.count(hps::kHello) == 0);                    // HELLO is not repeated on BLE
  radio.push(open_frame(5, 244));
  radio.sent.clear();
  run_for(board, hal, 500000);
  size_t biggest = 0;
  for (const auto& f : radio.sent) {
    hps::Decoded d = decoded(f);
    if (d.type == hps::kImu && d.n_samples > biggest) biggest = d.n_samples;
  }
  CHECK(biggest == 2);  // 15 ms flush limit at 104 Hz: two samples, never more
  CHECK(radio.replies.size() == 1 && radio.replies[0][0] == hps::kHello);  // the reply to OPEN
}

// A loop() that runs back to back, as on the board: board time moves only by what each pass spends.
void run_back_to_back(hps::Board& b, FakeHal& hal, uint32_t us, FakeTransport& host, uint64_t who, uint32_t nonce,
                      uint32_t& counter) {
  uint32_t end = hal.t + us;
  uint32_t next_command = hal.t;
  while (static_cast<int32_t>(end - hal.t) > 0) {
    if (static_cast<int32_t>(hal.t - next_command) >= 0) {  // the host's 25 Hz COMMAND (UDP's default rate)
      host.push(command(++counter, 100, -100, 0, nonce, true), who);
      next_command += 40000;
    }
    b.poll();
  }
}

// Issue 25: with a clock that moves inside a pass, `now - samples[0].t_us` underflowed for the sample
// read in the same pass, so every IMU frame carried one sample. At 104 Hz the 15 ms rule batches two.
void test_samples_are_batched_on_a_clock_that_moves(uint8_t kind, uint8_t cap) {
  FakeHal hal;
  FakeTransport radio(kind, kind == hps::kTransportBle ? 20 : hps::kMaxFrameBytes);
  const uint32_t nonce = 0x5EED;
  hps::Board board(hal, keyed_board_config(), nonce);  // a radio build carries a key
  board.add_transport(radio, cap);
  CHECK(board.begin());
  radio.push(open_frame(5, 244, 1, nonce, true), 0xA);
  uint32_t counter = 1;
  run_back_to_back(board, hal, 100000, radio, 0xA, nonce, counter);
  CHECK(board.gate().session());
  radio.sent.clear();
  const uint32_t span_us = 2000000;
  run_back_to_back(board, hal, span_us, radio, 0xA, nonce, counter);
  size_t frames = 0, samples = 0;
  for (const auto& f : radio.sent) {
    hps::Decoded d = decoded(f);
    if (d.type != hps::kImu) continue;
    frames++;
    samples += d.n_samples;
  }
  double per_frame = frames ? static_cast<double>(samples) / static_cast<double>(frames) : 0.0;
  double sent_per_s = static_cast<double>(radio.sent.size()) * 1e6 / span_us;
  std::printf("moving clock, %s at 104 Hz: %.2f samples per IMU frame, %.1f samples/s, %.1f frames/s sent\n",
              kind == hps::kTransportBle ? "BLE" : "UDP", per_frame, static_cast<double>(samples) * 1e6 / span_us,
              sent_per_s);
  CHECK_MSG(per_frame >= 1.8, "samples per IMU frame: " + std::to_string(per_frame));
  CHECK_MSG(samples >= 2 * 103 && samples <= 2 * 105, "every sample sent: " + std::to_string(samples));
  CHECK(board.gate().refusal() == hps::kRefusalNone && board.gate().port_cdeg() == 100);
}

void test_a_keyed_board_never_sends_a_notification_the_mtu_would_cut() {
  FakeHal hal;
  FakeTransport radio(hps::kTransportBle, 20);
  hps::BoardConfig c = keyed_board_config();
  const uint32_t nonce = 0x5EED;
  hps::Board board(hal, c, nonce);
  board.add_transport(radio, 16);
  board.begin();
  run_for(board, hal, 300000);
  CHECK(radio.sent.empty() && board.unsent_frames() > 0);  // a signed IMU frame is 28 bytes: not sent
  radio.push(open_frame(5, 244, 1, nonce, true));
  run_for(board, hal, 300000);
  CHECK(radio.count(hps::kImu) > 10);
  for (const auto& f : radio.sent) CHECK(f.size() <= 244);
}

void write_commands(QueuedTransport& ble, uint32_t first, uint32_t last) {
  for (uint32_t c = first; c <= last; c++) ble.write(command(c, 100, -100));
}

void test_health_counts_what_the_board_lost() {
  FakeHal hal;
  ShortStream stream;
  hps::StreamTransport usb(stream);
  QueuedTransport ble;
  hps::Board board(hal, board_config(), 7);
  board.add_transport(usb, 1);
  board.add_transport(ble, 16);
  CHECK(board.begin());
  ble.write(open_frame(3, 20, 0, 0, false, hps::kOpenHealth));
  run_for(board, hal, 2000);
  CHECK(board.gate().session());
  write_commands(ble, 1, 6);  // six writes before the loop reads: the queue keeps four, drops two
  stream.push({0x13, 0x37, 0xFF, 0x00, 0x01, 0x00});  // two runs of garbage on USB
  run_for(board, hal, 1100000);
  CHECK(board.gate().last_counter() == 6 && board.gate().refusal() == hps::kRefusalNone);
  std::vector<hps::Health> h = healths(ble.sent);
  CHECK_MSG(h.size() == 1, "HEALTH frames: " + std::to_string(h.size()));
  if (h.size() != 1) return;
  CHECK_MSG(h[0].queue_drops == 2 && h[0].stream_resyncs == 2 && h[0].tx_failed == 0 && h[0].imu_restarts == 0,
            "queue " + std::to_string(h[0].queue_drops) + " resyncs " + std::to_string(h[0].stream_resyncs) +
                " failed " + std::to_string(h[0].tx_failed));
  stream.full = true;  // the USB host stops reading: every HELLO, IMU and STATUS write times out
  run_for(board, hal, 1000000);
  stream.full = false;
  h = healths(ble.sent);
  CHECK(h.size() == 2);
  if (h.size() != 2) return;
  CHECK_MSG(h[1].tx_failed >= 90, "tx_failed " + std::to_string(h[1].tx_failed));  // ~104 IMU, 5 STATUS, 1 HELLO a second
  CHECK(h[1].queue_drops == 2 && h[1].stream_resyncs == 2);
}

// A pass held up in a radio library (here: 40 ms in the transport's poll) shows in HEALTH's pass_max_ms,
// and the next HEALTH, after passes back to normal, no longer does.
void test_health_reports_the_longest_pass() {
  FakeHal hal;
  FakeTransport radio(hps::kTransportBle, 20);
  radio.hal = &hal;
  hps::Board board(hal, board_config(), 7);
  board.add_transport(radio, 16);
  CHECK(board.begin());
  radio.push(open_frame(3, 244, 0, 0, false, hps::kOpenHealth));
  run_for(board, hal, 500000);
  radio.stall_us = 40000;
  board.poll();
  radio.stall_us = 0;
  run_for(board, hal, 600000);
  run_for(board, hal, 1000000);
  std::vector<hps::Health> h = healths(radio.sent);
  CHECK_MSG(h.size() == 2, "HEALTH frames: " + std::to_string(h.size()));
  if (h.size() != 2) return;
  CHECK_MSG(h[0].pass_max_ms >= 40 && h[0].pass_max_ms <= 44, "pass_max_ms " + std::to_string(h[0].pass_max_ms));
  CHECK_MSG(h[1].pass_max_ms <= 2, "pass_max_ms after " + std::to_string(h[1].pass_max_ms));
}

void test_board_refuses_an_unknown_imu_and_takes_the_tr_c() {
  FakeHal hal;
  hal.chip = 0x42;
  FakeTransport usb(hps::kTransportUsb);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(usb, 1);
  CHECK(!board.begin());
  run_for(board, hal, 3000000);
  CHECK(usb.count(hps::kImu) == 0);
  CHECK(!hal.lines.empty() && hal.lines[0].find("0x42") != std::string::npos);
  bool fault_flag = false;
  for (const auto& f : usb.sent) {
    hps::Decoded d = decoded(f);
    if (d.type == hps::kStatus) fault_flag |= (d.status.flags & hps::kStatusImuFault) != 0;
  }
  CHECK(fault_flag);
  FakeHal tr;
  tr.chip = 0x6A;  // LSM6DS3TR-C: register-compatible
  FakeTransport usb2(hps::kTransportUsb);
  hps::Board b2(tr, board_config(), 7);
  b2.add_transport(usb2, 1);
  CHECK(b2.begin());
  run_for(b2, tr, 100000);
  CHECK(usb2.count(hps::kImu) > 5);
}

void test_samples_are_timed_at_the_read_and_missed_ones_counted() {
  FakeHal hal;
  FakeTransport usb(hps::kTransportUsb);
  usb.hal = &hal;
  hps::Board board(hal, board_config(), 7);
  board.add_transport(usb, 1);
  board.begin();
  run_for(board, hal, 100000);
  usb.sent.clear();
  usb.stall_us = 30000;  // the radio holds the loop up 30 ms per pass: three sample periods
  run_for(board, hal, 200000);
  std::vector<hps::ImuSample> got;
  for (const auto& f : usb.sent) {
    hps::Decoded d = decoded(f);
    if (d.type == hps::kImu) got.push_back(d.samples[0]);
  }
  CHECK(got.size() >= 4);
  for (size_t i = 1; i < got.size(); i++) {
    uint32_t dt = got[i].t_us - got[i - 1].t_us;
    uint8_t dseq = static_cast<uint8_t>(got[i].seq - got[i - 1].seq);
    CHECK_MSG(dseq == (dt + 4807) / 9615, "seq steps by the periods elapsed: " + std::to_string(dseq));
    CHECK(dseq >= 3);
  }
  CHECK(got.back().t_us == hal.read_at || got.back().t_us + 30500 >= hal.read_at);  // stamped at the read
}

void test_hello_does_not_burst_after_a_slow_start() {
  FakeHal hal;
  FakeTransport usb(hps::kTransportUsb);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(usb, 1);
  board.begin();
  hal.t += 5000000;  // setup() took 5 s (a radio starting)
  board.poll();
  board.poll();
  CHECK(usb.count(hps::kHello) == 1);
  run_for(board, hal, 1100000);
  CHECK(usb.count(hps::kHello) == 2);
}

void test_the_failsafe_interrupt_centres_the_fins_while_the_loop_is_stuck() {
  FakeHal hal;
  FakeTransport usb(hps::kTransportUsb);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(usb, 1);
  board.begin();
  usb.push(open_frame(1));
  usb.push(command(1, 2000, -2000));
  for (int ms = 0; ms < 5; ms++) {
    hal.t += 1000;
    board.poll();
    board.failsafe_interrupt();
  }
  CHECK(hal.pulses.back().second != 1500);
  uint32_t stuck_at = hal.t;  // the loop never runs again: only the interrupt does
  size_t before = hal.pulses.size();
  for (int ms = 0; ms < 400; ms++) {
    hal.t += 1000;
    board.failsafe_interrupt();
  }
  CHECK(hal.pulses.size() == before + 2);  // one neutral pulse per fin, once
  CHECK(hal.pulses[before].second == 1500 && hal.pulses[before + 1].second == 1500);
  uint32_t after_ms = (hal.pulse_times[before] - stuck_at) / 1000;
  CHECK_MSG(after_ms >= 294 && after_ms <= 300, "neutral " + std::to_string(after_ms) + " ms after the last command");
  board.poll();  // the loop resumes: it keeps the fins neutral
  CHECK(hal.pulses.back().second == 1500);
  usb.push(command(2, 1000, -1000));  // and a new command moves them again
  board.poll();
  CHECK(hal.pulses.back().second != 1500);
  // Stuck again; and the first thing the loop reads when it resumes is the very command it last applied.
  for (int ms = 0; ms < 400; ms++) {
    hal.t += 1000;
    board.failsafe_interrupt();
  }
  CHECK(hal.pulses.back().second == 1500);
  usb.push(command(3, 1000, -1000));
  board.poll();
  CHECK_MSG(hal.pulses[hal.pulses.size() - 2].second != 1500 && hal.pulses.back().second != 1500,
            "the same command, after the interrupt centred the fins, reaches the servos again");
}

void test_the_epoch_counts_board_time_wraps_into_telemetry_tags() {
  FakeHal hal;
  hal.t = 0xFFFFF000u;  // 4 ms before micros() wraps
  hal.next_sample = hal.t;
  FakeTransport usb(hps::kTransportUsb);
  hps::BoardConfig c = keyed_board_config();
  hps::Board board(hal, c, 0x77);
  board.add_transport(usb, 1);
  board.begin();
  run_for(board, hal, 40000);  // across the wrap
  hps::Key k = {kKey, sizeof(kKey)};
  int before = 0, after = 0;
  for (const auto& f : usb.sent) {
    hps::Decoded d = decoded(f);
    if (d.type != hps::kImu) continue;
    uint16_t epoch = d.samples[0].t_us >= 0xF0000000u ? 0 : 1;
    uint8_t tag[hps::kTagBytes];
    hps::telemetry_tag(f.data(), d.signed_length, k, 0x77, epoch, tag);
    CHECK_MSG(memcmp(tag, d.tag, hps::kTagBytes) == 0, "signed in epoch " + std::to_string(epoch));
    (epoch ? after : before)++;
  }
  CHECK(before > 0 && after > 0);
  usb.push(open_frame(5));
  run_for(board, hal, 2000);
  hps::Decoded h = decoded(usb.replies.back());
  CHECK(h.hello.epoch == 1 && h.hello.t_us < 0x10000000u);  // HELLO says where board time is
}

void test_one_udp_holder_and_its_idle_timeout() {
  FakeHal hal;
  FakeTransport udp(hps::kTransportUdp);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(udp, 4);
  board.begin();
  run_for(board, hal, 100000);
  CHECK(udp.sent.empty());  // nobody to stream to
  udp.push(open_frame(1), 0xA);
  udp.push(command(1, 100, -100), 0xA);
  run_for(board, hal, 100000);
  CHECK(udp.has_session && udp.bound == 0xA && udp.count(hps::kImu) > 3);
  udp.push(open_frame(2), 0xB);  // a second host while the first is active: busy
  run_for(board, hal, 2000);
  CHECK(udp.bound == 0xA && (decoded(udp.replies.back()).hello.flags & hps::kHelloBusy));
  udp.push(command(2, 900, -900), 0xB);
  run_for(board, hal, 2000);
  CHECK(board.gate().port_cdeg() == 0 || board.gate().port_cdeg() == 100);  // B's command never applied
  CHECK(board.gate().refusal() == hps::kRefusalNoSession);
  run_for(board, hal, 2100000);  // A falls silent: after 2 s the session ends and streaming stops
  CHECK(!board.gate().session() && !udp.has_session);
  size_t sent = udp.sent.size();
  run_for(board, hal, 100000);
  CHECK(udp.sent.size() == sent);
}

void test_a_keyed_board_signs_everything_and_a_bad_key_refuses_everything() {
  FakeHal hal;
  FakeTransport usb(hps::kTransportUsb);
  hps::BoardConfig c = keyed_board_config();
  const uint32_t nonce = 0x5EED;
  hps::Board board(hal, c, nonce);
  board.add_transport(usb, 1);
  board.begin();
  usb.push(open_frame(9, 0, 1, nonce, true));
  usb.push(command(2, 300, -300, 0, nonce, true));
  run_for(board, hal, 300000);
  CHECK(board.gate().port_cdeg() == 300);
  hps::Key k = {kKey, sizeof(kKey)};
  size_t types = 0;
  for (const auto& f : usb.sent) {
    hps::Decoded d = decoded(f);
    CHECK(d.has_tag);
    uint8_t tag[hps::kTagBytes];
    if (d.type == hps::kHello) {
      hps::frame_tag(f.data(), d.signed_length, k, nonce, tag);
    } else {
      hps::telemetry_tag(f.data(), d.signed_length, k, nonce, 0, tag);  // board time has not wrapped yet
    }
    CHECK(memcmp(tag, d.tag, hps::kTagBytes) == 0);
    types |= 1u << d.type;
  }
  CHECK(types == ((1u << hps::kHello) | (1u << hps::kImu) | (1u << hps::kStatus)));
  FakeHal hal2;
  FakeTransport usb2(hps::kTransportUsb);
  hps::BoardConfig bad = board_config();
  bad.key_error = true;
  hps::Board b2(hal2, bad, nonce);
  b2.add_transport(usb2, 1);
  b2.begin();
  usb2.push(open_frame(9));
  usb2.push(open_frame(9, 0, 1, nonce, true));
  usb2.push(command(2, 300, -300));
  usb2.push(command(3, 300, -300, 0, nonce, true));
  run_for(b2, hal2, 50000);
  CHECK(b2.gate().port_cdeg() == 0 && !b2.gate().session() && b2.gate().rejected() == 3);
  CHECK(decoded(usb2.replies.at(0)).hello.flags & hps::kHelloKeyError);
}

std::string read_file(const char* path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace

int main(int argc, char** argv) {
  const char* path = argc > 1 ? argv[1] : "../tests/vectors/protocol_v2.json";
  std::string text = read_file(path);
  if (text.empty()) {
    std::fprintf(stderr, "cannot read the vectors at %s\n", path);
    return 2;
  }
  Value doc = json::Parser(text).parse();
  CHECK(doc["protocol_version"].i() == hps::kProtocolVersion);
  test_crc();
  test_sha256_and_hmac();
  test_frames(doc);
  test_errors(doc);
  test_streams(doc);
  std::string trace;
  test_board_rules(doc, trace);
  if (argc > 2) {  // make emulate: the host build's outcomes, for the M0+ build's to match
    std::ofstream out(argv[2]);
    out << trace;
    CHECK_MSG(out.good(), std::string("cannot write the trace to ") + argv[2]);
  }
  test_fin_pulses();
  test_key_checks();
  test_board_loop_usb();
  test_ble_packet_sizes(doc);
  test_writes_in_one_radio_poll_all_reach_the_board_in_order();
  test_board_batches_to_the_hosts_frame_size();
  test_a_keyed_board_never_sends_a_notification_the_mtu_would_cut();
  test_health_goes_only_to_a_host_that_asked();
  test_health_counts_what_the_board_lost();
  test_health_reports_the_longest_pass();
  test_samples_are_batched_on_a_clock_that_moves(hps::kTransportUdp, 4);
  test_samples_are_batched_on_a_clock_that_moves(hps::kTransportBle, 16);
  test_board_refuses_an_unknown_imu_and_takes_the_tr_c();
  test_samples_are_timed_at_the_read_and_missed_ones_counted();
  test_hello_does_not_burst_after_a_slow_start();
  test_the_failsafe_interrupt_centres_the_fins_while_the_loop_is_stuck();
  test_the_epoch_counts_board_time_wraps_into_telemetry_tags();
  test_one_udp_holder_and_its_idle_timeout();
  test_a_keyed_board_signs_everything_and_a_bad_key_refuses_everything();
  std::printf("firmware core: %d checks, %d failed\n", check::checks(), check::failures());
  return check::failures() == 0 ? 0 : 1;
}
