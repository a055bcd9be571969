// Total reads of JSON that comes from outside the process: a state file's metadata, a log line, a
// DDS message's attributes. nlohmann::json's own accessors throw on a wrong type (`value`, `at`,
// `get`) and convert a float to an integer with a cast that is undefined when it does not fit;
// JsonFields returns a Status naming the input (`where`), the field and what was expected instead,
// with the code the caller chose (kDataLoss for files, kInvalidArgument for messages).
//
//   ASSIGN_OR_RETURN(JsonFields f, JsonFields::Parse(text, path + ": metadata 'gate'",
//                                                    StatusCode::kDataLoss));
//   ASSIGN_OR_RETURN(int64_t update, f.Int("last_update"));
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "colon3r/core/status.hpp"

namespace colon3r {

class JsonFields {
 public:
  // `object` must be a JSON object: otherwise every read fails naming `where`.
  JsonFields(nlohmann::json object, std::string where, StatusCode code);
  // Parses `text` (no exceptions); an error for text that is not one JSON object.
  static Result<JsonFields> Parse(std::string_view text, std::string where, StatusCode code);

  bool Has(std::string_view key) const;
  // An integer that fits int64 (a float, even 3.0, is refused: our writers write integers).
  Result<int64_t> Int(std::string_view key) const;
  Result<int64_t> Int(std::string_view key, int64_t absent) const;  // `absent` when missing
  Result<uint64_t> Uint(std::string_view key) const;
  Result<bool> Bool(std::string_view key) const;
  // Any number; JSON null reads as NaN (how our writers write a non-finite double).
  Result<double> Number(std::string_view key) const;
  Result<double> Number(std::string_view key, double absent) const;
  Result<std::string> String(std::string_view key) const;
  Result<std::string> String(std::string_view key, std::string absent) const;
  // A nested object, its `where` extended by the key.
  Result<JsonFields> Object(std::string_view key) const;

  const nlohmann::json& json() const { return object_; }
  const std::string& where() const { return where_; }

 private:
  Result<const nlohmann::json*> Field(std::string_view key) const;
  Status Wrong(std::string_view key, const char* expected, const nlohmann::json& found) const;

  nlohmann::json object_;
  std::string where_;
  StatusCode code_;
};

}  // namespace colon3r
