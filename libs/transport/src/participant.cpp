#include "colon3r/transport/participant.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <mutex>

#include "colon3r/core/file_util.hpp"
#include "colon3r/core/logging.hpp"
#include "entity.hpp"

namespace colon3r::transport {
namespace {

using internal::DdsError;
using internal::EntityRef;

// Domains this process created from a profile, by id. Cyclone has one configuration per domain id
// and process, and deleting an explicitly created domain deletes its participants: so a domain is
// shared by every Participant of its id and deleted with the last of them.
struct DomainEntry {
  std::weak_ptr<EntityRef> domain;
  std::string profile_xml_path;
};
std::mutex& DomainMutex() {
  static std::mutex mutex;
  return mutex;
}
std::map<uint32_t, DomainEntry>& Domains() {
  static std::map<uint32_t, DomainEntry> domains;
  return domains;
}

// The configuration string of dds_create_domain for ParticipantOptions::profile_xml_path: one
// file's content, or for a comma-separated list the files' URIs (Cyclone merges them in order, as
// for CYCLONEDDS_URI), each checked readable first so that the error names the file.
Result<std::string> DomainConfig(const std::string& profiles) {
  if (profiles.find(',') == std::string::npos) return ReadFileToString(profiles);
  std::string config;
  size_t begin = 0;
  while (begin <= profiles.size()) {
    const size_t end = std::min(profiles.find(',', begin), profiles.size());
    const std::string path = profiles.substr(begin, end - begin);
    if (path.empty()) {
      return InvalidArgumentError("ParticipantOptions.profile_xml_path '" + profiles +
                                  "': empty file name in the comma-separated list");
    }
    RETURN_IF_ERROR(ReadFileToString(path).status());
    std::error_code ec;
    const std::filesystem::path absolute = std::filesystem::absolute(path, ec);
    if (ec) return IoError("profile '" + path + "': " + ec.message());
    config += (config.empty() ? "file://" : ",file://") + absolute.string();
    begin = end + 1;
  }
  return config;
}

// The domain entity of `options`, created from its profile when needed; null when the domain is
// Cyclone's implicit one (no profile), which Cyclone deletes with its last participant.
Result<std::shared_ptr<EntityRef>> AcquireDomain(const ParticipantOptions& options) {
  std::lock_guard<std::mutex> lock(DomainMutex());
  DomainEntry& entry = Domains()[options.domain_id];
  if (auto existing = entry.domain.lock()) {
    if (!options.profile_xml_path.empty() && options.profile_xml_path != entry.profile_xml_path) {
      return FailedPreconditionError(
          "participant of domain " + std::to_string(options.domain_id) + ": profile '" +
          options.profile_xml_path + "' requested, but this process already created the domain " +
          "from '" + entry.profile_xml_path + "' (one configuration per domain and process)");
    }
    return existing;
  }
  if (options.profile_xml_path.empty()) return std::shared_ptr<EntityRef>();
  ASSIGN_OR_RETURN(std::string xml, DomainConfig(options.profile_xml_path));
  if (const char* uri = std::getenv("CYCLONEDDS_URI"); uri != nullptr && *uri != '\0') {
    GetLogger("transport")
        ->warn("domain {}: CYCLONEDDS_URI='{}' is ignored, the profile '{}' is used instead "
               "(an empty profile, pipeline.profile \"\", lets CYCLONEDDS_URI apply)",
               options.domain_id, uri, options.profile_xml_path);
  }
  const std::string what = "dds_create_domain(domain " + std::to_string(options.domain_id) +
                           ", profile " + options.profile_xml_path + ")";
  const dds_entity_t domain = dds_create_domain(options.domain_id, xml.c_str());
  if (domain < 0) {
    if (domain == DDS_RETCODE_PRECONDITION_NOT_MET) {
      return FailedPreconditionError(what + ": the domain already exists in this process " +
                                     "(created without a profile); " + dds_strretcode(domain));
    }
    return DdsError(what, domain);
  }
  auto ref =
      std::make_shared<EntityRef>(domain, "domain " + std::to_string(options.domain_id), nullptr);
  entry.domain = ref;
  entry.profile_xml_path = options.profile_xml_path;
  return ref;
}

}  // namespace

Status ParticipantOptions::Validate() const {
  // Cyclone's default port mapping (7400 + 250 * domain + offsets) stays below 65536 up to 232.
  if (domain_id > 232) {
    return InvalidArgumentError("ParticipantOptions.domain_id: " + std::to_string(domain_id) +
                                " is above 232 (the largest with DDS's default port mapping)");
  }
  return OkStatus();
}

Result<Participant> Participant::Create(const ParticipantOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  ASSIGN_OR_RETURN(std::shared_ptr<EntityRef> domain, AcquireDomain(options));

  dds_qos_t* qos = dds_create_qos();
  const std::string user_data = "run_id=" + options.run_id + ";service=" + options.service_name +
                                ";pid=" + std::to_string(::getpid());
  dds_qset_userdata(qos, user_data.data(), user_data.size());
  if (!options.service_name.empty()) dds_qset_entity_name(qos, options.service_name.c_str());
  const dds_entity_t participant = dds_create_participant(options.domain_id, qos, nullptr);
  dds_delete_qos(qos);
  if (participant < 0) {
    return DdsError("dds_create_participant(domain " + std::to_string(options.domain_id) +
                        (options.service_name.empty() ? "" : ", service " + options.service_name) +
                        ")",
                    participant);
  }
  auto ref = std::make_shared<EntityRef>(
      participant, "participant of domain " + std::to_string(options.domain_id), std::move(domain));
  GetLogger("transport")
      ->debug("participant created: domain={} service={} run={} profile={}", options.domain_id,
              options.service_name, options.run_id,
              options.profile_xml_path.empty() ? "(default)" : options.profile_xml_path);
  return Participant(options, std::move(ref));
}

}  // namespace colon3r::transport
