// fuzz_replay: every fuzz target of tests/fuzz in one binary, for the ordinary and the sanitizer
// builds (libFuzzer itself is clang-only: tools/fuzz.sh).
//
//   fuzz_replay --list                  the targets
//   fuzz_replay --check-seeds           every target accepts each of its seeds (exit 1 otherwise)
//   fuzz_replay --write-seeds DIR       DIR/<target>/<seed>: libFuzzer's starting corpus
//   fuzz_replay TARGET [--expect-refused] PATH...
//                                       runs each file (folders: each file inside) through TARGET;
//                                       with --expect-refused, every input must be refused with an
//                                       error (exit 1 naming those the target accepted)
//
// A crash, a sanitizer report or an escaping exception is the failure; the exit status is 0 when
// every input ran through.
#include <algorithm>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include "fuzz_target.hpp"

namespace {

namespace fs = std::filesystem;
using colon3r::fuzz::Registry;
using colon3r::fuzz::Target;

const Target* Find(const std::string& name) {
  for (const Target& t : Registry()) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

bool Run(const Target& t, const std::string& bytes) {
  return t.run(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
}

int CheckSeeds() {
  int bad = 0, total = 0;
  for (const Target& t : Registry()) {
    const auto seeds = t.seeds();
    if (seeds.empty()) {
      std::fprintf(stderr, "fuzz_replay: target %s has no seeds\n", t.name.c_str());
      ++bad;
    }
    for (const auto& seed : seeds) {
      ++total;
      if (!Run(t, seed.bytes)) {
        std::fprintf(stderr, "fuzz_replay: target %s rejects its seed %s (%zu bytes)\n",
                     t.name.c_str(), seed.name.c_str(), seed.bytes.size());
        ++bad;
      }
    }
  }
  std::printf("fuzz_replay: %d seeds of %zu targets, %d rejected\n", total, Registry().size(), bad);
  return bad == 0 ? 0 : 1;
}

int WriteSeeds(const std::string& dir) {
  for (const Target& t : Registry()) {
    const fs::path folder = fs::path(dir) / t.name;
    fs::create_directories(folder);
    for (const auto& seed : t.seeds()) {
      std::ofstream out(folder / seed.name, std::ios::binary | std::ios::trunc);
      out.write(seed.bytes.data(), static_cast<std::streamsize>(seed.bytes.size()));
      if (!out) {
        std::fprintf(stderr, "fuzz_replay: cannot write %s\n", (folder / seed.name).c_str());
        return 1;
      }
    }
  }
  return 0;
}

bool ReadFile(const fs::path& path, std::string* bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::ostringstream s;
  s << in.rdbuf();
  *bytes = s.str();
  return true;
}

int Replay(const Target& t, int argc, char** argv) {
  std::vector<fs::path> files;
  bool expect_refused = false;
  for (int i = 2; i < argc; ++i) {
    if (std::string(argv[i]) == "--expect-refused") {
      expect_refused = true;
      continue;
    }
    const fs::path p = argv[i];
    if (fs::is_directory(p)) {
      for (const auto& e : fs::directory_iterator(p)) {
        if (e.is_regular_file()) files.push_back(e.path());
      }
    } else {
      files.push_back(p);
    }
  }
  std::sort(files.begin(), files.end());
  int accepted = 0;
  for (const fs::path& f : files) {
    std::string bytes;
    if (!ReadFile(f, &bytes)) {
      std::fprintf(stderr, "fuzz_replay: cannot read %s\n", f.c_str());
      return 1;
    }
    if (Run(t, bytes)) {
      ++accepted;
      if (expect_refused) std::fprintf(stderr, "fuzz_replay %s: accepted %s\n", t.name.c_str(), f.c_str());
    }
  }
  std::printf("fuzz_replay %s: %zu inputs ran (%d accepted, %zu refused with an error)\n",
              t.name.c_str(), files.size(), accepted, files.size() - accepted);
  return expect_refused && accepted > 0 ? 1 : 0;
}

int Main(int argc, char** argv) {
  const std::string first = argc > 1 ? argv[1] : "";
  if (first == "--list") {
    for (const Target& t : Registry()) std::printf("%s\n", t.name.c_str());
    return 0;
  }
  if (first == "--check-seeds") return CheckSeeds();
  if (first == "--write-seeds" && argc == 3) return WriteSeeds(argv[2]);
  if (const Target* t = Find(first); t != nullptr && argc >= 3) return Replay(*t, argc, argv);
  std::fprintf(stderr,
               "usage: fuzz_replay --list | --check-seeds | --write-seeds DIR | TARGET PATH...\n"
               "       (TARGET '%s' %s)\n",
               first.c_str(), Find(first) ? "needs paths" : "is not a target (--list)");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return Main(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz_replay: exception escaped a target: %s\n", e.what());
    return 3;
  }
}
