// The virtual board: hps_link's main loop (hps::Board, the same code the
// sketch runs) on a PC, over a fake hardware layer:
//   - USB serial is a pseudo-terminal; its path is the first line of stdout;
//   - the IMU answers from a script (a roll angle, or a file of them);
//   - servo pulses are recorded to a file ("t_us fin pulse_us"), with a line "t_us C n" each
//     time the failsafe interrupt sees the count of valid commands change (so a test can time
//     the failsafe from the last one); the override switch is a file;
//   - a thread plays the 1 kHz SysTick interrupt that runs the failsafe.
// The Python tests drive it with hpsctl over the pty, and steer it with lines on stdin:
//   reboot            restart the firmware with a new nonce (board time from 0)
//   reboot-same       restart it with the same nonce
//   stall MS          hold the main loop MS ms inside its next USB write, as ArduinoBLE can; past 1 s
//                     the watchdog (played by the SysTick thread, as the SAMD21's 1 s WDT) resets the board
//   forge-hello NONCE WHOAMI   write an unsigned HELLO that the firmware did not make
// Each line is answered with "ok <line>" on stdout once it has taken effect.
//
//   virtual_board [--roll-deg X] [--roll-script FILE] [--whoami 0x69]
//                 [--servo-log FILE] [--override-file FILE] [--key HEX]
//                 [--micros-start N] [--nonce N]
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <pty.h>
#include <signal.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <fstream>
#include <memory>
#include <mutex>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "../hps_link/config.example.h"
#include "../hps_link/hps_config.h"
#include "host_clock.h"

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

typedef std::chrono::steady_clock Clock;

// The watchdog's reset, thrown out of whatever the loop was stuck in (a real reset abandons it too).
struct WatchdogReset {};
std::atomic<bool> g_watchdog_fired{false};
const auto kWatchdogPeriod = std::chrono::milliseconds(1000);  // the sketch's kWdtLoopPeriod
const Clock::time_point kProcessStart = Clock::now();

uint32_t process_us() {
  return static_cast<uint32_t>(
      std::chrono::duration_cast<std::chrono::microseconds>(Clock::now() - kProcessStart).count());
}

struct Options {
  double roll_deg = 0.0;
  std::vector<std::pair<double, double>> script;  // (t_s, roll_deg), piecewise constant
  uint8_t whoami = 0x69;
  std::string servo_log, override_file, key_hex = HPS_LINK_KEY_HEX;
  uint32_t micros_start = 0;
  bool fixed_nonce = false;
  uint32_t nonce = 0;
};

// Board time here is the process's own clock, so the board's costs (host_clock.h) are spent for
// real: the call takes that long, and micros() and the SysTick thread agree.
void spend_us(uint32_t us) { std::this_thread::sleep_for(std::chrono::microseconds(us)); }

