// Line-by-line reading of the text formats (alignments, id lists, dictionaries). Internal to libchmm.
#pragma once

#include <sstream>
#include <string>
#include <vector>

namespace chmm::internal {

// Calls on_line(number, line, fields) for each line of `text` (numbered from 1, a trailing CR
// removed), with the line split into whitespace-separated fields; a blank line has no fields.
template <typename F>
void ForEachLine(const std::string& text, F&& on_line) {
  std::istringstream in(text);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::vector<std::string> fields;
    std::string f;
    while (ls >> f) fields.push_back(f);
    on_line(n, line, fields);
  }
}

}  // namespace chmm::internal
