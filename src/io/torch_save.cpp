// Reader and writer of torch.save's zip format. The pickle rebuilds each tensor with
// torch._utils._rebuild_tensor_v2(storage, offset, size, stride, requires_grad, hooks[,
// metadata]) where `storage` is a persistent id ('storage', torch.<Type>Storage, key,
// location, numel). State dicts are collections.OrderedDict objects whose `_metadata`
// attribute (set by BUILD) is ignored.
#include "io/torch_save.h"

#include <caffe2/serialize/inline_container.h>
#include <torch/torch.h>

#include <climits>
#include <cstring>
#include <functional>
#include <fstream>
#include <memory>
#include <set>
#include <sstream>
#include <unordered_map>

#include "util/error.h"
#include "util/fs.h"
#include "io/zip_bounds.h"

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

// `__torch__.Module` or `__torch__.___torch_mangle_<n>.Module`: the class libtorch's
// OutputArchive pickles each (sub)archive as.
bool libtorch_module_class(const std::string& name) {
  const std::string head = "__torch__.", tail = "Module", mangle = "___torch_mangle_";
  if (name.compare(0, head.size(), head) != 0) return false;
  std::string mid = name.substr(head.size());
  if (mid == tail) return true;
  if (mid.compare(0, mangle.size(), mangle) != 0 || mid.size() <= mangle.size() + tail.size() + 1) return false;
  mid = mid.substr(mangle.size());
  const size_t dot = mid.find('.');
  return dot != std::string::npos && dot > 0 && mid.substr(dot + 1) == tail &&
         mid.find_first_not_of("0123456789") == dot;
}

