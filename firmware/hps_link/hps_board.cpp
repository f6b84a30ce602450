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
  g.key_error = c.key_error;
  g.session_nonce = nonce;
  return g;
}

uint8_t batch_for(size_t max_frame_bytes, uint8_t cap, bool keyed) {
  size_t first = kImuFirstBytes + (keyed ? kTagBytes : 0);
  if (max_frame_bytes < first) return 1;
  size_t fit = (max_frame_bytes - first) / kImuNextBytes + 1;
  if (fit > cap) fit = cap;
  return static_cast<uint8_t>(fit < 1 ? 1 : fit);
}

Origin origin_of(int slot, uint64_t sender) { return (static_cast<Origin>(slot + 1) << 48) | (sender & 0xFFFFFFFFFFFFull); }

}  // namespace

uint32_t odr_period_us(uint8_t odr_code) {
  // 12.5, 26, 52, 104, 208, 416, 833, 1660, 3330, 6660 Hz (LSM6DS3 datasheet, CTRL1_XL ODR_XL)
  static const uint32_t kPeriods[] = {80000, 38462, 19231, 9615, 4808, 2404, 1200, 602, 300, 150};
  return odr_code >= 1 && odr_code <= 10 ? kPeriods[odr_code - 1] : 9615;
}

bool known_imu(uint8_t whoami) { return whoami == 0x69 || whoami == 0x6A || whoami == 0x6C; }

