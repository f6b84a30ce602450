// The firmware's main loop, hardware-free: IMU sampling and batching, host
// frames through the CommandGate, the session's holder, servos, STATUS and
// HELLO, the fault mode, and the failsafe interrupt's work.
// hps_link.ino calls begin() once, poll() from loop(), and
// failsafe_interrupt() from a 1 kHz interrupt.
#ifndef HPS_BOARD_H
#define HPS_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "hps_core.h"
#include "hps_hal.h"
#include "hps_protocol.h"

namespace hps {

struct BoardConfig {
  uint8_t firmware_version[3];
  uint8_t accel_fs_code;  // CTRL1_XL FS_XL: 0 = +-2 g
  uint8_t gyro_fs_code;   // CTRL2_G FS_G: 0 = +-245 dps; 4 = +-125 dps
  uint8_t odr_code;       // 4 = 104 Hz, 5 = 208 Hz, 6 = 416 Hz
  uint16_t failsafe_ms;
  int16_t fin_limit_cdeg;
  FinServo fins[2];  // port, starboard
  Key key;           // bytes null: no link key
  bool key_error;    // a key was configured but is malformed: refuse every command
  uint32_t board_uid;
  bool override_input;  // an override switch is fitted
};

// Host frames one pass reads at most, and the time it may spend on them (from the pass's start): the
// rest wait for the next pass (a transport's queue drops its oldest when full), so a flood of frames that
// each need their tag checked (~0.35 ms each on the M0+, make -C firmware emulate) cannot hold the loop
// past an IMU sample period. A transport always gets its first frame read.
const int kHostFramesPerPass = 8;
const uint32_t kHostFramesBudgetUs = 1500;

const uint32_t kStatusPeriodUs = 200000;
const uint32_t kHelloPeriodUs = 1000000;
const uint32_t kHealthPeriodUs = 1000000;  // HEALTH, to a host that asked for it in OPEN
const uint32_t kFaultReportUs = 2000000;
const uint32_t kUdpSessionIdleUs = 2000000;  // a UDP holder silent this long loses the session
// An IMU that gave no sample for this long (and at least kImuSilentPeriods sample periods) is in fault:
// a bus held low, a chip that stopped answering or lost its configuration, garbage on the bus.
const uint32_t kImuSilentUs = 100000;
const uint32_t kImuSilentPeriods = 4;
const uint32_t kImuRestartUs = 500000;  // in fault, the bus is recovered and the IMU started again this often

// The IMU's sample period for an ODR code (1..10), in microseconds.
uint32_t odr_period_us(uint8_t odr_code);
bool known_imu(uint8_t whoami);  // LSM6DS3 0x69, LSM6DS3TR-C 0x6A, LSM6DSOX 0x6C

class Board {
 public:
  static const int kMaxTransports = 2;

  Board(Hal& hal, const BoardConfig& config, uint32_t session_nonce);
  // `max_samples`: this transport's batching cap (USB 1, UDP 4, BLE 16).
  void add_transport(Transport& transport, uint8_t max_samples);
  // The nonce includes the crypto chip's random bits (HELLO says so); else it is the boot counter's alone.
  void set_nonce_random(bool random) { nonce_random_ = random; }
  bool begin();  // false: wrong or missing IMU; poll() then blinks and reports
  void poll();
  // From a 1 kHz interrupt: neutral pulses when no valid command came for failsafe_ms, or when the
  // pilot's switch (read and debounced here) goes to override, however long poll() has been held up.
  void failsafe_interrupt();
  bool override_active() const { return override_.active(); }

  // The HELLO this transport sends (BLE keeps it as its info characteristic's value).
  size_t hello_frame(int transport_index, uint8_t* out);
  const CommandGate& gate() const { return gate_; }
  bool imu_fault() const { return imu_fault_; }
  uint32_t imu_restarts() const { return imu_restarts_; }  // begin() again after a fault
  uint8_t whoami() const { return whoami_; }
  uint32_t unsent_frames() const { return unsent_; }

 private:
  struct Slot {
    Transport* transport;
    uint8_t cap;
    uint8_t batch;
    size_t max_frame;  // the host's, from OPEN, else the medium's: a longer frame is never sent
    size_t pending;
    bool health;     // its host's OPEN asked for HEALTH frames
    uint16_t epoch;  // of the first pending sample
    ImuSample samples[kMaxSamplesPerFrame];
  };
  Hello hello(const Slot& slot, bool busy, bool opened);
  Health health(uint32_t now) const;
  uint32_t clock();                             // micros(), and the wraps since boot it has seen
  size_t sealed(size_t body);                   // frame_ with its tag and CRC (HELLO)
  size_t sealed_telemetry(size_t body, uint16_t epoch);  // IMU, STATUS: the tag covers the epoch
  int holder() const;          // the slot whose host holds the session, or -1
  bool streaming(int slot) const;
  void handle_host_frames(int slot, uint32_t now);
  void end_session();
  void sample();
  void flush(Slot& slot);
  void set_max_frame(Slot& slot, size_t max_frame);
  void transmit(Slot& slot, size_t n, bool reply);
  void drive_servos();
  void periodic(uint32_t now);
  void start_imu(uint32_t now);
  void watch_imu(uint32_t now);
  void report_imu_fault();

  Hal& hal_;
  BoardConfig config_;
  CommandGate gate_;
  FailsafeGuard guard_;
  OverrideDebounce override_;
  uint32_t session_nonce_;
  bool nonce_random_;
  uint8_t reset_cause_;
  Slot slots_[kMaxTransports];
  int n_slots_;
  int bound_;  // the slot told bind_session(), or -1
  bool imu_fault_;
  bool imu_answered_;  // the last imu_begin() had an answer (a wrong WHO_AM_I, rather than silence)
  uint32_t imu_restarts_;
  uint32_t imu_ok_us_;  // the last sample, or the IMU's start
  uint32_t next_imu_restart_us_;
  uint8_t whoami_;
  uint8_t seq_;
  bool sampled_;
  uint32_t last_sample_us_;
  uint32_t period_us_;
  uint32_t next_status_us_;
  uint32_t next_hello_us_;
  uint32_t next_fault_report_us_;
  uint32_t next_health_us_;
  uint32_t pass_max_us_;  // the longest poll() since the last HEALTH
  uint16_t pulse_us_[2];
  uint16_t neutral_us_[2];
  uint32_t trips_seen_;  // failsafe trips the loop has caught up with
  uint32_t unsent_;      // telemetry frames longer than the host takes, dropped
  uint32_t clock_us_;    // the last micros() read
  uint16_t epoch_;       // how often micros() has wrapped since boot
  uint8_t frame_[kMaxFrameBytes];
};

}  // namespace hps

#endif  // HPS_BOARD_H
