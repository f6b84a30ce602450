// Fuzzing the firmware core: arbitrary bytes through the stream decoder, decode(), the
// CommandGate and the whole main loop (hps::Board), under ASan and UBSan.
//
//   make fuzz   libFuzzer (clang++ -fsanitize=fuzzer) when the compiler has it, else a seeded
//               generator of random and mutated frames with g++; >= 10^6 inputs either way.
//
// An input is a config byte, then chunks: [header][length][bytes]. The header picks the
// medium (a byte stream, COBS-framed by the harness or raw, or a datagram from one of two
// senders), whether the harness fixes up the chunk's CRC (so that structure, not the CRC,
// is what gets explored), and how far board time moves on.
//
// Invariants, checked after every chunk (abort() on failure, which the fuzzer reports):
//   - decode() never reports more than 16 samples;
//   - a keyed board never moves a fin: nobody here has the key, so nothing can pass;
//   - an unkeyed board never commands a fin past its limit, nor a pulse outside the servo's travel;
//   - after failsafe_ms without a valid command, the failsafe interrupt has centred the fins.
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <stdio.h>
#include <string.h>

#include <vector>

#include "../hps_link/hps_board.h"
#include "../hps_link/hps_protocol.h"

namespace {

void require_at(bool ok, int line, const char* what) {
  if (ok) return;
  fprintf(stderr, "fuzz_board.cpp:%d: invariant broken: %s\n", line, what);
  abort();
}
#define require(cond) require_at((cond), __LINE__, #cond)

struct FuzzHal : hps::Hal {
  uint32_t t = 1000;
  uint32_t next_sample = 0;
  bool overridden = false;
  uint8_t chip = 0x69;
  uint16_t last[2] = {1500, 1500};
  uint32_t micros() override { return t; }
  bool imu_begin(uint8_t, uint8_t, uint8_t, uint8_t& whoami) override {
    whoami = chip;
    return true;
  }
  bool imu_read(int16_t g[3], int16_t a[3]) override {
    if (static_cast<int32_t>(t - next_sample) < 0) return false;
    next_sample = t + 9615;
    for (int i = 0; i < 3; i++) g[i] = a[i] = static_cast<int16_t>(t >> (i * 3));
    return true;
  }
  void servo_write_us(int fin, uint16_t us) override {
    require(fin == 0 || fin == 1);
    require(us >= 900 && us <= 2100);
    last[fin] = us;
  }
  bool override_active() override { return overridden; }
  void led(bool) override {}
  void watchdog_kick() override {}
  void log_line(const char*) override {}
};

struct Bytes : hps::ByteStream {
  std::vector<uint8_t> in;
  size_t at = 0;
  int read_byte() override { return at < in.size() ? in[at++] : -1; }
  size_t write_bytes(const uint8_t*, size_t n) override { return n; }
  bool host_present() override { return true; }
};

struct Datagrams : hps::Transport {
  std::vector<std::vector<uint8_t>> in;
  std::vector<uint64_t> from;
  uint64_t last = 0;
  uint8_t kind() const override { return hps::kTransportUdp; }
  size_t receive(uint8_t* frame, size_t capacity) override {
    if (in.empty()) return 0;
    std::vector<uint8_t> f = in.front();
    last = from.front();
    in.erase(in.begin());
    from.erase(from.begin());
    if (f.size() > capacity) return capacity + 1;  // as UdpTransport: counted, never read
    if (f.empty()) return 0;
    memcpy(frame, f.data(), f.size());
    return f.size();
  }
  uint64_t sender() const override { return last; }
  void send(const uint8_t*, size_t) override {}
  bool connected() override { return true; }
};

const uint8_t kKey[16] = {9, 8, 7, 6, 5, 4, 3, 2, 1, 0, 1, 2, 3, 4, 5, 6};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  uint8_t cfg = data[0];
  bool keyed = (cfg & 1) != 0;
  FuzzHal hal;
  hal.chip = (cfg & 2) ? 0x69 : (cfg & 4) ? 0x6A : 0x6C;
  Bytes stream;
  hps::StreamTransport usb(stream);
  Datagrams udp;
  hps::BoardConfig c;
  memset(&c, 0, sizeof(c));
  c.odr_code = 4;
  c.failsafe_ms = 300;
  c.fin_limit_cdeg = 4500;
  c.fins[0] = {1500, 1, 111, 900, 2100};
  c.fins[1] = {1500, -1, 111, 900, 2100};
  c.key.bytes = keyed ? kKey : nullptr;
  c.key.length = keyed ? sizeof(kKey) : 0;
  c.key_error = (cfg & 0x18) == 0x18;
  c.override_input = (cfg & 0x20) != 0;
  hps::Board board(hal, c, 0xABCD);
  board.add_transport(usb, 1);
  board.add_transport(udp, 1 + (cfg >> 6) * 5);
  board.begin();
  uint32_t last_valid = board.gate().valid_commands();
  uint32_t quiet_ms = 0;
  size_t at = 1;
  // At most 12 chunks: an input is one short exchange, so that 10^6 of them fit CI's time.
  for (int chunks = 0; chunks < 12 && at + 2 <= size; chunks++) {
    uint8_t header = data[at];
    size_t n = data[at + 1];
    at += 2;
    if (n > size - at) n = size - at;
    std::vector<uint8_t> chunk(data + at, data + at + n);
    at += n;
    if ((header & 0x80) && chunk.size() >= 3) {  // a valid CRC: explore what lies behind it
      uint16_t crc = hps::crc16(chunk.data(), chunk.size() - 2);
      chunk[chunk.size() - 2] = static_cast<uint8_t>(crc);
      chunk[chunk.size() - 1] = static_cast<uint8_t>(crc >> 8);
    }
    hps::Decoded d;
    if (hps::decode(chunk.data(), chunk.size(), d) == hps::kOk) require(d.n_samples <= hps::kMaxSamplesPerFrame);
    switch (header & 0x03) {
      case 0: {  // COBS-framed on the USB stream
        uint8_t enc[hps::kMaxEncodedBytes + 64];
        if (chunk.size() <= hps::kMaxFrameBytes + 40) {
          size_t m = hps::cobs_encode(chunk.data(), chunk.size(), enc);
          stream.in.insert(stream.in.end(), enc, enc + m);
        }
        break;
      }
      case 1:  // raw bytes on the stream: garbage, partial frames
        stream.in.insert(stream.in.end(), chunk.begin(), chunk.end());
        break;
      default:  // a datagram from one of two hosts
        udp.in.push_back(chunk);
        udp.from.push_back((header & 0x01) ? 0x7F000001ull << 16 | 5005 : 0x0A000002ull << 16 | 6000);
        break;
    }
    hal.overridden = c.override_input && (header & 0x40);
    uint32_t step_us = (header & 0x1C) * 2000u;  // 0 to 56 ms
    for (uint32_t done = 0; done <= step_us; done += 1000) {
      hal.t += 1000;
      board.failsafe_interrupt();  // the 1 kHz SysTick hook
      uint32_t valid = board.gate().valid_commands();
      quiet_ms = valid == last_valid ? quiet_ms + 1 : 0;
      last_valid = valid;
      if (quiet_ms > c.failsafe_ms + 1 && valid != 0) require(hal.last[0] == 1500 && hal.last[1] == 1500);
    }
    board.poll();
    if (keyed || c.key_error) {
      require(board.gate().port_cdeg() == 0 && board.gate().starboard_cdeg() == 0);
      require(hal.last[0] == 1500 && hal.last[1] == 1500);
    }
    require(board.gate().port_cdeg() <= 4500 && board.gate().port_cdeg() >= -4500);
    require(board.gate().starboard_cdeg() <= 4500 && board.gate().starboard_cdeg() >= -4500);
  }
  return 0;
}

