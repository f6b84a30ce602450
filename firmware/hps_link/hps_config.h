// config.h's macros -> the Board's settings, checked at compile time where
// possible. Shared by hps_link.ino and the virtual board.
#ifndef HPS_CONFIG_MAP_H
#define HPS_CONFIG_MAP_H

#include <stddef.h>
#include <stdint.h>

#include "hps_board.h"

namespace hps {

const uint8_t kFirmwareVersion[3] = {0, 1, 0};

constexpr uint8_t accel_fs_code(int g) {
  return g == 2 ? 0 : g == 16 ? 1 : g == 4 ? 2 : g == 8 ? 3 : 0xFF;
}
constexpr uint8_t gyro_fs_code(int dps) {
  return dps == 245 ? 0 : dps == 500 ? 1 : dps == 1000 ? 2 : dps == 2000 ? 3 : dps == 125 ? 4 : 0xFF;
}
constexpr uint8_t odr_code(int hz) { return hz == 104 ? 4 : hz == 208 ? 5 : hz == 416 ? 6 : 0xFF; }

// Parses the link key; 0 for an empty key. Invalid hex or a wrong length
// also give 0, and the sketch then refuses to start (see hps_link.ino).
inline size_t parse_key_hex(const char* hex, uint8_t* out, size_t capacity) {
  size_t n = 0;
  for (const char* p = hex; p[0] != 0; p += 2) {
    if (p[1] == 0 || n == capacity) return 0;
    uint8_t v = 0;
    for (int i = 0; i < 2; i++) {
      char c = p[i];
      int d = c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : c >= 'A' && c <= 'F' ? c - 'A' + 10 : -1;
      if (d < 0) return 0;
      v = static_cast<uint8_t>((v << 4) | d);
    }
    out[n++] = v;
  }
  return n >= 16 ? n : 0;
}

}  // namespace hps

// Expands to a BoardConfig from the HPS_* macros of config.h.
#define HPS_BOARD_CONFIG(key_bytes, key_len, uid)                                                        \
  hps::BoardConfig {                                                                                     \
    {hps::kFirmwareVersion[0], hps::kFirmwareVersion[1], hps::kFirmwareVersion[2]},                      \
        hps::accel_fs_code(HPS_ACCEL_FS_G), hps::gyro_fs_code(HPS_GYRO_FS_DPS),                          \
        hps::odr_code(HPS_IMU_ODR_HZ), HPS_FAILSAFE_MS, static_cast<int16_t>(HPS_FIN_LIMIT_DEG * 100),   \
        {{HPS_SERVO_PORT_CENTER_US, HPS_SERVO_PORT_DIRECTION, HPS_SERVO_US_PER_DEG_X10, HPS_SERVO_MIN_US, \
          HPS_SERVO_MAX_US},                                                                             \
         {HPS_SERVO_STARBOARD_CENTER_US, HPS_SERVO_STARBOARD_DIRECTION, HPS_SERVO_US_PER_DEG_X10,         \
          HPS_SERVO_MIN_US, HPS_SERVO_MAX_US}},                                                          \
        (key_len) ? (key_bytes) : nullptr, (key_len), (uid), HPS_OVERRIDE_PIN >= 0                       \
  }

#define HPS_CHECK_CONFIG()                                                                          \
  static_assert(hps::accel_fs_code(HPS_ACCEL_FS_G) != 0xFF, "HPS_ACCEL_FS_G: use 2, 4, 8 or 16");    \
  static_assert(hps::gyro_fs_code(HPS_GYRO_FS_DPS) != 0xFF,                                         \
                "HPS_GYRO_FS_DPS: use 125, 245, 500, 1000 or 2000");                                 \
  static_assert(hps::odr_code(HPS_IMU_ODR_HZ) != 0xFF, "HPS_IMU_ODR_HZ: use 104, 208 or 416");       \
  static_assert(HPS_FIN_LIMIT_DEG > 0 && HPS_FIN_LIMIT_DEG <= 90, "HPS_FIN_LIMIT_DEG: 1 to 90");     \
  static_assert(HPS_SERVO_MIN_US < HPS_SERVO_MAX_US, "HPS_SERVO_MIN_US must be below HPS_SERVO_MAX_US"); \
  static_assert(HPS_FAILSAFE_MS >= 20 && HPS_FAILSAFE_MS <= 10000, "HPS_FAILSAFE_MS: 20 to 10000")

#endif
