// The virtual board: hps_link's main loop (hps::Board, the same code the
// sketch runs) on a PC, over a fake hardware layer:
//   - USB serial is a pseudo-terminal; its path is the first line of stdout;
//   - the IMU answers from a script (a roll angle, or a file of them);
//   - servo pulses are recorded to a file; the override switch is a file.
// The Python tests drive it with hpsctl over the pty.
//
//   virtual_board [--roll-deg X] [--roll-script FILE] [--whoami 0x69]
//                 [--servo-log FILE] [--override-file FILE] [--key HEX]
//                 [--micros-start N]
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "../hps_link/config.example.h"
#include "../hps_link/hps_config.h"

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

struct Options {
  double roll_deg = 0.0;
  std::vector<std::pair<double, double>> script;  // (t_s, roll_deg), piecewise constant
  uint8_t whoami = 0x69;
  std::string servo_log, override_file, key_hex = HPS_LINK_KEY_HEX;
  uint32_t micros_start = 0;
};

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
  void write_bytes(const uint8_t* data, size_t n) override {
    ssize_t w = ::write(fd_, data, n);  // a full pty drops the frame, as USB CDC does
    (void)w;
  }
  bool host_present() override { return true; }

 private:
  int fd_;
  uint8_t buf_[256];
  size_t len_ = 0, at_ = 0;
};

class VirtualHal : public hps::Hal {
 public:
  VirtualHal(const Options& o, int pty_fd) : o_(o), pty_(pty_fd), t0_(std::chrono::steady_clock::now()) {
    if (!o.servo_log.empty()) servo_log_ = std::fopen(o.servo_log.c_str(), "w");
  }
  ~VirtualHal() override {
    if (servo_log_) std::fclose(servo_log_);
  }
  uint32_t micros() override {
    auto us = std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t0_).count();
    return o_.micros_start + static_cast<uint32_t>(us);
  }
  bool imu_begin(uint8_t, uint8_t, uint8_t odr, uint8_t& whoami) override {
    whoami = o_.whoami;
    period_us_ = odr == 4 ? 9615 : odr == 5 ? 4808 : 2404;
    next_us_ = micros();
    return true;
  }
  bool imu_read(int16_t g[3], int16_t a[3]) override {
    uint32_t now = micros();
    if (static_cast<int32_t>(now - next_us_) < 0) return false;
    next_us_ += period_us_;
    double roll = roll_at((now - o_.micros_start) * 1e-6) * M_PI / 180.0;
    // Board component side up, antenna forward (the default mounting): the
    // board reads +1 g on z when level and g*sin(roll) on y.
    const double lsb_g = 0.061e-3;
    g[0] = g[1] = g[2] = 0;
    a[0] = 0;
    a[1] = static_cast<int16_t>(std::lround(std::sin(roll) / lsb_g));
    a[2] = static_cast<int16_t>(std::lround(std::cos(roll) / lsb_g));
    return true;
  }
  void servo_write_us(int fin, uint16_t us) override {
    if (servo_log_) {
      std::fprintf(servo_log_, "%u %d %u\n", micros() - o_.micros_start, fin, us);
      std::fflush(servo_log_);
    }
  }
  bool override_active() override {
    struct stat st;
    return !o_.override_file.empty() && ::stat(o_.override_file.c_str(), &st) == 0;
  }
  void led(bool) override {}
  void watchdog_kick() override {}
  void log_line(const char* text) override {
    std::fprintf(stderr, "%s\n", text);
    std::string line = std::string(text) + "\r\n";
    ssize_t w = ::write(pty_, line.c_str(), line.size() + 1);  // + the 0x00: hosts resync after it
    (void)w;
  }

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
  std::chrono::steady_clock::time_point t0_;
  std::FILE* servo_log_ = nullptr;
  uint32_t period_us_ = 9615, next_us_ = 0;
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
    } else {
      return false;
    }
    i++;
  }
  return true;
}

}  // namespace

HPS_CHECK_CONFIG();

int main(int argc, char** argv) {
  Options opts;
  if (!parse(argc, argv, opts)) {
    std::fprintf(stderr, "usage: virtual_board [--roll-deg X] [--roll-script FILE] [--whoami N] "
                         "[--servo-log FILE] [--override-file FILE] [--key HEX] [--micros-start N]\n");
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
  if (!opts.key_hex.empty() && key_length == 0) {
    std::fprintf(stderr, "virtual_board: the key must be 32 to 64 hex digits\n");
    return 2;
  }
  VirtualHal hal(opts, master);
  PtyStream stream(master);
  hps::StreamTransport usb(stream);
  uint32_t nonce = static_cast<uint32_t>(std::chrono::steady_clock::now().time_since_epoch().count()) ^ 0x9E3779B9u;
  static hps::Board board(hal, HPS_BOARD_CONFIG(key, key_length, 0x56425244u), nonce);
  board.add_transport(usb, 1);
  board.begin();
  while (!g_stop) {
    board.poll();
    usleep(200);
  }
  close(master);
  close(slave);
  return 0;
}
