#include "export/formats/int_format.h"

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>

#include "io/npy.h"
#include "util/checksum.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/json_number.h"

namespace sq {

namespace {

using nlohmann::json;

class ArrayWriter {
 public:
  explicit ArrayWriter(const std::string& dir) : dir_(dir) {}
  // Writes `name`.npy and returns the file name graph.json refers to.
  std::string operator()(const std::string& name, const NpyArray& a) const {
    const std::string file = name + ".npy";
    const std::string bytes = npy_serialize(a);
    write_file_atomic(join_path(dir_, file), bytes);
    checksums_[file] = fnv1a_hex(bytes);
    return file;
  }
  const std::map<std::string, std::string>& checksums() const { return checksums_; }

 private:
  std::string dir_;
  mutable std::map<std::string, std::string> checksums_;  // file -> FNV-1a of its bytes
};

json linear_json(const std::string& name, const LinearSpec& l, const ArrayWriter& write) {
  return {{"out_features", l.out},
          {"in_features", l.in},
          {"weight", write(name + ".weight", npy_float32(l.weight, {l.out, l.in}))},
          {"bias", write(name + ".bias", npy_float32(l.bias, {l.out}))}};
}

json node_json(const ExportGraph& g, const Node& n, const ArrayWriter& write) {
  json j = {{"name", n.name}, {"op", op_type_name(n.op)}, {"inputs", n.inputs}, {"output", n.output}};
  switch (n.op) {
    case OpType::Quant:
      j["scale"] = n.quant.scale;
      j["bits"] = n.quant.bits;
      j["signed"] = n.quant.is_signed;
      break;
    case OpType::Conv: {
      const ConvSpec& c = n.conv;
      j["out_channels"] = c.out_channels;
      j["in_per_group"] = c.in_per_group;
      j["kernel"] = c.kernel;
      j["stride"] = c.stride;
      j["pad"] = c.pad;
      j["groups"] = c.groups;
      j["weight_datatype"] = c.weight_type().name();
      j["accumulator_datatype"] = g.value(n.output).type.name();
      j["weights"] = write(n.name + ".weights", npy_int8(c.codes, {c.out_channels, c.in_per_group, c.kernel, c.kernel}));
      j["weight_scale"] = write(n.name + ".weight_scale", npy_float64(c.weight_scale, {c.out_channels}));
      break;
    }
    case OpType::MultiThreshold: {
      const ThresholdSpec& t = n.mt;
      const int64_t channels = t.thresholds.channels();
      const int64_t levels = channels ? static_cast<int64_t>(t.thresholds.thresholds[0].size()) : 0;
      std::vector<int64_t> flat;
      for (const auto& row : t.thresholds.thresholds) flat.insert(flat.end(), row.begin(), row.end());
      std::vector<uint8_t> inc(t.thresholds.increasing.begin(), t.thresholds.increasing.end());
      j["out_datatype"] = t.out_type.name();
      j["out_bias"] = t.thresholds.out_offset;
      j["out_scale"] = t.requant.out_scale;
      j["thresholds"] = write(n.name + ".thresholds", npy_int64(flat, {channels, levels}));
      j["increasing"] = write(n.name + ".increasing", npy_uint8(inc, {channels}));
      j["requant_a"] = write(n.name + ".requant_a", npy_float64(t.requant.a, {channels}));
      j["requant_b"] = write(n.name + ".requant_b", npy_float64(t.requant.b, {channels}));
      break;
    }
    case OpType::Add:
      break;
    case OpType::BatchNorm:
      SQ_FAIL("export --format int: batch norm '" << n.name << "' left in the graph");
  }
  return j;
}

// Field access for read_int_graph: errors name the file and the key.
struct Reader {
  std::string dir, file;
  const json* array_checksums;  // graph.json's "arrays_fnv1a"
  const json& at(const json& j, const std::string& key, const std::string& where) const {
    SQ_CHECK(j.is_object() && j.contains(key), "'" << file << "': " << where << " has no key '" << key << "'");
    return j[key];
  }
  template <class T>
  T get(const json& j, const std::string& key, const std::string& where) const {
    const json& v = at(j, key, where);
    const std::string what = "'" + file + "': " + where + " key '" + key + "'";
    if constexpr (std::is_arithmetic_v<T> && !std::is_same_v<T, bool>) {
      return json_number<T>(v, what);
    } else if constexpr (std::is_same_v<T, std::vector<int64_t>>) {
      SQ_CHECK(v.is_array(), what << " must be an array of integers");
      std::vector<int64_t> out;
      for (const json& x : v) out.push_back(json_number<int64_t>(x, what));
      return out;
    } else {
      try {
        return v.get<T>();
      } catch (const json::exception& e) {
        SQ_FAIL(what << " has the wrong type: " << e.what());
      }
    }
  }
  // The array file `key` names: a plain file name inside the graph's folder whose bytes
  // match the checksum graph.json recorded for it.
  NpyArray read(const json& j, const std::string& key, const std::string& where) const {
    const std::string name = get<std::string>(j, key, where);
    SQ_CHECK(!name.empty() && name.find('/') == std::string::npos && name.find('\\') == std::string::npos &&
                 name != "." && name != "..",
             "'" << file << "': " << where << " '" << key << "' is '" << name
                 << "': array files are plain file names inside the graph's folder");
    const std::string path = join_path(dir, name);
    auto sum = array_checksums->find(name);
    SQ_CHECK(array_checksums->is_object() && sum != array_checksums->end() && sum->is_string(),
             "'" << file << "': " << where << " '" << key << "': no checksum recorded for '" << name << "'");
    SQ_CHECK(file_exists(path), "'" << file << "': " << where << " '" << key << "': array file '" << path
                                    << "' does not exist");
    const std::string bytes = read_text_file(path);
    SQ_CHECK(fnv1a_hex(bytes) == sum->get<std::string>(),
             "'" << path << "': its bytes do not match the checksum recorded in graph.json (" << fnv1a_hex(bytes)
                 << ", recorded " << sum->get<std::string>() << "): the file changed after export; export again");
    return parse_npy(bytes, path);
  }
  NpyArray array(const json& j, const std::string& key, const std::string& where, size_t numel) const {
    const NpyArray a = read(j, key, where);
    SQ_CHECK(a.numel() == static_cast<int64_t>(numel),
             "'" << file << "': " << where << " '" << key << "' has " << a.numel() << " values, expected " << numel);
    return a;
  }
  std::vector<float> floats(const json& j, const std::string& key, const std::string& where, size_t numel) const {
    const auto d = npy_as_double(array(j, key, where, numel));
    return {d.begin(), d.end()};
  }
};

LinearSpec read_linear(const Reader& r, const json& j, const std::string& where) {
  LinearSpec l;
  l.out = r.get<int64_t>(j, "out_features", where);
  l.in = r.get<int64_t>(j, "in_features", where);
  l.weight = r.floats(j, "weight", where, l.out * l.in);
  l.bias = r.floats(j, "bias", where, l.out);
  return l;
}

}  // namespace

void write_int_graph(const ExportGraph& g, const std::string& dir) {
  SQ_CHECK(g.streamlined, "export --format int needs the streamlined graph");
  const ArrayWriter write(dir);
  json values = json::array();
  for (const auto& [name, v] : g.values) {
    json jv = {{"name", name}, {"shape", v.shape}, {"scale", v.scale}};
    jv["datatype"] = v.typed ? json(v.type.name()) : json(nullptr);
    values.push_back(jv);
  }
  json nodes = json::array();
  for (const Node& n : g.nodes) nodes.push_back(node_json(g, n, write));
  json j = {{"format", kIntGraphFormat},
                  {"input", g.input},
                  {"output", g.output},
                  {"output_scale", g.value(g.output).scale},
                  {"values", values},
                  {"nodes", nodes},
                  {"heads",
                   {{"pool", "GlobalAveragePool"},
                    {"pos", linear_json("heads.pos", g.heads.pos, write)},
                    {"ori", linear_json("heads.ori", g.heads.ori, write)}}}};
  j["arrays_fnv1a"] = write.checksums();
  j["fnv1a"] = int_graph_checksum(j);
  write_json_atomic(join_path(dir, "graph.json"), j);
}

std::string int_graph_checksum(nlohmann::json graph) {
  if (graph.is_object()) graph.erase("fnv1a");
  return fnv1a_hex(graph.dump());
}

ExportGraph read_int_graph(const std::string& dir) {
  const std::string file = join_path(dir, "graph.json");
  const json j = read_json_file(file);
  Reader r{dir, file, nullptr};
  const std::string format = r.get<std::string>(j, "format", "the graph");
  SQ_CHECK(format == kIntGraphFormat, "'" << r.file << "': format '" << format << "' is not " << kIntGraphFormat);
  // Integrity first: nothing of a graph whose bytes changed after export is used.
  const std::string recorded = r.get<std::string>(j, "fnv1a", "the graph");
  SQ_CHECK(recorded == int_graph_checksum(j),
           "'" << r.file << "': its contents do not match the checksum recorded when it was exported ("
               << int_graph_checksum(j) << ", recorded " << recorded << "): the file changed after export; export again");
  r.array_checksums = &r.at(j, "arrays_fnv1a", "the graph");
  ExportGraph g;
  g.input = r.get<std::string>(j, "input", "the graph");
  g.output = r.get<std::string>(j, "output", "the graph");
  for (const json& jv : r.at(j, "values", "the graph")) {
    Value v;
    v.name = r.get<std::string>(jv, "name", "a value");
    const std::string where = "value '" + v.name + "'";
    v.shape = r.get<std::vector<int64_t>>(jv, "shape", where);
    SQ_CHECK(v.shape.size() == 3, "'" << r.file << "': " << where << " shape must be [C, H, W]");
    v.scale = r.get<double>(jv, "scale", where);
    if (!r.at(jv, "datatype", where).is_null()) {
      v.type = IntType::parse(r.get<std::string>(jv, "datatype", where));
      v.typed = true;
    }
    g.values[v.name] = v;
  }
  for (const json& jn : r.at(j, "nodes", "the graph")) {
    Node n;
    n.name = r.get<std::string>(jn, "name", "a node");
    const std::string where = "node '" + n.name + "'";
    n.op = parse_op_type(r.get<std::string>(jn, "op", where));
    n.inputs = r.get<std::vector<std::string>>(jn, "inputs", where);
    n.output = r.get<std::string>(jn, "output", where);
    for (const auto& v : n.inputs) SQ_CHECK(g.values.count(v), "'" << r.file << "': " << where << " reads unknown value '" << v << "'");
    const Value& out = g.value(n.output);
    switch (n.op) {
      case OpType::Quant:
        n.quant = {r.get<double>(jn, "scale", where), r.get<int>(jn, "bits", where), r.get<bool>(jn, "signed", where)};
        break;
      case OpType::Conv: {
        ConvSpec& c = n.conv;
        c.out_channels = r.get<int64_t>(jn, "out_channels", where);
        c.in_per_group = r.get<int64_t>(jn, "in_per_group", where);
        c.kernel = r.get<int64_t>(jn, "kernel", where);
        c.stride = r.get<int>(jn, "stride", where);
        c.pad = r.get<int>(jn, "pad", where);
        c.groups = r.get<int>(jn, "groups", where);
        const IntType wt = IntType::parse(r.get<std::string>(jn, "weight_datatype", where));
        c.weight_bits = wt.bipolar ? 1 : wt.bits;
        c.codes = npy_as_int64(r.array(jn, "weights", where, c.out_channels * c.weights_per_channel()));
        c.weight_scale = npy_as_double(r.array(jn, "weight_scale", where, c.out_channels));
        for (int64_t v : c.codes)
          SQ_CHECK(wt.holds(v) && (!wt.bipolar || v != 0), "'" << r.file << "': " << where << " weight " << v << " is not " << wt.name());
        break;
      }
      case OpType::MultiThreshold: {
        ThresholdSpec& t = n.mt;
        const int64_t channels = out.shape.at(0);
        t.out_type = IntType::parse(r.get<std::string>(jn, "out_datatype", where));
        t.thresholds.out_offset = r.get<int64_t>(jn, "out_bias", where);
        const NpyArray th = r.read(jn, "thresholds", where);
        SQ_CHECK(th.shape.size() == 2 && th.shape[0] == channels,
                 "'" << r.file << "': " << where << " thresholds must be [" << channels << ", levels]");
        const auto flat = npy_as_int64(th);
        for (int64_t c = 0; c < channels; ++c) {
          t.thresholds.thresholds.emplace_back(flat.begin() + c * th.shape[1], flat.begin() + (c + 1) * th.shape[1]);
          SQ_CHECK(std::is_sorted(t.thresholds.thresholds.back().begin(), t.thresholds.thresholds.back().end()),
                   "'" << r.file << "': " << where << " thresholds of channel " << c << " are not sorted");
        }
        for (int64_t v : npy_as_int64(r.array(jn, "increasing", where, channels))) t.thresholds.increasing.push_back(v != 0);
        t.requant.a = npy_as_double(r.array(jn, "requant_a", where, channels));
        t.requant.b = npy_as_double(r.array(jn, "requant_b", where, channels));
        t.requant.out_scale = r.get<double>(jn, "out_scale", where);
        t.requant.range = {t.out_type.min(), t.out_type.max()};
        break;
      }
      case OpType::Add:
        SQ_CHECK(n.inputs.size() == 2, "'" << r.file << "': " << where << " Add needs two inputs");
        break;
      case OpType::BatchNorm:
        SQ_FAIL("'" << r.file << "': " << where << " is a batch norm; the integer graph has none");
    }
    g.nodes.push_back(std::move(n));
  }
  const json& heads = r.at(j, "heads", "the graph");
  g.heads.pos = read_linear(r, r.at(heads, "pos", "heads"), "heads.pos");
  g.heads.ori = read_linear(r, r.at(heads, "ori", "heads"), "heads.ori");
  g.streamlined = true;
  return g;
}

}  // namespace sq
