// A one-line terminal progress bar on stderr; plain lines when not a terminal.
#pragma once

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <string>

namespace hazmap::client {

class ProgressBar {
 public:
  explicit ProgressBar(std::string label) : label_(std::move(label)), tty_(isatty(2)) {}
  ~ProgressBar() { Done(); }

  // fraction in [0, 1]; redraws at most 10 times a second (every 10 % without a tty).
  void Update(double fraction, const std::string& detail) {
    fraction = fraction < 0 ? 0 : fraction > 1 ? 1 : fraction;
    const auto now = std::chrono::steady_clock::now();
    const int pct = static_cast<int>(fraction * 100);
    if (tty_) {
      if (now - last_ < std::chrono::milliseconds(100) && fraction < 1) return;
      constexpr int kWidth = 30;
      const int fill = static_cast<int>(fraction * kWidth);
      std::fprintf(stderr, "\r%-10s [%s%s] %3d%% %-40.40s", label_.c_str(),
                   std::string(fill, '#').c_str(), std::string(kWidth - fill, '.').c_str(), pct,
                   detail.c_str());
      drawn_ = true;
    } else if (pct / 10 != last_decile_) {  // 100 % is a decile of its own
      std::fprintf(stderr, "%s %3d%% %s\n", label_.c_str(), pct, detail.c_str());
      last_decile_ = pct / 10;
    }
    last_ = now;
    std::fflush(stderr);
  }

  void Done() {
    if (drawn_) std::fprintf(stderr, "\n");
    drawn_ = false;
  }

 private:
  std::string label_;
  bool tty_;
  bool drawn_ = false;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point last_{};
};

}  // namespace hazmap::client
