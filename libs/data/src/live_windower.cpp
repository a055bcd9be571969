#include "colon3r/data/live_windower.hpp"

#include <c10/core/GradMode.h>

#include <utility>

namespace colon3r::data {

Status LiveWindowerOptions::Validate() const {
  if (window_frames < 1) {
    return InvalidArgumentError("window.frames = " + std::to_string(window_frames) +
                                ": a live window needs >= 1 frame");
  }
  if (stride < 1 || stride > window_frames) {
    return InvalidArgumentError("map.stride = " + std::to_string(stride) +
                                ": the live window stride must be in [1, window.frames = " +
                                std::to_string(window_frames) + "]");
  }
  PreprocessOptions pre;
  pre.mode = prepare.mode;
  pre.target_size = prepare.image_size;
  pre.patch_size = prepare.patch_size;
  return pre.Validate().WithContext("live window preparation (model.image_size)");
}

Result<LiveWindower> LiveWindower::Create(const LiveWindowerOptions& options,
                                          std::string sequence) {
  RETURN_IF_ERROR(options.Validate());
  LiveWindower windower(options, std::move(sequence));
  windower.until_next_ = options.window_frames;
  return windower;
}

Result<LiveWindower::Prepared> LiveWindower::Prepare(const LiveFrame& frame) const {
  const std::string where = "live frame " + std::to_string(frame.frame_id);
  if (frame.rgb.empty() || frame.rgb.type() != CV_8UC3) {
    return InvalidArgumentError(where + ": expected a non-empty CV_8UC3 RGB image");
  }
  // The one-frame sequence goes through PrepareWindow, WindowDataset's own preparation.
  Sequence one;
  one.name = sequence_;
  one.camera.width = frame.rgb.cols;
  one.camera.height = frame.rgb.rows;
  one.rgb.push_back(frame.rgb);
  auto window = PrepareWindow(one, options_.prepare, frame.frame_id);
  if (!window.ok()) return window.status().WithContext(where);
  return Prepared{window->images[0], frame.frame_id, frame.timestamp_s, frame.capture_ns};
}

Result<std::optional<LiveWindow>> LiveWindower::Add(const LiveFrame& frame) {
  ASSIGN_OR_RETURN(Prepared prepared, Prepare(frame));
  ++frames_;
  const bool restart =
      !buffer_.empty() && (prepared.frame_id <= buffer_.back().frame_id ||
                           !buffer_.back().image.sizes().equals(prepared.image.sizes()));
  if (restart) {
    discarded_ += unwindowed_;
    unwindowed_ = 0;
    buffer_.clear();
    until_next_ = options_.window_frames;
  }
  buffer_.push_back(std::move(prepared));
  if (static_cast<int64_t>(buffer_.size()) > options_.window_frames) buffer_.pop_front();
  ++unwindowed_;
  if (--until_next_ > 0) return std::optional<LiveWindow>();
  until_next_ = options_.stride;
  unwindowed_ = 0;
  return std::optional<LiveWindow>(MakeWindow());
}

LiveWindow LiveWindower::MakeWindow() {
  c10::NoGradGuard no_grad;
  LiveWindow w;
  w.index = windows_++;
  std::vector<at::Tensor> images;
  for (const Prepared& p : buffer_) {
    images.push_back(p.image);
    w.frame_ids.push_back(p.frame_id);
    w.timestamps_s.push_back(p.timestamp_s);
    w.capture_ns.push_back(p.capture_ns);
  }
  w.tensors.sequence = sequence_;
  w.tensors.start = w.frame_ids.front();
  w.tensors.images = at::stack(images).contiguous();
  return w;
}

}  // namespace colon3r::data
