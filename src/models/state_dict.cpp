// Reader for torch.save's zip format. The archive holds `<name>/data.pkl` (a protocol-2
// pickle) and one record `<name>/data/<key>` per storage. The pickle rebuilds each tensor
// with torch._utils._rebuild_tensor_v2(storage, offset, size, stride, requires_grad,
// hooks[, metadata]) where `storage` is a persistent id
// ('storage', torch.<Type>Storage, key, location, numel). State dicts are
// collections.OrderedDict objects whose `_metadata` attribute (set by BUILD) is ignored.
#include "models/state_dict.h"

#include <caffe2/serialize/inline_container.h>
#include <torch/torch.h>

#include <cstring>
#include <fstream>
#include <memory>
#include <unordered_map>

#include "util/error.h"
#include "util/zip_bounds.h"

namespace sq {

namespace {

// A Python value as far as state dicts need it.
struct PyValue;
using PyPtr = std::shared_ptr<PyValue>;

struct PyValue {
  enum Kind { None, Bool, Int, Float, Str, Bytes, Tuple, List, Dict, Global, Tensor, Storage, Object };
  Kind kind = None;
  int64_t i = 0;  // Bool, Int
  double f = 0;   // Float
  std::string s;  // Str/Bytes; Global: "module.name"; Storage: record key
  std::vector<PyPtr> items;                       // Tuple, List; Object: (callable, args)
  std::vector<std::pair<PyPtr, PyPtr>> entries;   // Dict, in insertion order
  torch::Tensor tensor;                           // Tensor; Storage: flat data
};

PyPtr make_value(PyValue::Kind k) {
  auto v = std::make_shared<PyValue>();
  v->kind = k;
  return v;
}

const char* kind_name(PyValue::Kind k) {
  static const char* names[] = {"None", "bool",   "int",    "float",   "str",    "bytes", "tuple",
                                "list", "dict",   "global", "tensor",  "storage", "object"};
  return names[k];
}

std::string key_text(const PyPtr& k) {
  return k->kind == PyValue::Str || k->kind == PyValue::Bytes ? k->s : std::string("<") + kind_name(k->kind) + ">";
}

struct StorageType {
  const char* name;
  c10::ScalarType dtype;
};
constexpr StorageType kStorageTypes[] = {
    {"torch.FloatStorage", c10::kFloat},   {"torch.DoubleStorage", c10::kDouble},
    {"torch.HalfStorage", c10::kHalf},     {"torch.BFloat16Storage", c10::kBFloat16},
    {"torch.LongStorage", c10::kLong},     {"torch.IntStorage", c10::kInt},
    {"torch.ShortStorage", c10::kShort},   {"torch.CharStorage", c10::kChar},
    {"torch.ByteStorage", c10::kByte},     {"torch.BoolStorage", c10::kBool},
};

// The globals a state dict needs (what torch.load(weights_only=True) allows for one);
// every other global is refused, so no pickle can name code to run. The storage
// classes appear inside persistent ids.
bool allowed_global(const std::string& name) {
  static const char* const allowed[] = {
      "collections.OrderedDict",           "torch._utils._rebuild_tensor",
      "torch._utils._rebuild_tensor_v2",   "torch._utils._rebuild_parameter",
      "torch._utils._rebuild_parameter_with_state"};
  for (const char* a : allowed)
    if (name == a) return true;
  for (const auto& t : kStorageTypes)
    if (name == t.name) return true;
  return false;
}

// A pickle interpreter for the opcodes torch.save emits; every other opcode is refused.
// Memory stays bounded by the input: strings and storages are checked against the
// bytes actually present before anything is allocated for them, and values live in a
// registry that unlinks them at the end (deep nesting or a cycle built through the memo
// can neither overflow the stack on destruction nor leak).
class Unpickler {
 public:
  Unpickler(const std::string& file, const uint8_t* data, size_t size,
            caffe2::serialize::PyTorchStreamReader& reader)
      : file_(file), p_(data), end_(data + size), begin_(data), reader_(reader) {}
  ~Unpickler() {
    for (auto& v : all_) {
      v->items.clear();
      v->entries.clear();
    }
  }

