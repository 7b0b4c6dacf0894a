#include <cstdio>
#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "commands.h"
#include "export/hls/csim.h"
#include "util/fs.h"

namespace sq::cli {

int csim(int argc, char** argv) {
  cxxopts::Options o("spacequant csim",
                     "Build the exported HLS C++ with g++ and run it on dataset images: every output code must equal the "
                     "integer engine's (exit status 0 only then).");
  o.add_options()
    ("export", "export directory (export --format hls)", cxxopts::value<std::string>())
    ("data", "dataset ROOT[:DOMAIN]", cxxopts::value<std::string>())
    ("split", "val, train or test", cxxopts::value<std::string>()->default_value("val"))
    ("count", "images to simulate", cxxopts::value<int>()->default_value("2"))
    ("build-dir", "where to build the C simulation (default DIR/hls/build)", cxxopts::value<std::string>())
    ("jobs", "compiler processes", cxxopts::value<int>()->default_value("2"))
    ("json", "also write the report here", cxxopts::value<std::string>());
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "export");
  require(r, "data");
  CsimOptions opt;
  opt.export_dir = r["export"].as<std::string>();
  if (r.count("build-dir")) opt.build_dir = r["build-dir"].as<std::string>();
  opt.jobs = r["jobs"].as<int>();
  const auto images = csim_images(r["data"].as<std::string>(), opt.export_dir, r["split"].as<std::string>(),
                                  r["count"].as<int>());
  const CsimReport rep = run_csim(opt, images);
  std::printf("%s: %s in %.1f s, ran %d images in %.2f s\n%s", rep.executable.c_str(), rep.rebuilt ? "built" : "up to date",
              rep.build_seconds, rep.images, rep.run_seconds, csim_report_text(rep).c_str());
  if (r.count("json")) write_json_atomic(r["json"].as<std::string>(), csim_report_json(rep));
  return rep.bit_exact() ? 0 : 1;
}

}  // namespace sq::cli
