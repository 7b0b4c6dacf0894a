// Minimal hls::stream for C simulation with g++: an unbounded FIFO, as Vitis HLS's
// csim models it. Reading an empty stream is a design error here (Vitis warns and
// returns garbage): it stops the simulation naming the stream.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <deque>
#include <string>

namespace hls {

template <class T>
class stream {
 public:
  stream() = default;
  explicit stream(const char* name) : name_(name) {}
  stream(const stream&) = delete;
  stream& operator=(const stream&) = delete;

  void write(const T& v) { q_.push_back(v); }
  T read() {
    if (q_.empty()) {
      std::fprintf(stderr, "csim: hls::stream '%s' read while empty\n", name_.c_str());
      std::exit(3);
    }
    T v = q_.front();
    q_.pop_front();
    return v;
  }
  bool empty() const { return q_.empty(); }
  size_t size() const { return q_.size(); }
  const std::string& name() const { return name_; }
  stream& operator<<(const T& v) {
    write(v);
    return *this;
  }
  stream& operator>>(T& v) {
    v = read();
    return *this;
  }

 private:
  std::deque<T> q_;
  std::string name_ = "stream";
};

}  // namespace hls
