// Fuzz target: the JSON a service takes from another process or from its own files after a
// restart. The first byte picks the input, the rest is its text:
//   0  the attributes of a trainer's update request (colon3r/Control) -> FromUpdateRequest;
//   1  the attributes of ingest's run manifest (colon3r/RunManifest) -> FromRunManifestMsg;
//   2  the attributes of a reliability map (colon3r/ReliabilityMap) -> FromReliabilityMsg;
//   3  a JSON-lines log as a restarted process finds it (the next byte: the update its state file
//      is at): RunLog::Open cuts it back, and the gate reads every kept line as a decision.
// Properties checked besides "no crash, no exception" (a violation aborts: a finding):
//   - whatever a reader accepts, its writer writes back to something the reader reads as the
//     same values (request, manifest, decision: bit for bit, NaN payloads included);
//   - RunLog::Open keeps exactly the leading lines that have an integer "update" <= the state's
//     update, in order and unchanged, and drops everything from the first line that has not.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "colon3r/adaptation/checkpointer.hpp"
#include "colon3r/core/json_fields.hpp"
#include "colon3r/service/runtime.hpp"
#include "colon3r/service/wire.hpp"
#include "colon3r/transport/names.hpp"
#include "fuzz_target.hpp"

namespace {

using colon3r::JsonFields;
using colon3r::StatusCode;
namespace service = colon3r::service;

void Require(bool ok, const char* what) {
  if (ok) return;
  std::fprintf(stderr, "service_inputs: property violated: %s\n", what);
  std::abort();
}

bool Control(const std::string& attrs) {
  colon3r::transport::ControlMsg m;
  m.command = "update";
  m.update = 7;
  m.attrs_json = attrs;
  auto s = service::FromUpdateRequest(m);
  if (!s.ok()) return false;
  auto again = service::FromUpdateRequest(service::ToUpdateRequest("run", *s));
  Require(again.ok() && again->update == s->update && again->attempt == s->attempt &&
              again->teacher_version == s->teacher_version &&
              again->incarnation == s->incarnation && again->prefetch == s->prefetch,
          "an accepted update request survives a round trip");
  return true;
}

bool Manifest(const std::string& attrs) {
  colon3r::transport::ControlMsg m;
  m.command = "manifest";
  m.attrs_json = attrs;
  auto r = service::FromRunManifestMsg(m);
  if (!r.ok()) return false;
  auto again = service::FromRunManifestMsg(service::ToRunManifestMsg("run", *r));
  Require(again.ok() && again->source_windows == r->source_windows &&
              again->target_windows == r->target_windows && again->frames == r->frames &&
              again->height == r->height && again->width == r->width,
          "an accepted manifest survives a round trip");
  return true;
}

// An unusable map (no tensors) of a 2 x 4 x 6 window: only the attributes vary.
bool Reliability(const std::string& attrs) {
  colon3r::transport::ReliabilityMsg m;
  m.update = 3;
  m.reason = "teacher prediction invalid";
  m.attrs_json = attrs;
  return service::FromReliabilityMsg(colon3r::transport::kReliabilityMapTopic, m, 2, 4, 6).ok();
}

std::vector<std::string> NonEmptyLines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) lines.push_back(line);
  }
  return lines;
}

bool KeptByRunLog(const std::string& line, int64_t keep_through) {
  const auto j = nlohmann::json::parse(line, nullptr, false);
  return !j.is_discarded() && j.is_object() && j.contains("update") &&
         j["update"].is_number_integer() && j["update"].get<int64_t>() <= keep_through;
}

bool Log(int64_t keep_through, const std::string& text) {
  const std::string path = colon3r::fuzz::ScratchFile(text, ".jsonl");
  {
    auto log = colon3r::adaptation::RunLog::Open(path, keep_through);
    Require(log.ok(), "RunLog::Open takes any log");
  }
  std::ifstream in(path, std::ios::binary);
  std::ostringstream kept_text;
  kept_text << in.rdbuf();
  const std::vector<std::string> lines = NonEmptyLines(text), kept = NonEmptyLines(kept_text.str());
  size_t n = 0;
  while (n < lines.size() && KeptByRunLog(lines[n], keep_through)) ++n;
  Require(kept.size() == n, "RunLog keeps the leading lines at or before its update, no more");
  for (size_t i = 0; i < n; ++i) Require(kept[i] == lines[i], "RunLog keeps lines unchanged");

  bool all = true;
  for (size_t i = 0; i < kept.size(); ++i) {
    auto d = service::ParseGateDecisionLine(JsonFields(nlohmann::json::parse(kept[i]),
                                                       path + ":" + std::to_string(i + 1),
                                                       StatusCode::kDataLoss));
    if (!d.ok()) {
      all = false;
      continue;
    }
    auto again = service::ParseGateDecisionLine(
        JsonFields(service::GateDecisionLine(*d), "again", StatusCode::kDataLoss));
    Require(again.ok() && again->update == d->update && again->action == d->action &&
                again->q == d->q && service::DoubleBits(again->s_k) == service::DoubleBits(d->s_k) &&
                service::DoubleBits(again->delta_scale) ==
                    service::DoubleBits(d->delta_scale) &&
                again->teacher_version == d->teacher_version && again->accepted == d->accepted &&
                again->rejected == d->rejected && again->sup_ok == d->sup_ok &&
                again->scale_ok == d->scale_ok,
            "an accepted decision line survives a round trip");
  }
  return all && n == lines.size();
}

}  // namespace

COLON3R_FUZZ_TARGET(service_inputs) {
  if (size < 1) return false;
  const std::string text(reinterpret_cast<const char*>(data) + 1, size - 1);
  switch (data[0] % 4) {
    case 0: return Control(text);
    case 1: return Manifest(text);
    case 2: return Reliability(text);
    default:
      if (text.empty()) return false;
      return Log(static_cast<unsigned char>(text[0]), text.substr(1));
  }
}

// Written by the services' own writers.
COLON3R_FUZZ_SEEDS(service_inputs) {
  service::ControlState request;
  request.update = 7;
  request.attempt = 1;
  request.teacher_version = 2;
  request.incarnation = 123456789;
  request.prefetch = 2;
  colon3r::adaptation::ReliabilityMap map;
  map.update = 3;
  map.frames = 2;
  map.height = 4;
  map.width = 6;
  map.weights_update = 2;
  map.teacher_invalid_reason = "depth not finite";
  map.window_median_depth = 4.25;
  std::string log;
  int64_t accepted = 0;
  for (int64_t k = 1; k <= 4; ++k) {
    colon3r::training::GateDecision d;
    d.update = k;
    d.action = k <= 2 ? colon3r::training::GateAction::kHold
                      : (k == 3 ? colon3r::training::GateAction::kSync
                                : colon3r::training::GateAction::kAccept);
    d.q = k == 4;
    d.s_k = k == 1 ? std::nan("") : 0.1 * k;
    d.delta_scale = 0.01 * k;
    accepted += k == 4;
    d.teacher_version = k >= 3 ? 1 + accepted : 0;
    d.accepted = accepted;
    d.sup_ok = d.scale_ok = true;
    log += service::GateDecisionLine(d).dump() + "\n";
  }
  return {{"control.txt", std::string(1, '\0') + service::ToUpdateRequest("run", request).attrs_json},
          {"manifest.txt",
           std::string(1, '\1') + service::ToRunManifestMsg("run", {12, 4, 2, 4, 6}).attrs_json},
          {"reliability.txt",
           std::string(1, '\2') + service::ToReliabilityMsg("run", map).attrs_json},
          {"gate_log.txt", std::string(1, '\3') + std::string(1, '\4') + log}};
}