class PtyStream : public hps::ByteStream {
 public:
  explicit PtyStream(int fd) : fd_(fd) {}
  int read_byte() override {
    if (at_ == len_) {
      ssize_t n = ::read(fd_, buf_, sizeof(buf_));
      if (n <= 0) return -1;  // EAGAIN, or EIO while no host has the port open
      len_ = static_cast<size_t>(n);
      at_ = 0;
    }
    return buf_[at_++];
  }
  size_t write_bytes(const uint8_t* data, size_t n) override {
    int stall = stall_ms.exchange(0);
    Clock::time_point until = Clock::now() + std::chrono::milliseconds(stall);
    while (stall > 0 && Clock::now() < until) {  // a send that blocks, until it returns or the watchdog fires
      if (g_watchdog_fired) throw WatchdogReset();
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ssize_t w = ::write(fd_, data, n);  // a full pty drops the frame, as USB CDC does
    spend_us(host_clock::kUsbSendUs);
    return w > 0 ? static_cast<size_t>(w) : 0;
  }
  bool host_present() override { return true; }
  std::atomic<int> stall_ms{0};

 private:
  int fd_;
  uint8_t buf_[256];
  size_t len_ = 0, at_ = 0;
};

class VirtualHal : public hps::Hal, public host_clock::Payer {
 public:
  VirtualHal(const Options& o, int pty_fd) : o_(o), pty_(pty_fd) {
    if (!o.servo_log.empty()) servo_log_ = std::fopen(o.servo_log.c_str(), "w");
    restart(hps::kResetPowerOn);
  }
  ~VirtualHal() override {
    if (servo_log_) std::fclose(servo_log_);
  }
  void restart(uint8_t cause) {
    boot_ = Clock::now();
    kicked_ = boot_;
    cause_ = cause;
    last_micros_ = o_.micros_start - 1;  // board time starts again
  }
  // Never the same value twice: on the board each call takes about a microsecond.
  uint32_t micros() override {
    host_clock::pay_with(this);
    auto us = std::chrono::duration_cast<std::chrono::microseconds>(Clock::now() - boot_).count();
    uint32_t t = o_.micros_start + static_cast<uint32_t>(us);
    if (static_cast<int32_t>(t - last_micros_) <= 0) t = last_micros_ + host_clock::kMicrosCallUs;
    last_micros_ = t;
    return t;
  }
  void charge(uint32_t us) override { spend_us(us); }
  bool imu_begin(uint8_t, uint8_t, uint8_t odr, uint8_t& whoami) override {
    whoami = o_.whoami;
    period_us_ = hps::odr_period_us(odr);
    next_us_ = micros();
    return true;
  }
  bool imu_read(int16_t g[3], int16_t a[3]) override {
    spend_us(host_clock::kImuStatusReadUs);  // STATUS_REG: is a sample ready?
    uint32_t now = micros();
    if (static_cast<int32_t>(now - next_us_) < 0) return false;
    spend_us(host_clock::kImuBurstReadUs);
    while (static_cast<int32_t>(now - next_us_) >= 0) next_us_ += period_us_;  // the IMU overwrites old samples
    double roll = roll_at(process_us() * 1e-6) * M_PI / 180.0;
    // Board component side up, antenna forward (the default mounting): the
    // board reads +1 g on z when level and g*sin(roll) on y.
    const double lsb_g = 0.061e-3;
    g[0] = g[1] = g[2] = 0;
    a[0] = 0;
    a[1] = static_cast<int16_t>(std::lround(std::sin(roll) / lsb_g));
    a[2] = static_cast<int16_t>(std::lround(std::cos(roll) / lsb_g));
    return true;
  }
  // Called from the loop and from the interrupt thread: one line per write, in process time.
  void servo_write_us(int fin, uint16_t us) override {
    std::lock_guard<std::mutex> lock(log_mutex_);
    if (servo_log_) {
      std::fprintf(servo_log_, "%u %d %u\n", process_us(), fin, us);
      std::fflush(servo_log_);
    }
  }
  void note_valid_commands(uint32_t n) {
    std::lock_guard<std::mutex> lock(log_mutex_);
    if (servo_log_) {
      std::fprintf(servo_log_, "%u C %u\n", process_us(), n);
      std::fflush(servo_log_);
    }
  }
  // SysTick interrupts the process missed while it was descheduled (a total). A real board takes a pending
  // interrupt once, late, and the ones in between never happen; so here, and the failsafe's 300 ticks then
  // span 300 ms plus what was missed. A test allows for exactly that.
  void note_missed_ticks(uint32_t total) {
    std::lock_guard<std::mutex> lock(log_mutex_);
    if (servo_log_) {
      std::fprintf(servo_log_, "%u M %u\n", process_us(), total);
      std::fflush(servo_log_);
    }
  }
  // The seq gaps in the IMU frames the board sent: the periods its loop missed (the process was
  // descheduled) and the IMU overwrote. A test tells them from samples lost on the link.
  void note_sent_gaps(uint32_t n) {
    std::lock_guard<std::mutex> lock(log_mutex_);
    sent_gaps_ += n;
    if (servo_log_) {
      std::fprintf(servo_log_, "%u G %u\n", process_us(), sent_gaps_);
      std::fflush(servo_log_);
    }
  }
  bool override_active() override {
    struct stat st;
    return !o_.override_file.empty() && ::stat(o_.override_file.c_str(), &st) == 0;
  }
  void led(bool) override {}
  void watchdog_kick() override { kicked_ = Clock::now(); }
  bool watchdog_expired() const { return Clock::now() - kicked_.load() > kWatchdogPeriod; }
  void log_line(const char* text) override {
    std::fprintf(stderr, "%s\n", text);
    std::string line = std::string(text) + "\r\n";
    ssize_t w = ::write(pty_, line.c_str(), line.size() + 1);  // + the 0x00: hosts resync after it
    (void)w;
  }
  uint8_t reset_cause() override { return cause_; }