// A pickle interpreter for the opcodes torch.save emits; every other opcode is refused.
// Memory stays bounded by the input: strings and storages are checked against the
// bytes actually present before anything is allocated for them, and values live in a
// registry that unlinks them at the end (deep nesting or a cycle built through the memo
// can neither overflow the stack on destruction nor leak).
class Unpickler {
 public:
  Unpickler(const std::string& file, const uint8_t* data, size_t size,
            caffe2::serialize::PyTorchStreamReader& reader, bool libtorch_modules)
      : file_(file), p_(data), end_(data + size), begin_(data), reader_(reader),
        libtorch_modules_(libtorch_modules) {}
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
        case 'b': {  // BUILD
          const PyPtr state = pop();
          build(state, top());
          break;
        }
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
    SQ_CHECK(allowed_global(name) || (libtorch_modules_ && libtorch_module_class(name)),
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

  // An archive module's state is its attributes, a dict: the object becomes that dict.
  // Other objects' state (OrderedDict._metadata) is not needed.
  void build(const PyPtr& state, const PyPtr& obj) {
    if (obj->kind == PyValue::Object && !obj->items.empty() && obj->items[0]->kind == PyValue::Global &&
        libtorch_module_class(obj->items[0]->s) && state->kind == PyValue::Dict) {
      obj->kind = PyValue::Dict;
      obj->items.clear();
      obj->entries = state->entries;
    }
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
  bool libtorch_modules_ = false;
};

// The unpickled tree as a TorchDict. Memo references can make the tree a graph, even a
// cycle: a dict met again on the way down, or nesting deeper than any archive needs, is
// refused.
void to_torch_dict(const PyValue& d, TorchDict& out, const std::string& file, std::set<const PyValue*>& path,
                   const std::string& at) {
  SQ_CHECK(path.size() < 64 && path.insert(&d).second,
           "'" << file << "': dict '" << at << "' is nested too deeply or contains itself");
  for (const auto& [k, v] : d.entries) {
    // Keys are strings, or ints (an optimizer's state by parameter index); entries under
    // other keys are nothing a dict of tensors needs.
    if (k->kind != PyValue::Str && k->kind != PyValue::Bytes && k->kind != PyValue::Int) continue;
    const std::string key = k->kind == PyValue::Int ? std::to_string(k->i) : k->s;
    const std::string where = at.empty() ? key : at + "." + key;
    SQ_CHECK(!out.tensors.count(key) && !out.strings.count(key) && !out.dicts.count(key) && !out.others.count(key),
             "'" << file << "': duplicate key '" << where << "'");
    switch (v->kind) {
      case PyValue::Tensor: out.tensors.emplace(key, v->tensor); break;
      case PyValue::Str: out.strings.emplace(key, v->s); break;
      case PyValue::Dict: to_torch_dict(*v, out.dicts[key], file, path, where); break;
      default: out.others.emplace(key, kind_name(v->kind));
    }
  }
  path.erase(&d);
}

TorchDict read_archive(caffe2::serialize::PyTorchStreamReader& reader, const std::string& name,
                       const TorchReadOptions& o) {
  SQ_CHECK(reader.hasRecord("data.pkl"),
           "'" << name << "' has no data.pkl: it is a TorchScript or other archive, not torch.save output");
  if (reader.hasRecord("byteorder")) {
    at::DataPtr p;
    size_t n = 0;
    std::tie(p, n) = reader.getRecord("byteorder");
    const std::string order(static_cast<const char*>(p.get()), n);
    SQ_CHECK(order == "little", "'" << name << "': byte order '" << order.substr(0, 20) << "' is not supported");
  }
  at::DataPtr pkl;
  size_t size = 0;
  std::tie(pkl, size) = reader.getRecord("data.pkl");
  Unpickler unpickler(name, static_cast<const uint8_t*>(pkl.get()), size, reader, o.libtorch_modules);
  PyPtr root = unpickler.run();
  SQ_CHECK(root->kind != PyValue::Object,
           "'" << name << "' holds a pickled object (a libtorch/TorchScript archive, or a whole "
                  "torch.save(model)), not a dict of tensors; save model.state_dict() instead");
  SQ_CHECK(root->kind == PyValue::Dict, "'" << name << "' holds a " << kind_name(root->kind) << ", not a dict");
  TorchDict out;
  std::set<const PyValue*> path;
  to_torch_dict(*root, out, name, path, "");
  return out;
}

// libtorch's zip reader throws c10::Error for a record that does not read back: every
// such failure becomes an error naming the file.
template <class F>
TorchDict reading(const std::string& name, const TorchReadOptions& o, F&& open) {
  try {
    std::unique_ptr<caffe2::serialize::PyTorchStreamReader> reader;
    try {
      reader = open();
    } catch (const c10::Error& e) {
      std::string why = e.what_without_backtrace();
      if (why.size() > 200) why = why.substr(0, 200) + "...";
      SQ_FAIL(o.what << " '" << name << "' is not a torch.save zip archive (" << why << ")");
    }
    return read_archive(*reader, name, o);
  } catch (const c10::Error& e) {
    std::string why = e.what_without_backtrace();
    if (why.size() > 200) why = why.substr(0, 200) + "...";
    SQ_FAIL(o.what << " '" << name << "' is not a readable torch.save zip archive (" << why << ")");
  }
}

// --- writing: the pickle torch.save emits for a dict of tensors, strings and dicts ---

class Pickler {
 public:
  std::string out;
  std::vector<torch::Tensor> storages;  // record data/<i>

  void dict(const TorchDict& d) {
    out += '}';  // EMPTY_DICT
    std::map<std::string, std::function<void()>> items;  // one key order for all kinds
    auto add = [&](const std::string& k, std::function<void()> f) {
      SQ_CHECK(items.emplace(k, std::move(f)).second, "torch.save dict: key '" << k << "' is used twice");
    };
    // (pairs, not structured bindings: C++17 lambdas cannot capture those)
    for (const auto& kv : d.tensors) add(kv.first, [this, &kv] { tensor(kv.second); });
    for (const auto& kv : d.strings) add(kv.first, [this, &kv] { str(kv.second); });
    for (const auto& kv : d.dicts) add(kv.first, [this, &kv] { dict(kv.second); });
    SQ_CHECK(d.others.empty(), "torch.save dict: values of other types cannot be written");
    if (items.empty()) return;
    out += '(';  // MARK
    for (const auto& [k, f] : items) {
      str(k);
      f();
    }
    out += 'u';  // SETITEMS
  }

 private:
  void le(uint64_t v, int n) {
    for (int k = 0; k < n; ++k) out += static_cast<char>((v >> (8 * k)) & 0xff);
  }
  void str(const std::string& s) {
    out += 'X';  // BINUNICODE
    le(s.size(), 4);
    out += s;
  }
  void integer(int64_t v) {
    if (v >= 0 && v < 256) {
      out += 'K';
      le(static_cast<uint64_t>(v), 1);
    } else if (v >= 0 && v < 65536) {
      out += 'M';
      le(static_cast<uint64_t>(v), 2);
    } else if (v >= INT32_MIN && v <= INT32_MAX) {
      out += 'J';
      le(static_cast<uint32_t>(static_cast<int32_t>(v)), 4);
    } else {
      out += '\x8a';  // LONG1, 8 bytes two's complement
      out += '\x08';
      le(static_cast<uint64_t>(v), 8);
    }
  }
  void global(const char* module, const char* name) {
    out += 'c';
    out += module;
    out += '\n';
    out += name;
    out += '\n';
  }
  void int_tuple(c10::IntArrayRef v) {
    out += '(';
    for (int64_t x : v) integer(x);
    out += 't';
  }
  void tensor(const torch::Tensor& t) {
    const torch::Tensor c = t.detach().to(torch::kCPU).contiguous();
    const char* storage = nullptr;
    for (const auto& s : kStorageTypes)
      if (s.dtype == c.scalar_type()) storage = s.name + 6;  // after "torch."
    SQ_CHECK(storage != nullptr, "torch.save dict: tensors of type " << c.scalar_type() << " cannot be written");
    global("torch._utils", "_rebuild_tensor_v2");
    out += '(';
    out += '(';  // the persistent id ('storage', type, key, location, numel)
    str("storage");
    global("torch", storage);
    str(std::to_string(storages.size()));
    str("cpu");
    integer(c.numel());
    out += 't';
    out += 'Q';  // BINPERSID
    storages.push_back(c);
    integer(0);  // storage offset
    int_tuple(c.sizes());
    int_tuple(c.strides());
    out += '\x89';  // requires_grad: False
    global("collections", "OrderedDict");  // backward hooks: OrderedDict()
    out += ')';
    out += 'R';
    out += 't';
    out += 'R';  // _rebuild_tensor_v2(*args)
  }
};

}  // namespace

const TorchDict* TorchDict::dict_at(const std::string& dotted) const {
  const TorchDict* d = this;
  size_t start = 0;
  while (d && start <= dotted.size()) {
    const size_t dot = dotted.find('.', start);
    const std::string key = dotted.substr(start, dot == std::string::npos ? std::string::npos : dot - start);
    auto it = d->dicts.find(key);
    d = it == d->dicts.end() ? nullptr : &it->second;
    if (dot == std::string::npos) break;
    start = dot + 1;
  }
  return d;
}

std::map<std::string, torch::Tensor> TorchDict::flat_tensors() const {
  std::map<std::string, torch::Tensor> out = tensors;
  for (const auto& [k, sub] : dicts)
    for (auto& [name, t] : sub.flat_tensors()) out.emplace(k + "." + name, t);
  return out;
}

TorchDict read_torch_dict(const std::string& path, const TorchReadOptions& o) {
  {
    std::ifstream probe(path, std::ios::binary);
    SQ_CHECK(probe.good(), "cannot read " << o.what << " '" << path << "' (missing or unreadable)");
  }
  check_zip_bounds(path);
  return reading(path, o, [&] { return std::make_unique<caffe2::serialize::PyTorchStreamReader>(path); });
}

TorchDict read_torch_dict_bytes(const std::string& bytes, const std::string& name, const TorchReadOptions& o) {
  std::istringstream in(bytes);
  check_zip_bounds(in, name);
  in.clear();
  in.seekg(0);
  return reading(name, o, [&] { return std::make_unique<caffe2::serialize::PyTorchStreamReader>(&in); });
}

std::string torch_dict_bytes(const TorchDict& dict) {
  Pickler pickler;
  pickler.out = "\x80\x02";  // PROTO 2
  pickler.dict(dict);
  pickler.out += '.';  // STOP
  std::string bytes;
  caffe2::serialize::PyTorchStreamWriter writer([&bytes](const void* data, size_t n) {
    bytes.append(static_cast<const char*>(data), n);
    return n;
  });
  writer.writeRecord("data.pkl", pickler.out.data(), pickler.out.size());
  writer.writeRecord("byteorder", "little", 6);
  for (size_t k = 0; k < pickler.storages.size(); ++k) {
    const torch::Tensor& t = pickler.storages[k];
    const size_t n = t.numel() * t.element_size();
    writer.writeRecord("data/" + std::to_string(k), n ? t.data_ptr() : "", n);
  }
  writer.writeEndOfFile();
  return bytes;
}

void write_torch_dict(const std::string& path, const TorchDict& dict) { write_file_atomic(path, torch_dict_bytes(dict)); }

}  // namespace sq
