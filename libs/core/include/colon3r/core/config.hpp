// Configuration files: protobuf messages (schema in idl/) written in protobuf text format.
// Parsing fails on a syntax error, an unknown field or a value of the wrong type with
//   "configs/demo.pbtxt:12:5: Message type "colon3r.config.GateConfig" has no field named "tau""
// and validation failures name the file, the line where the field was set, the field path and
// the violated constraint:
//   "configs/demo.pbtxt:14: adaptation.gate.ema_momentum = 1.5: must be in [0, 1)".
#pragma once

#include <google/protobuf/message.h>

#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "colon3r/core/status.hpp"

namespace colon3r {

namespace config {
class Colon3rConfig;
}  // namespace config

// A constraint a parsed message violates; `field` is a dotted path ("adaptation.gate.mu",
// repeated elements as "windows[2].frames").
struct FieldViolation {
  std::string field;
  std::string problem;  // "must be in [0, 1)"
};

// Where each field of a parsed text file was set: the field path -> 1-based line.
class TextProtoLocations {
 public:
  TextProtoLocations() = default;
  TextProtoLocations(std::string file, std::map<std::string, int> lines)
      : file_(std::move(file)), lines_(std::move(lines)) {}

  const std::string& file() const { return file_; }
  // 1-based line of `field`, or of its closest set ancestor; 0 when nothing of it was set.
  int LineOf(std::string_view field) const;
  // InvalidArgument "<file>:<line>: <field> = <value>: <problem>" (value read by reflection from
  // `message` when given).
  Status ViolationError(const FieldViolation& violation,
                        const google::protobuf::Message* message = nullptr) const;

 private:
  std::string file_;
  std::map<std::string, int> lines_;
};

// Parses text-format `text` (named `file` in messages) into `message`, which is cleared first.
Result<TextProtoLocations> ParseTextProto(std::string_view text, const std::string& file,
                                          google::protobuf::Message* message);
// Reads and parses the file at `path`.
Result<TextProtoLocations> ReadTextProtoFile(const std::string& path,
                                             google::protobuf::Message* message);

// The value of `field` (dotted path) of `message` as text, or "" when the path does not resolve.
std::string FieldValueText(const google::protobuf::Message& message, std::string_view field);

// Every constraint of METHOD.md §8 the configuration violates (empty when valid).
std::vector<FieldViolation> ValidateConfig(const config::Colon3rConfig& config);

// Reads, parses and validates a Colon3R configuration file; the first violation is returned as
// an error naming file, line and field.
Status LoadConfig(const std::string& path, config::Colon3rConfig* config);

// A device name of the configuration and the CLI: "cpu", "cuda" (index -1: the current card) or
// "cuda:N" with N in [0, 63]. Syntax only (whether the card exists is checked where the device
// is opened, adaptation::ParseDevice). InvalidArgument `<field> = "<text>": expected cpu, cuda or
// cuda:N` otherwise.
struct DeviceName {
  bool cuda = false;
  int index = -1;
};
Result<DeviceName> ParseDeviceName(const std::string& text, const std::string& field);

}  // namespace colon3r
