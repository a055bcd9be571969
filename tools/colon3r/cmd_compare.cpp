// `colon3r compare --row LABEL=metrics.json [--row ...]`: one Markdown table per evaluation set
// from the metrics.json files `colon3r eval --out` writes. A label "model/set" puts the row into
// the table of "set" (in first-appearance order); a label without '/' goes into one table.
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "commands.hpp"

namespace colon3r::cli {
namespace {

struct Column {
  const char* key;
  const char* header;
  double scale;  // delta1 as a percentage
};
constexpr Column kColumns[] = {
    {"abs_rel", "AbsRel", 1},          {"delta1", "delta_1 (%)", 100},
    {"pointmap_l2", "L2", 1},          {"pointmap_p95", "p95", 1},
    {"rpe_rot_deg", "RPE-rot (deg)", 1}, {"rpe_trans", "RPE-trans (cm)", 1},
    {"cv", "CV (cm)", 1},
};

Status RunCompare(const Flags& flags) {
  const std::vector<std::string> rows = flags.GetAll("row");
  if (rows.empty()) return InvalidArgumentError("--row: give at least one LABEL=metrics.json");
  std::vector<std::string> sets;
  std::map<std::string, std::vector<std::pair<std::string, nlohmann::json>>> tables;
  for (const std::string& row : rows) {
    const auto eq = row.find('=');
    if (eq == std::string::npos || eq == 0) {
      return InvalidArgumentError("--row '" + row + "': expected LABEL=metrics.json");
    }
    const std::string label = row.substr(0, eq), path = row.substr(eq + 1);
    std::ifstream in(path);
    if (!in) return NotFoundError("--row " + label + ": cannot read '" + path + "'");
    nlohmann::json j = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded() || !j.is_object()) {
      return DataLossError("--row " + label + ": '" + path + "' is not a metrics JSON object");
    }
    const auto slash = label.find('/');
    const std::string model = slash == std::string::npos ? label : label.substr(0, slash);
    const std::string set = slash == std::string::npos ? "" : label.substr(slash + 1);
    if (!tables.count(set)) sets.push_back(set);
    tables[set].emplace_back(model, std::move(j));
  }
  std::ostringstream out;
  for (const std::string& set : sets) {
    if (!set.empty()) out << "\n**held-out " << set << "**\n\n";
    const auto& entries = tables[set];
    std::vector<const Column*> present;
    for (const Column& c : kColumns) {
      for (const auto& [model, j] : entries) {
        if (j.contains(c.key)) {
          present.push_back(&c);
          break;
        }
      }
    }
    out << "| model |";
    for (const Column* c : present) out << " " << c->header << " |";
    out << " windows |\n|---|";
    for (size_t i = 0; i < present.size(); ++i) out << "---|";
    out << "---|\n";
    for (const auto& [model, j] : entries) {
      out << "| " << model << " |";
      for (const Column* c : present) {
        char cell[64] = "–";
        if (j.contains(c->key) && j[c->key].is_number()) {
          std::snprintf(cell, sizeof(cell), "%.4f", j[c->key].get<double>() * c->scale);
          if (c->scale == 100) std::snprintf(cell, sizeof(cell), "%.2f", j[c->key].get<double>() * 100);
        } else if (j.contains(c->key)) {
          std::snprintf(cell, sizeof(cell), "n/a");
        }
        out << " " << cell << " |";
      }
      out << " " << (j.contains("windows") ? j["windows"].dump() : "?") << " |\n";
    }
  }
  std::fputs(out.str().c_str(), stdout);
  return OkStatus();
}

}  // namespace

Command CompareCommand() {
  return {"compare",
          "one Markdown table per evaluation set from `colon3r eval --out` metrics.json files",
          "colon3r compare --row MODEL/SET=metrics.json [--row ...]",
          {{"row", "LABEL=metrics.json; LABEL model/set groups rows by set (repeatable)", false,
            true, ""}},
          &RunCompare};
}

}  // namespace colon3r::cli
