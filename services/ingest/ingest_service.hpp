// The ingest service: owns the datasets of a run (data.source, data.target), publishes their sizes
// (RunManifest, state QoS) and, when the trainer asks for update k (Control), the windows the
// stateless sampler draws for it: SourceWindow (M_s slots, images + labels + camera) and
// TargetWindow (images + camera; labels never leave this process). In pipelined mode it also
// publishes the windows of the next `prefetch` updates. A repeated request (a higher attempt or a
// restarted trainer) is answered again.
//
// With pipeline.live.kind set it also runs the live path (live_ingest.hpp: capture thread,
// windows on colon3r/LiveWindow); a node whose configuration has no data.source (a mapping-only
// node) runs the live path alone and exits when its stream ends. After the training path is done
// the live stream runs on until it ends or the service is stopped.
#pragma once

#include "colon3r/core/status.hpp"
#include "colon3r/service/runtime.hpp"

namespace colon3r::service {

Status RunIngest(ServiceContext& context);

}  // namespace colon3r::service