  PyPtr run() {
    while (true) {
      SQ_CHECK(p_ < end_, where() << "pickle ends without STOP");
      const uint8_t op = *p_++;
      switch (op) {
        case 0x80: byte(); break;           // PROTO
        case 0x95: bytes(8); break;         // FRAME (protocol 4)
        case '.':                           // STOP
          SQ_CHECK(!stack_.empty(), where() << "empty stack at STOP");
          return stack_.back();
        case '(': marks_.push_back(stack_.size()); break;  // MARK
        case '0': pop(); break;                            // POP
        case '1': pop_mark(); break;                       // POP_MARK
        case '2': push(top()); break;                      // DUP
        case 'N': push(make(PyValue::None)); break;
        case 0x88: push_bool(true); break;   // NEWTRUE
        case 0x89: push_bool(false); break;  // NEWFALSE
        case 'K': push_int(byte()); break;   // BININT1
        case 'M': push_int(le(2)); break;    // BININT2
        case 'J': push_int(static_cast<int32_t>(le(4))); break;  // BININT
        case 0x8a: push_int(long1()); break;                     // LONG1
        case 'G': push_float(); break;                           // BINFLOAT
        case 'X': push_str(PyValue::Str, le(4)); break;          // BINUNICODE
        case 0x8c: push_str(PyValue::Str, byte()); break;        // SHORT_BINUNICODE
        case 0x8d: push_str(PyValue::Str, le(8)); break;         // BINUNICODE8
        case 'T': push_str(PyValue::Bytes, le(4)); break;        // BINSTRING
        case 'U': push_str(PyValue::Bytes, byte()); break;       // SHORT_BINSTRING
        case 'B': push_str(PyValue::Bytes, le(4)); break;        // BINBYTES
        case 'C': push_str(PyValue::Bytes, byte()); break;       // SHORT_BINBYTES
        case ')': push(make(PyValue::Tuple)); break;             // EMPTY_TUPLE
        case ']': push(make(PyValue::List)); break;              // EMPTY_LIST
        case '}': push(make(PyValue::Dict)); break;              // EMPTY_DICT
        case 0x85: tuple_n(1); break;                            // TUPLE1
        case 0x86: tuple_n(2); break;                            // TUPLE2
        case 0x87: tuple_n(3); break;                            // TUPLE3
        case 't': {                                              // TUPLE
          auto t = make(PyValue::Tuple);
          t->items = pop_mark();
          push(t);
          break;
        }
        case 'l': {  // LIST
          auto l = make(PyValue::List);
          l->items = pop_mark();
          push(l);
          break;
        }
        case 'd': {  // DICT
          auto d = make(PyValue::Dict);
          set_items(*d, pop_mark());
          push(d);
          break;
        }
        case 'a': {  // APPEND
          auto v = pop();
          list_of(top())->items.push_back(v);
          break;
        }
        case 'e': {  // APPENDS
          auto vs = pop_mark();
          auto& l = list_of(top())->items;
          l.insert(l.end(), vs.begin(), vs.end());
          break;
        }
        case 's': {  // SETITEM
          auto v = pop();
          auto k = pop();
          dict_of(top())->entries.emplace_back(k, v);
          break;
        }
        case 'u': {  // SETITEMS
          auto kvs = pop_mark();
          set_items(*dict_of(top()), kvs);
          break;
        }
        case 'c': {  // GLOBAL
          const std::string module = line();
          push(global(module + "." + line()));
          break;
        }
        case 0x93: {  // STACK_GLOBAL
          auto name = pop();
          auto module = pop();
          SQ_CHECK(name->kind == PyValue::Str && module->kind == PyValue::Str,
                   where(1) << "STACK_GLOBAL needs two strings");
          push(global(module->s + "." + name->s));
          break;
        }
        case 'R':    // REDUCE
        case 0x81: { // NEWOBJ (cls, args): same for the classes state dicts use
          auto args = pop();
          auto fn = pop();
          push(reduce(fn, args));
          break;
        }
        case 'b': pop(); break;  // BUILD: object state (OrderedDict._metadata) is not needed
        case 'Q': push(persistent_load(pop())); break;  // BINPERSID
        case 'q': memo_[byte()] = top(); break;         // BINPUT
        case 'r': memo_[le(4)] = top(); break;          // LONG_BINPUT
        case 0x94: memo_[memo_.size()] = top(); break;  // MEMOIZE
        case 'h': push(memo_get(byte())); break;        // BINGET
        case 'j': push(memo_get(le(4))); break;         // LONG_BINGET
        default:
          SQ_FAIL(where(1) << "unsupported pickle opcode 0x" << std::hex << int(op)
                           << " (this reader handles what torch.save emits for state dicts)");
      }
    }
  }

