// The hardware the board's main loop needs, as small interfaces. hps_link.ino
// implements them with the Arduino libraries; the virtual board in
// firmware/test/ implements them on a PC (pseudo-terminal, scripted IMU,
// recorded servos), so both run the same Board::poll().
#ifndef HPS_HAL_H
#define HPS_HAL_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "hps_protocol.h"

namespace hps {

class Hal {
 public:
  virtual ~Hal() {}
  virtual uint32_t micros() = 0;
  // Configure the IMU; `whoami` gets what the chip answered (0 if nothing did).
  virtual bool imu_begin(uint8_t accel_fs_code, uint8_t gyro_fs_code, uint8_t odr_code, uint8_t& whoami) = 0;
  // True when a new sample was ready and has been read (raw counts, board axes).
  virtual bool imu_read(int16_t gyro[3], int16_t accel[3]) = 0;
  // Fin 0 port, 1 starboard. Also called from the failsafe interrupt: it must be interrupt-safe.
  // Board::begin() writes the trimmed neutral before servos_attach(): the first pulse is neutral.
  virtual void servo_write_us(int fin, uint16_t pulse_us) = 0;
  virtual void servos_attach() {}  // start the pulses
  // The pilot's switch, raw (Board debounces it). Called from the failsafe interrupt: interrupt-safe.
  virtual bool override_active() = 0;
  virtual void led(bool on) = 0;
  virtual void watchdog_kick() = 0;
  virtual void log_line(const char* text) = 0;  // a human-readable line on USB serial
  virtual uint8_t reset_cause() { return kResetPowerOn; }  // ResetCause bits of the last reset
};

// One medium to the host. Frames are bare; a transport frames them itself.
class Transport {
 public:
  virtual ~Transport() {}
  virtual uint8_t kind() const = 0;  // TransportKind
  virtual void poll() {}
  // One host frame, or 0. A frame longer than `capacity` is dropped and reported as `capacity + 1`
  // (its bytes are not copied), so that the board counts it as oversize.
  virtual size_t receive(uint8_t* frame, size_t capacity) = 0;
  // Who sent the last frame received, within this transport (UDP: address and port).
  virtual uint64_t sender() const { return 0; }
  virtual void send(const uint8_t* frame, size_t n) = 0;  // telemetry: to the session's holder (UDP) or the host
  virtual void reply(const uint8_t* frame, size_t n) { send(frame, n); }  // to the last sender
  virtual void bind_session() {}    // the last sender now holds the session (UDP streams to it)
  virtual void unbind_session() {}  // nobody on this transport holds it any more
  // USB: a host holds the port open (DTR); BLE: a central is connected and subscribed.
  // UDP has no connection: true, and the board streams only to the session's holder.
  virtual bool connected() = 0;
  virtual size_t default_max_frame() const { return kMaxFrameBytes; }
  // What this medium lost on the board, running totals (docs/protocol.md, HEALTH).
  virtual uint32_t queue_drops() const { return 0; }     // host frames its receive queue dropped, full
  virtual uint32_t stream_resyncs() const { return 0; }  // a byte stream's runs of bytes that were not a frame
  virtual uint32_t send_failures() const { return 0; }   // frames it did not take (not sent, or cut short)
};

// Frames a radio library hands over one at a time, kept in order until the main loop reads them.
// ArduinoBLE keeps one value per characteristic and one written() flag, and BLE.poll() handles every
// packet waiting (HCI.cpp, HCIClass::poll): two writes in one poll, which one connection event can
// carry, would leave only the last, and an OPEN followed by the tick's COMMAND would lose the OPEN.
// Its written-event handler runs for each write, so it pushes here.
template <size_t kDepth, size_t kBytes>
class FrameQueue {
 public:
  // Full: the oldest goes (a newer command supersedes it) and is counted. Longer than kBytes: cut,
  // as the characteristic's value would be.
  void push(const uint8_t* frame, size_t n) {
    if (n == 0) return;  // nothing to act on; as a 0 from pop() it would end the board's read for this pass
    if (count_ == kDepth) {
      head_ = (head_ + 1) % kDepth;
      count_--;
      dropped_++;
    }
    size_t slot = (head_ + count_) % kDepth;
    lengths_[slot] = n < kBytes ? n : kBytes;
    memcpy(frames_[slot], frame, lengths_[slot]);
    count_++;
  }
  // As Transport::receive: the oldest frame, 0 when empty, `capacity + 1` (uncopied) when it is longer.
  size_t pop(uint8_t* out, size_t capacity) {
    if (count_ == 0) return 0;
    size_t n = lengths_[head_];
    if (n <= capacity) memcpy(out, frames_[head_], n);
    head_ = (head_ + 1) % kDepth;
    count_--;
    return n <= capacity ? n : capacity + 1;
  }
  uint32_t dropped() const { return dropped_; }

 private:
  uint8_t frames_[kDepth][kBytes];
  size_t lengths_[kDepth] = {};
  size_t head_ = 0, count_ = 0;
  uint32_t dropped_ = 0;
};

// A transport whose host frames a radio library hands over one at a time (BLE's written handler): they
// wait in a FrameQueue, and what the queue drops is this transport's queue_drops in HEALTH.
template <size_t kDepth, size_t kBytes>
class QueuedTransport : public Transport {
 public:
  void written(const uint8_t* frame, size_t n) { queue_.push(frame, n); }
  size_t receive(uint8_t* frame, size_t capacity) override { return queue_.pop(frame, capacity); }
  uint32_t queue_drops() const override { return queue_.dropped(); }

 protected:
  FrameQueue<kDepth, kBytes> queue_;
};

// What a COBS stream transport needs from Arduino's Stream (or a pty).
class ByteStream {
 public:
  virtual ~ByteStream() {}
  virtual int read_byte() = 0;  // -1 when nothing is waiting
  virtual size_t write_bytes(const uint8_t* data, size_t n) = 0;  // the bytes it took (fewer: a timeout)
  virtual bool host_present() = 0;  // USB: the host holds DTR
};

// The most bytes one StreamTransport::receive() reads: a whole frame of the longest kind and its delimiter.
const size_t kStreamBytesPerReceive = kMaxEncodedBytes + 1;

// COBS frames over a byte stream: USB serial on the board, a pty on a PC.
class StreamTransport : public Transport {
 public:
  explicit StreamTransport(ByteStream& stream, uint8_t kind = kTransportUsb) : stream_(stream), kind_(kind) {}
  uint8_t kind() const override { return kind_; }
  size_t receive(uint8_t* frame, size_t capacity) override;
  void send(const uint8_t* frame, size_t n) override;
  bool connected() override { return stream_.host_present(); }
  uint32_t resyncs() const { return decoder_.resyncs(); }
  uint32_t stream_resyncs() const override { return decoder_.resyncs(); }
  uint32_t send_failures() const override { return send_failures_; }

 private:
  ByteStream& stream_;
  uint8_t kind_;
  uint32_t send_failures_ = 0;
  StreamDecoder decoder_;
  uint8_t encoded_[kMaxEncodedBytes];
};

}  // namespace hps

#endif  // HPS_HAL_H
