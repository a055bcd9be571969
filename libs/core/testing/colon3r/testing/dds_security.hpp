// DDS Security for tests: the test PKI of deploy/security/make_test_pki.sh, made once under the
// build tree, and the secure profile (deploy/cyclonedds/loopback.xml + secure.xml) that uses it.
// A process picks its identity with COLON3R_DDS_IDENTITY and finds the PKI through
// COLON3R_SECURITY_DIR (deploy/cyclonedds/secure.xml).
#pragma once

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <string>

#include "colon3r/testing/command.hpp"

namespace colon3r::testing {

// <build>/test-data/dds-pki: the test PKI for every domain id the tests use (0-230: Cyclone
// refuses higher ids in a governance), with the per-service permissions (not -O). Made on first
// use and brought up to date by a rerun of the script when it changed (idempotent: keys kept,
// changed documents re-signed), under a file lock because ctest runs tests in parallel. Returns "" and sets `error`
// when the script fails.
inline std::string TestPkiDir(std::string* error) {
  const std::string dir = std::string(COLON3R_BINARY_DIR) + "/test-data/dds-pki";
  const std::string parent = std::string(COLON3R_BINARY_DIR) + "/test-data";
  (void)RunCommand("mkdir -p '" + parent + "'");
  const int lock = ::open((parent + "/.dds-pki.lock").c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  if (lock < 0 || ::flock(lock, LOCK_EX) != 0) {
    *error = "cannot lock " + parent + "/.dds-pki.lock";
    if (lock >= 0) ::close(lock);
    return "";
  }
  // The script that made the PKI, kept beside it: an unchanged script need not run again.
  const std::string script = std::string(COLON3R_SOURCE_DIR) + "/deploy/security/make_test_pki.sh";
  if (RunCommand("cmp -s '" + script + "' '" + dir + "/.made-by.sh'").exit_code == 0) {
    ::flock(lock, LOCK_UN);
    ::close(lock);
    return dir;
  }
  const CommandResult made = RunCommand("'" + std::string(COLON3R_SOURCE_DIR) +
                                            "/deploy/security/make_test_pki.sh' -o '" + dir +
                                            "' -d 0-230",
                                        /*merge_stderr=*/true);
  if (made.exit_code == 0) (void)RunCommand("cp '" + script + "' '" + dir + "/.made-by.sh'");
  ::flock(lock, LOCK_UN);
  ::close(lock);
  if (made.exit_code != 0) {
    *error = "deploy/security/make_test_pki.sh -o " + dir + " failed (exit " +
             std::to_string(made.exit_code) + "):\n" + made.output;
    return "";
  }
  return dir;
}

inline std::string LoopbackProfilePath() {
  return std::string(COLON3R_SOURCE_DIR) + "/deploy/cyclonedds/loopback.xml";
}
inline std::string SecureProfilePath() {
  return std::string(COLON3R_SOURCE_DIR) + "/deploy/cyclonedds/secure.xml";
}
// ParticipantOptions::profile_xml_path of a secure participant over loopback.
inline std::string SecureLoopbackProfiles() {
  return LoopbackProfilePath() + "," + SecureProfilePath();
}
// The same as CYCLONEDDS_URI (what deploy/README.md tells a node to set).
inline std::string SecureLoopbackUri() {
  return "file://" + LoopbackProfilePath() + ",file://" + SecureProfilePath();
}

}  // namespace colon3r::testing
