// The board's rules for host frames: validation, authentication, the
// failsafe state machine, fin limits and the degree -> servo pulse mapping.
// The Python twin is hpsctl/sim/firmware.py; both pass the board_rules vectors.
#ifndef HPS_CORE_H
#define HPS_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "hps_protocol.h"

namespace hps {

// What became of one host frame. The names are the vectors' "outcome" strings.
enum Outcome {
  kApplied,
  kRejectedCrc,
  kRejectedTruncated,
  kRejectedOversize,
  kRejectedBadLength,
  kRejectedUnknownType,
  kRejectedNotHostFrame,
  kRejectedAuth,
  kRejectedRange,
  kRejectedStale,
  kIgnoredOverride,
  kOpened,
  kHelloOnly
};
const char* outcome_name(Outcome o);

struct FrameResult {
  Outcome outcome;
  bool reply_hello;
  bool open_session;
  uint8_t max_frame_bytes;  // from OPEN; 0 = the medium's default
};

// RFC 1982 serial-number comparison on u16.
inline bool seq_newer(uint16_t seq, uint16_t last) {
  uint16_t d = static_cast<uint16_t>(seq - last);
  return d != 0 && d < 0x8000;
}

struct GateConfig {
  int16_t fin_limit_cdeg;  // the board's own clamp (default 4500)
  uint32_t failsafe_us;    // no valid command this long -> neutral (default 300 ms)
  const uint8_t* key;      // link key, or null: commands need no tag
  size_t key_length;
  uint32_t session_nonce;  // bound into every tag; new at each boot
};

class CommandGate {
 public:
  explicit CommandGate(const GateConfig& config);

  FrameResult on_frame(const uint8_t* raw, size_t n, uint32_t now_us);
  // Enter failsafe when commands stopped arriving. Wrap-safe on u32 micros().
  void poll(uint32_t now_us);
  void set_override(bool active);
  Status status(uint32_t now_us, uint32_t t_us) const;

  int16_t port_cdeg() const { return port_cdeg_; }
  int16_t starboard_cdeg() const { return starboard_cdeg_; }
  bool failsafe() const { return !valid_; }
  bool override_active() const { return override_; }
  bool session() const { return session_; }
  bool commanded() const { return commanded_; }

 private:
  bool fresh_auth(const Auth& auth, const uint8_t* raw, size_t n);

  GateConfig config_;
  int16_t port_cdeg_;
  int16_t starboard_cdeg_;
  bool have_seq_;  // the sequence window; forgotten in failsafe
  uint16_t last_seq_;
  uint16_t applied_seq_;  // what STATUS echoes
  bool valid_;
  uint32_t last_valid_us_;
  bool commanded_;
  bool override_;
  bool session_;
  uint32_t auth_counter_;
  uint16_t crc_errors_;
  uint16_t rejected_;
};

// One fin's servo: pulse = center + direction * deflection * us_per_deg, clamped.
struct FinServo {
  uint16_t center_us;     // the neutral pulse, trim included
  int8_t direction;       // +1, or -1 for a servo mounted the other way round
  uint16_t us_per_deg_x10;  // tenths of a microsecond per degree (111 = 11.1 us/deg)
  uint16_t min_us;
  uint16_t max_us;
};
uint16_t fin_pulse_us(int16_t cdeg, const FinServo& servo);

}  // namespace hps

#endif  // HPS_CORE_H
