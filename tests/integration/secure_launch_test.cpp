// `colon3r launch` under DDS Security, the way a node runs it (deploy/README.md "DDS Security"):
// pipeline.profile "" and CYCLONEDDS_URI = loopback.xml + secure.xml, the test PKI of
// deploy/security/make_test_pki.sh with its per-service permissions. Each service must run with
// its own identity (launch sets COLON3R_DDS_IDENTITY per child): a service under another
// service's identity, or under none, is refused its topics or its participant, and the launch
// fails.
#include <gmock/gmock.h>

#include "colon3r/testing/dds_security.hpp"
#include "services_fixture.hpp"

namespace colon3r {
namespace {

using ::testing::HasSubstr;

constexpr int kSecureUpdates = 3;

std::string SecureEnvironment(const std::string& pki) {
  return "CYCLONEDDS_URI='" + testing::SecureLoopbackUri() + "' COLON3R_SECURITY_DIR='" + pki +
         "' ";
}

TEST_F(ServicesTest, SecureLaunchRunsEveryServiceUnderItsOwnIdentityAndWritesItsCheckpoint) {
  std::string error;
  const std::string pki = testing::TestPkiDir(&error);
  ASSERT_FALSE(pki.empty()) << error;
  Prepare("secure", 61, "", /*profile=*/"", kSecureUpdates);
  // An inherited identity that may write nothing (monitor): launch's own participant runs under
  // it, and every child must replace it with its own, or its writers are refused.
  const CommandResult r = RunCommand(
      SecureEnvironment(pki) + "COLON3R_DDS_IDENTITY=monitor " + LaunchCommand(), true);
  std::string logs;
  for (const char* s : {"ingest", "teacher", "reliability", "gate", "student"}) {
    logs += std::string("\n--- ") + s + ".log:\n" +
            ReadFile(run_dir_ + "/logs/services/" + s + ".log");
  }
  ASSERT_EQ(r.exit_code, 0) << r.output << logs;
  EXPECT_TRUE(fs::exists(run_dir_ + "/checkpoints/colon3r.safetensors"));
  EXPECT_EQ(Lines(run_dir_ + "/logs/colon3r.jsonl"), static_cast<size_t>(kSecureUpdates));
  EXPECT_EQ(Lines(run_dir_ + "/logs/colon3r.gate.jsonl"), static_cast<size_t>(kSecureUpdates));
  const nlohmann::json s = Services();
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["services"].size(), 5u);
  for (const auto& service : s["services"]) {
    EXPECT_EQ(service["state"], "done") << service.dump();
    EXPECT_EQ(service["restarts"], 0) << service.dump() << logs;
  }
}

// The control of the test above: the secure profile is really applied (not silently replaced by
// the loopback one), so without the identity's certificate the launch cannot even join.
TEST_F(ServicesTest, SecureLaunchWithoutCertificatesFailsAtOnce) {
  Prepare("secure_no_pki", 62, "", /*profile=*/"", kSecureUpdates);
  const std::string empty = dir_.File("no-pki");
  fs::create_directories(empty);
  const auto t0 = std::chrono::steady_clock::now();
  const CommandResult r = RunCommand(SecureEnvironment(empty) + LaunchCommand(), true);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("dds_create_participant"));
  EXPECT_LT(seconds, 20.0);
  EXPECT_FALSE(fs::exists(run_dir_ + "/checkpoints/colon3r.safetensors"));
}

}  // namespace
}  // namespace colon3r
