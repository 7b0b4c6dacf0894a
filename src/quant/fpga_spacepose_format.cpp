#include "quant/fpga_spacepose_format.h"

#include <regex>
#include <set>
#include <sstream>

#include "util/error.h"

namespace sq {

namespace {

constexpr int kNone = 0;  // "None" in a tuple

// "(6, 4)" -> {6, 4}; "[(None, None), (6, 4), (4,)]" -> three tuples. A bare "8" is a
// tuple of one.
std::vector<std::vector<int>> parse_tuples(const std::string& text, const std::string& where) {
  static const std::regex tuple(R"(\(([^()]*)\))");
  std::vector<std::vector<int>> out;
  auto parse_items = [&](const std::string& items) {
    std::vector<int> t;
    std::stringstream ss(items);
    for (std::string item; std::getline(ss, item, ',');) {
      item = std::regex_replace(item, std::regex(R"(^\s+|\s+$)"), "");
      if (item.empty()) continue;  // "(4,)"
      if (item == "None") {
        t.push_back(kNone);
        continue;
      }
      SQ_CHECK(std::regex_match(item, std::regex("[0-9]+")),
               where << ": '" << text << "': '" << item << "' is not a bit width (an integer or None)");
      t.push_back(std::stoi(item));
    }
    return t;
  };
  if (std::regex_match(text, std::regex(R"(\s*[0-9]+\s*)"))) return {parse_items(text)};
  for (std::sregex_iterator it(text.begin(), text.end(), tuple), end; it != end; ++it) out.push_back(parse_items((*it)[1]));
  SQ_CHECK(!out.empty(), where << ": '" << text << "' is not a tuple like \"(4, 4)\" or a list like \"[(3, 4), (3, 4), (3,)]\"");
  return out;
}

std::string string_value(const nlohmann::json& j, const std::string& key, const std::string& where) {
  SQ_CHECK(j.contains(key), where << ": FPGA-SpacePose bit widths need the key '" << key << "'");
  const auto& v = j.at(key);
  if (v.is_number_integer()) return std::to_string(v.get<int>());
  SQ_CHECK(v.is_string(), where << ": '" << key << "' must be a string like \"(4, 4)\", got " << v.dump());
  return v.get<std::string>();
}

// A tuple of exactly `n` entries, each a bit width unless None is allowed.
std::vector<int> tuple_of(const std::vector<int>& t, size_t n, const std::string& where, const std::string& text) {
  SQ_CHECK(t.size() == n, where << ": '" << text << "' has " << t.size() << " entries, expected " << n);
  return t;
}

int single(const std::string& text, const std::string& where) {
  const auto t = parse_tuples(text, where);
  SQ_CHECK(t.size() == 1 && t[0].size() == 1 && t[0][0] != kNone, where << ": '" << text << "' is not one bit width");
  return t[0][0];
}

std::string pair_text(int w, int a) { return "(" + std::to_string(w) + ", " + std::to_string(a) + ")"; }

}  // namespace

bool is_fpga_spacepose_bits(const nlohmann::json& j) {
  return j.is_object() && !j.contains("format") && j.contains("inverted_residual");
}

BitWidthConfig fpga_spacepose_to_config(const nlohmann::json& j, const LayerTable& table, const std::string& where) {
  static const std::set<std::string> allowed{"image",  "first_conv",        "last_conv", "shared_act",
                                             "inverted_residual", "fully_connected", "pooling"};
  for (const auto& item : j.items())
    SQ_CHECK(allowed.count(item.key()),
             where << ": unknown key '" << item.key()
                   << "' (FPGA-SpacePose bit widths: image, first_conv, last_conv, shared_act, inverted_residual, "
                      "fully_connected, pooling)");
  const int shared = single(string_value(j, "shared_act", where), where + ": shared_act");
  nlohmann::json layers = nlohmann::json::object();
  auto put = [&](const LayerInfo& l, int w, int a, const std::string& at) {
    SQ_CHECK(w != kNone && a != kNone, at << ": layer " << l.name << " (" << layer_role_name(l.role) << ") needs bit widths, got None");
    layers[l.name] = {{"weight_bits", w}, {"act_bits", a}};
  };
  const auto& all = table.layers();
  for (const char* key : {"first_conv", "last_conv"}) {
    const std::string text = string_value(j, key, where);
    const auto t = parse_tuples(text, where + ": " + key);
    SQ_CHECK(t.size() == 1, where << ": " << key << " '" << text << "' must be one (weight, act) tuple");
    const auto wa = tuple_of(t[0], 2, where + ": " + key, text);
    put(std::string(key) == "first_conv" ? all.front() : all.back(), wa[0], wa[1], where + ": " + key);
  }
  const auto& blocks = j.at("inverted_residual");
  const int num_blocks = all.back().block - 1;
  SQ_CHECK(blocks.is_array() && static_cast<int>(blocks.size()) == num_blocks,
           where << ": 'inverted_residual' must be a list of " << num_blocks << " block strings, got " << blocks.dump());
  for (int b = 1; b <= num_blocks; ++b) {
    const std::string at = where + ": inverted_residual[" + std::to_string(b - 1) + "]";
    SQ_CHECK(blocks[b - 1].is_string(), at << " must be a string like \"[(3, 4), (3, 4), (3,)]\", got " << blocks[b - 1].dump());
    const std::string text = blocks[b - 1];
    const auto t = parse_tuples(text, at);
    SQ_CHECK(t.size() == 3, at << ": '" << text << "' must list expand, depthwise and projection tuples");
    for (const auto& l : all) {
      if (l.block != b) continue;
      if (l.role == LayerRole::Expand) {
        const auto wa = tuple_of(t[0], 2, at + " (expand)", text);
        put(l, wa[0], wa[1], at);
      } else if (l.role == LayerRole::Depthwise) {
        const auto wa = tuple_of(t[1], 2, at + " (depthwise)", text);
        put(l, wa[0], wa[1], at);
      } else {
        const auto w = tuple_of(t[2], 1, at + " (projection)", text);
        put(l, w[0], shared, at);  // the projection output goes to the shared quantizer
      }
    }
  }
  const nlohmann::json native = {{"format", BitWidthConfig::kFormat},
                                 {"input_bits", single(string_value(j, "image", where), where + ": image")},
                                 {"shared_act_bits", shared},
                                 {"layers", layers}};
  return BitWidthConfig::from_json(native, table, where);
}

nlohmann::json config_to_fpga_spacepose(const BitWidthConfig& bits, const LayerTable& table) {
  SQ_CHECK(!bits.is_float(), "a Float32 model has no FPGA-SpacePose bit widths");
  const auto& all = table.layers();
  std::vector<std::string> blocks;
  for (int b = 1; b < all.back().block; ++b) {
    std::string expand = "(None, None)", depthwise, project;
    for (const auto& l : all) {
      if (l.block != b) continue;
      const LayerBits& lb = bits.layer(l.index);
      if (l.role == LayerRole::Expand) expand = pair_text(lb.weight_bits, lb.act_bits);
      if (l.role == LayerRole::Depthwise) depthwise = pair_text(lb.weight_bits, lb.act_bits);
      if (l.role == LayerRole::Project) project = "(" + std::to_string(lb.weight_bits) + ",)";
    }
    blocks.push_back("[" + expand + ", " + depthwise + ", " + project + "]");
  }
  const LayerBits& first = bits.layer(all.front().index);
  const LayerBits& last = bits.layer(all.back().index);
  return {{"image", std::to_string(bits.input_bits())},
          {"first_conv", pair_text(first.weight_bits, first.act_bits)},
          {"last_conv", pair_text(last.weight_bits, last.act_bits)},
          {"shared_act", std::to_string(bits.shared_act_bits())},
          {"inverted_residual", blocks}};
}

}  // namespace sq
