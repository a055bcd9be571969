// Small helpers shared by the benchmark subcommands (bench-predict, bench-update).
#pragma once

#include <algorithm>
#include <sstream>
#include <string>
#include <vector>

namespace colon3r::cli {

// The q-quantile (0..1) of `v` with linear interpolation between order statistics; 0 when empty.
inline double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

// "a,b,,c" -> {"a", "b", "", "c"}; "" -> {}.
inline std::vector<std::string> SplitCommas(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) out.push_back(item);
  return out;
}

}  // namespace colon3r::cli
