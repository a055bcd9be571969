// Readers of a map directory's point cloud (PLY) and trajectory (TUM): what `colon3r eval-map`
// reads back, and what the tests use to check WriteMap independently of its own code.
#include <ATen/ATen.h>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/mapping/map_io.hpp"

namespace colon3r::mapping {
namespace {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "the binary PLY reader copies little-endian values as they are");

// ---- PLY header ----

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;
  std::string type_name;  // as written in the file, for messages
  bool is_list = false;
  int line = 0;
};

struct PlyElement {
  std::string name;
  int64_t count = 0;
  int line = 0;
  std::vector<PlyProperty> properties;
};

struct PlyHeader {
  bool ascii = false;
  std::vector<PlyElement> elements;
  size_t data_offset = 0;  // first byte after "end_header\n"
  int data_line = 0;       // line number of the first data line (ASCII)
};

size_t TypeSize(PlyType type) {
  switch (type) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 0;
}

bool ParsePlyType(const std::string& name, PlyType* type) {
  static const std::pair<const char*, PlyType> kNames[] = {
      {"char", PlyType::kInt8},      {"int8", PlyType::kInt8},       {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},    {"short", PlyType::kInt16},     {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16},  {"uint16", PlyType::kUint16},   {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},    {"uint", PlyType::kUint32},     {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32},  {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& [n, t] : kNames) {
    if (name == n) {
      *type = t;
      return true;
    }
  }
  return false;
}

std::vector<std::string> Tokens(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::string> out;
  for (std::string token; in >> token;) out.push_back(token);
  return out;
}

std::string At(const std::string& path, int line) { return path + " line " + std::to_string(line); }

Status ParseElementLine(const std::vector<std::string>& tokens, const std::string& text,
                        const std::string& where, PlyHeader* header) {
  char* end = nullptr;
  const long long count = tokens.size() == 3 ? std::strtoll(tokens[2].c_str(), &end, 10) : -1;
  if (tokens.size() != 3 || end == nullptr || *end != '\0' || count < 0) {
    return DataLossError(where + ": expected 'element <name> <count>' with count >= 0, got '" +
                         text + "'");
  }
  header->elements.push_back({tokens[1], count, 0, {}});
  return OkStatus();
}

Status ParsePropertyLine(const std::vector<std::string>& tokens, const std::string& text,
                         const std::string& where, PlyHeader* header) {
  if (header->elements.empty()) return DataLossError(where + ": property before any element");
  const bool is_list = tokens.size() >= 2 && tokens[1] == "list";
  if (tokens.size() != (is_list ? 5u : 3u)) {
    return DataLossError(where + ": expected 'property <type> <name>' or 'property list " +
                         "<count type> <type> <name>', got '" + text + "'");
  }
  PlyProperty property;
  property.is_list = is_list;
  property.name = tokens.back();
  property.type_name = tokens[tokens.size() - 2];
  PlyType count_type;
  if (!ParsePlyType(property.type_name, &property.type) ||
      (is_list && !ParsePlyType(tokens[2], &count_type))) {
    return DataLossError(where + ": unknown property type in '" + text +
                         "', expected char uchar short ushort int uint float double (or int8 .. "
                         "float64)");
  }
  header->elements.back().properties.push_back(property);
  return OkStatus();
}

// One header line (after "ply"); sets *done at end_header.
Status ParseHeaderLine(const std::string& text, const std::string& where, int line_number,
                       PlyHeader* header, bool* have_format, bool* done) {
  const std::vector<std::string> tokens = Tokens(text);
  if (tokens.empty() || tokens[0] == "comment" || tokens[0] == "obj_info") return OkStatus();
  if (tokens[0] == "format") {
    if (tokens.size() != 3 || (tokens[1] != "binary_little_endian" && tokens[1] != "ascii")) {
      return DataLossError(where + ": '" + text +
                           "' is not supported, expected 'format binary_little_endian 1.0' or "
                           "'format ascii 1.0'");
    }
    header->ascii = tokens[1] == "ascii";
    *have_format = true;
    return OkStatus();
  }
  if (tokens[0] == "element") {
    RETURN_IF_ERROR(ParseElementLine(tokens, text, where, header));
    header->elements.back().line = line_number;
    return OkStatus();
  }
  if (tokens[0] == "property") {
    RETURN_IF_ERROR(ParsePropertyLine(tokens, text, where, header));
    header->elements.back().properties.back().line = line_number;
    return OkStatus();
  }
  if (tokens[0] == "end_header") {
    if (!*have_format) return DataLossError(where + ": end_header before a format line");
    *done = true;
    return OkStatus();
  }
  return DataLossError(where + ": unexpected header line '" + text +
                       "', expected format, comment, element, property or end_header");
}

Result<PlyHeader> ParsePlyHeader(const std::string& bytes, const std::string& path) {
  PlyHeader header;
  bool have_format = false, done = false;
  size_t pos = 0;
  for (int line_number = 1; !done; ++line_number) {
    const size_t eol = bytes.find('\n', pos);
    if (eol == std::string::npos) {
      return DataLossError(path + ": the header ends at byte " + std::to_string(bytes.size()) +
                           " (line " + std::to_string(line_number) + ") without 'end_header'");
    }
    std::string text = bytes.substr(pos, eol - pos);
    if (!text.empty() && text.back() == '\r') text.pop_back();
    pos = eol + 1;
    if (line_number == 1) {
      if (text != "ply") {
        return DataLossError(At(path, 1) + ": expected 'ply' (the PLY magic), got '" +
                             text.substr(0, 32) + "'");
      }
      continue;
    }
    RETURN_IF_ERROR(
        ParseHeaderLine(text, At(path, line_number), line_number, &header, &have_format, &done));
    header.data_line = line_number + 1;
  }
  header.data_offset = pos;
  return header;
}

// ---- The vertex element ----

// Indices into the vertex element's properties; -1 when absent.
struct VertexLayout {
  int xyz[3] = {-1, -1, -1};
  int rgb[3] = {-1, -1, -1};
  int confidence = -1;
};

Status CheckPropertyType(const PlyProperty& p, const std::string& path, bool want_float_or_double,
                         PlyType want) {
  const bool ok = want_float_or_double
                      ? (p.type == PlyType::kFloat32 || p.type == PlyType::kFloat64)
                      : p.type == want;
  if (ok && !p.is_list) return OkStatus();
  const std::string expected = want_float_or_double      ? "float or double"
                               : want == PlyType::kUint8 ? "uchar"
                                                         : "float";
  return DataLossError(At(path, p.line) + ": property '" + p.name + "' of element vertex is " +
                       (p.is_list ? "a list of " : "") + p.type_name + ", expected " + expected);
}

Result<VertexLayout> FindVertexLayout(const PlyElement& vertex, const std::string& path) {
  static const char* kXyz[3] = {"x", "y", "z"};
  static const char* kRgb[3] = {"red", "green", "blue"};
  VertexLayout layout;
  for (int i = 0; i < static_cast<int>(vertex.properties.size()); ++i) {
    const PlyProperty& p = vertex.properties[static_cast<size_t>(i)];
    for (int c = 0; c < 3; ++c) {
      if (p.name == kXyz[c]) {
        RETURN_IF_ERROR(CheckPropertyType(p, path, true, PlyType::kFloat32));
        layout.xyz[c] = i;
      } else if (p.name == kRgb[c]) {
        RETURN_IF_ERROR(CheckPropertyType(p, path, false, PlyType::kUint8));
        layout.rgb[c] = i;
      }
    }
    if (p.name == "confidence") {
      RETURN_IF_ERROR(CheckPropertyType(p, path, false, PlyType::kFloat32));
      layout.confidence = i;
    } else if (p.is_list) {
      return DataLossError(At(path, p.line) + ": list property '" + p.name +
                           "' in element vertex is not supported (scalar properties only)");
    }
  }
  for (int c = 0; c < 3; ++c) {
    if (layout.xyz[c] < 0) {
      return DataLossError(At(path, vertex.line) + ": element vertex has no property '" + kXyz[c] +
                           "', expected x y z (float or double)");
    }
  }
  const int colours = (layout.rgb[0] >= 0) + (layout.rgb[1] >= 0) + (layout.rgb[2] >= 0);
  if (colours != 0 && colours != 3) {
    return DataLossError(At(path, vertex.line) +
                         ": element vertex has only some of red green blue, expected all or none");
  }
  return layout;
}

// Fills one row of the output from the vertex's property values.
void StoreVertex(const VertexLayout& layout, const std::vector<double>& values, int64_t row,
                 float* points, uint8_t* colors, float* confidence) {
  for (int c = 0; c < 3; ++c) {
    points[row * 3 + c] = static_cast<float>(values[static_cast<size_t>(layout.xyz[c])]);
    colors[row * 3 + c] =
        layout.rgb[0] < 0 ? 0 : static_cast<uint8_t>(values[static_cast<size_t>(layout.rgb[c])]);
  }
  confidence[row] = layout.confidence < 0
                        ? 1.0f
                        : static_cast<float>(values[static_cast<size_t>(layout.confidence)]);
}

double ReadBinaryScalar(const char* p, PlyType type) {
  auto get = [p](auto value) {
    std::memcpy(&value, p, sizeof(value));
    return static_cast<double>(value);
  };
  switch (type) {
    case PlyType::kInt8:
      return get(int8_t{});
    case PlyType::kUint8:
      return get(uint8_t{});
    case PlyType::kInt16:
      return get(int16_t{});
    case PlyType::kUint16:
      return get(uint16_t{});
    case PlyType::kInt32:
      return get(int32_t{});
    case PlyType::kUint32:
      return get(uint32_t{});
    case PlyType::kFloat32:
      return get(float{});
    case PlyType::kFloat64:
      return get(double{});
  }
  return 0;
}

FusedCloud AllocateCloud(int64_t n) {
  return {at::empty({n, 3}, at::kFloat), at::empty({n, 3}, at::kByte), at::empty({n}, at::kFloat)};
}

// Byte size of one row of a scalar-only element; 0 when it has a list property.
size_t RowBytes(const PlyElement& element) {
  size_t bytes = 0;
  for (const PlyProperty& p : element.properties) {
    if (p.is_list) return 0;
    bytes += TypeSize(p.type);
  }
  return bytes;
}

Result<FusedCloud> ReadBinaryVertices(const std::string& bytes, const PlyHeader& header,
                                      size_t vertex_index, const VertexLayout& layout,
                                      const std::string& path) {
  size_t offset = header.data_offset;
  for (size_t e = 0; e < vertex_index; ++e) {
    const PlyElement& before = header.elements[e];
    const size_t row = RowBytes(before);
    if (row == 0 && before.count > 0) {
      return DataLossError(At(path, before.line) + ": element '" + before.name +
                           "' has list properties and comes before element vertex (not supported)");
    }
    // A count beyond the file's size cannot fit (and must not overflow the product).
    const size_t count = std::min(static_cast<size_t>(before.count), bytes.size() + 1);
    offset = std::min(offset + row * count, bytes.size() + 1);
  }
  const PlyElement& vertex = header.elements[vertex_index];
  const size_t row = RowBytes(vertex);
  const size_t available = bytes.size() > offset ? bytes.size() - offset : 0;
  if (row == 0 || available / row < static_cast<size_t>(vertex.count)) {
    const size_t whole = row == 0 ? 0 : available / row;
    return DataLossError(path + ": element vertex truncated: " + std::to_string(vertex.count) +
                         " vertices of " + std::to_string(row) + " bytes from byte " +
                         std::to_string(offset) + ", the file holds " + std::to_string(available) +
                         " bytes there (vertex " + std::to_string(whole) + " is incomplete)");
  }
  FusedCloud cloud = AllocateCloud(vertex.count);
  std::vector<double> values(vertex.properties.size());
  const char* p = bytes.data() + offset;
  for (int64_t v = 0; v < vertex.count; ++v) {
    for (size_t k = 0; k < vertex.properties.size(); ++k) {
      values[k] = ReadBinaryScalar(p, vertex.properties[k].type);
      p += TypeSize(vertex.properties[k].type);
    }
    StoreVertex(layout, values, v, cloud.points.data_ptr<float>(), cloud.colors.data_ptr<uint8_t>(),
                cloud.confidence.data_ptr<float>());
  }
  return cloud;
}

// Parses one ASCII vertex line into `values`; uchar values must be integers in [0, 255].
Status ParseAsciiVertex(const std::string& text, const PlyElement& vertex, const std::string& where,
                        std::vector<double>* values) {
  const std::vector<std::string> tokens = Tokens(text);
  if (tokens.size() != vertex.properties.size()) {
    return DataLossError(where + ": expected " + std::to_string(vertex.properties.size()) +
                         " values, got " + std::to_string(tokens.size()));
  }
  for (size_t k = 0; k < tokens.size(); ++k) {
    char* end = nullptr;
    const double value = std::strtod(tokens[k].c_str(), &end);
    const PlyProperty& p = vertex.properties[k];
    const bool byte_ok =
        p.type != PlyType::kUint8 || (value >= 0 && value <= 255 && value == std::floor(value));
    if (end == tokens[k].c_str() || *end != '\0' || !byte_ok) {
      return DataLossError(where + ": " + p.name + " = '" + tokens[k] + "', expected a " +
                           p.type_name + " value");
    }
    (*values)[k] = value;
  }
  return OkStatus();
}

Result<FusedCloud> ReadAsciiVertices(const std::string& bytes, const PlyHeader& header,
                                     size_t vertex_index, const VertexLayout& layout,
                                     const std::string& path) {
  int64_t skip = 0;
  for (size_t e = 0; e < vertex_index; ++e) skip += header.elements[e].count;
  const PlyElement& vertex = header.elements[vertex_index];
  std::istringstream in(bytes.substr(header.data_offset));
  std::string text;
  int line = header.data_line;
  for (int64_t i = 0; i < skip && std::getline(in, text); ++i) ++line;
  FusedCloud cloud = AllocateCloud(vertex.count);
  std::vector<double> values(vertex.properties.size());
  for (int64_t v = 0; v < vertex.count; ++v, ++line) {
    if (!std::getline(in, text)) {
      return DataLossError(path + ": element vertex truncated: " + std::to_string(vertex.count) +
                           " vertices declared, the file ends at line " + std::to_string(line - 1) +
                           " after vertex " + std::to_string(v));
    }
    if (!text.empty() && text.back() == '\r') text.pop_back();
    RETURN_IF_ERROR(ParseAsciiVertex(
        text, vertex, At(path, line) + " (vertex " + std::to_string(v) + ")", &values));
    StoreVertex(layout, values, v, cloud.points.data_ptr<float>(), cloud.colors.data_ptr<uint8_t>(),
                cloud.confidence.data_ptr<float>());
  }
  return cloud;
}

// ---- TUM ----

Result<FramePose> ParseTumLine(const std::string& text, const std::string& where,
                               int64_t frame_id) {
  static const char* kFields[8] = {"timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"};
  const std::vector<std::string> tokens = Tokens(text);
  if (tokens.size() != 8) {
    return DataLossError(where + ": expected 8 numbers 'timestamp tx ty tz qx qy qz qw', got " +
                         std::to_string(tokens.size()));
  }
  double v[8];
  for (int k = 0; k < 8; ++k) {
    char* end = nullptr;
    v[k] = std::strtod(tokens[static_cast<size_t>(k)].c_str(), &end);
    if (end == tokens[static_cast<size_t>(k)].c_str() || *end != '\0' || !std::isfinite(v[k])) {
      return DataLossError(where + ": " + kFields[k] + " = '" + tokens[static_cast<size_t>(k)] +
                           "', expected a finite number");
    }
  }
  Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
  if (q.norm() < 1e-9) {
    return DataLossError(where + ": the quaternion (qx qy qz qw) has norm " +
                         std::to_string(q.norm()) + ", expected a unit quaternion");
  }
  FramePose pose;
  pose.frame_id = frame_id;
  pose.timestamp = v[0];
  pose.map_from_camera.R = q.normalized().toRotationMatrix();
  pose.map_from_camera.t = Eigen::Vector3d(v[1], v[2], v[3]);
  return pose;
}

}  // namespace