#ifdef HPS_FUZZ_STANDALONE
// Without libFuzzer: seeded random inputs, half of them mutations of well-formed frames.

namespace {

uint64_t g_state = 0x9E3779B97F4A7C15ull;
uint32_t next() {
  g_state ^= g_state << 13;
  g_state ^= g_state >> 7;
  g_state ^= g_state << 17;
  return static_cast<uint32_t>(g_state);
}

// Half the authenticated frames get a tag under a key of their own: forgeries a board must refuse.
size_t sealed(uint8_t* out, size_t body, bool authenticated) {
  if (!authenticated) return hps::seal(out, body, nullptr, 0);
  uint8_t bytes[16];
  for (size_t i = 0; i < sizeof(bytes); i++) bytes[i] = static_cast<uint8_t>(next());
  hps::Key key = {bytes, sizeof(bytes)};
  return hps::seal(out, body, &key, 0xABCD);
}

size_t good_frame(uint8_t* out) {
  switch (next() % 5) {
    case 4: {  // the shape of 17 samples, 244 bytes: the frame that overflowed protocol v1's decoder
      hps::ImuSample s[hps::kMaxSamplesPerFrame];
      memset(s, 0, sizeof(s));
      for (size_t k = 0; k < hps::kMaxSamplesPerFrame; k++) s[k].seq = static_cast<uint8_t>(k);
      size_t body = hps::imu_body(s, hps::kMaxSamplesPerFrame, out);
      memset(out + body, 0, hps::kImuNextBytes);
      return hps::seal(out, body + hps::kImuNextBytes, nullptr, 0);
    }
    case 0: {
      hps::Open o = {0, hps::kProtocolVersion, static_cast<uint8_t>(next()), next(), 1 + next() % 64};
      bool authenticated = next() % 2;
      return sealed(out, hps::open_body(o, authenticated, out), authenticated);
    }
    case 1:
    case 2: {
      hps::Command cm = {static_cast<uint8_t>(next() & 0x03), next() % 64, static_cast<int16_t>(next() % 20000 - 10000),
                         static_cast<int16_t>(next() % 20000 - 10000)};
      bool authenticated = next() % 2;
      return sealed(out, hps::command_body(cm, authenticated, out), authenticated);
    }
    default: {
      hps::ImuSample s[hps::kMaxSamplesPerFrame];
      size_t n = 1 + next() % hps::kMaxSamplesPerFrame;
      for (size_t k = 0; k < n; k++) {
        memset(&s[k], 0, sizeof(s[k]));
        s[k].seq = static_cast<uint8_t>(k);
        s[k].t_us = static_cast<uint32_t>(k * 100);
      }
      return hps::seal(out, hps::imu_body(s, n, out), nullptr, 0);
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  long runs = argc > 1 ? atol(argv[1]) : 1000000;
  g_state ^= argc > 2 ? static_cast<uint64_t>(atoll(argv[2])) : 1;
  std::vector<uint8_t> input;
  for (long r = 0; r < runs; r++) {
    input.clear();
    input.push_back(static_cast<uint8_t>(next()));
    int chunks = 1 + static_cast<int>(next() % 8);
    for (int k = 0; k < chunks; k++) {
      uint8_t frame[hps::kMaxFrameBytes + 32];
      size_t n;
      if (next() % 2) {
        n = good_frame(frame);
        int flips = static_cast<int>(next() % 3);
        for (int f = 0; f < flips && n; f++) frame[next() % n] ^= static_cast<uint8_t>(1u << (next() % 8));
        if (next() % 4 == 0 && n) n = next() % (n + 1);  // cut short
      } else {
        n = next() % sizeof(frame);
        for (size_t i = 0; i < n; i++) frame[i] = static_cast<uint8_t>(next());
      }
      if (n > 255) n = 255;
      bool fix_crc = n > 200;  // the longest frames: keep their CRC valid, so that their length is what is tested
      input.push_back(static_cast<uint8_t>(fix_crc ? (next() | 0x80) : next()));
      input.push_back(static_cast<uint8_t>(n));
      input.insert(input.end(), frame, frame + n);
    }
    LLVMFuzzerTestOneInput(input.data(), input.size());
  }
  printf("fuzz: %ld inputs, no invariant broken, no sanitizer report\n", runs);
  return 0;
}
#endif
