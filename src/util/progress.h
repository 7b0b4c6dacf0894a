// Progress reporting for long work: a one-line bar with rate, ETA and a metric on a
// terminal; plain periodic lines (every `plain_every_s` seconds) otherwise.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace sq {

class Progress {
 public:
  // total: number of units (images, layers...), unit: their name ("img").
  Progress(std::string label, int64_t total, std::string unit, double plain_every_s = 10.0);
  // Advance by n units; `extra` is shown after the rate (e.g. "loss 1.234").
  void update(int64_t n, const std::string& extra = "");
  // Ends the line (on a terminal) and prints the final rate.
  void finish(const std::string& extra = "");
  double elapsed_s() const;

 private:
  void print(bool final_line, const std::string& extra);
  std::string label_, unit_;
  int64_t total_, done_ = 0;
  double plain_every_s_;
  bool tty_;
  std::chrono::steady_clock::time_point start_, last_print_;
};

}  // namespace sq
