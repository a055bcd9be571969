// The fixture of the distributed-run tests (services_test.cpp, dashboard_test.cpp): simulated
// data, a Theta_0 and the single-process `colon3r adapt` result, built once under the build tree;
// a tiny configuration per test on a private DDS domain; helpers to read the run's files.
#pragma once

#include <ATen/ATen.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "cli_test_util.hpp"
#include "colon3r/core/file_util.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/tensor/tensor_io.hpp"
#include "colon3r/testing/command.hpp"
#include "colon3r/testing/paths.hpp"

namespace colon3r {

namespace fs = std::filesystem;
using ::colon3r::testing::Cli;
using ::colon3r::testing::CommandResult;
using ::colon3r::testing::RunCommand;
using ::colon3r::testing::TempDir;

inline constexpr int kUpdates = 10;

inline std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

inline size_t Lines(const std::string& path) {
  const std::string text = ReadFile(path);
  return static_cast<size_t>(std::count(text.begin(), text.end(), '\n'));
}

// Joins a thread running a launch when the test leaves early (a failed ASSERT): the launch
// finishes or fails within its own timeouts and stops its services, so nothing outlives the test.
struct JoinOnExit {
  std::thread& thread;
  ~JoinOnExit() {
    if (thread.joinable()) thread.join();
  }
};

// A unique DDS domain per test process (ctest runs tests in parallel).
inline uint32_t Domain(int salt) { return 20 + static_cast<uint32_t>((getpid() * 7 + salt) % 200); }

// Shared by every test (built once under the build tree, guarded by a file lock): simulated source
// and target data, a Theta_0 with a finite camera, and the single-process `colon3r adapt` result.
class ServicesTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = std::string(COLON3R_BINARY_DIR) + "/test-data/services";
    fs::create_directories(root_);
    const int lock = open((root_ + "/.lock").c_str(), O_CREAT | O_RDWR, 0644);
    ASSERT_GE(lock, 0);
    ASSERT_EQ(flock(lock, LOCK_EX), 0);
    // Rebuilt whenever the binary changes (a cached single-process result of older code would
    // hide a difference).
    if (ReadFile(root_ + "/.done") != BinaryIdentity()) {
      (void)RemoveTree(root_ + "/data");
      (void)RemoveTree(root_ + "/single");
      (void)RemoveTree(root_ + "/theta0_run");
      Build();
    }
    flock(lock, LOCK_UN);
    close(lock);
  }

  static void Build() {
    const std::string data = root_ + "/data";
    const std::vector<std::vector<std::string>> sets = {{"phantom", "c3vd", "1"},
                                                        {"synthetic", "simcol3d", "2"},
                                                        {"invivo", "video", "3"}};
    for (const auto& s : sets) {
      const CommandResult r = RunCommand(Cli("simulate --domain " + s[0] + " --format " + s[1] +
                                             " --frames 12 --seed " + s[2] +
                                             " --size 112x84 --out " + data + "/" + s[0]),
                                         true);
      ASSERT_EQ(r.exit_code, 0) << r.output;
    }
    WriteConfig(root_ + "/base.pbtxt", root_ + "/theta0_run", 0, "");
    const CommandResult t = RunCommand(Cli("train-source --config " + root_ + "/base.pbtxt"), true);
    ASSERT_EQ(t.exit_code, 0) << t.output;
    // Two stage-1 updates leave a degenerate field of view; a constant camera head makes the
    // teacher supervise, so that L_cv, S_k, the gate and the EMA all take part.
    auto tensors = ReadSafetensorsFile(root_ + "/theta0_run/checkpoints/theta0.safetensors");
    ASSERT_TRUE(tensors.ok()) << tensors.status().ToString();
    std::map<std::string, at::Tensor> m = *tensors;
    m["camera_head.pose_branch.fc2.weight"] = at::zeros_like(m["camera_head.pose_branch.fc2.weight"]);
    m["camera_head.pose_branch.fc2.bias"] =
        at::tensor({0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25, 0.4, 0.4}, at::kFloat);
    std::map<std::string, std::string> metadata;
    {
      auto file = SafetensorsFile::Open(root_ + "/theta0_run/checkpoints/theta0.safetensors");
      ASSERT_TRUE(file.ok());
      metadata = file->metadata();
    }
    std::vector<std::pair<std::string, at::Tensor>> list(m.begin(), m.end());
    ASSERT_TRUE(WriteSafetensorsFile(Theta0(), list, metadata).ok());
    WriteConfig(root_ + "/single.pbtxt", root_ + "/single", 0, "");
    const CommandResult a =
        RunCommand(Cli("adapt --config " + root_ + "/single.pbtxt --init " + Theta0()), true);
    ASSERT_EQ(a.exit_code, 0) << a.output;
    std::ofstream(root_ + "/.done") << BinaryIdentity();
  }

  static std::string BinaryIdentity() {
    std::error_code ec;
    const auto size = fs::file_size(COLON3R_CLI, ec);
    const auto time = fs::last_write_time(COLON3R_CLI, ec).time_since_epoch().count();
    return std::to_string(size) + ":" + std::to_string(time) + "\n";
  }

  static std::string Theta0() { return root_ + "/theta0.safetensors"; }

  // The tiny configuration of every run here (the gate's dashboard on any free port); `pipeline`
  // is appended inside `pipeline { }`; `profile` is pipeline.profile ("" = CYCLONEDDS_URI).
  static void WriteConfig(const std::string& path, const std::string& run_dir, uint32_t domain,
                          const std::string& pipeline,
                          const std::string& profile = std::string(COLON3R_SOURCE_DIR) +
                                                       "/deploy/cyclonedds/loopback.xml",
                          int updates = kUpdates) {
    const std::string data = root_ + "/data";
    std::ofstream out(path);
    out << "logging { level: \"warn\" }\nseed: 3\nwindow { frames: 4 }\n"
        << "model { preset: \"tiny\" image_size: 112 }\n"
        << "source { updates: 2 optimizer { peak_lr: 1e-3 warmup_updates: 1 } }\n"
        << "optimizer { peak_lr: 3e-4 warmup_updates: 2 }\n"
        << "lora { rank: 4 alpha: 4 last_global_blocks: 4 }\n"
        << "adaptation { updates: " << updates << " source_microbatches: 2 mode: \"colon3r\"\n"
        << "  gate { hold_updates: 3 ema_momentum: 0.9 tau_sup: 0.01 } }\n"
        << "data {\n  source { format: \"c3vd\" root: \"" << data << "/phantom\" }\n"
        << "  source { format: \"simcol3d\" root: \"" << data << "/synthetic\" }\n"
        << "  target { format: \"video\" root: \"" << data << "/invivo\" }\n}\n"
        << "run { dir: \"" << run_dir << "\" checkpoint_every: 3 threads: 1 }\n"
        << "pipeline { domain_id: " << domain << " profile: \"" << profile
        << "\" request_timeout_s: 2 restart_backoff_s: 0.2 "
        << "dashboard { port: 0 } "  // any free port: tests run in parallel
        << pipeline << " }\n";
  }

  // A run directory and config for one test.
  std::string Prepare(const std::string& name, int salt, const std::string& pipeline = "",
                      const std::string& profile = std::string(COLON3R_SOURCE_DIR) +
                                                   "/deploy/cyclonedds/loopback.xml",
                      int updates = kUpdates) {
    run_dir_ = dir_.File(name);
    config_ = dir_.File(name + ".pbtxt");
    WriteConfig(config_, run_dir_, Domain(salt), pipeline, profile, updates);
    return config_;
  }

  std::string LaunchCommand(const std::string& extra = "") const {
    return Cli("launch --config " + config_ + " --init " + Theta0() + " " + extra);
  }

  void ExpectSameAsSingleProcess() const {
    const std::string single = root_ + "/single";
    EXPECT_EQ(ReadFile(run_dir_ + "/checkpoints/colon3r.safetensors"),
              ReadFile(single + "/checkpoints/colon3r.safetensors"))
        << "final checkpoint bytes differ from colon3r adapt";
    const std::string log = ReadFile(run_dir_ + "/logs/colon3r.jsonl");
    const std::string expected = ReadFile(single + "/logs/colon3r.jsonl");
    EXPECT_EQ(Lines(run_dir_ + "/logs/colon3r.jsonl"), static_cast<size_t>(kUpdates));
    EXPECT_EQ(log, expected) << "update log differs from colon3r adapt";
  }

  nlohmann::json Services() const {
    return nlohmann::json::parse(ReadFile(run_dir_ + "/services.json"), nullptr, false);
  }

  int64_t PidOf(const std::string& service) const {
    const nlohmann::json j = Services();
    if (!j.is_object()) return 0;
    for (const auto& s : j["services"]) {
      if (s["name"] == service) return s["pid"].get<int64_t>();
    }
    return 0;
  }

  inline static std::string root_;
  TempDir dir_;
  std::string run_dir_, config_;
};

}  // namespace colon3r