 private:
  double roll_at(double t) const {
    double r = o_.roll_deg;
    for (const auto& step : o_.script) {
      if (step.first <= t) r = step.second;
    }
    return r;
  }
  const Options& o_;
  int pty_;
  uint32_t sent_gaps_ = 0;
  Clock::time_point boot_;
  std::atomic<Clock::time_point> kicked_{Clock::now()};
  uint8_t cause_ = hps::kResetPowerOn;
  std::mutex log_mutex_;
  std::FILE* servo_log_ = nullptr;
  uint32_t period_us_ = 9615, next_us_ = 0;
  uint32_t last_micros_ = 0;
};

bool parse(int argc, char** argv, Options& o) {
  for (int i = 1; i < argc; i++) {
    std::string a = argv[i];
    const char* v = i + 1 < argc ? argv[i + 1] : nullptr;
    if (!v) return false;
    if (a == "--roll-deg") {
      o.roll_deg = std::atof(v);
    } else if (a == "--roll-script") {
      std::ifstream f(v);
      double t, r;
      while (f >> t >> r) o.script.push_back(std::make_pair(t, r));
    } else if (a == "--whoami") {
      o.whoami = static_cast<uint8_t>(std::strtol(v, nullptr, 0));
    } else if (a == "--servo-log") {
      o.servo_log = v;
    } else if (a == "--override-file") {
      o.override_file = v;
    } else if (a == "--key") {
      o.key_hex = v;
    } else if (a == "--micros-start") {
      o.micros_start = static_cast<uint32_t>(std::strtoul(v, nullptr, 0));
    } else if (a == "--nonce") {
      o.fixed_nonce = true;
      o.nonce = static_cast<uint32_t>(std::strtoul(v, nullptr, 0));
    } else {
      return false;
    }
    i++;
  }
  return true;
}

// Lines from stdin, read on their own thread so the loop never waits for them.
class Control {
 public:
  Control() : thread_([this] { run(); }) { thread_.detach(); }
  bool take(std::string& line) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (lines_.empty()) return false;
    line = lines_.front();
    lines_.pop_front();
    return true;
  }

 private:
  void run() {
    char buf[256];
    while (std::fgets(buf, sizeof(buf), stdin) != nullptr) {
      std::string s(buf);
      while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
      std::lock_guard<std::mutex> lock(mutex_);
      lines_.push_back(s);
    }
  }
  std::mutex mutex_;
  std::deque<std::string> lines_;
  std::thread thread_;
};

// One boot of the firmware: what a reset throws away and builds again.
// The board's USB transport, watching the seq numbers of the IMU frames it sends.
class WatchedTransport : public hps::StreamTransport {
 public:
  WatchedTransport(hps::ByteStream& stream, VirtualHal& hal) : hps::StreamTransport(stream), hal_(hal) {}
  void send(const uint8_t* frame, size_t n) override {
    hps::Decoded d;
    if (n && frame[0] == hps::kImu && hps::decode(frame, n, d) == hps::kOk && d.n_samples) {
      if (sent_any_) {
        uint8_t gap = static_cast<uint8_t>(d.samples[0].seq - last_seq_ - 1);
        if (gap) hal_.note_sent_gaps(gap);
      }
      sent_any_ = true;
      last_seq_ = d.samples[d.n_samples - 1].seq;
    }
    hps::StreamTransport::send(frame, n);
  }

 private:
  VirtualHal& hal_;
  bool sent_any_ = false;
  uint8_t last_seq_ = 0;
};

struct Firmware {
  Firmware(VirtualHal& hal, PtyStream& stream, const hps::BoardConfig& config, uint32_t nonce)
      : usb(stream, hal), board(hal, config, nonce) {
    board.add_transport(usb, 1);
    board.begin();
  }
  WatchedTransport usb;
  hps::Board board;
};

}  // namespace

HPS_CHECK_CONFIG();

