#include "colon3r/adaptation/update_log.hpp"

#include <fmt/format.h>

#include <cmath>

namespace colon3r::adaptation {
namespace {

nlohmann::json FiniteOrNull(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

}  // namespace

nlohmann::json UpdateLogLine(const std::string& mode_name, const GateStats& s,
                             const std::optional<training::GateDecision>& d,
                             std::optional<int64_t> staleness) {
  nlohmann::json j = {{"stage", "adapt"}, {"mode", mode_name}, {"update", s.update}, {"lr", s.lr}};
  j["source_windows"] = s.source_windows;
  j["l_src"] = s.l_src;
  if (s.target) {
    j["target_window"] = s.target_window;
    j["l_cv"] = s.l_cv;
    j["l_anc"] = s.l_anc;
    j["lambda_t"] = s.lambda_t;
    j["s_k"] = s.s_k;
    j["delta_scale"] = FiniteOrNull(s.delta_scale);
    j["w_seq"] = s.w_seq;
    j["rho_n"] = FiniteOrNull(s.rho_n);
    if (!s.w_seq_reason.empty()) j["w_seq_reason"] = s.w_seq_reason;
    if (d) {
      j["action"] = training::GateActionName(d->action);
      j["q"] = d->q;
      j["accepted"] = d->accepted;
      j["rejected"] = d->rejected;
      j["teacher_version"] = d->teacher_version;
    }
    if (staleness) j["staleness"] = *staleness;
  }
  if (s.gradients.measured) {
    const auto norms = [](const GradientNorms& n) {
      return nlohmann::json{{"lora", n.lora}, {"camera", n.camera}, {"depth", n.depth},
                            {"point", n.point}};
    };
    nlohmann::json g = {{"source", norms(s.gradients.source)},
                        {"lora_step", s.gradients.lora_step},
                        {"lora_delta", s.gradients.lora_delta}};
    if (s.target) g["target"] = norms(s.gradients.target);
    j["grad"] = std::move(g);
  }
  j["loss"] = s.loss;
  return j;
}

std::string UpdateSummary(const GateStats& s, const std::optional<training::GateDecision>& d) {
  if (!s.target || !d) return fmt::format("loss {:.4f}", s.loss);
  return fmt::format("loss {:.4f} L_cv {:.4f} S_k {:.3f} {} acc {}/{} v{}", s.loss, s.l_cv, s.s_k,
                     training::GateActionName(d->action), d->accepted, d->accepted + d->rejected,
                     d->teacher_version);
}

}  // namespace colon3r::adaptation
