#include "colon3r/adaptation/trainer_state.hpp"

#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>

namespace colon3r::adaptation {

Result<AdaptationState> OpenAdaptationState(const AdaptationRun& run, bool resume) {
  AdaptationState st;
  st.checkpointer = StateCheckpointer(run.state_path, run.fingerprint);
  if (!resume) return st;
  ASSIGN_OR_RETURN(std::optional<adaptation::StateFile> state, st.checkpointer.Read());
  if (!state) return st;
  st.update = state->update;
  st.tensors = std::move(state->tensors);
  if (run.traits.target) {
    ASSIGN_OR_RETURN(const GateMetadata g, ParseGateMetadata(*state, run.state_path));
    st.gate = g.gate;
    st.teacher_weights_update = g.teacher_weights_update;
    // A resumed teacher's gate must be at the state file's update.
    if (st.gate.last_update != st.update) {
      return DataLossError(run.state_path + ": gate state is at update " +
                           std::to_string(st.gate.last_update) + ", the state file at " +
                           std::to_string(st.update));
    }
  }
  return st;
}

Status WriteAdaptationState(const AdaptationState& st, int64_t update,
                            const adaptation::StudentTrainer& student,
                            const adaptation::TeacherState* teacher,
                            const std::optional<training::GateState>& gate) {
  std::vector<std::pair<std::string, at::Tensor>> tensors = student.StateTensors();
  std::map<std::string, std::string> meta;
  if (teacher) {
    for (const auto& [k, t] : teacher->tensors()) tensors.emplace_back("teacher." + k, t.detach());
  }
  if (gate) {
    meta["gate"] = GateMetadataJson({*gate, teacher ? teacher->weights_update() : 0});
  }
  return st.checkpointer.Write(update, tensors, meta);
}

std::map<std::string, std::string> FinalWeightsMetadata(const AdaptationRun& run) {
  return {{"stage", "adapt"}, {"mode", run.name}, {"updates", std::to_string(run.updates)},
          {"init", run.init}};
}

Status RestoreTensors(const model::NamedTensors& params,
                      const std::map<std::string, at::Tensor>& tensors, const std::string& prefix,
                      const std::string& file) {
  c10::NoGradGuard no_grad;
  for (const auto& [key, p] : params) {
    auto it = tensors.find(prefix + key);
    if (it == tensors.end()) {
      return DataLossError(file + ": state has no tensor '" + prefix + key + "'");
    }
    if (it->second.sizes() != p.sizes()) {
      return DataLossError(file + ": tensor '" + prefix + key + "' has shape " +
                           c10::str(it->second.sizes()) + ", the model expects " +
                           c10::str(p.sizes()));
    }
    p.copy_(it->second);
  }
  return OkStatus();
}

}  // namespace colon3r::adaptation
