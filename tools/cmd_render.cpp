// spacequant render (alias: synth): renders a synthetic SPEED-layout dataset (data/render.h).
#include <cxxopts.hpp>
#include <cstdio>
#include <string>
#include <vector>

#include "cli_common.h"
#include "commands.h"
#include "data/render.h"
#include "util/error.h"

namespace sq::cli {
namespace {

// "WxH" with positive integers.
void parse_size(const std::string& s, int& w, int& h) {
  size_t used_w = 0, used_h = 0;
  const size_t x = s.find_first_of("xX");
  bool ok = x != std::string::npos && x > 0 && x + 1 < s.size();
  try {
    if (ok) {
      const std::string ws = s.substr(0, x), hs = s.substr(x + 1);
      w = std::stoi(ws, &used_w);
      h = std::stoi(hs, &used_h);
      ok = used_w == ws.size() && used_h == hs.size() && w > 0 && h > 0;
    }
  } catch (const std::exception&) {
    ok = false;
  }
  SQ_CHECK(ok, "--size '" << s << "' is not WxH with positive integers (e.g. 1920x1200)");
}

// "MIN,MAX" in metres.
void parse_distance(const std::string& s, double& lo, double& hi) {
  const std::vector<double> v = parse_number_list("distance", s);
  SQ_CHECK(v.size() == 2 && v[0] > 0 && v[0] <= v[1],
           "--distance '" << s << "' is not MIN,MAX in metres with 0 < MIN <= MAX (e.g. 3,40)");
  lo = v[0];
  hi = v[1];
}

}  // namespace

int render(int argc, char** argv) {
  RenderOptions o;
  cxxopts::Options options("spacequant render",
                           "Render a synthetic dataset in the SPEED layout: DIR/{train,test}.json, "
                           "DIR/images/{train,test}/*.jpg, DIR/camera.json");
  // clang-format off
  options.add_options()
    ("out", "output directory", cxxopts::value<std::string>())
    ("count", "number of training images", cxxopts::value<int>())
    ("test-count", "number of (labeled) test images (default: count / 10)", cxxopts::value<int>())
    ("size", "image size WxH (the SPEED camera scaled to it)", cxxopts::value<std::string>()->default_value("1920x1200"))
    ("seed", "random seed", cxxopts::value<uint64_t>()->default_value("0"))
    ("distance", "range MIN,MAX of the distance to the spacecraft, metres", cxxopts::value<std::string>()->default_value("3,40"))
    ("orientation-spread", "largest rotation from the nominal attitude, degrees (180 = uniform on SO(3))",
     cxxopts::value<double>()->default_value("180"))
    ("background", "fraction of images with an Earth-like background", cxxopts::value<double>()->default_value("0.3"))
    ("noise", "sensor noise standard deviation, gray levels", cxxopts::value<double>()->default_value("3"))
    ("jpeg-quality", "JPEG quality 1..100", cxxopts::value<int>()->default_value("95"))
    ("force", "write into a non-empty output directory");
  add_thread_options(options, false);
  // clang-format on
  cxxopts::ParseResult args;
  if (!parse_or_help(options, argc, argv, args)) return 0;
  require(args, "out");
  require(args, "count");
  o.out_dir = args["out"].as<std::string>();
  o.count = args["count"].as<int>();
  if (args.count("test-count")) {
    o.test_count = args["test-count"].as<int>();
    SQ_CHECK(o.test_count >= 0, "--test-count " << o.test_count << " must be >= 0");
  }
  parse_size(args["size"].as<std::string>(), o.width, o.height);
  parse_distance(args["distance"].as<std::string>(), o.min_distance, o.max_distance);
  o.seed = args["seed"].as<uint64_t>();
  o.orientation_spread_deg = args["orientation-spread"].as<double>();
  o.background_prob = args["background"].as<double>();
  o.noise_sigma = args["noise"].as<double>();
  o.jpeg_quality = args["jpeg-quality"].as<int>();
  o.threads = read_threads(args);
  o.force = args.count("force") > 0;

  render_dataset(o);
  std::printf("wrote %d training and %d test images to %s\n", o.count,
              o.test_count < 0 ? o.count / 10 : o.test_count, o.out_dir.c_str());
  return 0;
}

}  // namespace sq::cli