int main(int argc, char** argv) {
  Options opts;
  if (!parse(argc, argv, opts)) {
    std::fprintf(stderr, "usage: virtual_board [--roll-deg X] [--roll-script FILE] [--whoami N] "
                         "[--servo-log FILE] [--override-file FILE] [--key HEX] [--micros-start N] [--nonce N]\n");
    return 2;
  }
  int master = -1, slave = -1;
  if (openpty(&master, &slave, nullptr, nullptr, nullptr) != 0) {
    std::perror("openpty");
    return 1;
  }
  struct termios raw;
  tcgetattr(slave, &raw);
  cfmakeraw(&raw);
  tcsetattr(slave, TCSANOW, &raw);
  fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
  std::printf("%s\n", ttyname(slave));
  std::fflush(stdout);
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);

  static uint8_t key[32];
  size_t key_length = hps::parse_key_hex(opts.key_hex.c_str(), key, sizeof(key));
  // A key that does not parse must not mean "no key": the board refuses every command and says so.
  bool key_error = !opts.key_hex.empty() && key_length == 0;
  if (key_error) std::fprintf(stderr, "virtual_board: the key must be 32 to 64 hex digits; refusing every command\n");
  std::mt19937 rng(static_cast<uint32_t>(Clock::now().time_since_epoch().count()));
  uint32_t nonce = opts.fixed_nonce ? opts.nonce : static_cast<uint32_t>(rng());
  hps::BoardConfig config = HPS_BOARD_CONFIG(key, key_length, key_error, 0x56425244u);
  VirtualHal hal(opts, master);
  PtyStream stream(master);
  std::mutex firmware_mutex;  // held by the "interrupt" while it runs, and by a reset
  std::unique_ptr<Firmware> fw(new Firmware(hal, stream, config, nonce));
  std::atomic<bool> running{true};
  std::thread systick([&] {
    // An interrupt preempts everything on the board; here the closest is a real-time thread, where
    // the system allows one (a busy test machine would otherwise delay the failsafe by its scheduling).
    sched_param rt;
    rt.sched_priority = sched_get_priority_min(SCHED_FIFO);
    if (pthread_setschedparam(pthread_self(), SCHED_FIFO, &rt) != 0) {
      std::fprintf(stderr, "virtual_board: no real-time priority for the SysTick thread; its timing is the OS's\n");
    }
    Clock::time_point next = Clock::now();
    uint32_t seen = 0, missed = 0;
    while (running) {
      next += std::chrono::milliseconds(1);
      std::this_thread::sleep_until(next);
      Clock::time_point now = Clock::now();
      if (now - next >= std::chrono::milliseconds(1)) {  // woken late: the ticks in between are lost
        auto lost = std::chrono::duration_cast<std::chrono::milliseconds>(now - next).count();
        missed += static_cast<uint32_t>(lost);
        next += std::chrono::milliseconds(lost);
        hal.note_missed_ticks(missed);
      }
      if (hal.watchdog_expired()) g_watchdog_fired = true;
      std::lock_guard<std::mutex> lock(firmware_mutex);
      fw->board.failsafe_interrupt();
      // Noted here, where the failsafe sees it, so that a test times the failsafe against what it counts from.
      uint32_t valid = fw->board.gate().valid_commands();
      if (valid != seen) {
        seen = valid;
        hal.note_valid_commands(valid);
      }
    }
  });
  Control control;
  std::string line;
  while (!g_stop) {
    try {
      fw->board.poll();
    } catch (const WatchdogReset&) {
      std::fprintf(stderr, "virtual_board: watchdog reset (the loop was stuck for over 1 s)\n");
      nonce = opts.fixed_nonce ? nonce + 1 : static_cast<uint32_t>(rng());
      std::lock_guard<std::mutex> lock(firmware_mutex);
      fw.reset();
      hal.restart(hps::kResetWatchdog);
      fw.reset(new Firmware(hal, stream, config, nonce));
      g_watchdog_fired = false;
    }
    while (control.take(line)) {
      std::istringstream in(line);
      std::string verb;
      in >> verb;
      if (verb == "reboot" || verb == "reboot-same") {
        if (verb == "reboot") nonce = opts.fixed_nonce ? nonce + 1 : static_cast<uint32_t>(rng());
        std::lock_guard<std::mutex> lock(firmware_mutex);
        fw.reset();
        hal.restart(hps::kResetWatchdog);
        fw.reset(new Firmware(hal, stream, config, nonce));
      } else if (verb == "stall") {
        int ms = 0;
        in >> ms;
        stream.stall_ms = ms;
      } else if (verb == "forge-hello") {
        std::string nonce_text, who_text;
        in >> nonce_text >> who_text;
        hps::Hello h;
        std::memset(&h, 0, sizeof(h));
        h.protocol_version = hps::kProtocolVersion;
        h.whoami = static_cast<uint8_t>(std::strtoul(who_text.c_str(), nullptr, 0));
        h.odr_code = 4;
        h.session_nonce = static_cast<uint32_t>(std::strtoul(nonce_text.c_str(), nullptr, 0));
        uint8_t frame[hps::kMaxFrameBytes];
        size_t n = hps::seal(frame, hps::hello_body(h, frame), nullptr, 0);
        fw->usb.send(frame, n);
      } else {
        std::fprintf(stderr, "virtual_board: unknown control line '%s'\n", line.c_str());
        continue;
      }
      std::printf("ok %s\n", line.c_str());
      std::fflush(stdout);
    }
    usleep(200);
  }
  running = false;
  systick.join();
  close(master);
  close(slave);
  return 0;
}
