// The Arduino side of hps_link: the HAL over Wire, Servo, SerialUSB, the
// SAMD21 watchdog, and the radio transport chosen in config.h. Included once,
// by hps_link.ino, after config.h.
#ifndef HPS_ARDUINO_H
#define HPS_ARDUINO_H

#include <Arduino.h>
#include <Servo.h>
#include <Wire.h>

#if HPS_RADIO == HPS_RADIO_WIFI_UDP
#include <WiFiNINA.h>
#include <WiFiUdp.h>
#elif HPS_RADIO == HPS_RADIO_BLE
#include <ArduinoBLE.h>
#endif

#include "hps_config.h"

HPS_CHECK_CONFIG();
static_assert(HPS_SERVO_MIN_US >= 36 && HPS_SERVO_MIN_US <= 1056,
              "HPS_SERVO_MIN_US: the Servo library stores it as 544 us +- 127*4 us");
static_assert(HPS_SERVO_MAX_US >= 1892 && HPS_SERVO_MAX_US <= 2904,
              "HPS_SERVO_MAX_US: the Servo library stores it as 2400 us +- 127*4 us");

namespace hps_arduino {

// --- LSM6DS3 / LSM6DSOX over I2C ------------------------------------------------------------
const uint8_t kImuAddress = 0x6A;
const uint8_t kWhoAmI = 0x0F, kCtrl1Xl = 0x10, kCtrl2G = 0x11, kCtrl3C = 0x12, kStatusReg = 0x1E;
const uint8_t kOutxLG = 0x22;  // gyro x,y,z then accel x,y,z: 12 bytes in one burst

bool imu_write(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(kImuAddress);
  Wire.write(reg);
  Wire.write(value);
  return Wire.endTransmission() == 0;
}

bool imu_read_regs(uint8_t reg, uint8_t* out, size_t n) {
  Wire.beginTransmission(kImuAddress);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return false;
  if (Wire.requestFrom(kImuAddress, n) != n) return false;
  for (size_t i = 0; i < n; i++) out[i] = static_cast<uint8_t>(Wire.read());
  return true;
}

// --- the SAMD21 watchdog: GCLK2 (OSCULP32K / 32 = 1.024 kHz), 1024 cycles = 1 s -------------
void wdt_begin() {
  GCLK->GENDIV.reg = GCLK_GENDIV_ID(2) | GCLK_GENDIV_DIV(4);
  GCLK->GENCTRL.reg = GCLK_GENCTRL_ID(2) | GCLK_GENCTRL_GENEN | GCLK_GENCTRL_SRC_OSCULP32K | GCLK_GENCTRL_DIVSEL;
  while (GCLK->STATUS.bit.SYNCBUSY) {
  }
  GCLK->CLKCTRL.reg = GCLK_CLKCTRL_ID_WDT | GCLK_CLKCTRL_CLKEN | GCLK_CLKCTRL_GEN_GCLK2;
  WDT->CTRL.reg = 0;
  while (WDT->STATUS.bit.SYNCBUSY) {
  }
  WDT->CONFIG.reg = WDT_CONFIG_PER_1K;
  WDT->CTRL.reg = WDT_CTRL_ENABLE;
  while (WDT->STATUS.bit.SYNCBUSY) {
  }
}

void wdt_kick() {
  // Writing CLEAR while the register synchronises would stall the bus for milliseconds.
  if (!WDT->STATUS.bit.SYNCBUSY) WDT->CLEAR.reg = WDT_CLEAR_CLEAR_KEY;
}

// The SAMD21's 128-bit serial number (datasheet 9.3.3), folded with FNV-1a.
uint32_t board_uid() {
  const uint32_t* words[4] = {reinterpret_cast<const uint32_t*>(0x0080A00C),
                              reinterpret_cast<const uint32_t*>(0x0080A040),
                              reinterpret_cast<const uint32_t*>(0x0080A044),
                              reinterpret_cast<const uint32_t*>(0x0080A048)};
  uint32_t h = 2166136261u;
  for (int i = 0; i < 4; i++) {
    uint32_t w = *words[i];
    for (int b = 0; b < 4; b++) h = (h ^ ((w >> (8 * b)) & 0xFF)) * 16777619u;
  }
  return h;
}

// The SAMD21 has no random number generator. The session nonce mixes the
// ADC's noise on a floating pin with the time setup took; it only has to
// differ between boots, so that frames recorded before a reboot are useless.
uint32_t session_nonce() {
  uint32_t h = board_uid() ^ micros();
  for (int i = 0; i < 64; i++) {
    h = (h ^ static_cast<uint32_t>(analogRead(A7) & 0x0F)) * 16777619u;
    h ^= micros() << (i % 24);
  }
  return h;
}

class ArduinoHal : public hps::Hal {
 public:
  void attach_servos() {
    servos_[0].attach(HPS_SERVO_PORT_PIN, HPS_SERVO_MIN_US, HPS_SERVO_MAX_US);
    servos_[1].attach(HPS_SERVO_STARBOARD_PIN, HPS_SERVO_MIN_US, HPS_SERVO_MAX_US);
  }
  uint32_t micros() override { return ::micros(); }
  // Servo::writeMicroseconds only stores the pulse width for the TC4 interrupt (Servo src/samd/Servo.cpp),
  // so the failsafe interrupt may call it.
  bool imu_begin(uint8_t accel_fs, uint8_t gyro_fs, uint8_t odr, uint8_t& whoami) override {
    Wire.begin();
    Wire.setClock(400000);
    if (!imu_read_regs(kWhoAmI, &whoami, 1)) {
      whoami = 0;
      return false;
    }
    if (!hps::known_imu(whoami)) return true;
    imu_write(kCtrl3C, 0x01);  // SW_RESET, self-clearing
    delay(10);
    imu_write(kCtrl3C, 0x44);  // BDU: no torn samples; IF_INC: burst reads
    imu_write(kCtrl1Xl, static_cast<uint8_t>((odr << 4) | (accel_fs << 2)));
    imu_write(kCtrl2G, static_cast<uint8_t>((odr << 4) | (gyro_fs == 4 ? 0x02 : (gyro_fs << 2))));
    return true;
  }
  bool imu_read(int16_t gyro[3], int16_t accel[3]) override {
    uint8_t status;
    if (!imu_read_regs(kStatusReg, &status, 1) || (status & 0x03) != 0x03) return false;  // XLDA and GDA
    uint8_t raw[12];
    if (!imu_read_regs(kOutxLG, raw, sizeof(raw))) return false;
    for (int i = 0; i < 3; i++) {
      gyro[i] = static_cast<int16_t>(raw[2 * i] | (raw[2 * i + 1] << 8));
      accel[i] = static_cast<int16_t>(raw[6 + 2 * i] | (raw[6 + 2 * i + 1] << 8));
    }
    return true;
  }
  void servo_write_us(int fin, uint16_t us) override { servos_[fin].writeMicroseconds(us); }
  bool override_active() override { return HPS_OVERRIDE_PIN >= 0 && digitalRead(HPS_OVERRIDE_PIN) == LOW; }
  void led(bool on) override { digitalWrite(LED_BUILTIN, on ? HIGH : LOW); }
  void watchdog_kick() override { wdt_kick(); }
  uint8_t reset_cause() override { return PM->RCAUSE.reg; }  // CMSIS-Atmel component/pm.h: the bits HELLO reports
  void log_line(const char* text) override {
    // Text, then a 0x00: a host decoding frames drops the text as one resync.
    Serial.write(reinterpret_cast<const uint8_t*>(text), strlen(text));
    Serial.write(reinterpret_cast<const uint8_t*>("\r\n"), 3);  // the string's own 0x00 included
  }

