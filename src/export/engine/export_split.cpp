#include "export/engine/export_split.h"

#include <nlohmann/json.hpp>

#include "train/evaluation.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

Batch export_split_batch(const std::string& data, const std::string& export_dir, const std::string& split, int count,
                         const std::string& who) {
  SQ_CHECK(count > 0, who << ": --count " << count << " must be positive");
  const std::string meta_path = join_path(export_dir, "export.json");
  SQ_CHECK(file_exists(meta_path), who << ": '" << meta_path << "' is missing: '" << export_dir << "' is not an export");
  const nlohmann::json meta = read_json_file(meta_path);
  const Dataset ds = open_dataset(data);
  std::vector<Sample> samples = samples_for_split(ds, meta.at("checkpoint").get<std::string>(), split);
  SQ_CHECK(!samples.empty(), who << ": split '" << split << "' of '" << data << "' has no images");
  if (static_cast<int>(samples.size()) > count) samples.resize(count);
  LoaderOptions lo;
  lo.batch_size = static_cast<int>(samples.size());
  lo.image_size = ImageSize{meta.at("image_size")[0].get<int>(), meta.at("image_size")[1].get<int>()};
  lo.workers = 1;
  DataLoader loader(samples, ds.camera, lo);
  loader.start_epoch(0);
  Batch b;
  SQ_CHECK(loader.next(b), who << ": no batch from '" << data << "'");
  b.images = b.images.contiguous();
  return b;
}

}  // namespace sq
