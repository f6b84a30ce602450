// Host tests of the firmware's portable core against the shared vectors.
//   build/test_core ../tests/vectors/protocol_v2.json
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "../hps_link/hps_board.h"
#include "../hps_link/hps_core.h"
#include "../hps_link/hps_protocol.h"
#include "../hps_link/hps_sha256.h"
#include "check.h"
#include "mini_json.h"

using json::Value;

namespace {

std::string name_of(const Value& v) { return v.has("name") ? v["name"].s() : "?"; }

void check_auth(const hps::Auth& a, const Value& f, const std::string& where) {
  if (f["auth"].is_null()) {
    CHECK_MSG(!a.present, where);
    return;
  }
  CHECK_MSG(a.present, where);
  CHECK_MSG(a.counter == static_cast<uint32_t>(f["auth"]["counter"].i()), where);
  CHECK_MSG(json::to_hex(a.tag, hps::kAuthTagBytes) == f["auth"]["tag_hex"].s(), where);
}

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

void test_frames(const Value& doc) {
  const Value& frames = doc["frames"];
  CHECK(frames.size() >= 10);
  for (const Value& v : frames.items) {
    std::string where = name_of(v);
    std::vector<uint8_t> raw = json::hex(v["hex"].s());
    hps::Decoded d;
    CHECK_MSG(hps::decode(raw.data(), raw.size(), d) == hps::kOk, where);
    const Value& f = v["fields"];
    uint8_t out[hps::kMaxFrameBytes];
    size_t n = 0;
    const std::string& type = v["type"].s();
    if (type == "HELLO") {
      const hps::Hello& h = d.hello;
      CHECK_MSG(h.protocol_version == f["protocol_version"].i() && h.whoami == f["whoami"].i() &&
                    h.accel_fs_code == f["accel_fs_code"].i() && h.gyro_fs_code == f["gyro_fs_code"].i() &&
                    h.odr_code == f["odr_code"].i() && h.board_uid == f["board_uid"].i() &&
                    h.failsafe_ms == f["failsafe_ms"].i() &&
                    h.max_samples_per_frame == f["max_samples_per_frame"].i() && h.flags == f["flags"].i() &&
                    h.transport == f["transport"].i() && h.session_nonce == f["session_nonce"].i(),
                where);
      for (int i = 0; i < 3; i++) CHECK_MSG(h.firmware_version[i] == f["firmware_version"][i].i(), where);
      n = hps::encode_hello(h, out);
    } else if (type == "IMU") {
      const Value& ss = f["samples"];
      CHECK_MSG(d.n_samples == ss.size(), where);
      for (size_t k = 0; k < d.n_samples && k < ss.size(); k++) {
        const hps::ImuSample& s = d.samples[k];
        const Value& e = ss[k];
        CHECK_MSG(s.seq == e["seq"].i() && s.t_us == static_cast<uint32_t>(e["t_us"].i()) &&
                      s.gyro[0] == e["gx"].i() && s.gyro[1] == e["gy"].i() && s.gyro[2] == e["gz"].i() &&
                      s.accel[0] == e["ax"].i() && s.accel[1] == e["ay"].i() && s.accel[2] == e["az"].i(),
                  where + " sample " + std::to_string(k));
      }
      n = hps::encode_imu(d.samples, d.n_samples, out);
    } else if (type == "STATUS") {
      const hps::Status& s = d.status;
      CHECK_MSG(s.flags == f["flags"].i() && s.t_us == static_cast<uint32_t>(f["t_us"].i()) &&
                    s.last_command_seq == f["last_command_seq"].i() && s.port_cdeg == f["port_cdeg"].i() &&
                    s.starboard_cdeg == f["starboard_cdeg"].i() && s.crc_errors == f["crc_errors"].i() &&
                    s.commands_rejected == f["commands_rejected"].i() &&
                    s.command_age_us == static_cast<uint32_t>(f["command_age_us"].i()),
                where);
      n = hps::encode_status(s, out);
    } else if (type == "COMMAND") {
      const hps::Command& c = d.command;
      CHECK_MSG(c.seq == f["seq"].i() && c.port_cdeg == f["port_cdeg"].i() &&
                    c.starboard_cdeg == f["starboard_cdeg"].i() && c.flags == f["flags"].i(),
                where);
      check_auth(c.auth, f, where);
      n = hps::encode_command(c, out);
    } else if (type == "OPEN") {
      const hps::Open& o = d.open;
      CHECK_MSG(o.flags == f["flags"].i() && o.max_frame_bytes == f["max_frame_bytes"].i(), where);
      check_auth(o.auth, f, where);
      n = hps::encode_open(o, out);
    } else {
      CHECK_MSG(false, "unknown type " + type);
    }
    CHECK_MSG(json::to_hex(out, n) == v["hex"].s(), where + ": re-encoded bytes differ");
    uint8_t enc[hps::kMaxEncodedBytes];
    size_t m = hps::cobs_encode(raw.data(), raw.size(), enc);
    CHECK_MSG(json::to_hex(enc, m) == v["cobs_hex"].s(), where + ": COBS differs");
    if (v.has("auth_valid")) {
      std::vector<uint8_t> key = json::hex(doc["auth"]["key_hex"].s());
      uint32_t nonce = static_cast<uint32_t>(doc["auth"]["session_nonce"].i());
      uint8_t nb[4] = {static_cast<uint8_t>(nonce), static_cast<uint8_t>(nonce >> 8),
                       static_cast<uint8_t>(nonce >> 16), static_cast<uint8_t>(nonce >> 24)};
      uint8_t mac[32];
      hps::hmac_sha256(key.data(), key.size(), nb, 4, raw.data(), hps::auth_signed_length(raw.size()), mac);
      CHECK_MSG(json::to_hex(mac, 8) == f["auth"]["tag_hex"].s(), where + ": tag");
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

void test_board_rules(const Value& doc) {
  for (const Value& c : doc["board_rules"].items) {
    std::vector<uint8_t> key;
    if (!c["key_hex"].is_null()) key = json::hex(c["key_hex"].s());
    hps::GateConfig g;
    g.fin_limit_cdeg = static_cast<int16_t>(c["fin_limit_cdeg"].i());
    g.failsafe_us = static_cast<uint32_t>(c["failsafe_ms"].i()) * 1000u;
    g.key = key.empty() ? nullptr : key.data();
    g.key_length = key.size();
    g.session_nonce = c.has("session_nonce") ? static_cast<uint32_t>(c["session_nonce"].i()) : 0;
    hps::CommandGate gate(g);
    for (const Value& step : c["steps"].items) {
      uint32_t now = static_cast<uint32_t>(step["t_ms"].i()) * 1000u;
      std::string where = name_of(c) + " @ " + std::to_string(step["t_ms"].i()) + " ms";
      if (step.has("override")) gate.set_override(step["override"].boolean);
      gate.poll(now);
      std::string outcome = step.has("override") && step["override"].boolean ? "override" : "none";
      if (!step["hex"].is_null()) {
        std::vector<uint8_t> raw = json::hex(step["hex"].s());
        hps::FrameResult r = gate.on_frame(raw.data(), raw.size(), now);
        outcome = hps::outcome_name(r.outcome);
        if (step.has("max_frame_bytes")) CHECK_MSG(r.max_frame_bytes == step["max_frame_bytes"].i(), where);
      } else if (outcome == "none") {
        outcome = gate.failsafe() ? "failsafe" : "none";
      }
      CHECK_MSG(outcome == step["outcome"].s(), where + ": got " + outcome);
      CHECK_MSG(gate.port_cdeg() == step["fins"][0].i() && gate.starboard_cdeg() == step["fins"][1].i(), where);
    }
  }
}

void test_fin_pulses() {
  hps::FinServo s = {1500, 1, 111, 900, 2100};
  CHECK(hps::fin_pulse_us(0, s) == 1500);
  CHECK(hps::fin_pulse_us(4500, s) == 2000);   // 45 deg * 11.1 us/deg = 499.5 -> 500
  CHECK(hps::fin_pulse_us(-4500, s) == 1000);
  CHECK(hps::fin_pulse_us(9000, s) == 2100);   // clamped to the servo's travel
  s.direction = -1;
  s.center_us = 1520;                          // trim
  CHECK(hps::fin_pulse_us(1000, s) == 1409);   // 10 deg the other way: 1520 - 111
}

// --- the main loop over an in-memory HAL --------------------------------------------------

struct FakeHal : hps::Hal {
  uint32_t t = 0;
  uint8_t chip = 0x69;
  uint32_t next_sample = 0;
  bool overridden = false;
  std::vector<std::pair<int, uint16_t>> pulses;
  std::vector<std::string> lines;
  uint32_t micros() override { return t; }
  bool imu_begin(uint8_t, uint8_t, uint8_t, uint8_t& whoami) override {
    whoami = chip;
    return true;
  }
  bool imu_read(int16_t g[3], int16_t a[3]) override {
    if (static_cast<int32_t>(t - next_sample) < 0) return false;
    next_sample += 9615;
    g[0] = 1;
    g[1] = 2;
    g[2] = 3;
    a[0] = 0;
    a[1] = 0;
    a[2] = 16393;
    return true;
  }
  void servo_write_us(int fin, uint16_t us) override { pulses.push_back(std::make_pair(fin, us)); }
  bool override_active() override { return overridden; }
  void led(bool) override {}
  void watchdog_kick() override {}
  void log_line(const char* text) override { lines.push_back(text); }
};

struct FakeTransport : hps::Transport {
  uint8_t kind_;
  size_t default_max;
  std::vector<std::vector<uint8_t>> inbox, sent;
  explicit FakeTransport(uint8_t k, size_t max_frame = hps::kMaxFrameBytes) : kind_(k), default_max(max_frame) {}
  uint8_t kind() const override { return kind_; }
  size_t receive(uint8_t* frame, size_t cap) override {
    if (inbox.empty() || inbox.front().size() > cap) return 0;
    size_t n = inbox.front().size();
    memcpy(frame, inbox.front().data(), n);
    inbox.erase(inbox.begin());
    return n;
  }
  void send(const uint8_t* frame, size_t n) override { sent.push_back(std::vector<uint8_t>(frame, frame + n)); }
  bool streaming() override { return true; }
  size_t default_max_frame() const override { return default_max; }
  size_t count(uint8_t type) const {
    size_t c = 0;
    for (const auto& f : sent) c += f[0] == type;
    return c;
  }
};

hps::BoardConfig board_config() {
  hps::BoardConfig c;
  c.firmware_version[0] = 0;
  c.firmware_version[1] = 1;
  c.firmware_version[2] = 0;
  c.accel_fs_code = 0;
  c.gyro_fs_code = 0;
  c.odr_code = 4;
  c.failsafe_ms = 300;
  c.fin_limit_cdeg = 4500;
  c.fins[0] = {1500, 1, 111, 900, 2100};
  c.fins[1] = {1500, -1, 111, 900, 2100};
  c.key = nullptr;
  c.key_length = 0;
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

std::vector<uint8_t> command(uint16_t seq, int16_t port, int16_t stbd) {
  hps::Command c = {seq, port, stbd, 0, {false, 0, {0}}};
  uint8_t out[hps::kMaxFrameBytes];
  size_t n = hps::encode_command(c, out);
  return std::vector<uint8_t>(out, out + n);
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
  usb.inbox.push_back(command(1, 1000, -1000));
  run_for(board, hal, 20000);
  CHECK(hal.pulses.back().second == 1389 || hal.pulses.back().second == 1611);
  CHECK(board.gate().port_cdeg() == 1000);
  bool port_moved = false;
  for (const auto& p : hal.pulses) port_moved |= p.first == 0 && p.second == 1611;  // +10 deg * 11.1
  CHECK(port_moved);
  run_for(board, hal, 350000);  // no command for longer than the failsafe time
  CHECK(board.gate().failsafe() && hal.pulses[hal.pulses.size() - 1].second == 1500 &&
        hal.pulses[hal.pulses.size() - 2].second == 1500);
  usb.inbox.push_back(command(2, 1000, -1000));
  hal.overridden = true;
  run_for(board, hal, 20000);
  CHECK(board.gate().port_cdeg() == 0 && board.gate().override_active());
  hps::Decoded d;
  CHECK(hps::decode(usb.sent.back().data(), usb.sent.back().size(), d) == hps::kOk);
}

void test_board_batches_to_the_hosts_frame_size() {
  FakeHal hal;
  FakeTransport radio(hps::kTransportBle, 20);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(radio, 16);
  board.begin();
  run_for(board, hal, 200000);
  for (const auto& f : radio.sent) CHECK(f.size() <= 20);  // default MTU: one sample each
  CHECK(radio.count(hps::kHello) == 0);                    // HELLO is not repeated on BLE
  hps::Open o = {0, 244, {false, 0, {0}}};
  uint8_t out[hps::kMaxFrameBytes];
  size_t n = hps::encode_open(o, out);
  radio.inbox.push_back(std::vector<uint8_t>(out, out + n));
  radio.sent.clear();
  run_for(board, hal, 500000);
  size_t biggest = 0;
  for (const auto& f : radio.sent) {
    hps::Decoded d;
    CHECK(hps::decode(f.data(), f.size(), d) == hps::kOk);
    if (d.type == hps::kImu && d.n_samples > biggest) biggest = d.n_samples;
  }
  CHECK(biggest == 2);  // 15 ms flush limit at 104 Hz: two samples, never more
  CHECK(radio.count(hps::kHello) == 1);  // the reply to OPEN
}

void test_board_refuses_an_unknown_imu() {
  FakeHal hal;
  hal.chip = 0x6A;
  FakeTransport usb(hps::kTransportUsb);
  hps::Board board(hal, board_config(), 7);
  board.add_transport(usb, 1);
  CHECK(!board.begin());
  run_for(board, hal, 3000000);
  CHECK(usb.count(hps::kImu) == 0);
  CHECK(!hal.lines.empty() && hal.lines[0].find("0x6A") != std::string::npos);
  bool fault_flag = false;
  for (const auto& f : usb.sent) {
    hps::Decoded d;
    if (hps::decode(f.data(), f.size(), d) == hps::kOk && d.type == hps::kStatus)
      fault_flag |= (d.status.flags & hps::kStatusImuFault) != 0;
  }
  CHECK(fault_flag);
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
  test_board_rules(doc);
  test_fin_pulses();
  test_board_loop_usb();
  test_board_batches_to_the_hosts_frame_size();
  test_board_refuses_an_unknown_imu();
  std::printf("firmware core: %d checks, %d failed\n", check::checks(), check::failures());
  return check::failures() == 0 ? 0 : 1;
}