 private:
  std::string where(size_t back = 0) const {
    std::ostringstream os;
    os << "'" << file_ << "': data.pkl offset " << (p_ - begin_ - back) << ": ";
    return os.str();
  }
  PyPtr global(const std::string& name) {
    SQ_CHECK(allowed_global(name),
             where() << "global '" << name.substr(0, 200)
                     << "' is refused: a state dict needs only collections.OrderedDict, torch._utils' tensor "
                        "rebuilders and torch storage classes (this file is not a state dict saved with "
                        "torch.save(model.state_dict(), f))");
    auto g = make(PyValue::Global);
    g->s = name;
    return g;
  }
  void need(size_t n) { SQ_CHECK(static_cast<size_t>(end_ - p_) >= n, where() << "truncated pickle"); }
  uint8_t byte() {
    need(1);
    return *p_++;
  }
  const uint8_t* bytes(size_t n) {
    need(n);
    const uint8_t* q = p_;
    p_ += n;
    return q;
  }
  uint64_t le(int n) {
    const uint8_t* q = bytes(n);
    uint64_t v = 0;
    for (int k = n - 1; k >= 0; --k) v = (v << 8) | q[k];
    return v;
  }
  int64_t long1() {
    const int n = byte();
    SQ_CHECK(n <= 8, where() << "LONG1 integer of " << n << " bytes is too large");
    if (n == 0) return 0;
    uint64_t v = le(n);
    if (n < 8 && (v >> (8 * n - 1)) & 1) v |= ~uint64_t(0) << (8 * n);  // sign-extend
    return static_cast<int64_t>(v);
  }
  std::string line() {
    const uint8_t* q = p_;
    while (q < end_ && *q != '\n') ++q;
    SQ_CHECK(q < end_, where() << "unterminated GLOBAL name");
    std::string s(reinterpret_cast<const char*>(p_), q - p_);
    p_ = q + 1;
    return s;
  }

