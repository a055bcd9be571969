// Simulator throughput: frames per second per domain, image size and thread count.
//   simulator_bench [frames_per_case=4] [max_threads=2] [contact_sheet_dir]
// Prints a Markdown table; each case renders `frames` consecutive frames (one Render call, which
// includes building the ground truth and the mesh) after one warm-up frame. The machine is shared,
// so besides wall-clock fps the table gives the process CPU time per frame and the fps that CPU
// time implies on `threads` otherwise idle cores (cpu fps = threads / cpu s per frame).
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

#include "colon3r/data/simulator.hpp"
#include "colon3r/data/simulator_preview.hpp"

namespace {
double CpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
}  // namespace

int main(int argc, char** argv) {
  const int frames = argc > 1 ? std::max(1, std::atoi(argv[1])) : 4;
  const int max_threads = argc > 2 ? std::max(1, std::atoi(argv[2])) : 2;
  const std::string sheet_dir = argc > 3 ? argv[3] : "";
  const std::vector<std::pair<int, int>> sizes = {{140, 112}, {518, 518}};
  std::printf("| domain | size | threads | frames | wall s/frame | wall fps | cpu s/frame | "
              "cpu fps | valid px |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (const std::string& domain : colon3r::data::SimulatorDomains()) {
    auto options = colon3r::data::LoadSimulatorPreset(domain);
    if (!options.ok()) {
      std::fprintf(stderr, "%s\n", options.status().ToString().c_str());
      return 1;
    }
    for (const auto& [w, h] : sizes) {
      for (int threads = 1; threads <= max_threads; threads *= 2) {
        options->threads = threads;
        auto sim = colon3r::data::ColonSimulator::Create(*options, 7);
        if (!sim.ok()) {
          std::fprintf(stderr, "%s\n", sim.status().ToString().c_str());
          return 1;
        }
        if (!sim->Render(1, w, h).ok()) return 1;  // warm-up (page faults, caches)
        const double cpu_start = CpuSeconds();
        const auto start = std::chrono::steady_clock::now();
        auto seq = sim->Render(frames, w, h, 1);
        const double seconds =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const double cpu = CpuSeconds() - cpu_start;
        if (!seq.ok()) {
          std::fprintf(stderr, "%s\n", seq.status().ToString().c_str());
          return 1;
        }
        if (!sheet_dir.empty() && threads == 1) {
          const std::string path =
              sheet_dir + "/" + domain + "_" + std::to_string(w) + "x" + std::to_string(h) + ".png";
          if (auto status = colon3r::data::WriteContactSheet(*seq, path); !status.ok()) {
            std::fprintf(stderr, "%s\n", status.ToString().c_str());
            return 1;
          }
        }
        double valid = 0;
        for (const auto& v : seq->valid) valid += cv::countNonZero(v);
        valid /= static_cast<double>(frames) * w * h;
        std::printf("| %s | %dx%d | %d | %d | %.3f | %.2f | %.3f | %.2f | %.0f%% |\n",
                    domain.c_str(), w, h, threads, frames, seconds / frames, frames / seconds,
                    cpu / frames, threads * frames / cpu, 100 * valid);
        std::fflush(stdout);
      }
    }
  }
  return 0;
}
