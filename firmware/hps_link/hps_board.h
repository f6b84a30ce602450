// The firmware's main loop, hardware-free: IMU sampling and batching, host
// frames through the CommandGate, servos, STATUS and HELLO, the fault mode.
// hps_link.ino calls begin() once and poll() from loop().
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
  const uint8_t* key;
  size_t key_length;
  uint32_t board_uid;
  bool override_input;  // an override switch is fitted
};

const uint32_t kStatusPeriodUs = 200000;
const uint32_t kHelloPeriodUs = 1000000;
const uint32_t kBatchFlushUs = 15000;  // a batched sample never waits longer than this
const uint32_t kFaultReportUs = 2000000;

class Board {
 public:
  static const int kMaxTransports = 2;

  Board(Hal& hal, const BoardConfig& config, uint32_t session_nonce);
  // `max_samples`: this transport's batching cap (USB 1, UDP 4, BLE 16).
  void add_transport(Transport& transport, uint8_t max_samples);
  bool begin();  // false: wrong or missing IMU; poll() then blinks and reports
  void poll();

  // The HELLO this transport sends (BLE keeps it as its info characteristic's value).
  size_t hello_frame(int transport_index, uint8_t* out) const;
  const CommandGate& gate() const { return gate_; }
  bool imu_fault() const { return imu_fault_; }
  uint8_t whoami() const { return whoami_; }

 private:
  struct Slot {
    Transport* transport;
    uint8_t cap;
    uint8_t batch;
    size_t pending;
    ImuSample samples[kMaxSamplesPerFrame];
  };
  Hello hello(const Slot& slot) const;
  void handle_host_frames(Slot& slot, uint32_t now);
  void sample(uint32_t now);
  void flush(Slot& slot);
  void drive_servos();
  void periodic(uint32_t now);

  Hal& hal_;
  BoardConfig config_;
  CommandGate gate_;
  uint32_t session_nonce_;
  Slot slots_[kMaxTransports];
  int n_slots_;
  bool imu_fault_;
  uint8_t whoami_;
  uint8_t seq_;
  uint32_t next_status_us_;
  uint32_t next_hello_us_;
  uint32_t next_fault_report_us_;
  uint16_t pulse_us_[2];
  uint8_t frame_[kMaxFrameBytes];
};

}  // namespace hps

#endif  // HPS_BOARD_H
