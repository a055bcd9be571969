// The concrete live sources behind LiveSource::Open (live_source.hpp), one file each:
// live_video_source.cpp, live_folder_source.cpp, live_device_source.cpp.
#pragma once

#include <memory>
#include <string>

#include "colon3r/core/status.hpp"
#include "colon3r/data/live_source.hpp"

namespace colon3r::data::internal {

Result<std::unique_ptr<LiveSource>> OpenVideoFileSource(const std::string& uri,
                                                        const LiveSourceOptions& options);
Result<std::unique_ptr<LiveSource>> OpenImageFolderSource(const std::string& uri,
                                                          const LiveSourceOptions& options);
Result<std::unique_ptr<LiveSource>> OpenCaptureSource(const std::string& uri,
                                                      const LiveSourceOptions& options);

// seconds -> a steady_clock duration (rounded to the clock's resolution).
std::chrono::steady_clock::duration SteadySeconds(double seconds);

}  // namespace colon3r::data::internal
