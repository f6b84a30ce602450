// The Arduino side of hps_link: the HAL over Wire, Servo, SerialUSB, the
// SAMD21 watchdog, and the radio transport chosen in config.h. Included once,
// by hps_link.ino, after config.h.
#ifndef HPS_ARDUINO_H
#define HPS_ARDUINO_H

#include <Arduino.h>
#include <ArduinoECCX08.h>
#include <Servo.h>
#include <Wire.h>

#if HPS_RADIO == HPS_RADIO_WIFI_UDP
#include <WiFiNINA.h>
#include <WiFiUdp.h>
#elif HPS_RADIO == HPS_RADIO_BLE
#include <ArduinoBLE.h>
#endif

#include "hps_config.h"
#include "hps_i2c.h"
#include "hps_join.h"
#include "hps_nonce.h"

HPS_CHECK_CONFIG();
static_assert(HPS_SERVO_MIN_US >= 36 && HPS_SERVO_MIN_US <= 1056,
              "HPS_SERVO_MIN_US: the Servo library stores it as 544 us +- 127*4 us");
static_assert(HPS_SERVO_MAX_US >= 1892 && HPS_SERVO_MAX_US <= 2904,
              "HPS_SERVO_MAX_US: the Servo library stores it as 2400 us +- 127*4 us");

namespace hps_arduino {

// --- the IMU's I2C bus (Wire: SERCOM4 on PIN_WIRE_SDA/PIN_WIRE_SCL), every wait bounded ----------
// ArduinoCore-samd 1.8.14's Wire busy-waits without a timeout (SERCOM.cpp: startTransmissionWIRE,
// sendDataMasterWIRE, readDataWIRE) and has no timeout API. Wire.begin() still sets the SERCOM up
// (clock, baud rate, pins); the transfers are done here on its registers, each wait with a deadline.
class SercomI2c : public hps::I2cBus, public hps::I2cLines {
 public:
  hps::I2cResult transfer(uint8_t address, const uint8_t* tx, size_t n_tx, uint8_t* rx, size_t n_rx) override {
    start_us_ = ::micros();
    SercomI2cm& m = SERCOM4->I2CM;
    if (n_tx > 0) {
      m.ADDR.reg = static_cast<uint32_t>(address << 1);  // START and the address, write
      if (!wait(SERCOM_I2CM_INTFLAG_MB)) return stop(hps::kI2cTimeout);
      if (m.STATUS.reg & (SERCOM_I2CM_STATUS_RXNACK | SERCOM_I2CM_STATUS_BUSERR | SERCOM_I2CM_STATUS_ARBLOST)) {
        return stop(hps::kI2cNack);
      }
      for (size_t i = 0; i < n_tx; i++) {
        m.DATA.reg = tx[i];
        if (!wait(SERCOM_I2CM_INTFLAG_MB)) return stop(hps::kI2cTimeout);
        if (m.STATUS.reg & (SERCOM_I2CM_STATUS_RXNACK | SERCOM_I2CM_STATUS_BUSERR)) return stop(hps::kI2cNack);
      }
    }
    if (n_rx > 0) {
      m.CTRLB.reg &= ~SERCOM_I2CM_CTRLB_ACKACT;  // ACK every byte but the last
      if (!sync()) return stop(hps::kI2cTimeout);
      m.ADDR.reg = static_cast<uint32_t>((address << 1) | 1);  // (repeated) START, read
      // SB: the first byte is in; MB instead: the address was not acknowledged.
      if (!wait(SERCOM_I2CM_INTFLAG_SB | SERCOM_I2CM_INTFLAG_MB)) return stop(hps::kI2cTimeout);
      if (m.INTFLAG.reg & SERCOM_I2CM_INTFLAG_MB) return stop(hps::kI2cNack);
      for (size_t i = 0; i < n_rx; i++) {
        if (i > 0 && !wait(SERCOM_I2CM_INTFLAG_SB)) return stop(hps::kI2cTimeout);
        if (i + 1 == n_rx) {
          m.CTRLB.reg |= SERCOM_I2CM_CTRLB_ACKACT;  // NACK the last byte, then STOP
          if (!sync()) return stop(hps::kI2cTimeout);
          m.CTRLB.reg |= SERCOM_I2CM_CTRLB_CMD(3);
          if (!sync()) return stop(hps::kI2cTimeout);
          rx[i] = static_cast<uint8_t>(m.DATA.reg);
          return hps::kI2cOk;
        }
        rx[i] = static_cast<uint8_t>(m.DATA.reg);
        m.CTRLB.reg |= SERCOM_I2CM_CTRLB_CMD(2);  // ACK, read the next byte
        if (!sync()) return stop(hps::kI2cTimeout);
      }
    }
    return stop(hps::kI2cOk);
  }
  // Before the first Wire.begin() too (setup()), when the SERCOM has no clock yet: it is then not touched.
  bool recover() override {
    if (begun_) Wire.end();  // the SERCOM off; pinMode() below takes the pins from it (clears PMUXEN)
    bool free = hps::i2c_recover(*this);
    Wire.begin();  // the pins back to the SERCOM, bus state forced idle (SERCOM::enableWIRE)
    Wire.setClock(400000);
    begun_ = true;
    return free;
  }
  void delay_ms(uint32_t ms) override { delay(ms); }
  // Open drain by hand: released is an input (the board's pull-ups take the line high), low is driven.
  void scl(bool released) override { line(PIN_WIRE_SCL, released); }
  void sda(bool released) override { line(PIN_WIRE_SDA, released); }
  bool scl_high() override { return digitalRead(PIN_WIRE_SCL) == HIGH; }
  bool sda_high() override { return digitalRead(PIN_WIRE_SDA) == HIGH; }
  void half_bit() override { delayMicroseconds(5); }

