// Matching names as people write them: case, punctuation and spacing ignored.
#pragma once

#include <cctype>
#include <string>
#include <string_view>

namespace hazmap {

// Letters and digits only, lower case: "2nd Deck" -> "2nddeck".
inline std::string Squash(std::string_view s) {
  std::string out;
  for (char c : s)
    if (std::isalnum(static_cast<unsigned char>(c)))
      out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// Lower case, punctuation to spaces, single spaces, one space padding each
// side, so whole words are found as " word ": "E/R, Fr." -> " e r fr ".
inline std::string Words(std::string_view s) {
  std::string out = " ";
  for (char c : s) {
    const unsigned char u = static_cast<unsigned char>(c);
    const char w = std::isalnum(u) ? static_cast<char>(std::tolower(u)) : ' ';
    if (w != ' ' || out.back() != ' ') out += w;
  }
  if (out.back() != ' ') out += ' ';
  return out;
}

}  // namespace hazmap
