#include "colon3r/core/flags.hpp"

#include <cstdlib>
#include <sstream>

namespace colon3r {

Result<Flags> Flags::Parse(int argc, const char* const* argv, int first,
                           const std::vector<FlagSpec>& specs) {
  Flags flags;
  std::map<std::string, const FlagSpec*> by_name;
  for (const FlagSpec& spec : specs) {
    by_name[spec.name] = &spec;
    if (!spec.default_value.empty()) flags.defaults_[spec.name] = spec.default_value;
  }
  for (int i = first; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg.rfind("--", 0) != 0 || arg == "--") {
      flags.positional_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(2);
    std::optional<std::string> value;
    if (const size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name.resize(eq);
    }
    auto it = by_name.find(name);
    if (it == by_name.end()) {
      return InvalidArgumentError("unknown flag --" + name + " (see `colon3r help <command>`)");
    }
    if (it->second->is_switch) {
      if (value) return InvalidArgumentError("flag --" + name + " takes no value");
      flags.values_[name] = "true";
      continue;
    }
    if (!value) {
      if (i + 1 >= argc) return InvalidArgumentError("flag --" + name + " expects a value");
      value = argv[++i];
    }
    flags.values_[name] = *value;
    flags.all_values_[name].push_back(*value);
  }
  for (const FlagSpec& spec : specs) {
    if (spec.required && !flags.Has(spec.name)) {
      return InvalidArgumentError("missing required flag --" + spec.name + " (" + spec.help + ")");
    }
  }
  return flags;
}

std::string Flags::Get(const std::string& name) const {
  if (auto it = values_.find(name); it != values_.end()) return it->second;
  if (auto it = defaults_.find(name); it != defaults_.end()) return it->second;
  return "";
}

std::vector<std::string> Flags::GetAll(const std::string& name) const {
  if (auto it = all_values_.find(name); it != all_values_.end()) return it->second;
  return {};
}

Result<double> Flags::GetDouble(const std::string& name) const {
  const std::string text = Get(name);
  char* end = nullptr;
  const double value = std::strtod(text.c_str(), &end);
  if (text.empty() || end == nullptr || *end != '\0') {
    return InvalidArgumentError("flag --" + name + ": expected a number, got '" + text + "'");
  }
  return value;
}

Result<long long> Flags::GetInt(const std::string& name) const {
  const std::string text = Get(name);
  char* end = nullptr;
  const long long value = std::strtoll(text.c_str(), &end, 10);
  if (text.empty() || end == nullptr || *end != '\0') {
    return InvalidArgumentError("flag --" + name + ": expected an integer, got '" + text + "'");
  }
  return value;
}

Result<long long> Flags::GetIntAtLeast(const std::string& name, long long min) const {
  auto value = GetInt(name);
  if (!value.ok()) return value.status().WithContext("--" + name);
  if (*value < min) {
    return InvalidArgumentError("--" + name + " " + std::to_string(*value) +
                                ": must be >= " + std::to_string(min));
  }
  return *value;
}

std::string Flags::Usage(const std::vector<FlagSpec>& specs) {
  std::ostringstream os;
  for (const FlagSpec& spec : specs) {
    std::string left = "  --" + spec.name + (spec.is_switch ? "" : " VALUE");
    os << left;
    for (size_t i = left.size(); i < 28; ++i) os << ' ';
    os << spec.help;
    if (spec.required) os << " (required)";
    if (!spec.default_value.empty()) os << " (default: " << spec.default_value << ")";
    os << "\n";
  }
  return os.str();
}

}  // namespace colon3r
