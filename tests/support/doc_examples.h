// The example files of docs/examples/: each is read by the real reader in the test of
// that reader, and must appear verbatim on the docs page that shows it, so a page can
// neither show a file the reader refuses nor drift from the file that is tested.
#pragma once

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>

namespace sq::test {

inline std::string read_doc_file(const std::string& relative) {
  std::ifstream in(std::string(SPACEQUANT_SOURCE_DIR) + "/" + relative, std::ios::binary);
  EXPECT_TRUE(in.good()) << relative << " is missing";
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

// The path of docs/examples/<example>, after checking that docs/<page> shows it whole.
inline std::string doc_example(const std::string& page, const std::string& example) {
  const std::string text = read_doc_file("docs/examples/" + example);
  EXPECT_FALSE(text.empty()) << example;
  EXPECT_NE(read_doc_file("docs/" + page).find(text), std::string::npos)
      << "docs/examples/" << example << " is not shown verbatim in docs/" << page;
  return std::string(SPACEQUANT_SOURCE_DIR) + "/docs/examples/" + example;
}

}  // namespace sq::test
