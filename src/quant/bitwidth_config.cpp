#include "quant/bitwidth_config.h"

#include <filesystem>
#include <regex>
#include <set>
#include <sstream>

#include "quant/fpga_spacepose_format.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

void check_weight_bits(int b, const std::string& where) {
  SQ_CHECK(b >= 1 && b <= 8, where << ": weight_bits " << b << " is not allowed (1..8; 1 = binarized)");
}
void check_act_bits(int b, const std::string& where, const char* key = "act_bits") {
  SQ_CHECK(b >= 2 && b <= 8, where << ": " << key << " " << b << " is not allowed (2..8)");
}

int int_value(const nlohmann::json& v, const std::string& where, const std::string& key) {
  SQ_CHECK(v.is_number_integer(), where << ": '" << key << "' must be an integer, got " << v.dump());
  return v.get<int>();
}

void check_keys(const nlohmann::json& obj, const std::set<std::string>& allowed, const std::string& where) {
  SQ_CHECK(obj.is_object(), where << " must be a JSON object, got " << obj.dump());
  for (const auto& item : obj.items()) {
    if (allowed.count(item.key())) continue;
    std::ostringstream os;
    for (const auto& a : allowed) os << (os.tellp() ? ", " : "") << a;
    SQ_FAIL(where << ": unknown key '" << item.key() << "' (allowed: " << os.str() << ")");
  }
}

// Reads {"weight_bits", "act_bits"} (either optional) over `bits`.
void read_layer_bits(const nlohmann::json& obj, const std::string& where, LayerBits& bits) {
  check_keys(obj, {"weight_bits", "act_bits"}, where);
  if (obj.contains("weight_bits")) bits.weight_bits = int_value(obj["weight_bits"], where, "weight_bits");
  if (obj.contains("act_bits")) bits.act_bits = int_value(obj["act_bits"], where, "act_bits");
  check_weight_bits(bits.weight_bits, where);
  check_act_bits(bits.act_bits, where);
}

}  // namespace

std::vector<std::string> BitWidthConfig::preset_names() { return {"float", "int8", "w<b>a<b>", "paper"}; }

BitWidthConfig BitWidthConfig::preset(const std::string& name, const LayerTable& table) {
  BitWidthConfig c;
  for (const auto& l : table.layers()) c.names_.push_back(l.name);
  c.layers_.assign(table.layers().size(), LayerBits{8, 8});
  if (name == "float") {
    c.float_ = true;
    return c;
  }
  if (name == "int8") return c;
  if (name == "paper") {
    // The paper's mixed-precision map: 4-bit activations, the first three layers (the
    // most sensitive in its sweep) 4/6/4-bit weights, 3-bit weights elsewhere.
    c.shared_act_bits_ = 4;
    for (auto& l : c.layers_) l = {3, 4};
    c.layers_.at(0).weight_bits = 4;
    c.layers_.at(1).weight_bits = 6;
    c.layers_.at(2).weight_bits = 4;
    return c;
  }
  std::smatch m;
  static const std::regex uniform("w([0-9])a([0-9])");
  if (std::regex_match(name, m, uniform)) {
    const int w = std::stoi(m[1]), a = std::stoi(m[2]);
    check_weight_bits(w, "preset '" + name + "'");
    check_act_bits(a, "preset '" + name + "'");
    c.shared_act_bits_ = a;
    for (auto& l : c.layers_) l = {w, a};
    return c;
  }
  SQ_FAIL("unknown bit-width preset '" << name << "' (presets: float, int8, w<b>a<b> e.g. w4a4, paper;"
                                       << " or a path to a " << kFormat << " JSON file)");
}

BitWidthConfig BitWidthConfig::load(const std::string& name_or_path, const LayerTable& table) {
  // A bare name is a preset unless a file of that name is here (a directory named like a
  // preset, e.g. a run called int8, is not a config).
  if (name_or_path.find('/') == std::string::npos && name_or_path.find(".json") == std::string::npos &&
      !std::filesystem::is_regular_file(name_or_path))
    return preset(name_or_path, table);
  return from_json(read_json_file(name_or_path), table, name_or_path);
}