 private:
  Servo servos_[2];
};

ArduinoHal hal;

class UsbStream : public hps::ByteStream {
 public:
  int read_byte() override { return Serial.available() > 0 ? Serial.read() : -1; }
  void write_bytes(const uint8_t* data, size_t n) override { Serial.write(data, n); }
  // Without a host holding the port open, writes would only wait out the
  // USB core's 70 ms TX timeout; DTR says someone is there.
  bool host_present() override { return Serial.dtr(); }
};

#if HPS_RADIO == HPS_RADIO_WIFI_UDP
// Joins (or re-joins) the network without blocking: WiFi.begin with a zero timeout only
// sends the credentials to the NINA (WiFiNINA WiFi.cpp), and status() is one SPI exchange.
class WifiJoin {
 public:
  bool start() {
#if HPS_WIFI_MODE == HPS_WIFI_ACCESS_POINT
    return WiFi.beginAP(HPS_WIFI_SSID, HPS_WIFI_PASSWORD) == WL_AP_LISTENING;  // blocks: setup() only
#else
    WiFi.setTimeout(0);
    WiFi.begin(HPS_WIFI_SSID, HPS_WIFI_PASSWORD);
    last_try_ms_ = millis();
    return true;
#endif
  }
  // True when the link just came (back) up.
  bool poll() {
#if HPS_WIFI_MODE == HPS_WIFI_ACCESS_POINT
    return false;
#else
    uint32_t now = millis();
    if (now - last_check_ms_ < 500) return false;
    last_check_ms_ = now;
    bool up = WiFi.status() == WL_CONNECTED;
    bool came_up = up && !up_;
    up_ = up;
    if (!up && now - last_try_ms_ >= 5000) {  // the NINA does not rejoin by itself after most drops
      WiFi.begin(HPS_WIFI_SSID, HPS_WIFI_PASSWORD);
      last_try_ms_ = now;
    }
    return came_up;
#endif
  }

