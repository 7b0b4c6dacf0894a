// File-system helpers with the project's guarantees: writes are atomic (temp file +
// rename), so a killed process never leaves a half-written file behind.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>

namespace sq {

// Reads a whole file; throws sq::Error naming the path when it cannot.
std::string read_text_file(const std::string& path);
// The same, "" when the file cannot be read (/proc and /sys entries a kernel may lack).
std::string read_text_file_or_empty(const std::string& path);

// Parses a JSON file; errors name the file and the parser's position.
nlohmann::json read_json_file(const std::string& path);

// Writes `content` to `path` atomically (path.tmp.<pid> then rename).
void write_file_atomic(const std::string& path, const std::string& content);
void write_json_atomic(const std::string& path, const nlohmann::json& j, int indent = 2);

// Creates an output directory. If it exists and is non-empty, throws unless `force`
// (then it is left in place and files are overwritten one by one, atomically).
void prepare_output_dir(const std::string& dir, bool force, const std::string& what);

// An output directory that appears whole or not at all: files go into path(), a
// sibling "DIR.partial.<pid>"; commit() renames it to DIR, replacing an existing DIR
// only when `force`. Destroyed without commit (an error on the way), it is removed and
// DIR is as it was. Errors name the directory.
class StagedDir {
 public:
  StagedDir(const std::string& dir, bool force, const std::string& what);
  ~StagedDir();
  StagedDir(const StagedDir&) = delete;
  StagedDir& operator=(const StagedDir&) = delete;
  const std::string& path() const { return staged_; }
  void commit();

 private:
  std::string dir_, staged_, what_;
  bool force_ = false, committed_ = false;
};

bool file_exists(const std::string& path);
std::string join_path(const std::string& a, const std::string& b);

}  // namespace sq
