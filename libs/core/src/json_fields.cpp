#include "colon3r/core/json_fields.hpp"

#include <cmath>
#include <limits>
#include <utility>

namespace colon3r {

namespace {

const char* TypeName(const nlohmann::json& v) {
  if (v.is_number_integer()) return "an integer";
  if (v.is_number_float()) return "a fractional number";
  return v.type_name();  // "null", "boolean", "string", "array", "object"
}

}  // namespace

JsonFields::JsonFields(nlohmann::json object, std::string where, StatusCode code)
    : object_(std::move(object)), where_(std::move(where)), code_(code) {}

Result<JsonFields> JsonFields::Parse(std::string_view text, std::string where, StatusCode code) {
  nlohmann::json j = nlohmann::json::parse(text.begin(), text.end(), nullptr,
                                           /*allow_exceptions=*/false);
  if (j.is_discarded()) return Status(code, where + ": not valid JSON");
  if (!j.is_object()) {
    return Status(code, where + ": expected a JSON object, found " + TypeName(j));
  }
  return JsonFields(std::move(j), std::move(where), code);
}

bool JsonFields::Has(std::string_view key) const {
  return object_.is_object() && object_.find(key) != object_.end();
}

Result<const nlohmann::json*> JsonFields::Field(std::string_view key) const {
  if (!object_.is_object()) {
    return Status(code_, where_ + ": expected a JSON object, found " + TypeName(object_));
  }
  const auto it = object_.find(key);
  if (it == object_.end()) {
    return Status(code_, where_ + ": field '" + std::string(key) + "' is missing");
  }
  return &*it;
}

Status JsonFields::Wrong(std::string_view key, const char* expected,
                         const nlohmann::json& found) const {
  std::string shown = found.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  if (shown.size() > 40) shown = shown.substr(0, 37) + "...";
  return Status(code_, where_ + ": field '" + std::string(key) + "' = " + shown + ": expected " +
                           expected + ", found " + TypeName(found));
}

Result<int64_t> JsonFields::Int(std::string_view key) const {
  ASSIGN_OR_RETURN(const nlohmann::json* v, Field(key));
  if (v->is_number_unsigned()) {
    const uint64_t u = v->get<uint64_t>();
    if (u > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
      return Wrong(key, "an integer that fits 64 bits", *v);
    }
    return static_cast<int64_t>(u);
  }
  if (v->is_number_integer()) return v->get<int64_t>();
  return Wrong(key, "an integer", *v);
}

Result<int64_t> JsonFields::Int(std::string_view key, int64_t absent) const {
  if (!Has(key)) return absent;
  return Int(key);
}

Result<uint64_t> JsonFields::Uint(std::string_view key) const {
  ASSIGN_OR_RETURN(const nlohmann::json* v, Field(key));
  if (v->is_number_unsigned()) return v->get<uint64_t>();
  return Wrong(key, "a non-negative integer", *v);
}

Result<bool> JsonFields::Bool(std::string_view key) const {
  ASSIGN_OR_RETURN(const nlohmann::json* v, Field(key));
  if (!v->is_boolean()) return Wrong(key, "true or false", *v);
  return v->get<bool>();
}

Result<double> JsonFields::Number(std::string_view key) const {
  ASSIGN_OR_RETURN(const nlohmann::json* v, Field(key));
  if (v->is_null()) return std::numeric_limits<double>::quiet_NaN();
  if (!v->is_number()) return Wrong(key, "a number", *v);
  return v->get<double>();
}

Result<double> JsonFields::Number(std::string_view key, double absent) const {
  if (!Has(key)) return absent;
  return Number(key);
}

Result<std::string> JsonFields::String(std::string_view key) const {
  ASSIGN_OR_RETURN(const nlohmann::json* v, Field(key));
  if (!v->is_string()) return Wrong(key, "a string", *v);
  return v->get<std::string>();
}

Result<std::string> JsonFields::String(std::string_view key, std::string absent) const {
  if (!Has(key)) return absent;
  return String(key);
}

Result<JsonFields> JsonFields::Object(std::string_view key) const {
  ASSIGN_OR_RETURN(const nlohmann::json* v, Field(key));
  if (!v->is_object()) return Wrong(key, "an object", *v);
  return JsonFields(*v, where_ + " field '" + std::string(key) + "'", code_);
}

}  // namespace colon3r
