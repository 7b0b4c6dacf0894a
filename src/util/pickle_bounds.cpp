#include "util/pickle_bounds.h"

#include "util/error.h"

namespace sq {

void check_pickle_bounds(const uint8_t* data, size_t size, const std::string& where) {
  size_t p = 0;
  auto need = [&](uint64_t n, size_t op_at) {
    SQ_CHECK(n <= size - p, where << ": pickle offset " << op_at << ": opcode 0x" << std::hex << int(data[op_at])
                                  << std::dec << " claims " << n << " bytes, " << size - p << " remain");
  };
  auto le = [&](int n, size_t op_at) {
    need(n, op_at);
    uint64_t v = 0;
    for (int k = n - 1; k >= 0; --k) v = (v << 8) | data[p + k];
    p += n;
    return v;
  };
  auto line = [&](size_t op_at) {
    while (p < size && data[p] != '\n') ++p;
    SQ_CHECK(p < size, where << ": pickle offset " << op_at << ": unterminated text argument");
    ++p;
  };
  while (p < size) {
    const size_t at = p;
    const uint8_t op = data[p++];
    switch (op) {
      case '.':  // STOP
        return;
      // No argument.
      case '(': case '0': case '1': case '2': case 'N': case ')': case ']': case '}': case 'a': case 'e':
      case 'b': case 'd': case 'l': case 't': case 's': case 'u': case 'R': case 'o': case 'Q':
      case 0x81: case 0x85: case 0x86: case 0x87: case 0x88: case 0x89: case 0x8f: case 0x90:
      case 0x91: case 0x92: case 0x93: case 0x94: case 0x97: case 0x98:
        break;
      // Fixed-size arguments.
      case 0x80: case 'K': case 'h': case 'q': case 0x82: le(1, at); break;
      case 'M': case 0x83: le(2, at); break;
      case 'J': case 'j': case 'r': case 0x84: le(4, at); break;
      case 'G': le(8, at); break;
      case 0x95: le(8, at); break;  // FRAME: its length is informative; the opcodes inside are walked
      // Length-prefixed arguments.
      case 'U': case 'C': case 0x8c: case 0x8a: { const uint64_t n = le(1, at); need(n, at); p += n; break; }
      case 'T': case 'B': case 'X': case 0x8b: { const uint64_t n = le(4, at); need(n, at); p += n; break; }
      case 0x8d: case 0x8e: case 0x96: { const uint64_t n = le(8, at); need(n, at); p += n; break; }
      // Newline-terminated arguments.
      case 'c': case 'i': line(at); line(at); break;
      case 'I': case 'L': case 'F': case 'S': case 'V': case 'P': case 'g': case 'p': line(at); break;
      default:
        SQ_FAIL(where << ": pickle offset " << at << ": unknown opcode 0x" << std::hex << int(op));
    }
  }
  SQ_FAIL(where << ": pickle ends without STOP");
}

}  // namespace sq
