#include "colon3r/core/config.hpp"

#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/text_format.h>

#include <fstream>
#include <sstream>
#include <set>
#include <string>
#include <utility>

#include "colon3r/core/logging.hpp"
#include "colon3r/idl/colon3r_config.pb.h"

namespace colon3r {
namespace {

namespace pb = google::protobuf;

class CollectingErrors : public pb::io::ErrorCollector {
 public:
  CollectingErrors(std::string file, std::string_view text) : file_(std::move(file)), text_(text) {}
  // Quotes the offending line so that the field is named even where protobuf's message is not.
  void AddError(int line, pb::io::ColumnNumber column, const std::string& message) override {
    if (!first_.empty()) return;
    std::ostringstream os;
    os << file_ << ":" << (line + 1) << ":" << (column + 1) << ": " << message;
    const std::string quoted = LineText(line);
    if (!quoted.empty()) os << " (in `" << quoted << "`)";
    first_ = os.str();
  }
  void AddWarning(int line, pb::io::ColumnNumber column, const std::string& message) override {}
  const std::string& first() const { return first_; }

 private:
  std::string LineText(int line) const {
    size_t begin = 0;
    for (int i = 0; i < line && begin != std::string_view::npos; ++i) {
      begin = text_.find('\n', begin);
      if (begin != std::string_view::npos) ++begin;
    }
    if (begin == std::string_view::npos || begin >= text_.size()) return "";
    const size_t end = text_.find('\n', begin);
    std::string_view l = text_.substr(begin, end == std::string_view::npos ? end : end - begin);
    while (!l.empty() && (l.front() == ' ' || l.front() == '\t')) l.remove_prefix(1);
    return std::string(l.substr(0, 120));
  }
  std::string file_;
  std::string_view text_;
  std::string first_;
};

void CollectLines(const pb::Message& message, const pb::TextFormat::ParseInfoTree* tree,
                  const std::string& prefix, std::map<std::string, int>* lines) {
  const pb::Reflection* reflection = message.GetReflection();
  std::vector<const pb::FieldDescriptor*> fields;
  reflection->ListFields(message, &fields);
  for (const pb::FieldDescriptor* field : fields) {
    const int count = field->is_repeated() ? reflection->FieldSize(message, field) : 1;
    for (int i = 0; i < count; ++i) {
      std::string path = prefix + field->name();
      if (field->is_repeated()) path += "[" + std::to_string(i) + "]";
      const pb::TextFormat::ParseLocation location =
          tree->GetLocation(field, field->is_repeated() ? i : -1);
      if (location.line >= 0) (*lines)[path] = location.line + 1;
      if (field->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
        const pb::TextFormat::ParseInfoTree* nested =
            tree->GetTreeForNested(field, field->is_repeated() ? i : -1);
        if (nested == nullptr) continue;
        const pb::Message& child = field->is_repeated()
                                       ? reflection->GetRepeatedMessage(message, field, i)
                                       : reflection->GetMessage(message, field);
        CollectLines(child, nested, path + ".", lines);
      }
    }
  }
}

}  // namespace

int TextProtoLocations::LineOf(std::string_view field) const {
  std::string path(field);
  while (!path.empty()) {
    if (auto it = lines_.find(path); it != lines_.end()) return it->second;
    const size_t dot = path.find_last_of('.');
    if (dot == std::string::npos) break;
    path.resize(dot);
  }
  return 0;
}

Status TextProtoLocations::ViolationError(const FieldViolation& violation,
                                          const pb::Message* message) const {
  std::ostringstream os;
  os << file_;
  if (const int line = LineOf(violation.field); line > 0) os << ":" << line;
  os << ": " << violation.field;
  if (message != nullptr) {
    const std::string value = FieldValueText(*message, violation.field);
    if (!value.empty()) os << " = " << value;
  }
  os << ": " << violation.problem;
  return InvalidArgumentError(os.str());
}

std::string FieldValueText(const pb::Message& message, std::string_view field) {
  const pb::Message* current = &message;
  std::string_view rest = field;
  while (true) {
    const size_t dot = rest.find('.');
    const std::string_view part = rest.substr(0, dot);
    const pb::FieldDescriptor* descriptor =
        current->GetDescriptor()->FindFieldByName(std::string(part));
    if (descriptor == nullptr || descriptor->is_repeated()) return "";
    const pb::Reflection* reflection = current->GetReflection();
    if (dot == std::string_view::npos) {
      std::string text;
      pb::TextFormat::PrintFieldValueToString(*current, descriptor, -1, &text);
      return text;
    }
    if (descriptor->cpp_type() != pb::FieldDescriptor::CPPTYPE_MESSAGE) return "";
    current = &reflection->GetMessage(*current, descriptor);
    rest = rest.substr(dot + 1);
  }
}

Result<TextProtoLocations> ParseTextProto(std::string_view text, const std::string& file,
                                          pb::Message* message) {
  message->Clear();
  CollectingErrors errors(file, text);
  pb::TextFormat::ParseInfoTree tree;
  pb::TextFormat::Parser parser;
  parser.RecordErrorsTo(&errors);
  parser.WriteLocationsTo(&tree);
  parser.AllowUnknownField(false);
  parser.AllowUnknownExtension(false);
  if (!parser.ParseFromString(std::string(text), message)) {
    return InvalidArgumentError(errors.first().empty() ? file + ": cannot parse as " +
                                                             message->GetTypeName()
                                                       : errors.first());
  }
  std::map<std::string, int> lines;
  CollectLines(*message, &tree, "", &lines);
  return TextProtoLocations(file, std::move(lines));
}

Result<TextProtoLocations> ReadTextProtoFile(const std::string& path, pb::Message* message) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(path + ": cannot open configuration file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) return IoError(path + ": read failed");
  return ParseTextProto(text.str(), path, message);
}

namespace {

bool IsDeviceName(const std::string& text, bool allow_empty) {
  return text.empty() ? allow_empty : ParseDeviceName(text, "").ok();
}

}  // namespace

Result<DeviceName> ParseDeviceName(const std::string& text, const std::string& field) {
  if (text == "cpu") return DeviceName{};
  if (text == "cuda") return DeviceName{true, -1};
  const std::string digits = text.rfind("cuda:", 0) == 0 ? text.substr(5) : "";
  const bool number = !digits.empty() && digits.size() <= 3 &&
                      digits.find_first_not_of("0123456789") == std::string::npos;
  if (!number || std::stoi(digits) > 63) {
    return InvalidArgumentError(field + " = \"" + text + "\": expected cpu, cuda or cuda:N");
  }
  return DeviceName{true, std::stoi(digits)};
}

std::vector<FieldViolation> ValidateConfig(const config::Colon3rConfig& c) {
  std::vector<FieldViolation> v;
  auto require = [&v](bool ok, const std::string& field, const char* problem) {
    if (!ok) v.push_back({field, problem});
  };
  require(ParseLogLevel(c.logging().level()).ok(), "logging.level",
          "must be one of trace, debug, info, warn, error, critical, off");
  require(c.window().frames() >= 2, "window.frames", "must be >= 2 (cross-view needs pairs)");
  require(c.window().image_size() > 0 && c.window().image_size() % 14 == 0, "window.image_size",
          "must be a positive multiple of the patch size 14");
  require(c.optimizer().peak_lr() > 0, "optimizer.peak_lr", "must be > 0");
  require(c.optimizer().weight_decay() >= 0, "optimizer.weight_decay", "must be >= 0");
  require(c.optimizer().warmup_updates() >= 0, "optimizer.warmup_updates", "must be >= 0");
  require(c.lora().rank() >= 1, "lora.rank", "must be >= 1");
  require(c.lora().alpha() > 0, "lora.alpha", "must be > 0");
  require(c.lora().last_global_blocks() >= 0, "lora.last_global_blocks", "must be >= 0");
  require(c.source().updates() >= 0, "source.updates", "must be >= 0");
  const auto& a = c.adaptation();
  require(a.updates() >= 0, "adaptation.updates", "must be >= 0");
  require(a.source_microbatches() >= 1, "adaptation.source_microbatches", "must be >= 1");
  require(a.lambda_t_start() >= 0, "adaptation.lambda_t_start", "must be >= 0");
  require(a.lambda_t_end() >= a.lambda_t_start(), "adaptation.lambda_t_end",
          "must be >= adaptation.lambda_t_start");
  require(a.lambda_anc() >= 0, "adaptation.lambda_anc", "must be >= 0");
  require(a.reference_cache_windows() >= 1, "adaptation.reference_cache_windows", "must be >= 1");
  require(a.gate().hold_updates() >= 0, "adaptation.gate.hold_updates", "must be >= 0");
  require(a.gate().ema_momentum() >= 0 && a.gate().ema_momentum() < 1,
          "adaptation.gate.ema_momentum", "must be in [0, 1)");
  require(a.gate().tau_sup() >= 0 && a.gate().tau_sup() <= 1, "adaptation.gate.tau_sup",
          "must be in [0, 1] (a mean reliability weight)");
  require(a.gate().tau_scale() >= 0, "adaptation.gate.tau_scale", "must be >= 0");
  require(IsDeviceName(c.run().device(), false), "run.device", "must be cpu, cuda or cuda:N (N <= 63)");
  require(c.run().precision() == "f32" || c.run().precision() == "bf16" ||
              c.run().precision() == "bf16-heads",
          "run.precision",
          "must be f32, bf16 (CUDA autocast of the aggregator) or bf16-heads (and of the DPT "
          "heads)");
  const auto& r = c.reliability();
  require(r.beta() >= 0 && r.beta() <= 1, "reliability.beta", "must be in [0, 1]");
  require(r.rho_min() > 0, "reliability.rho_min", "must be > 0");
  require(r.rho_max() >= r.rho_min(), "reliability.rho_max", "must be >= reliability.rho_min");
  require(r.min_pair_coverage() >= 0 && r.min_pair_coverage() <= 1,
          "reliability.min_pair_coverage", "must be in [0, 1]");
  require(r.occlusion_ratio() >= 1, "reliability.occlusion_ratio", "must be >= 1");
  require(r.border_px() >= 0, "reliability.border_px", "must be >= 0");
  const auto& p = c.pipeline();
  require(p.mode() == "lockstep" || p.mode() == "pipelined", "pipeline.mode",
          "must be lockstep or pipelined");
  require(p.domain_id() <= 230, "pipeline.domain_id", "must be in [0, 230] (DDSI port range)");
  require(p.prefetch() >= 0, "pipeline.prefetch", "must be >= 0");
  for (const auto& [service, field] :
       {std::pair{&p.ingest(), "pipeline.ingest.device"},
        std::pair{&p.teacher(), "pipeline.teacher.device"},
        std::pair{&p.reliability(), "pipeline.reliability.device"},
        std::pair{&p.student(), "pipeline.student.device"},
        std::pair{&p.gate(), "pipeline.gate.device"},
        std::pair{&p.mapper(), "pipeline.mapper.device"}}) {
    require(IsDeviceName(service->device(), true), field,
            "must be empty (run.device), cpu, cuda or cuda:N (N <= 63)");
  }
  require(p.max_staleness() >= 0, "pipeline.max_staleness", "must be >= 0");
  require(p.teacher_sync_every() >= 1, "pipeline.teacher_sync_every", "must be >= 1");
  require(p.max_staleness() >= p.teacher_sync_every() - 1, "pipeline.max_staleness",
          "must be >= pipeline.teacher_sync_every - 1 (else the teacher waits for a snapshot "
          "the trainer only sends later)");
  require(p.startup_timeout_s() > 0, "pipeline.startup_timeout_s", "must be > 0");
  require(p.request_timeout_s() > 0, "pipeline.request_timeout_s", "must be > 0");
  require(p.max_restarts() >= 0, "pipeline.max_restarts", "must be >= 0");
  require(p.restart_backoff_s() >= 0, "pipeline.restart_backoff_s", "must be >= 0");
  require(p.heartbeat_timeout_s() > 0, "pipeline.heartbeat_timeout_s", "must be > 0");
  const auto& live = p.live();
  require(live.kind().empty() || live.kind() == "video_file" || live.kind() == "image_folder" ||
              live.kind() == "capture",
          "pipeline.live.kind", "must be empty, video_file, image_folder or capture");
  require(live.kind().empty() || !live.uri().empty(), "pipeline.live.uri",
          "must name the source when pipeline.live.kind is set");
  require(live.fps() >= 0, "pipeline.live.fps", "must be >= 0");
  require(live.queue_frames() >= 1, "pipeline.live.queue_frames", "must be >= 1");
  require(live.idle_timeout_s() > 0, "pipeline.live.idle_timeout_s", "must be > 0");
  require(live.max_frames() >= 0, "pipeline.live.max_frames", "must be >= 0");
  require(p.dashboard().port() >= 0 && p.dashboard().port() <= 65535, "pipeline.dashboard.port",
          "must be in [0, 65535]");
  require(!p.dashboard().bind().empty(), "pipeline.dashboard.bind", "must be an address");
  const auto& m = c.map();
  require(m.stride() >= 0 && m.stride() < c.window().frames(), "map.stride",
          "must be in [0, window.frames) (consecutive windows must share frames)");
  require(m.confidence_quantile() >= 0 && m.confidence_quantile() < 1,
          "map.confidence_quantile", "must be in [0, 1)");
  require(m.voxel_cm() > 0, "map.voxel_cm", "must be > 0");
  require(m.max_points() >= 1000, "map.max_points", "must be >= 1000");
  require(m.ransac_iterations() >= 1, "map.ransac_iterations", "must be >= 1");
  require(m.inlier_fraction() > 0, "map.inlier_fraction", "must be > 0");
  require(m.min_correspondences() >= 3, "map.min_correspondences", "must be >= 3");
  require(m.max_correspondences() >= m.min_correspondences(), "map.max_correspondences",
          "must be >= map.min_correspondences");
  require(m.tsdf_voxel_cm() > 0, "map.tsdf_voxel_cm", "must be > 0");
  require(m.tsdf_truncation_cm() > m.tsdf_voxel_cm(), "map.tsdf_truncation_cm",
          "must be > map.tsdf_voxel_cm");
  require(m.write_every() >= 0, "map.write_every", "must be >= 0");
  const auto& dp = p.data_parallel();
  require(dp.ranks() >= 1 && dp.ranks() <= 1024, "pipeline.data_parallel.ranks",
          "must be in [1, 1024]");
  require(dp.timeout_s() > 0, "pipeline.data_parallel.timeout_s", "must be > 0");
  require(dp.store().rfind(':') != std::string::npos && dp.store().rfind(':') > 0,
          "pipeline.data_parallel.store", "must be host:port");
  const auto& st = c.study();
  std::set<std::string> set_names;
  for (int i = 0; i < st.eval_size(); ++i) {
    const auto& e = st.eval(i);
    const std::string f = "study.eval[" + std::to_string(i) + "]";
    require(!e.name().empty() && e.name().find_first_of("/\\ ") == std::string::npos,
            f + ".name", "must be a name without '/', '\\' or spaces (it names files)");
    require(set_names.insert(e.name()).second, f + ".name", "must be unique among study.eval");
    require(e.role() == "source" || e.role() == "target", f + ".role",
            "must be \"source\" or \"target\"");
    require(!e.data().root().empty(), f + ".data.root", "must name a dataset folder");
  }
  require(st.bootstrap_resamples() >= 100, "study.bootstrap_resamples", "must be >= 100");
  if (st.has_select()) {
    const auto& sel = st.select();
    const std::string& f = sel.field();
    // Stage-2 settings only: stage 1 (source.*, model.*, data.*) is shared by every candidate.
    const bool stage2 = f.rfind("adaptation.", 0) == 0 || f.rfind("optimizer.", 0) == 0 ||
                        f.rfind("lora.", 0) == 0 || f.rfind("reliability.", 0) == 0;
    require(stage2, "study.select.field",
            "must be a stage-2 setting (adaptation.*, optimizer.*, lora.*, reliability.*)");
    require(sel.values_size() >= 2, "study.select.values", "must list at least two values");
    require(st.has_validation() && !st.validation().root().empty(), "study.validation.root",
            "must name the validation split that study.select chooses on");
  }
  return v;
}

Status LoadConfig(const std::string& path, config::Colon3rConfig* config) {
  ASSIGN_OR_RETURN(TextProtoLocations locations, ReadTextProtoFile(path, config));
  const std::vector<FieldViolation> violations = ValidateConfig(*config);
  if (!violations.empty()) return locations.ViolationError(violations.front(), config);
  return OkStatus();
}

}  // namespace colon3r