Result<FusedCloud> ReadPointCloudPly(const std::string& path) {
  ASSIGN_OR_RETURN(const std::string bytes, ReadFileToString(path));
  ASSIGN_OR_RETURN(const PlyHeader header, ParsePlyHeader(bytes, path));
  size_t vertex_index = header.elements.size();
  for (size_t e = 0; e < header.elements.size(); ++e) {
    if (header.elements[e].name == "vertex") {
      vertex_index = e;
      break;
    }
  }
  if (vertex_index == header.elements.size()) {
    return DataLossError(path + ": the header has no 'element vertex <count>'");
  }
  ASSIGN_OR_RETURN(const VertexLayout layout,
                   FindVertexLayout(header.elements[vertex_index], path));
  return header.ascii ? ReadAsciiVertices(bytes, header, vertex_index, layout, path)
                      : ReadBinaryVertices(bytes, header, vertex_index, layout, path);
}

Result<std::vector<FramePose>> ReadTumTrajectory(const std::string& path) {
  ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  std::istringstream in(text);
  std::vector<FramePose> poses;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    ASSIGN_OR_RETURN(FramePose pose, ParseTumLine(line, path + ":" + std::to_string(number),
                                                  static_cast<int64_t>(poses.size())));
    poses.push_back(pose);
  }
  return poses;
}

}  // namespace colon3r::mapping
