// Command-line flags of the `colon3r` subcommands and the services: `--name value`,
// `--name=value` and boolean `--name`; positional arguments are kept in order. Every flag a
// command reads must be declared, so a misspelt flag is an error naming it.
#pragma once

#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r {

struct FlagSpec {
  std::string name;        // without the leading "--"
  std::string help;
  bool is_switch = false;  // takes no value
  bool required = false;
  std::string default_value;
};

class Flags {
 public:
  // Parses argv[first..argc) against `specs`. Errors: unknown flag, missing value, missing
  // required flag, each named.
  static Result<Flags> Parse(int argc, const char* const* argv, int first,
                             const std::vector<FlagSpec>& specs);

  bool Has(const std::string& name) const { return values_.count(name) > 0; }
  // The value given, else the declared default ("" when none).
  std::string Get(const std::string& name) const;
  // Every value given for a flag that may repeat ("--row a --row b"), in order; Get() returns the
  // last one.
  std::vector<std::string> GetAll(const std::string& name) const;
  Result<double> GetDouble(const std::string& name) const;
  Result<long long> GetInt(const std::string& name) const;
  // GetInt, and InvalidArgument "--name V: must be >= min" below `min`.
  Result<long long> GetIntAtLeast(const std::string& name, long long min) const;
  bool GetSwitch(const std::string& name) const { return Has(name); }
  const std::vector<std::string>& positional() const { return positional_; }

  // "  --name VALUE   help (default: x)" lines for `colon3r help <command>`.
  static std::string Usage(const std::vector<FlagSpec>& specs);

 private:
  std::map<std::string, std::string> values_;
  std::map<std::string, std::vector<std::string>> all_values_;
  std::map<std::string, std::string> defaults_;
  std::vector<std::string> positional_;
};

}  // namespace colon3r