 private:
  static void line(pin_size_t pin, bool released) {
    if (released) {
      pinMode(pin, INPUT);
    } else {
      digitalWrite(pin, LOW);
      pinMode(pin, OUTPUT);
    }
  }
  bool expired() const { return ::micros() - start_us_ > hps::kI2cTransferTimeoutUs; }
  bool wait(uint8_t flags) {
    while ((SERCOM4->I2CM.INTFLAG.reg & flags) == 0) {
      if (SERCOM4->I2CM.STATUS.reg & SERCOM_I2CM_STATUS_BUSERR) return false;
      if (expired()) return false;
    }
    return true;
  }
  bool sync() {
    while (SERCOM4->I2CM.SYNCBUSY.reg & SERCOM_I2CM_SYNCBUSY_SYSOP) {
      if (expired()) return false;
    }
    return true;
  }
  hps::I2cResult stop(hps::I2cResult r) {
    SERCOM4->I2CM.CTRLB.reg |= SERCOM_I2CM_CTRLB_CMD(3);
    sync();
    return r;
  }
  uint32_t start_us_ = 0;
  bool begun_ = false;
};

SercomI2c imu_bus;
hps::Lsm6 imu(imu_bus);

// --- the SAMD21 watchdog: GCLK2 (OSCULP32K / 32 = 1.024 kHz) -------------------------------
// Armed first thing in setup() with a long period (a radio's start blocks for seconds: WiFiNINA's beginAP
// polls for up to 10 s, a NINA that never answers spins in SpiDrv::waitForSlaveReady for ever), then
// shortened to 1 s for loop(). CONFIG can only be written while the watchdog is off.
const uint32_t kWdtSetupPeriod = WDT_CONFIG_PER_16K;  // 16 s
const uint32_t kWdtLoopPeriod = WDT_CONFIG_PER_1K;    // 1 s
void wdt_begin(uint32_t period) {
  GCLK->GENDIV.reg = GCLK_GENDIV_ID(2) | GCLK_GENDIV_DIV(4);
  GCLK->GENCTRL.reg = GCLK_GENCTRL_ID(2) | GCLK_GENCTRL_GENEN | GCLK_GENCTRL_SRC_OSCULP32K | GCLK_GENCTRL_DIVSEL;
  while (GCLK->STATUS.bit.SYNCBUSY) {
  }
  GCLK->CLKCTRL.reg = GCLK_CLKCTRL_ID_WDT | GCLK_CLKCTRL_CLKEN | GCLK_CLKCTRL_GEN_GCLK2;
  WDT->CTRL.reg = 0;
  while (WDT->STATUS.bit.SYNCBUSY) {
  }
  WDT->CONFIG.reg = static_cast<uint8_t>(period);
  WDT->CTRL.reg = WDT_CTRL_ENABLE;
  while (WDT->STATUS.bit.SYNCBUSY) {
  }
}

// --- brown-out: BOD33 (SYSCTRL on the SAMD21) resets below ~2.85 V -----------------------------
// The core runs 48 MHz with one flash wait state, which the datasheet allows only above 2.7 V; the
// fuse default (LEVEL 7, ~1.7 V) lets it run on, and misbehave, in between. LEVEL 41 (step 34 mV
// from LEVEL 39's 2.78 V low / 2.84 V high threshold) with hysteresis: reset below ~2.85 V, in the
// 2.8-3.0 V band, above the 2.7 V limit; docs/hardware-test.md measures it.
const uint32_t kBod33Level = 41;
void bod33_begin() {
  SYSCTRL->BOD33.reg = 0;  // LEVEL may be changed only while the BOD33 is off
  while (!(SYSCTRL->PCLKSR.reg & SYSCTRL_PCLKSR_B33SRDY)) {
  }
  SYSCTRL->BOD33.reg = SYSCTRL_BOD33_LEVEL(kBod33Level) | SYSCTRL_BOD33_ACTION_RESET | SYSCTRL_BOD33_HYST;
  SYSCTRL->BOD33.reg |= SYSCTRL_BOD33_ENABLE;
  while (!(SYSCTRL->PCLKSR.reg & SYSCTRL_PCLKSR_B33SRDY)) {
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

// --- the session nonce: a boot counter in flash, and the ATECC608A's random number generator --------
// Two rows at the top of the application flash, reserved by this array (a new upload erases them:
// the counter starts again, which the build time in the salt and the random bits cover).
#define HPS_FF4 0xFFFFFFFFu, 0xFFFFFFFFu, 0xFFFFFFFFu, 0xFFFFFFFFu
#define HPS_FF32 HPS_FF4, HPS_FF4, HPS_FF4, HPS_FF4, HPS_FF4, HPS_FF4, HPS_FF4, HPS_FF4
__attribute__((aligned(256), used)) const uint32_t boot_rows[hps::BootFlash::kRows * hps::BootFlash::kWordsPerRow] = {
    HPS_FF32, HPS_FF32, HPS_FF32, HPS_FF32};
static_assert(sizeof(boot_rows) == 2 * 256, "two SAMD21 flash rows");

class NvmBootFlash : public hps::BootFlash {
 public:
  uint32_t read(int row, size_t word) override { return *address(row, word); }
  bool write(int row, size_t word, uint32_t value) override {
    NVMCTRL->CTRLB.bit.MANW = 1;  // the page is written by the WP command below, not by filling it
    if (!command(NVMCTRL_CTRLA_CMD_PBC, address(row, 0))) return false;  // page buffer: all 1s
    *address(row, word) = value;  // into the page buffer; the other words' 1s leave flash as it is
    return command(NVMCTRL_CTRLA_CMD_WP, address(row, word));
  }
  bool erase(int row) override { return command(NVMCTRL_CTRLA_CMD_ER, address(row, 0)); }

 private:
  static volatile uint32_t* address(int row, size_t word) {
    return const_cast<volatile uint32_t*>(&boot_rows[static_cast<size_t>(row) * kWordsPerRow + word]);
  }
  static bool command(uint32_t cmd, volatile uint32_t* at) {
    NVMCTRL->STATUS.reg = NVMCTRL_STATUS_MASK;  // clear the error bits
    NVMCTRL->ADDR.reg = static_cast<uint32_t>(reinterpret_cast<uintptr_t>(at) / 2);  // a 16-bit word address
    NVMCTRL->CTRLA.reg = static_cast<uint16_t>(cmd | NVMCTRL_CTRLA_CMDEX_KEY);
    while (!(NVMCTRL->INTFLAG.reg & NVMCTRL_INTFLAG_READY)) {  // 6 ms at most for an erase (datasheet 37.12)
    }
    return (NVMCTRL->STATUS.reg & (NVMCTRL_STATUS_PROGE | NVMCTRL_STATUS_LOCKE | NVMCTRL_STATUS_NVME)) == 0;
  }
};

// A build's own salt: the same sketch uploaded again gets a new one.
constexpr uint32_t fnv1a(const char* s, uint32_t h = 2166136261u) {
  return *s ? fnv1a(s + 1, (h ^ static_cast<uint8_t>(*s)) * 16777619u) : h;
}

// The ATECC608A's RNG gives a fixed pattern (FF FF 00 00 ...) until its configuration zone is locked
// (datasheet, Random command), and ECCX08.random() does not check: the lock is checked here, and the
// pattern too. ECCX08 uses Wire without timeouts: this runs in setup(), under the setup watchdog.
bool crypto_random16(uint16_t& out) {
  uint8_t r[32];
  if (!ECCX08.begin() || !ECCX08.locked() || !ECCX08.random(r, sizeof(r))) return false;
  bool pattern = true;
  for (size_t i = 0; i < sizeof(r); i++) pattern = pattern && r[i] == ((i & 2) ? 0x00 : 0xFF);
  out = static_cast<uint16_t>(r[0] | (r[1] << 8));
  return !pattern;
}

struct NonceChoice {
  uint32_t nonce;
  bool random;  // HELLO's nonce-random flag
  bool stored;  // the boot counter was written
};

NonceChoice choose_nonce(uint32_t uid) {
  NvmBootFlash flash;
  NonceChoice c;
  uint32_t count = hps::next_boot_count(flash, c.stored);
  uint16_t r = 0;
  c.random = crypto_random16(r);
  c.nonce = hps::session_nonce(count, uid ^ fnv1a(__DATE__ " " __TIME__), c.random, r);
  return c;
}

class ArduinoHal : public hps::Hal {
 public:
  uint32_t micros() override { return ::micros(); }
  // Servo::writeMicroseconds only stores the pulse width for the TC4 interrupt (Servo src/samd/Servo.cpp),
  // so the failsafe interrupt may call it; before attach() it clamps to 544-2400 us (min and max are
  // still 0), which holds every trim HPS_SERVO_MIN_US/MAX_US allow, and attach() keeps the stored width.
  void servo_write_us(int fin, uint16_t us) override { servos_[fin].writeMicroseconds(us); }
  void servos_attach() override {
    if (attached_) return;  // setup() attached them first thing; Board::begin() asks again
    attached_ = true;
    servos_[0].attach(HPS_SERVO_PORT_PIN, HPS_SERVO_MIN_US, HPS_SERVO_MAX_US);
    servos_[1].attach(HPS_SERVO_STARBOARD_PIN, HPS_SERVO_MIN_US, HPS_SERVO_MAX_US);
  }
  bool imu_begin(uint8_t accel_fs, uint8_t gyro_fs, uint8_t odr, uint8_t& whoami) override {
    return imu.begin(accel_fs, gyro_fs, odr, whoami);  // recovers the bus first
  }
  bool imu_read(int16_t gyro[3], int16_t accel[3]) override {
    bool error;
    return imu.read(gyro, accel, error);  // an error is no sample: Board's silence check takes it from there
  }
  // Normally closed (config.h): the switch holds the pin at GND; pressed, or a broken wire, lets the
  // pull-up take it high: override, fins neutral. digitalRead is a register read: interrupt-safe.
  bool override_active() override {
    return HPS_OVERRIDE_PIN >= 0 &&
           digitalRead(HPS_OVERRIDE_PIN) == (HPS_OVERRIDE_WIRING == HPS_OVERRIDE_NORMALLY_CLOSED ? HIGH : LOW);
  }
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
  bool attached_ = false;
};

ArduinoHal hal;

class UsbStream : public hps::ByteStream {
 public:
  int read_byte() override { return Serial.available() > 0 ? Serial.read() : -1; }
  // A failed write is counted by StreamTransport (HEALTH's tx_failed). ArduinoCore-samd 1.8.14 reports one
  // oddly: USBDeviceClass::send returns -1 as a uint32_t when the 70 ms TX timeout runs out (a host that
  // stopped reading) or USB is not configured, and Serial_::write passes that on (r > 0) as 0xFFFFFFFF
  // (USB/USBCore.cpp, USB/CDC.cpp): more than was asked means nothing was taken.
  size_t write_bytes(const uint8_t* data, size_t n) override {
    size_t r = Serial.write(data, n);
    return r <= n ? r : 0;
  }
  // Without a host holding the port open, writes would only wait out the
  // USB core's 70 ms TX timeout; DTR says someone is there.
  bool host_present() override { return Serial.dtr(); }
};

#if HPS_RADIO == HPS_RADIO_WIFI_UDP
constexpr bool same_state(wl_status_t wl, hps::WifiState ours) { return static_cast<int>(wl) == static_cast<int>(ours); }
static_assert(same_state(WL_IDLE_STATUS, hps::kWifiIdle) && same_state(WL_NO_SSID_AVAIL, hps::kWifiNoSsid) &&
                  same_state(WL_CONNECTED, hps::kWifiConnected) && same_state(WL_CONNECT_FAILED, hps::kWifiConnectFailed) &&
                  same_state(WL_CONNECTION_LOST, hps::kWifiConnectionLost) &&
                  same_state(WL_DISCONNECTED, hps::kWifiDisconnected),
              "hps_join.h's WiFi states must be WiFiNINA's wl_status_t");
// Joins (or re-joins) the network without blocking: WiFi.begin with a zero timeout only
// sends the credentials to the NINA (WiFiNINA WiFi.cpp), and status() is one SPI exchange.
// hps::WifiJoin decides when: never while an association is in progress.
class WifiJoin {
 public:
  bool start() {
#if HPS_WIFI_MODE == HPS_WIFI_ACCESS_POINT
    return WiFi.beginAP(HPS_WIFI_SSID, HPS_WIFI_PASSWORD) == WL_AP_LISTENING;  // blocks: setup() only
#else
    WiFi.setTimeout(0);
    WiFi.begin(HPS_WIFI_SSID, HPS_WIFI_PASSWORD);
    join_.started(millis());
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
    bool was_up = join_.up();
    if (join_.should_begin(now, WiFi.status())) WiFi.begin(HPS_WIFI_SSID, HPS_WIFI_PASSWORD);
    return join_.up() && !was_up;
#endif
  }

 private:
  uint32_t last_check_ms_ = 0;
  hps::WifiJoin join_;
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
  uint32_t send_failures() const override { return send_failures_; }

 private:
  void write_to(IPAddress ip, uint16_t port, const uint8_t* frame, size_t n) {
    // The datagram is built in RAM and written once: each write() is an SPI command. beginPacket and
    // endPacket return 0 when the NINA refused (no socket, no buffer): HEALTH's tx_failed.
    bool ok = udp_.beginPacket(ip, port) == 1;
    ok = ok && udp_.write(frame, n) == n;
    ok = ok && udp_.endPacket() == 1;
    if (!ok) send_failures_++;
  }
  uint32_t send_failures_ = 0;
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
// Every write goes into the transport's FrameQueue, in order; when it is full the oldest goes and is counted
// (HEALTH's queue_drops). ArduinoBLE calls the written handler from whichever of its calls polls the
// controller (BLE.poll, BLE.connected, a notification waiting for buffers in HCIClass::sendAclPkt): always
// in loop(), never in an interrupt, so the queue needs no lock.
class BleTransport : public hps::QueuedTransport<4, kCommandValueBytes> {
 public:
  uint8_t kind() const override { return hps::kTransportBle; }
  void poll() override { BLE.poll(); }
  // ArduinoBLE truncates a notification to MTU - 3 without a word (utility/ATT.cpp): the host's
  // OPEN says how large a frame it takes, and the board batches to fit. writeValue returns the bytes
  // notified: 0 when no central is connected any more (ATTClass::handleNotify), fewer when it cut the frame.
  void send(const uint8_t* frame, size_t n) override {
    if (telemetry.writeValue(frame, static_cast<int>(n)) != static_cast<int>(n)) send_failures_++;
  }
  uint32_t send_failures() const override { return send_failures_; }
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

 private:
  uint32_t send_failures_ = 0;
};
BleTransport radio;

void on_command_written(BLEDevice, BLECharacteristic c) { radio.written(c.value(), static_cast<size_t>(c.valueLength())); }
#endif

UsbStream usb_stream;
hps::StreamTransport usb(usb_stream);
uint8_t key[32];
hps::Board* volatile board = nullptr;  // set once setup() built it; the SysTick hook reads it

}  // namespace hps_arduino

// ArduinoCore-samd calls this from SysTick_Handler every millisecond (cores/arduino/cortex_handlers.c),
// in interrupt context: the failsafe and the override switch run even while loop() is stuck inside a radio library
// (ArduinoBLE's HCIClass::sendAclPkt can spin for ever when the link drops, its issue #45).
// It must return 0, or the core would skip its own tick: millis() and the 1200-baud reset.
extern "C" int sysTickHook(void) {
  hps::Board* b = hps_arduino::board;
  if (b != nullptr) b->failsafe_interrupt();
  return 0;
}


// A fault stops the fins by resetting at once. The core's own handlers (cortex_handlers.c: weak aliases
// of Dummy_Handler) spin at the highest priority, where neither the SysTick failsafe nor Servo's timer
// runs: a digital servo then holds its last position until the watchdog fires, and beyond. After
// NVIC_SystemReset the servo pins are inputs (no pulses) through the bootloader's wait and the core's
// start-up, until setup() writes the trimmed neutral and attaches the servos; firmware/README.md
// ("Faults") gives the time and what a servo does meanwhile. PM.RCAUSE then reads SYST: HELLO
// reports a software reset.
extern "C" void HardFault_Handler(void) { NVIC_SystemReset(); }
extern "C" void NMI_Handler(void) { NVIC_SystemReset(); }

#endif  // HPS_ARDUINO_H