BitWidthConfig BitWidthConfig::from_json(const nlohmann::json& j, const LayerTable& table, const std::string& where) {
  if (j.is_null()) return preset("float", table);
  if (is_fpga_spacepose_bits(j)) return fpga_spacepose_to_config(j, table, where);
  check_keys(j, {"format", "input_bits", "default", "shared_act_bits", "layers", "weight_scale", "binary_scale"},
             where);
  SQ_CHECK(j.contains("format") && j["format"] == kFormat,
           where << ": 'format' must be \"" << kFormat << "\" (or the file an FPGA-SpacePose bit_width.json), got " << (j.contains("format") ? j["format"].dump() : "nothing"));
  BitWidthConfig c = preset("int8", table);
  LayerBits def{8, 8};
  if (j.contains("default")) read_layer_bits(j["default"], where + ": default", def);
  for (auto& l : c.layers_) l = def;
  c.shared_act_bits_ = def.act_bits;
  if (j.contains("input_bits")) {
    c.input_bits_ = int_value(j["input_bits"], where, "input_bits");
    check_act_bits(c.input_bits_, where, "input_bits");
  }
  if (j.contains("shared_act_bits")) {
    c.shared_act_bits_ = int_value(j["shared_act_bits"], where, "shared_act_bits");
    check_act_bits(c.shared_act_bits_, where, "shared_act_bits");
  }
  if (j.contains("weight_scale")) {
    const auto& v = j["weight_scale"];
    SQ_CHECK(v == "stats" || v == "learned", where << ": weight_scale " << v.dump() << " is not allowed (stats, learned)");
    c.weight_scale_ = v == "learned" ? WeightScaleMode::Learned : WeightScaleMode::Stats;
  }
  if (j.contains("binary_scale")) {
    const auto& v = j["binary_scale"];
    SQ_CHECK(v == "mean" || v == "const", where << ": binary_scale " << v.dump() << " is not allowed (mean, const)");
    c.binary_scale_ = v == "const" ? BinaryScaleMode::Const : BinaryScaleMode::Mean;
  }
  if (j.contains("layers")) {
    SQ_CHECK(j["layers"].is_object(), where << ": 'layers' must be an object keyed by layer name or index");
    std::set<int> seen;
    for (const auto& item : j["layers"].items()) {
      const LayerInfo* info = nullptr;
      try {
        info = &table.find(item.key());
      } catch (const Error& e) {
        SQ_FAIL(where << ": layers: " << e.what());
      }
      SQ_CHECK(seen.insert(info->index).second,
               where << ": layer '" << item.key() << "' (index " << info->index << ") is given twice");
      read_layer_bits(item.value(), where + ": layer '" + item.key() + "'", c.layers_.at(info->index));
    }
  }
  return c;
}

void BitWidthConfig::set_layer(int index, LayerBits bits) {
  SQ_CHECK(index >= 0 && index < static_cast<int>(layers_.size()),
           "layer index " << index << " is out of range (0.." << layers_.size() - 1 << ")");
  check_weight_bits(bits.weight_bits, "layer " + std::to_string(index));
  check_act_bits(bits.act_bits, "layer " + std::to_string(index));
  float_ = false;
  layers_[index] = bits;
}

nlohmann::json BitWidthConfig::to_json() const {
  if (float_) return nullptr;
  nlohmann::json layers = nlohmann::json::object();
  for (size_t i = 0; i < layers_.size(); ++i)
    layers[names_[i]] = {{"weight_bits", layers_[i].weight_bits}, {"act_bits", layers_[i].act_bits}};
  return {{"format", kFormat},
          {"input_bits", input_bits_},
          {"default", {{"weight_bits", 8}, {"act_bits", 8}}},
          {"shared_act_bits", shared_act_bits_},
          {"weight_scale", weight_scale_ == WeightScaleMode::Learned ? "learned" : "stats"},
          {"binary_scale", binary_scale_ == BinaryScaleMode::Const ? "const" : "mean"},
          {"layers", layers}};
}

LayerTable::BitsFn BitWidthConfig::bits_fn() const {
  const BitWidthConfig copy = *this;
  return [copy](const LayerInfo& l) -> std::pair<int, int> {
    if (copy.is_float()) return {32, 32};
    const LayerBits& b = copy.layer(l.index);
    return {b.weight_bits, b.act_bits};
  };
}

}  // namespace sq
