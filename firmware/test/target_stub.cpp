// Stands in for hps_link.ino in `make target-check`: a HAL that does nothing,
// so the linker keeps exactly the core the sketch uses.
#include "../hps_link/hps_board.h"

namespace {

struct StubHal : hps::Hal {
  uint32_t micros() override { return 0; }
  bool imu_begin(uint8_t, uint8_t, uint8_t, uint8_t& whoami) override {
    whoami = 0x69;
    return true;
  }
  bool imu_read(int16_t*, int16_t*) override { return false; }
  void servo_write_us(int, uint16_t) override {}
  bool override_active() override { return false; }
  void led(bool) override {}
  void watchdog_kick() override {}
  void log_line(const char*) override {}
};

struct StubStream : hps::ByteStream {
  int read_byte() override { return -1; }
  size_t write_bytes(const uint8_t*, size_t n) override { return n; }
  bool host_present() override { return true; }
};

StubHal hal;
StubStream stream;
hps::StreamTransport usb(stream);
const uint8_t key[16] = {1};

}  // namespace

int main() {
  hps::BoardConfig c = {};
  c.failsafe_ms = 300;
  c.fin_limit_cdeg = 4500;
  c.fins[0] = {1500, 1, 111, 900, 2100};
  c.fins[1] = {1500, -1, 111, 900, 2100};
  c.key.bytes = key;
  c.key.length = sizeof(key);
  static hps::Board board(hal, c, 1);
  board.add_transport(usb, 1);
  board.begin();
  for (;;) {
    board.poll();
    board.failsafe_interrupt();  // in the sketch, from the SysTick hook
  }
}