size_t StreamTransport::receive(uint8_t* frame, size_t capacity) {
  int b;
  // Bounded: a host streaming bytes faster than they are read (or never sending a delimiter) cannot keep
  // the loop here; what is left waits for the next call.
  for (size_t k = 0; k < kStreamBytesPerReceive && (b = stream_.read_byte()) >= 0; k++) {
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
  size_t m = cobs_encode(frame, n, encoded_);
  if (stream_.write_bytes(encoded_, m) < m) send_failures_++;
}

Board::Board(Hal& hal, const BoardConfig& config, uint32_t session_nonce)
    : hal_(hal),
      config_(config),
      gate_(gate_config(config, session_nonce)),
      session_nonce_(session_nonce),
      nonce_random_(false),
      reset_cause_(0),
      n_slots_(0),
      bound_(-1),
      imu_fault_(false),
      imu_answered_(false),
      imu_restarts_(0),
      imu_ok_us_(0),
      next_imu_restart_us_(0),
      whoami_(0),
      seq_(0),
      sampled_(false),
      last_sample_us_(0),
      period_us_(odr_period_us(config.odr_code)),
      next_status_us_(0),
      next_hello_us_(0),
      next_fault_report_us_(0),
      next_health_us_(0),
      pass_max_us_(0),
      trips_seen_(0),
      unsent_(0),
      clock_us_(0),
      epoch_(0) {
  for (int fin = 0; fin < 2; fin++) {
    neutral_us_[fin] = fin_pulse_us(0, config_.fins[fin]);
    pulse_us_[fin] = 0;
  }
}

void Board::add_transport(Transport& transport, uint8_t max_samples) {
  if (n_slots_ >= kMaxTransports) return;
  Slot& s = slots_[n_slots_++];
  s.transport = &transport;
  s.cap = max_samples < 1 ? 1 : max_samples > kMaxSamplesPerFrame ? kMaxSamplesPerFrame : max_samples;
  set_max_frame(s, transport.default_max_frame());
  s.pending = 0;
  s.health = false;
}

void Board::set_max_frame(Slot& slot, size_t max_frame) {
  slot.max_frame = max_frame;
  slot.batch = batch_for(max_frame, slot.cap, gate_.keyed());
}

// ArduinoBLE would cut a notification longer than MTU - 3 short without a word: such a frame
// (a keyed one before the host has said its MTU) is not sent at all, and counted.
void Board::transmit(Slot& slot, size_t n, bool reply) {
  if (n == 0) return;
  if (n > slot.max_frame) {
    unsent_++;
    return;
  }
  if (reply) {
    slot.transport->reply(frame_, n);
  } else {
    slot.transport->send(frame_, n);
  }
}

uint32_t Board::clock() {
  uint32_t t = hal_.micros();
  if (t < clock_us_) epoch_ = static_cast<uint16_t>(epoch_ + 1);  // read at least once a wrap: every loop
  clock_us_ = t;
  return t;
}

bool Board::begin() {
  drive_servos();  // the trimmed neutral is the first pulse: written before the pulses start
  hal_.servos_attach();
  if (config_.override_input) override_.seed(hal_.override_active());
  reset_cause_ = hal_.reset_cause();
  clock_us_ = hal_.micros();
  start_imu(clock_us_);
  clock_us_ = hal_.micros();
  uint32_t now = clock_us_;
  next_status_us_ = now + kStatusPeriodUs;
  next_health_us_ = now + kHealthPeriodUs;
  next_hello_us_ = now;
  next_fault_report_us_ = now;
  return !imu_fault_;
}

Hello Board::hello(const Slot& slot, bool busy, bool opened) {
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
  h.flags = static_cast<uint8_t>((gate_.keyed() ? kHelloAuthRequired : 0) | (config_.key_error ? kHelloKeyError : 0) |
                                 (config_.override_input ? kHelloOverrideInput : 0) | (busy ? kHelloBusy : 0) |
                                 (opened ? kHelloOpened : 0) | (nonce_random_ ? kHelloNonceRandom : 0));
  h.transport = slot.transport->kind();
  h.session_nonce = session_nonce_;
  h.reset_cause = reset_cause_;
  h.last_counter = gate_.last_counter();
  h.challenge = gate_.challenge();
  h.t_us = clock();
  h.epoch = epoch_;
  return h;
}

// Signed with the gate's pads, made at boot: two compressions a frame, not four.
size_t Board::sealed(size_t body) { return seal_with_pads(frame_, body, gate_.signing_pads(), session_nonce_); }

size_t Board::sealed_telemetry(size_t body, uint16_t epoch) {
  return seal_telemetry_with_pads(frame_, body, gate_.signing_pads(), session_nonce_, epoch);
}

size_t Board::hello_frame(int transport_index, uint8_t* out) {
  if (transport_index < 0 || transport_index >= n_slots_) return 0;
  return seal_with_pads(out, hello_body(hello(slots_[transport_index], false, false), out), gate_.signing_pads(),
                        session_nonce_);
}

int Board::holder() const {
  if (!gate_.session()) return -1;
  int slot = static_cast<int>(gate_.session_origin() >> 48) - 1;
  return slot >= 0 && slot < n_slots_ ? slot : -1;
}

bool Board::streaming(int slot) const {
  Transport& t = *slots_[slot].transport;
  if (t.kind() == kTransportUdp) return holder() == slot;  // UDP: only to the session's address
  return t.connected();
}

void Board::end_session() {
  gate_.end_session();
  if (bound_ >= 0) slots_[bound_].transport->unbind_session();
  bound_ = -1;
}

void Board::handle_host_frames(int index, uint32_t now) {
  Slot& slot = slots_[index];
  Transport& t = *slot.transport;
  uint8_t in[kMaxFrameBytes];  // a longer frame arrives as kMaxFrameBytes + 1, unread: decode refuses it first
  size_t n;
  // A bounded number and time per pass, so a flood of frames cannot starve the IMU.
  for (int k = 0; k < kHostFramesPerPass && (k == 0 || !due(clock(), now + kHostFramesBudgetUs)) &&
                  (n = t.receive(in, sizeof(in))) > 0;
       k++) {
    int before = holder();
    FrameResult r = gate_.on_frame(in, n, now, origin_of(index, t.sender()));
    if (r.opened) {
      if (bound_ >= 0 && bound_ != index) slots_[bound_].transport->unbind_session();
      t.bind_session();
      bound_ = index;
      flush(slot);
      set_max_frame(slot, r.max_frame_bytes ? r.max_frame_bytes : t.default_max_frame());
      slot.health = (in[1] & kOpenHealth) != 0;  // an opening frame is an OPEN: its flags ask for HEALTH or not
    }
    if (r.closed || (before >= 0 && holder() < 0)) {
      flush(slot);
      if (bound_ >= 0) slots_[bound_].transport->unbind_session();
      bound_ = -1;
    }
    if (r.reply == kReplyHello) {
      bool holder = gate_.session() && gate_.session_origin() == origin_of(index, t.sender());
      t.reply(frame_, sealed(hello_body(hello(slot, r.busy, holder), frame_)));
    } else if (r.reply == kReplyStatus) {
      Status s = gate_.status(now, clock());
      if (imu_fault_) s.flags |= kStatusImuFault;
      transmit(slot, sealed_telemetry(status_body(s, frame_), epoch_), true);
    }
  }
}

void Board::flush(Slot& slot) {
  if (slot.pending == 0) return;
  size_t n = sealed_telemetry(imu_body(slot.samples, slot.pending, frame_), slot.epoch);
  slot.pending = 0;
  int index = static_cast<int>(&slot - slots_);
  if (streaming(index)) transmit(slot, n, false);
}

void Board::sample() {
  int16_t g[3], a[3];
  if (!hal_.imu_read(g, a)) return;
  uint32_t t = clock();  // at the read: a loop held up by a radio must not shift it
  imu_ok_us_ = t;
  if (sampled_) {
    // The IMU overwrote the samples of the periods the loop missed: count them, so the host sees the gap.
    uint32_t periods = (t - last_sample_us_ + period_us_ / 2) / period_us_;
    if (periods > 1) seq_ = static_cast<uint8_t>(seq_ + (periods - 1));
  }
  ImuSample s;
  s.seq = seq_++;
  s.t_us = t;
  memcpy(s.gyro, g, sizeof(g));
  memcpy(s.accel, a, sizeof(a));
  for (int i = 0; i < n_slots_; i++) {
    Slot& slot = slots_[i];
    if (!streaming(i)) {
      // Nobody to send to; the next host says its own frame size in OPEN.
      slot.pending = 0;
      set_max_frame(slot, slot.transport->default_max_frame());
      continue;
    }
    if (slot.pending) {
      const ImuSample& prev = slot.samples[slot.pending - 1];
      if (s.seq != static_cast<uint8_t>(prev.seq + 1) || t - prev.t_us > 0xFFFF) flush(slot);  // not batchable
    }
    if (slot.pending == 0) slot.epoch = epoch_;
    slot.samples[slot.pending++] = s;
    if (slot.pending >= slot.batch) flush(slot);
  }
  sampled_ = true;
  last_sample_us_ = t;
}

void Board::drive_servos() {
  uint32_t trips = guard_.trips();
  if (trips != trips_seen_) {  // the interrupt wrote neutral pulses behind the loop's back
    trips_seen_ = trips;
    pulse_us_[0] = neutral_us_[0];
    pulse_us_[1] = neutral_us_[1];
  }
  uint32_t valid = gate_.valid_commands();
  for (int fin = 0; fin < 2; fin++) {
    // Once the interrupt has centred the fins, only a new valid command moves them again.
    int16_t cdeg = guard_.tripped(valid) ? 0 : fin == 0 ? gate_.port_cdeg() : gate_.starboard_cdeg();
    uint16_t us = fin_pulse_us(cdeg, config_.fins[fin]);
    if (us != pulse_us_[fin]) {
      hal_.servo_write_us(fin, us);
      pulse_us_[fin] = us;
      // The interrupt may have tripped, or seen the override, between the check and the write: centre again.
      if ((guard_.tripped(valid) || override_.active()) && cdeg != 0) {
        hal_.servo_write_us(fin, neutral_us_[fin]);
        pulse_us_[fin] = neutral_us_[fin];
      }
    }
  }
}

void Board::failsafe_interrupt() {
  bool overridden = config_.override_input && override_.tick(hal_.override_active());
  if (guard_.tick(gate_.valid_commands(), config_.failsafe_ms) || overridden) {
    hal_.servo_write_us(0, neutral_us_[0]);
    hal_.servo_write_us(1, neutral_us_[1]);
  }
}

void Board::start_imu(uint32_t now) {
  imu_answered_ = hal_.imu_begin(config_.accel_fs_code, config_.gyro_fs_code, config_.odr_code, whoami_);
  imu_fault_ = !imu_answered_ || !known_imu(whoami_);
  imu_ok_us_ = now;
  next_imu_restart_us_ = now + kImuRestartUs;
  sampled_ = false;  // the IMU's own timing starts again: no periods to count across the restart
}

// A running IMU that went silent is in fault; one in fault is started again (the HAL recovers the bus
// first) every kImuRestartUs, so a glitch that latched the bus ends without a power cycle.
void Board::watch_imu(uint32_t now) {
  if (!imu_fault_) {
    uint32_t silent = kImuSilentPeriods * period_us_ > kImuSilentUs ? kImuSilentPeriods * period_us_ : kImuSilentUs;
    if (!due(now, imu_ok_us_ + silent)) return;  // imu_ok_us_ may be later than `now`: read in this pass
    imu_fault_ = true;
    imu_answered_ = false;
    whoami_ = 0;
    next_imu_restart_us_ = now;  // restart at once
    next_fault_report_us_ = now;
  }
  if (!due(now, next_imu_restart_us_)) return;
  imu_restarts_++;
  start_imu(now);
  if (!imu_fault_) hal_.log_line("hps_link: IMU started again after a fault");
}

void Board::report_imu_fault() {
  if (!imu_answered_) {
    hal_.log_line("hps_link: IMU not answering on I2C (bus recovered, restarting it every 0.5 s): no samples sent");
    return;
  }
  // Formatted by hand: snprintf would pull newlib's printf into the M0+ image.
  static const char kHex[] = "0123456789ABCDEF";
  char text[] =
      "hps_link: IMU WHO_AM_I is 0x??, expected 0x69 (LSM6DS3), 0x6A (LSM6DS3TR-C) or 0x6C (LSM6DSOX): no samples "
      "sent";
  char* q = strchr(text, '?');
  q[0] = kHex[whoami_ >> 4];
  q[1] = kHex[whoami_ & 0xF];
  hal_.log_line(text);
}

Health Board::health(uint32_t now) const {
  Health h;
  uint32_t ms = pass_max_us_ / 1000u;
  h.pass_max_ms = static_cast<uint16_t>(ms < 0xFFFFu ? ms : 0xFFFFu);  // health_body sends it in 4 ms steps
  h.t_us = now;
  uint32_t queue = 0, resyncs = 0, failed = 0;
  for (int i = 0; i < n_slots_; i++) {
    queue += slots_[i].transport->queue_drops();
    resyncs += slots_[i].transport->stream_resyncs();
    failed += slots_[i].transport->send_failures();
  }
  // Sent wrapping at 2^16: the host adds the differences.
  h.queue_drops = static_cast<uint16_t>(queue);
  h.stream_resyncs = static_cast<uint16_t>(resyncs);
  h.tx_unsent = static_cast<uint16_t>(unsent_);
  h.tx_failed = static_cast<uint16_t>(failed);
  h.imu_restarts = static_cast<uint16_t>(imu_restarts_);
  return h;
}

void Board::periodic(uint32_t now) {
  for (int i = 0; i < n_slots_; i++) {
    Slot& slot = slots_[i];
    if (!streaming(i)) slot.health = false;  // the host that asked is gone; the next one says in its OPEN
    // Wrap-safe, and signed: a sample read later in this pass is stamped after `now`, and unsigned
    // `now - t_us` would then be ~4e9, flushing every sample alone (issue 25).
    if (slot.pending && due(now, slot.samples[0].t_us + kBatchFlushUs)) flush(slot);
  }
  if (due(now, next_status_us_)) {
    next_status_us_ += kStatusPeriodUs;
    if (due(now, next_status_us_)) next_status_us_ = now + kStatusPeriodUs;  // after a stall: no burst
    Status s = gate_.status(now, now);
    if (imu_fault_) s.flags |= kStatusImuFault;
    size_t n = sealed_telemetry(status_body(s, frame_), epoch_);
    for (int i = 0; i < n_slots_; i++) {
      if (streaming(i)) transmit(slots_[i], n, false);
    }
  }
  if (due(now, next_health_us_)) {
    next_health_us_ += kHealthPeriodUs;
    if (due(now, next_health_us_)) next_health_us_ = now + kHealthPeriodUs;
    size_t n = 0;
    for (int i = 0; i < n_slots_; i++) {
      if (!slots_[i].health) continue;
      if (n == 0) n = sealed_telemetry(health_body(health(now), frame_), epoch_);
      transmit(slots_[i], n, false);
    }
    pass_max_us_ = 0;  // each HEALTH has the longest pass since the one before
  }
  if (due(now, next_hello_us_)) {
    next_hello_us_ += kHelloPeriodUs;
    if (due(now, next_hello_us_)) next_hello_us_ = now + kHelloPeriodUs;  // a slow radio start: one, not a burst
    for (int i = 0; i < n_slots_; i++) {
      Slot& slot = slots_[i];
      // Only USB repeats HELLO: a host may open the port at any time.
      if (slot.transport->kind() == kTransportUsb && slot.transport->connected()) {
        slot.transport->send(frame_, sealed(hello_body(hello(slot, false, holder() == i), frame_)));
      }
    }
  }
}

void Board::poll() {
  hal_.watchdog_kick();
  uint32_t now = clock();
  // The switch first: a command in this pass must see whether the pilot holds the override.
  if (config_.override_input) gate_.set_override(override_.active());
  for (int i = 0; i < n_slots_; i++) {
    slots_[i].transport->poll();
    handle_host_frames(i, now);
  }
  int h = holder();
  if (h >= 0) {
    Transport& t = *slots_[h].transport;
    bool udp = t.kind() == kTransportUdp;
    if ((!udp && !t.connected()) || gate_.poll(now, udp ? kUdpSessionIdleUs : 0)) end_session();
  }
  gate_.poll(now, 0);
  drive_servos();
  if (!imu_fault_) {
    sample();  // before the silence check: a loop held up past kImuSilentUs finds a sample waiting
    hal_.led(gate_.commanded() && !gate_.failsafe());  // on while the host is in control
  }
  watch_imu(now);
  if (imu_fault_) {
    hal_.led(((now / 250000u) & 1u) != 0);  // fast blink: look at the serial monitor
    if (due(now, next_fault_report_us_)) {
      next_fault_report_us_ = now + kFaultReportUs;
      report_imu_fault();
    }
  }
  periodic(now);
  uint32_t pass_us = clock() - now;
  if (pass_us > pass_max_us_) pass_max_us_ = pass_us;
}

}  // namespace hps
