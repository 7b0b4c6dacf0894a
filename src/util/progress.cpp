#include "util/progress.h"

#include <unistd.h>

#include <cstdio>

namespace sq {

Progress::Progress(std::string label, int64_t total, std::string unit, double plain_every_s)
    : label_(std::move(label)), unit_(std::move(unit)), total_(total),
      plain_every_s_(plain_every_s), tty_(::isatty(STDERR_FILENO)) {
  start_ = last_print_ = std::chrono::steady_clock::now();
}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::update(int64_t n, const std::string& extra) {
  done_ += n;
  auto now = std::chrono::steady_clock::now();
  double since = std::chrono::duration<double>(now - last_print_).count();
  if ((tty_ && since > 0.2) || (!tty_ && since >= plain_every_s_)) {
    last_print_ = now;
    print(false, extra);
  }
}

void Progress::finish(const std::string& extra) { print(true, extra); }

void Progress::print(bool final_line, const std::string& extra) {
  double el = elapsed_s();
  double rate = el > 0 ? done_ / el : 0.0;
  double eta = (rate > 0 && total_ > done_) ? (total_ - done_) / rate : 0.0;
  char buf[512];
  if (tty_) {
    int width = 24;
    int fill = total_ > 0 ? static_cast<int>(width * done_ / total_) : 0;
    std::string bar(fill, '#');
    bar.resize(width, '.');
    std::snprintf(buf, sizeof buf, "\r%s [%s] %lld/%lld %.1f %s/s ETA %.0fs %s\033[K", label_.c_str(),
                  bar.c_str(), (long long)done_, (long long)total_, rate, unit_.c_str(), eta,
                  extra.c_str());
    std::fputs(buf, stderr);
    if (final_line) std::fputs("\n", stderr);
  } else {
    std::snprintf(buf, sizeof buf, "%s %lld/%lld %.1f %s/s ETA %.0fs %s\n", label_.c_str(),
                  (long long)done_, (long long)total_, rate, unit_.c_str(), eta, extra.c_str());
    std::fputs(buf, stderr);
  }
  std::fflush(stderr);
}

}  // namespace sq