 private:
  uint32_t last_check_ms_ = 0, last_try_ms_ = 0;
  bool up_ = false;
};
WifiJoin wifi;

class UdpTransport : public hps::Transport {
 public:
  bool begin() { return udp_.begin(HPS_UDP_PORT) == 1; }
  uint8_t kind() const override { return hps::kTransportUdp; }
  void poll() override {
    if (wifi.poll()) {  // a new association: the NINA's old socket is gone
      udp_.stop();
      begin();
      session_ = false;
      IPAddress ip = WiFi.localIP();
      String text = String("hps_link: WiFi joined, UDP on ") + ip[0] + "." + ip[1] + "." + ip[2] + "." + ip[3] +
                    ":" + HPS_UDP_PORT;
      hal.log_line(text.c_str());
    }
  }
  size_t receive(uint8_t* frame, size_t capacity) override {
    int n = udp_.parsePacket();  // ~10 ms on the NINA when a datagram is waiting
    if (n <= 0) return 0;
    last_ip_ = udp_.remoteIP();
    last_port_ = udp_.remotePort();
    if (static_cast<size_t>(n) > capacity) {
      udp_.flush();
      return capacity + 1;  // counted as oversize, never read
    }
    int r = udp_.read(frame, static_cast<size_t>(n));
    return r > 0 ? static_cast<size_t>(r) : 0;
  }
  uint64_t sender() const override {
    return (static_cast<uint64_t>(static_cast<uint32_t>(last_ip_)) << 16) | last_port_;
  }
  void send(const uint8_t* frame, size_t n) override {
    if (session_) write_to(session_ip_, session_port_, frame, n);
  }
  void reply(const uint8_t* frame, size_t n) override { write_to(last_ip_, last_port_, frame, n); }
  void bind_session() override {
    session_ip_ = last_ip_;
    session_port_ = last_port_;
    session_ = true;
  }
  void unbind_session() override { session_ = false; }
  bool connected() override { return true; }

 private:
  void write_to(IPAddress ip, uint16_t port, const uint8_t* frame, size_t n) {
    // The datagram is built in RAM and written once: each write() is an SPI command.
    udp_.beginPacket(ip, port);
    udp_.write(frame, n);
    udp_.endPacket();
  }
  WiFiUDP udp_;
  IPAddress last_ip_, session_ip_;
  uint16_t last_port_ = 0, session_port_ = 0;
  bool session_ = false;
};
UdpTransport radio;
#elif HPS_RADIO == HPS_RADIO_BLE
BLEService service("7b1e0001-8a8c-4c2d-9d3f-5d1a3c6e2b10");
BLECharacteristic telemetry("7b1e0002-8a8c-4c2d-9d3f-5d1a3c6e2b10", BLENotify, hps::kMaxFrameBytes);
const int kCommandValueBytes = 32;  // a keyed COMMAND is 22 bytes, an authenticated OPEN 28
BLECharacteristic command("7b1e0003-8a8c-4c2d-9d3f-5d1a3c6e2b10", BLEWriteWithoutResponse, kCommandValueBytes);
BLECharacteristic info("7b1e0004-8a8c-4c2d-9d3f-5d1a3c6e2b10", BLERead, hps::kMaxHelloBytes, false);
hps::FrameQueue<4, kCommandValueBytes> written_commands;

// Every write, in order (see FrameQueue). ArduinoBLE calls this from whichever of its calls polls the
// controller (BLE.poll, BLE.connected, a notification waiting for buffers): always in loop(), never
// in an interrupt, so the queue needs no lock.
void on_command_written(BLEDevice, BLECharacteristic c) {
  written_commands.push(c.value(), static_cast<size_t>(c.valueLength()));
}

class BleTransport : public hps::Transport {
 public:
  uint8_t kind() const override { return hps::kTransportBle; }
  void poll() override { BLE.poll(); }
  size_t receive(uint8_t* frame, size_t capacity) override { return written_commands.pop(frame, capacity); }
  // ArduinoBLE truncates a notification to MTU - 3 without a word (utility/ATT.cpp): the host's
  // OPEN says how large a frame it takes, and the board batches to fit.
  void send(const uint8_t* frame, size_t n) override { telemetry.writeValue(frame, static_cast<int>(n)); }
  // HELLO is the info characteristic's value (a default notification cannot hold it); a CLOSE's
  // STATUS goes out as a notification like any other.
  void reply(const uint8_t* frame, size_t n) override {
    if (frame[0] == hps::kHello) {
      info.writeValue(frame, static_cast<int>(n));
    } else {
      send(frame, n);
    }
  }
  bool connected() override { return BLE.connected() && telemetry.subscribed(); }
  size_t default_max_frame() const override { return 20; }  // ATT MTU 23 until the host says more
};
BleTransport radio;
#endif

UsbStream usb_stream;
hps::StreamTransport usb(usb_stream);
uint8_t key[32];
hps::Board* volatile board = nullptr;  // set once setup() built it; the SysTick hook reads it

}  // namespace hps_arduino

// ArduinoCore-samd calls this from SysTick_Handler every millisecond (cores/arduino/cortex_handlers.c),
// in interrupt context: the failsafe runs even while loop() is stuck inside a radio library
// (ArduinoBLE's HCIClass::sendAclPkt can spin for ever when the link drops, its issue #45).
// It must return 0, or the core would skip its own tick: millis() and the 1200-baud reset.
extern "C" int sysTickHook(void) {
  hps::Board* b = hps_arduino::board;
  if (b != nullptr) b->failsafe_interrupt();
  return 0;
}


#endif  // HPS_ARDUINO_H
