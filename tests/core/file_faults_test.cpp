// Faults while writing (issue 14): a writer SIGKILL'ed 20 times at random moments never leaves a
// torn file, and a write that runs out of space (RLIMIT_FSIZE: the process's "disk" is full)
// fails with an error naming the file and leaves the previous content intact. Real processes
// (fork), real files.
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/safetensors.hpp"
#include "colon3r/testing/paths.hpp"
#include "colon3r/testing/status_matchers.hpp"

namespace colon3r {
namespace {

using ::colon3r::testing::TempDir;

constexpr size_t kBytes = 1 << 20;

// Exits the child with 0 when `body` returns true.
template <typename Body>
pid_t Fork(Body body) {
  const pid_t pid = ::fork();
  if (pid == 0) ::_exit(body() ? 0 : 1);
  return pid;
}

int ExitCode(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(FileFaults, AWriterKilledTwentyTimesNeverLeavesATornFile) {
  TempDir dir;
  const std::string path = dir.File("state.bin");
  ASSERT_OK(WriteFileAtomically(path, std::string(kBytes, 'z')));  // the state before the run
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> delay_us(0, 200000);
  int replaced = 0;
  for (int round = 0; round < 20; ++round) {
    // Each round's writer rewrites the file with a run of its own letter, over and over.
    const char letter = static_cast<char>('a' + round % 25);
    const pid_t writer = Fork([&] {
      const std::string content(kBytes, letter);
      for (;;) {
        if (!WriteFileAtomically(path, content).ok()) return false;
      }
    });
    ASSERT_GT(writer, 0);
    std::this_thread::sleep_for(std::chrono::microseconds(delay_us(rng)));
    ::kill(writer, SIGKILL);
    ::waitpid(writer, nullptr, 0);
    // Always a whole file: the previous one or one the killed writer completed.
    ASSERT_OK_AND_ASSIGN(const std::string read, ReadFileToString(path));
    ASSERT_EQ(read.size(), kBytes) << "round " << round << ": torn file";
    EXPECT_EQ(read.find_first_not_of(read[0]), std::string::npos) << "round " << round;
    replaced += read[0] == letter;
  }
  // Some writers got to complete a write before the kill (else the kills proved nothing).
  EXPECT_GT(replaced, 0);
  // Temporary files of killed writers do not pile up beside the target.
  size_t entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) entries += e.exists();
  EXPECT_LE(entries, 3u);
}

TEST(FileFaults, AFullDiskLeavesThePreviousCheckpointIntact) {
  TempDir dir;
  const std::string path = dir.File("checkpoint.safetensors");
  std::vector<float> small(1024, 1.5f), large(kBytes, 2.5f);  // 4 MiB: beyond the limit
  ASSERT_OK(WriteSafetensors(path, {{"w", DType::kF32, {1024}, small.data()}}));
  const pid_t child = Fork([&] {
    ::signal(SIGXFSZ, SIG_IGN);  // a write past the limit fails with EFBIG, as on a full disk
    const rlimit limit{1 << 20, 1 << 20};
    if (::setrlimit(RLIMIT_FSIZE, &limit) != 0) return false;
    const Status status =
        WriteSafetensors(path, {{"w", DType::kF32, {static_cast<int64_t>(large.size())},
                                 large.data()}});
    // Refused, naming the file.
    return !status.ok() && status.message().find(path) != std::string::npos;
  });
  EXPECT_EQ(ExitCode(child), 0) << "the oversized write did not fail with an error naming it";
  ASSERT_OK_AND_ASSIGN(SafetensorsFile file, SafetensorsFile::Open(path));
  ASSERT_OK_AND_ASSIGN(TensorView w, file.Get("w"));
  EXPECT_EQ(w.info->numel(), 1024);
  EXPECT_EQ(reinterpret_cast<const float*>(w.data)[1023], 1.5f);
  size_t entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) entries += e.exists();
  EXPECT_EQ(entries, 1u) << "the failed write left its temporary file";
}

}  // namespace
}  // namespace colon3r
