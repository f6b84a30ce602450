#include "hps_board.h"

#include <string.h>

namespace hps {

namespace {

// Wrap-safe "now is at or after t" on u32 micros().
bool due(uint32_t now, uint32_t t) { return static_cast<int32_t>(now - t) >= 0; }

GateConfig gate_config(const BoardConfig& c, uint32_t nonce) {
  GateConfig g;
  g.fin_limit_cdeg = c.fin_limit_cdeg;
  g.failsafe_us = static_cast<uint32_t>(c.failsafe_ms) * 1000u;
  g.key = c.key;
  g.key_length = c.key_length;
  g.session_nonce = nonce;
  return g;
}

uint8_t batch_for(size_t max_frame_bytes, uint8_t cap) {
  if (max_frame_bytes < kImuFirstBytes) return 1;
  size_t fit = (max_frame_bytes - kImuFirstBytes) / kImuNextBytes + 1;
  if (fit > cap) fit = cap;
  return static_cast<uint8_t>(fit < 1 ? 1 : fit);
}

}  // namespace

size_t StreamTransport::receive(uint8_t* frame, size_t capacity) {
  int b;
  while ((b = stream_.read_byte()) >= 0) {
    if (decoder_.push(static_cast<uint8_t>(b))) {
      size_t n = decoder_.frame_length();
      if (n > capacity) continue;
      memcpy(frame, decoder_.frame(), n);
      return n;
    }
  }
  return 0;
}

void StreamTransport::send(const uint8_t* frame, size_t n) {
  stream_.write_bytes(encoded_, cobs_encode(frame, n, encoded_));
}

Board::Board(Hal& hal, const BoardConfig& config, uint32_t session_nonce)
    : hal_(hal),
      config_(config),
      gate_(gate_config(config, session_nonce)),
      session_nonce_(session_nonce),
      n_slots_(0),
      imu_fault_(false),
      whoami_(0),
      seq_(0),
      next_status_us_(0),
      next_hello_us_(0),
      next_fault_report_us_(0) {
  pulse_us_[0] = pulse_us_[1] = 0;
}

void Board::add_transport(Transport& transport, uint8_t max_samples) {
  if (n_slots_ >= kMaxTransports) return;
  Slot& s = slots_[n_slots_++];
  s.transport = &transport;
  s.cap = max_samples < 1 ? 1 : max_samples > kMaxSamplesPerFrame ? kMaxSamplesPerFrame : max_samples;
  s.batch = batch_for(transport.default_max_frame(), s.cap);
  s.pending = 0;
}

bool Board::begin() {
  drive_servos();  // neutral from the first pulse
  bool answered = hal_.imu_begin(config_.accel_fs_code, config_.gyro_fs_code, config_.odr_code, whoami_);
  imu_fault_ = !answered || (whoami_ != 0x69 && whoami_ != 0x6C);
  uint32_t now = hal_.micros();
  next_status_us_ = now + kStatusPeriodUs;
  next_hello_us_ = now;
  next_fault_report_us_ = now;
  return !imu_fault_;
}

Hello Board::hello(const Slot& slot) const {
  Hello h;
  h.protocol_version = kProtocolVersion;
  memcpy(h.firmware_version, config_.firmware_version, 3);
  h.whoami = whoami_;
  h.accel_fs_code = config_.accel_fs_code;
  h.gyro_fs_code = config_.gyro_fs_code;
  h.odr_code = config_.odr_code;
  h.board_uid = config_.board_uid;
  h.failsafe_ms = config_.failsafe_ms;
  h.max_samples_per_frame = slot.cap;
  h.flags = static_cast<uint8_t>((config_.key ? kHelloAuthRequired : 0) |
                                 (config_.override_input ? kHelloOverrideInput : 0));
  h.transport = slot.transport->kind();
  h.session_nonce = session_nonce_;
  return h;
}

size_t Board::hello_frame(int transport_index, uint8_t* out) const {
  if (transport_index < 0 || transport_index >= n_slots_) return 0;
  Hello h = hello(slots_[transport_index]);
  return encode_hello(h, out);
}

void Board::handle_host_frames(Slot& slot, uint32_t now) {
  Transport& t = *slot.transport;
  uint8_t in[kMaxFrameBytes];
  size_t n;
  // A bounded number per loop, so a flood of frames cannot starve the IMU.
  for (int k = 0; k < 8 && (n = t.receive(in, sizeof(in))) > 0; k++) {
    FrameResult r = gate_.on_frame(in, n, now);
    if (r.open_session) {
      t.bind_session();
      flush(slot);
      slot.batch = batch_for(r.max_frame_bytes ? r.max_frame_bytes : t.default_max_frame(), slot.cap);
    }
    if (r.reply_hello) {
      Hello h = hello(slot);
      t.reply(frame_, encode_hello(h, frame_));
    }
  }
}

void Board::flush(Slot& slot) {
  if (slot.pending == 0) return;
  size_t n = encode_imu(slot.samples, slot.pending, frame_);
  slot.pending = 0;
  if (n && slot.transport->streaming()) slot.transport->send(frame_, n);
}

void Board::sample(uint32_t now) {
  int16_t g[3], a[3];
  if (!hal_.imu_read(g, a)) return;
  ImuSample s;
  s.seq = seq_++;
  s.t_us = now;
  memcpy(s.gyro, g, sizeof(g));
  memcpy(s.accel, a, sizeof(a));
  for (int i = 0; i < n_slots_; i++) {
    Slot& slot = slots_[i];
    if (!slot.transport->streaming()) {
      // Nobody to send to; the next host says its own frame size in OPEN.
      slot.pending = 0;
      slot.batch = batch_for(slot.transport->default_max_frame(), slot.cap);
      continue;
    }
    slot.samples[slot.pending++] = s;
    if (slot.pending >= slot.batch) flush(slot);
  }
}

void Board::drive_servos() {
  int16_t cdeg[2] = {gate_.port_cdeg(), gate_.starboard_cdeg()};
  for (int fin = 0; fin < 2; fin++) {
    uint16_t us = fin_pulse_us(cdeg[fin], config_.fins[fin]);
    if (us != pulse_us_[fin]) {
      hal_.servo_write_us(fin, us);
      pulse_us_[fin] = us;
    }
  }
}

void Board::periodic(uint32_t now) {
  for (int i = 0; i < n_slots_; i++) {
    Slot& slot = slots_[i];
    if (slot.pending && static_cast<uint32_t>(now - slot.samples[0].t_us) >= kBatchFlushUs) flush(slot);
  }
  if (due(now, next_status_us_)) {
    next_status_us_ += kStatusPeriodUs;
    if (due(now, next_status_us_)) next_status_us_ = now + kStatusPeriodUs;  // after a stall: no burst
    Status s = gate_.status(now, now);
    if (imu_fault_) s.flags |= kStatusImuFault;
    size_t n = encode_status(s, frame_);
    for (int i = 0; i < n_slots_; i++) {
      if (slots_[i].transport->streaming()) slots_[i].transport->send(frame_, n);
    }
  }
  if (due(now, next_hello_us_)) {
    next_hello_us_ += kHelloPeriodUs;
    for (int i = 0; i < n_slots_; i++) {
      Slot& slot = slots_[i];
      // Only USB repeats HELLO: a host may open the port at any time.
      if (slot.transport->kind() == kTransportUsb && slot.transport->streaming()) {
        Hello h = hello(slot);
        slot.transport->send(frame_, encode_hello(h, frame_));
      }
    }
  }
}

void Board::poll() {
  hal_.watchdog_kick();
  uint32_t now = hal_.micros();
  for (int i = 0; i < n_slots_; i++) {
    slots_[i].transport->poll();
    handle_host_frames(slots_[i], now);
  }
  if (config_.override_input) gate_.set_override(hal_.override_active());
  gate_.poll(now);
  drive_servos();
  if (imu_fault_) {
    hal_.led(((now / 250000u) & 1u) != 0);  // fast blink: look at the serial monitor
    if (due(now, next_fault_report_us_)) {
      next_fault_report_us_ = now + kFaultReportUs;
      // Formatted by hand: snprintf would pull newlib's printf into the M0+ image.
      static const char kHex[] = "0123456789ABCDEF";
      char text[] = "hps_link: IMU WHO_AM_I is 0x??, expected 0x69 (LSM6DS3) or 0x6C (LSM6DSOX): no samples sent";
      char* q = strchr(text, '?');
      q[0] = kHex[whoami_ >> 4];
      q[1] = kHex[whoami_ & 0xF];
      hal_.log_line(text);
    }
  } else {
    sample(now);
    hal_.led(gate_.commanded() && !gate_.failsafe());  // on while the host is in control
  }
  periodic(now);
}

}  // namespace hps
