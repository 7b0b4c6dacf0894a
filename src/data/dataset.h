// SPEED / SPEED+ dataset index: labels, camera and the train/validation split.
// Layouts (detected automatically from ROOT[:DOMAIN]):
//   SPEED:  ROOT/train.json, ROOT/test.json, ROOT/real_test.json (optional),
//           images in ROOT/images/{train,test,real_test}/, key q_vbs2tango.
//   SPEED+: ROOT/camera.json, ROOT/<domain>/{train,validation,test}.json,
//           images in ROOT/<domain>/images/, key q_vbs2tango_true.
#pragma once

#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "data/camera.h"
#include "data/pose.h"

namespace sq {

struct Sample {
  std::string filename;    // as in the label file, e.g. "img000001.jpg"
  std::string image_path;  // resolved path of the image file
  Pose pose;               // meaningful only when has_label
  bool has_label = false;
};

enum class DatasetLayout { Speed, SpeedPlus };

struct Dataset {
  std::string root;
  std::string domain;  // SPEED+ domain ("synthetic", "lightbox", ...); empty for SPEED
  DatasetLayout layout = DatasetLayout::Speed;
  Camera camera;                   // ROOT/camera.json if present, else SPEED's
  std::vector<Sample> train;       // train.json
  std::vector<Sample> validation;  // SPEED+ validation.json (empty for SPEED)
  std::vector<Sample> test;        // test.json (labels when the file has them)
  std::vector<Sample> real_test;   // SPEED real_test.json (optional)
};

// Opens "ROOT" or "ROOT:DOMAIN"; errors name the missing file or malformed entry.
Dataset open_dataset(const std::string& spec);

// Reads a label file; each entry needs "filename", and (when present) a 4-element
// quaternion under q_vbs2tango or q_vbs2tango_true and a 3-element r_Vo2To_vbs_true.
std::vector<Sample> read_label_file(const std::string& json_path, const std::string& images_dir);
// Writes labels in the SPEED format (used by synth and by the split record).
void write_label_file(const std::string& json_path, const std::vector<Sample>& samples);

struct Split {
  std::vector<Sample> train, val;
  std::string method;  // "seeded" (85/15 of train.json) or "validation-file"
  uint64_t seed = 1001;
};

// Deterministic: the same dataset and seed give the same lists on every machine.
Split make_split(const Dataset& ds, uint64_t seed = 1001, double train_fraction = 0.85);
// split.json of a run directory: {"method", "seed", "train": [filenames], "val": [...]}.
nlohmann::json split_to_json(const Split& s);
Split split_from_json(const nlohmann::json& j, const Dataset& ds, const std::string& where);

}  // namespace sq
