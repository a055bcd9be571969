// `colon3r eval-map --map DIR --data D --format F [--json] [--coverage-threshold-cm X]
//  [--gt-voxel-cm X] [--timestamp-tolerance-s X] [--gt-frame-period-s X]`: map quality against
// ground truth (mapping/map_evaluation.hpp): ATE after Sim(3) alignment, chamfer distance of the
// fused cloud to the seen ground-truth surface, coverage within 2 mm.
//
// DIR is one map directory (map.ply + trajectory.txt, map_io.hpp) of the single sequence D, or a
// folder of map directories DIR/<sequence>/, each matched to the sequence of D with the same path
// relative to D (or, failing that, the same folder name); then every sequence is reported and
// the mean. Markdown on stdout, or with --json one object whose keys `ate`, `chamfer` (cm) and
// `coverage` (fraction) are those of the map (or the means), plus `sequences` for several maps.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "colon3r/core/logging.hpp"
#include "colon3r/data/window_dataset.hpp"
#include "colon3r/data/windows.hpp"
#include "colon3r/mapping/map_evaluation.hpp"
#include "colon3r/mapping/map_io.hpp"
#include "commands.hpp"

namespace colon3r::cli {
namespace {

namespace fs = std::filesystem;

// Frames read at once: bounds memory on full-resolution sequences.
constexpr int64_t kChunkFrames = 16;

struct MapJob {
  std::string name;      // sequence path relative to --data ("" -> its folder name)
  std::string map_dir;   // holds map.ply and trajectory.txt
  std::string sequence;  // sequence path on disk
};

struct MapResult {
  std::string name;
  mapping::MapQuality quality;
};

std::string Relative(const std::string& path, const std::string& root) {
  const std::string rel = fs::path(path).lexically_relative(root).generic_string();
  return rel.empty() || rel == "." ? fs::path(path).filename().string() : rel;
}

std::string JoinNames(const std::vector<std::string>& sequences, const std::string& root) {
  std::string out;
  for (const std::string& s : sequences) out += (out.empty() ? "" : ", ") + Relative(s, root);
  return out;
}

// Map directories under `dir` (one or two levels down), sorted.
std::vector<std::string> MapSubfolders(const std::string& dir) {
  std::vector<std::string> found;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (it.depth() >= 1) it.disable_recursion_pending();
    if (it->is_directory() && fs::exists(it->path() / "map.ply")) found.push_back(it->path());
  }
  std::sort(found.begin(), found.end());
  return found;
}

// The sequence the map folder `rel` (relative to --map) is of: root/rel when that reads as a
// sequence, else the one of `sequences` with that relative path or folder name.
Result<std::string> MatchSequence(const std::string& rel, const std::vector<std::string>& sequences,
                                  const std::string& root, const std::string& map_dir,
                                  data::DatasetFormat format) {
  const std::string direct = (fs::path(root) / rel).string();
  if (auto frames = data::CountDatasetFrames(format, direct); frames.ok() && *frames > 0) {
    return direct;
  }
  std::vector<std::string> by_name;
  for (const std::string& s : sequences) {
    if (Relative(s, root) == rel) return s;
    if (fs::path(s).filename() == fs::path(rel).filename()) by_name.push_back(s);
  }
  if (by_name.size() == 1) return by_name.front();
  return NotFoundError(
      "map folder " + (fs::path(map_dir) / rel).string() + " " +
      (by_name.empty() ? "matches no sequence" : "matches several sequences") + " of --data " +
      root + " (sequences: " + JoinNames(by_name.empty() ? sequences : by_name, root) + ")");
}

Result<std::vector<MapJob>> ListJobs(const std::string& map_dir, const std::string& root,
                                     data::DatasetFormat format) {
  auto sequences = data::DiscoverSequences(format, root);
  if (!sequences.ok()) return sequences.status().WithContext("--data " + root);
  if (fs::exists(fs::path(map_dir) / "map.ply")) {
    if (sequences->size() != 1) {
      return InvalidArgumentError(
          "--map " + map_dir + " is one map (map.ply) but --data " + root + " holds " +
          std::to_string(sequences->size()) + " sequences (" + JoinNames(*sequences, root) +
          "): give one sequence, or a folder with one map sub-folder per sequence");
    }
    return std::vector<MapJob>{{Relative(sequences->front(), root), map_dir, sequences->front()}};
  }
  const std::vector<std::string> folders = MapSubfolders(map_dir);
  if (folders.empty()) {
    return NotFoundError("--map " + map_dir + ": no map.ply there and no sub-folder holding one");
  }
  std::vector<MapJob> jobs;
  for (const std::string& folder : folders) {
    const std::string rel = fs::path(folder).lexically_relative(map_dir).generic_string();
    ASSIGN_OR_RETURN(const std::string sequence,
                     MatchSequence(rel, *sequences, root, map_dir, format));
    jobs.push_back({Relative(sequence, root), folder, sequence});
  }
  for (const std::string& s : *sequences) {
    const bool mapped = std::any_of(jobs.begin(), jobs.end(),
                                    [&](const MapJob& j) { return j.sequence.rfind(s, 0) == 0; });
    if (!mapped) {
      GetLogger("eval-map")->warn("sequence {} has no map under {}: not evaluated", s, map_dir);
    }
  }
  return jobs;
}

// The ground truth of one sequence, read in chunks of kChunkFrames.
Result<mapping::MapGroundTruth> ReadGroundTruth(data::DatasetFormat format, const MapJob& job,
                                                const mapping::MapEvalOptions& options) {
  ASSIGN_OR_RETURN(const int64_t frames, data::CountDatasetFrames(format, job.sequence));
  mapping::MapGroundTruthBuilder builder(options.gt_sample_voxel_cm, options.gt_frame_period_s);
  for (int64_t start = 0; start < frames; start += kChunkFrames) {
    ASSIGN_OR_RETURN(
        const data::Sequence chunk,
        data::ReadDataset(format, job.sequence, {start, std::min(kChunkFrames, frames - start)}));
    RETURN_IF_ERROR(builder.Add(chunk));
  }
  return builder.Build(job.name);
}

Result<mapping::MapQuality> EvaluateJob(data::DatasetFormat format, const MapJob& job,
                                        const mapping::MapEvalOptions& options) {
  const std::string ply = (fs::path(job.map_dir) / "map.ply").string();
  const std::string tum = (fs::path(job.map_dir) / "trajectory.txt").string();
  for (const std::string& file : {ply, tum}) {
    if (!fs::exists(file)) {
      return NotFoundError(file + " not found: a map directory holds map.ply and trajectory.txt");
    }
  }
  ASSIGN_OR_RETURN(const mapping::FusedCloud cloud, mapping::ReadPointCloudPly(ply));
  ASSIGN_OR_RETURN(const std::vector<mapping::FramePose> trajectory,
                   mapping::ReadTumTrajectory(tum));
  auto gt = ReadGroundTruth(format, job, options);
  if (!gt.ok()) return gt.status().WithContext("--data " + job.sequence);
  auto quality = mapping::EvaluateMap(cloud, trajectory, *gt, options);
  if (!quality.ok()) return quality.status().WithContext(job.map_dir);
  return quality;
}

nlohmann::json QualityJson(const mapping::MapQuality& q) {
  return {{"ate", q.ate_cm},
          {"chamfer", q.chamfer_cm},
          {"coverage", q.coverage},
          {"ate_max", q.ate_max_cm},
          {"accuracy", q.accuracy_cm},
          {"completeness", q.completeness_cm},
          {"frames_matched", q.frames_matched},
          {"trajectory_frames", q.trajectory_frames},
          {"gt_frames", q.gt_frames},
          {"map_points", q.map_points},
          {"gt_points", q.gt_points},
          {"scale", q.gt_from_map.s}};
}

// Unweighted means over the maps of the metrics (counts summed).
mapping::MapQuality Mean(const std::vector<MapResult>& results) {
  mapping::MapQuality m;
  const double n = static_cast<double>(results.size());
  for (const MapResult& r : results) {
    const mapping::MapQuality& q = r.quality;
    m.ate_cm += q.ate_cm / n;
    m.ate_max_cm = std::max(m.ate_max_cm, q.ate_max_cm);
    m.chamfer_cm += q.chamfer_cm / n;
    m.accuracy_cm += q.accuracy_cm / n;
    m.completeness_cm += q.completeness_cm / n;
    m.coverage += q.coverage / n;
    m.frames_matched += q.frames_matched;
    m.trajectory_frames += q.trajectory_frames;
    m.gt_frames += q.gt_frames;
    m.map_points += q.map_points;
    m.gt_points += q.gt_points;
  }
  return m;
}

std::string MarkdownRow(const std::string& name, const mapping::MapQuality& q) {
  char row[512];
  std::snprintf(
      row, sizeof(row), "| %s | %.3f | %.3f | %.3f | %.3f | %.1f | %lld / %lld | %lld | %lld |\n",
      name.c_str(), q.ate_cm, q.chamfer_cm, q.accuracy_cm, q.completeness_cm, 100.0 * q.coverage,
      static_cast<long long>(q.frames_matched), static_cast<long long>(q.trajectory_frames),
      static_cast<long long>(q.map_points), static_cast<long long>(q.gt_points));
  return row;
}

// `one_map`: --map is one map directory (the JSON is that map's); else a folder of them (the
// JSON holds the means and `sequences`).
void Print(const std::vector<MapResult>& results, const mapping::MapEvalOptions& options,
           bool one_map, bool json) {
  const mapping::MapQuality mean = Mean(results);
  if (json) {
    nlohmann::json out = one_map ? QualityJson(results.front().quality) : QualityJson(mean);
    out["coverage_threshold_cm"] = options.coverage_threshold_cm;
    out["gt_voxel_cm"] = options.gt_sample_voxel_cm;
    if (one_map) out["sequence"] = results.front().name;
    for (const MapResult& r : results) {
      if (one_map) break;
      nlohmann::json one = QualityJson(r.quality);
      one["sequence"] = r.name;
      out["sequences"].push_back(one);
    }
    std::printf("%s\n", out.dump(2).c_str());
  } else {
    std::printf(
        "| sequence | ATE (cm) | chamfer (cm) | accuracy (cm) | completeness (cm) | "
        "coverage @ %.1f mm (%%) | frames matched | map points | GT points |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        10.0 * options.coverage_threshold_cm);
    for (const MapResult& r : results) std::printf("%s", MarkdownRow(r.name, r.quality).c_str());
    if (results.size() > 1) std::printf("%s", MarkdownRow("**mean**", mean).c_str());
  }
  std::fflush(stdout);
}

Result<mapping::MapEvalOptions> OptionsFromFlags(const Flags& flags) {
  mapping::MapEvalOptions options;
  ASSIGN_OR_RETURN(options.coverage_threshold_cm, flags.GetDouble("coverage-threshold-cm"));
  ASSIGN_OR_RETURN(options.gt_sample_voxel_cm, flags.GetDouble("gt-voxel-cm"));
  ASSIGN_OR_RETURN(options.timestamp_tolerance_s, flags.GetDouble("timestamp-tolerance-s"));
  ASSIGN_OR_RETURN(options.gt_frame_period_s, flags.GetDouble("gt-frame-period-s"));
  RETURN_IF_ERROR(options.Validate());
  return options;
}

Status RunEvalMap(const Flags& flags) {
  auto log = GetLogger("eval-map");
  auto format = data::ResolveDatasetFormat(flags.Get("format"), flags.Get("data"));
  if (!format.ok()) return format.status().WithContext("--format");
  ASSIGN_OR_RETURN(const mapping::MapEvalOptions options, OptionsFromFlags(flags));
  const std::string map_dir = flags.Get("map");
  if (!fs::is_directory(map_dir)) return NotFoundError("--map " + map_dir + ": not a directory");
  ASSIGN_OR_RETURN(const std::vector<MapJob> jobs, ListJobs(map_dir, flags.Get("data"), *format));
  std::vector<MapResult> results;
  for (const MapJob& job : jobs) {
    ASSIGN_OR_RETURN(const mapping::MapQuality quality, EvaluateJob(*format, job, options));
    log->info(
        "eval-map {}: ate={:.3f} cm chamfer={:.3f} cm coverage={:.3f} matched={}/{} "
        "points={} gt_points={} scale={:.4f}",
        job.name, quality.ate_cm, quality.chamfer_cm, quality.coverage, quality.frames_matched,
        quality.trajectory_frames, quality.map_points, quality.gt_points, quality.gt_from_map.s);
    results.push_back({job.name, quality});
  }
  Print(results, options, fs::exists(fs::path(map_dir) / "map.ply"), flags.GetSwitch("json"));
  return OkStatus();
}

}  // namespace

Command EvalMapCommand() {
  return {
      "eval-map",
      "map quality against ground truth: ATE after Sim(3) alignment, chamfer distance to the seen "
      "surface, coverage within 2 mm",
      "colon3r eval-map --map DIR --data D [--format c3vd|simcol3d|video] [--json] "
      "[--coverage-threshold-cm X] [--gt-voxel-cm X] [--timestamp-tolerance-s X] "
      "[--gt-frame-period-s X]",
      {
          {"map", "a map directory (map.ply, trajectory.txt) or a folder of them, one per sequence",
           false, true, ""},
          {"data", "the ground truth: a sequence, or a folder of sequences", false, true, ""},
          {"format", "dataset layout: c3vd, simcol3d or video (default: detected)", false, false, ""},
          {"json", "print one JSON object (ate, chamfer in cm; coverage as a fraction)", true,
           false, ""},
          {"coverage-threshold-cm", "a GT surface sample is covered within this distance", false,
           false, "0.2"},
          {"gt-voxel-cm", "voxel edge of the GT surface samples", false, false, "0.1"},
          {"timestamp-tolerance-s", "largest timestamp difference of a trajectory / GT match",
           false, false, "0.005"},
          {"gt-frame-period-s",
           "GT frame i is at i times this when the data has no timestamps (1: the frame index, as "
           "`colon3r reconstruct` writes)",
           false, false, "1"},
      },
      &RunEvalMap};
}

}  // namespace colon3r::cli
