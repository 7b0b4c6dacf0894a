// File-system helpers with the project's guarantees: writes are atomic (temp file +
// rename), so a killed process never leaves a half-written file behind.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>

namespace sq {

// Reads a whole file; throws sq::Error naming the path when it cannot.
std::string read_text_file(const std::string& path);

// Parses a JSON file; errors name the file and the parser's position.
nlohmann::json read_json_file(const std::string& path);

// Writes `content` to `path` atomically (path.tmp.<pid> then rename).
void write_file_atomic(const std::string& path, const std::string& content);
void write_json_atomic(const std::string& path, const nlohmann::json& j, int indent = 2);

// Creates an output directory. If it exists and is non-empty, throws unless `force`
// (then it is left in place and files are overwritten one by one, atomically).
void prepare_output_dir(const std::string& dir, bool force, const std::string& what);

bool file_exists(const std::string& path);
std::string join_path(const std::string& a, const std::string& b);

}  // namespace sq