  PyPtr make(PyValue::Kind k) {
    all_.push_back(make_value(k));
    return all_.back();
  }
  void push(PyPtr v) { stack_.push_back(std::move(v)); }
  void push_bool(bool b) {
    auto v = make(PyValue::Bool);
    v->i = b;
    push(v);
  }
  void push_int(int64_t i) {
    auto v = make(PyValue::Int);
    v->i = i;
    push(v);
  }
  void push_float() {
    uint64_t bits = 0;
    const uint8_t* q = bytes(8);
    for (int k = 0; k < 8; ++k) bits = (bits << 8) | q[k];  // big-endian
    auto v = make(PyValue::Float);
    std::memcpy(&v->f, &bits, 8);
    push(v);
  }
  void push_str(PyValue::Kind k, uint64_t n) {
    const uint8_t* q = bytes(n);
    auto v = make(k);
    v->s.assign(reinterpret_cast<const char*>(q), n);
    push(v);
  }
  PyPtr& top() {
    SQ_CHECK(!stack_.empty(), where() << "pickle stack underflow");
    return stack_.back();
  }
  PyPtr pop() {
    SQ_CHECK(stack_.size() > (marks_.empty() ? 0 : marks_.back()), where() << "pickle stack underflow");
    PyPtr v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  std::vector<PyPtr> pop_mark() {
    SQ_CHECK(!marks_.empty(), where() << "pickle MARK missing");
    const size_t m = marks_.back();
    marks_.pop_back();
    std::vector<PyPtr> items(stack_.begin() + m, stack_.end());
    stack_.resize(m);
    return items;
  }
  void tuple_n(size_t n) {
    auto t = make(PyValue::Tuple);
    t->items.resize(n);
    for (size_t k = n; k-- > 0;) t->items[k] = pop();
    push(t);
  }
  PyPtr memo_get(uint64_t k) {
    auto it = memo_.find(k);
    SQ_CHECK(it != memo_.end(), where() << "pickle memo key " << k << " not set");
    return it->second;
  }
  PyValue* list_of(const PyPtr& v) {
    SQ_CHECK(v->kind == PyValue::List, where() << "APPEND on a " << kind_name(v->kind));
    return v.get();
  }
  PyValue* dict_of(const PyPtr& v) {
    // Objects rebuilt from unknown classes (e.g. an optimizer's defaultdict) accept
    // items too; they are kept as a dict.
    if (v->kind == PyValue::Object) v->kind = PyValue::Dict;
    SQ_CHECK(v->kind == PyValue::Dict, where() << "SETITEM on a " << kind_name(v->kind));
    return v.get();
  }
  void set_items(PyValue& d, const std::vector<PyPtr>& kvs) {
    SQ_CHECK(kvs.size() % 2 == 0, where() << "odd number of items for a dict");
    for (size_t k = 0; k < kvs.size(); k += 2) d.entries.emplace_back(kvs[k], kvs[k + 1]);
  }

  static int64_t as_int(const PyPtr& v, const std::string& what, const std::string& at) {
    SQ_CHECK(v->kind == PyValue::Int || v->kind == PyValue::Bool,
             at << what << " must be an int, got " << kind_name(v->kind));
    return v->i;
  }
  std::vector<int64_t> int_tuple(const PyPtr& v, const std::string& what) {
    SQ_CHECK(v->kind == PyValue::Tuple || v->kind == PyValue::List,
             where() << what << " must be a tuple, got " << kind_name(v->kind));
    std::vector<int64_t> out;
    for (const auto& x : v->items) out.push_back(as_int(x, what, where()));
    return out;
  }

  PyPtr reduce(const PyPtr& fn, const PyPtr& args) {
    SQ_CHECK(args->kind == PyValue::Tuple, where() << "REDUCE arguments are not a tuple");
    const auto& a = args->items;
    if (fn->kind == PyValue::Global) {
      if (fn->s == "collections.OrderedDict") return make(PyValue::Dict);
      if (fn->s == "torch._utils._rebuild_tensor_v2" || fn->s == "torch._utils._rebuild_tensor")
        return rebuild_tensor(a);
      if (fn->s == "torch._utils._rebuild_parameter" ||
          fn->s == "torch._utils._rebuild_parameter_with_state") {
        SQ_CHECK(!a.empty() && a[0]->kind == PyValue::Tensor,
                 where() << fn->s << " without a tensor argument");
        return a[0];
      }
    }
    auto obj = make(PyValue::Object);  // anything else: kept opaque
    obj->items = {fn, args};
    return obj;
  }

  PyPtr rebuild_tensor(const std::vector<PyPtr>& a) {
    SQ_CHECK(a.size() >= 4 && a[0]->kind == PyValue::Storage,
             where() << "_rebuild_tensor_v2 expects (storage, offset, size, stride, ...)");
    const torch::Tensor& storage = a[0]->tensor;
    const int64_t offset = as_int(a[1], "storage offset", where());
    const auto size = int_tuple(a[2], "tensor size");
    const auto stride = int_tuple(a[3], "tensor stride");
    SQ_CHECK(size.size() == stride.size(), where() << "tensor size and stride differ in rank");
    int64_t last = offset;  // largest element index the view touches
    int64_t numel = 1;
    bool empty = false;
    for (size_t d = 0; d < size.size(); ++d) {
      SQ_CHECK(size[d] >= 0 && stride[d] >= 0, where() << "negative tensor size or stride");
      if (size[d] == 0) empty = true;
      int64_t reach = 0;
      SQ_CHECK(!__builtin_mul_overflow(std::max<int64_t>(size[d] - 1, 0), stride[d], &reach) &&
                   !__builtin_add_overflow(last, reach, &last) && !__builtin_mul_overflow(numel, size[d], &numel),
               where() << "tensor size or stride out of range");
    }
    SQ_CHECK(offset >= 0 && (empty || last < storage.numel()),
             where() << "tensor view (offset " << offset << ") runs past its storage '"
                     << a[0]->s << "' of " << storage.numel() << " elements");
    auto v = make(PyValue::Tensor);
    v->tensor = empty ? torch::empty(size, storage.options()) : storage.as_strided(size, stride, offset);
    return v;
  }

  PyPtr persistent_load(const PyPtr& pid) {
    SQ_CHECK(pid->kind == PyValue::Tuple && pid->items.size() >= 5 &&
                 pid->items[0]->kind == PyValue::Str && pid->items[0]->s == "storage",
             where() << "unsupported persistent id (expected ('storage', type, key, location, numel))");
    const auto& type = pid->items[1];
    const auto& key = pid->items[2];
    SQ_CHECK(type->kind == PyValue::Global, where() << "storage type is not a class");
    SQ_CHECK(key->kind == PyValue::Str && !key->s.empty() && key->s.size() <= 64 &&
                 key->s.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_") ==
                     std::string::npos,
             where() << "storage key must be a short plain name (letters, digits, '_'), got '"
                     << key_text(key).substr(0, 80) << "'");
    const int64_t numel = as_int(pid->items[4], "storage size", where());
    auto cached = storages_.find(key->s);
    if (cached != storages_.end()) return cached->second;

    const StorageType* st = nullptr;
    for (const auto& t : kStorageTypes)
      if (type->s == t.name) st = &t;
    SQ_CHECK(st != nullptr, where() << "unsupported storage type " << type->s);

    const std::string record = "data/" + key->s;
    SQ_CHECK(reader_.hasRecord(record), "'" << file_ << "': storage record '" << record << "' is missing");
    at::DataPtr ptr;
    size_t bytes = 0;
    std::tie(ptr, bytes) = reader_.getRecord(record);
    const size_t item = c10::elementSize(st->dtype);
    SQ_CHECK(numel >= 0 && static_cast<size_t>(numel) <= bytes / item,
             "'" << file_ << "': storage record '" << record << "' holds " << bytes << " bytes, " << numel
                 << " elements of " << item << " bytes claimed");
    const size_t need = static_cast<size_t>(numel) * item;
    auto v = make(PyValue::Storage);
    v->s = key->s;
    v->tensor = torch::empty({numel}, torch::TensorOptions().dtype(st->dtype));
    if (need > 0) std::memcpy(v->tensor.data_ptr(), ptr.get(), need);
    storages_[key->s] = v;
    return v;
  }

  std::string file_;
  const uint8_t* p_;
  const uint8_t* end_;
  const uint8_t* begin_;
  caffe2::serialize::PyTorchStreamReader& reader_;
  std::vector<PyPtr> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, PyPtr> memo_;
  std::unordered_map<std::string, PyPtr> storages_;
  std::vector<PyPtr> all_;
};

bool holds_tensors(const PyValue& d) {
  if (d.kind != PyValue::Dict || d.entries.empty()) return false;
  for (const auto& [k, v] : d.entries)
    if (v->kind != PyValue::Tensor) return false;
  return true;
}

}  // namespace

namespace {

StateDict read_state_dict_archive(const std::string& path);

}  // namespace

// Any failure inside libtorch's zip reader (a record that does not read back, after the
// archive opened) becomes an error naming the file, like the ones below.
StateDict read_torch_state_dict(const std::string& path) {
  try {
    return read_state_dict_archive(path);
  } catch (const c10::Error& e) {
    std::string why = e.what_without_backtrace();
    if (why.size() > 200) why = why.substr(0, 200) + "...";
    SQ_FAIL("'" << path << "' is not a readable torch.save zip archive (" << why << ")");
  }
}

namespace {

StateDict read_state_dict_archive(const std::string& path) {
  {
    std::ifstream probe(path, std::ios::binary);
    SQ_CHECK(probe.good(), "cannot read PyTorch file '" << path << "' (missing or unreadable)");
  }
  check_zip_bounds(path);
  std::unique_ptr<caffe2::serialize::PyTorchStreamReader> reader;
  try {
    reader = std::make_unique<caffe2::serialize::PyTorchStreamReader>(path);
  } catch (const c10::Error& e) {
    std::string why = e.what_without_backtrace();
    if (why.size() > 200) why = why.substr(0, 200) + "...";
    SQ_FAIL("'" << path << "' is not a torch.save zip archive (" << why
                << "); save it with torch.save(model.state_dict(), f) from PyTorch >= 1.6");
  }
  SQ_CHECK(reader->hasRecord("data.pkl"),
           "'" << path << "' has no data.pkl: it is a TorchScript or other archive, not torch.save output");
  if (reader->hasRecord("byteorder")) {
    at::DataPtr p;
    size_t n = 0;
    std::tie(p, n) = reader->getRecord("byteorder");
    const std::string order(static_cast<const char*>(p.get()), n);
    SQ_CHECK(order == "little", "'" << path << "': byte order '" << order << "' is not supported");
  }
  at::DataPtr pkl;
  size_t size = 0;
  std::tie(pkl, size) = reader->getRecord("data.pkl");
  Unpickler unpickler(path, static_cast<const uint8_t*>(pkl.get()), size, *reader);
  PyPtr root = unpickler.run();

  // A state dict, or a training checkpoint wrapping one under "state_dict" / "model".
  const PyValue* dict = root.get();
  if (dict->kind == PyValue::Dict && !holds_tensors(*dict)) {
    for (const char* wrapper : {"state_dict", "model"}) {
      for (const auto& [k, v] : root->entries)
        if (k->kind == PyValue::Str && k->s == wrapper && holds_tensors(*v)) dict = v.get();
      if (dict != root.get()) break;
    }
  }
  SQ_CHECK(root->kind != PyValue::Object,
           "'" << path << "' holds a pickled object (a libtorch/TorchScript archive such as a "
                  "spacequant checkpoint, or a whole torch.save(model)), not a state dict; save "
                  "model.state_dict() instead");
  SQ_CHECK(dict->kind == PyValue::Dict,
           "'" << path << "' holds a " << kind_name(root->kind) << ", not a state dict");
  StateDict sd;
  for (const auto& [k, v] : dict->entries) {
    SQ_CHECK(v->kind == PyValue::Tensor,
             "'" << path << "': entry '" << key_text(k) << "' is a " << kind_name(v->kind)
                 << ", not a tensor (expected a state dict, or a dict with one under 'state_dict' or 'model')");
    SQ_CHECK(sd.emplace(key_text(k), v->tensor).second, "'" << path << "': duplicate key '" << key_text(k) << "'");
  }
  SQ_CHECK(!sd.empty(), "'" << path << "' holds an empty state dict");

  // nn.DataParallel checkpoints prefix every key with "module.".
  const std::string dp = "module.";
  bool all_dp = true;
  for (const auto& kv : sd) all_dp = all_dp && kv.first.compare(0, dp.size(), dp) == 0;
  if (all_dp) {
    StateDict stripped;
    for (auto& kv : sd) stripped.emplace(kv.first.substr(dp.size()), kv.second);
    sd.swap(stripped);
  }
  return sd;
}

std::string shape_text(const torch::Tensor& t) {
  std::ostringstream os;
  os << t.sizes();
  return os.str();
}

std::string list_keys(const std::vector<std::string>& keys, size_t max = 5) {
  std::ostringstream os;
  for (size_t k = 0; k < keys.size() && k < max; ++k) os << (k ? ", " : "") << "'" << keys[k] << "'";
  if (keys.size() > max) os << " and " << keys.size() - max << " more";
  return os.str();
}

}  // namespace

void require_complete(const LoadReport& report, const std::string& source) {
  SQ_CHECK(report.unexpected.empty(),
           "'" << source << "': unexpected key " << list_keys(report.unexpected)
               << " (not a parameter or buffer of the model; --partial skips such keys)");
  SQ_CHECK(report.missing.empty(),
           "'" << source << "': missing key " << list_keys(report.missing)
               << " (the model has it, the file does not; --partial keeps such tensors at their "
                  "initialization)");
}

LoadReport load_state_dict(torch::nn::Module& module, const StateDict& sd, bool partial,
                           const std::string& source) {
  std::vector<std::pair<std::string, torch::Tensor>> targets;
  for (auto& p : module.named_parameters()) targets.emplace_back(p.key(), p.value());
  for (auto& b : module.named_buffers()) targets.emplace_back(b.key(), b.value());

  LoadReport report;
  std::map<std::string, torch::Tensor> own;
  for (auto& [name, t] : targets) {
    own.emplace(name, t);
    auto it = sd.find(name);
    if (it == sd.end()) {
      report.missing.push_back(name);
      continue;
    }
    SQ_CHECK(it->second.sizes() == t.sizes(),
             "'" << source << "': '" << name << "' has shape " << shape_text(it->second)
                 << " but the model expects " << shape_text(t));
    SQ_CHECK(it->second.is_floating_point() == t.is_floating_point(),
             "'" << source << "': '" << name << "' is " << it->second.dtype()
                 << " but the model expects " << t.dtype());
  }
  for (const auto& kv : sd)
    if (!own.count(kv.first)) report.unexpected.push_back(kv.first);

  if (!partial) require_complete(report, source);

  torch::NoGradGuard no_grad;
  for (auto& [name, t] : targets) {
    auto it = sd.find(name);
    if (it == sd.end()) continue;
    t.copy_(it->second);
    report.loaded.push_back(name);
  }
  return report;
}

}  // namespace sq
