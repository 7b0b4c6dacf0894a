#include "util/fs.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "util/error.h"

namespace fs = std::filesystem;

namespace sq {

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  SQ_CHECK(in.good(), "cannot read file '" << path << "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string read_text_file_or_empty(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in.good()) return "";
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

nlohmann::json read_json_file(const std::string& path) {
  const std::string text = read_text_file(path);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {  // parse_error; out_of_range: a number beyond double
    SQ_FAIL("malformed JSON in '" << path << "': " << e.what());
  }
}

void write_file_atomic(const std::string& path, const std::string& content) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    SQ_CHECK(out.good(), "cannot write file '" << path << "' (temporary '" << tmp << "')");
    out << content;
    out.flush();
    SQ_CHECK(out.good(), "write failed for '" << tmp << "'");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp);
    SQ_FAIL("cannot rename '" << tmp << "' to '" << path << "': " << ec.message());
  }
}

void write_json_atomic(const std::string& path, const nlohmann::json& j, int indent) {
  write_file_atomic(path, j.dump(indent) + "\n");
}

void prepare_output_dir(const std::string& dir, bool force, const std::string& what) {
  std::error_code ec;
  if (fs::exists(dir)) {
    SQ_CHECK(fs::is_directory(dir), what << " '" << dir << "' exists and is not a directory");
    SQ_CHECK(force || fs::is_empty(dir),
             what << " '" << dir << "' already exists and is not empty; pass --force to overwrite");
    return;
  }
  fs::create_directories(dir, ec);
  SQ_CHECK(!ec, "cannot create " << what << " '" << dir << "': " << ec.message());
}

StagedDir::StagedDir(const std::string& dir, bool force, const std::string& what)
    : dir_(fs::path(dir).lexically_normal().string()), what_(what), force_(force) {
  if (!dir_.empty() && dir_.back() == '/') dir_.pop_back();
  SQ_CHECK(!dir_.empty(), what << ": empty output directory name");
  SQ_CHECK(!fs::exists(dir_) || fs::is_directory(dir_), what << " '" << dir << "' exists and is not a directory");
  SQ_CHECK(force || !fs::exists(dir_) || fs::is_empty(dir_),
           what << " '" << dir << "' already exists and is not empty; pass --force to replace it");
  staged_ = dir_ + ".partial." + std::to_string(::getpid());
  std::error_code ec;
  fs::remove_all(staged_, ec);
  fs::create_directories(staged_, ec);
  SQ_CHECK(!ec, "cannot create " << what << " '" << dir << "' (staging in '" << staged_ << "'): " << ec.message());
}

StagedDir::~StagedDir() {
  std::error_code ec;
  if (!committed_) fs::remove_all(staged_, ec);
}

void StagedDir::commit() {
  std::error_code ec;
  const std::string old = dir_ + ".old." + std::to_string(::getpid());
  const bool replace = fs::exists(dir_);
  if (replace) {
    fs::rename(dir_, old, ec);
    SQ_CHECK(!ec, "cannot replace " << what_ << " '" << dir_ << "': " << ec.message());
  }
  fs::rename(staged_, dir_, ec);
  if (ec) {
    if (replace) fs::rename(old, dir_);
    SQ_FAIL("cannot move " << what_ << " into place at '" << dir_ << "': " << ec.message());
  }
  committed_ = true;
  if (replace) fs::remove_all(old, ec);
}

bool file_exists(const std::string& path) { return fs::exists(path); }

std::string join_path(const std::string& a, const std::string& b) {
  return (fs::path(a) / b).string();
}

}  // namespace sq
