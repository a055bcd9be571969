// A DDS domain participant: the root of every Writer, Reader, WaitSet and GuardCondition of a
// process (usually one per service process).
//
// Lifetime: handles are reference counted. Every entity made from a Participant (and every tensor
// received through one of its Readers, see messages.hpp) keeps the DDS participant alive, so
// destroying objects in any order never leaves a dangling handle or a freed buffer. The DDS
// participant itself is deleted (and its peers told so at once) when the Participant and all of
// those are gone; in a service they are members of one object and go together.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "colon3r/core/status.hpp"

namespace colon3r::transport {

namespace internal {
class EntityRef;  // a shared DDS entity handle (src/entity.hpp)
}  // namespace internal

struct ParticipantOptions {
  // DDS domain id (0..232 with Cyclone's default port mapping).
  uint32_t domain_id = 0;
  // A Cyclone XML profile (deploy/cyclonedds/*.xml). "" = the configuration of the CYCLONEDDS_URI
  // environment variable, or Cyclone's defaults. When set, the file is read and the domain created
  // from its content (dds_create_domain), so a process (or a test) needs no environment variable;
  // CYCLONEDDS_URI is then ignored (logged at warn when set). Several files separated by commas,
  // later ones adding to / overriding earlier ones as in CYCLONEDDS_URI, e.g.
  //   "deploy/cyclonedds/loopback.xml,deploy/cyclonedds/secure.xml"
  // (DDS Security: the process also needs COLON3R_DDS_IDENTITY, see secure.xml). Within one
  // process a domain id has one configuration: a second Participant of the same id shares the
  // first one's domain and must name the same profile (or "").
  std::string profile_xml_path;
  // Stamped into the participant's user data ("run_id=...;service=...") for discovery tools.
  std::string run_id;
  // Also the participant's entity name.
  std::string service_name;

  // InvalidArgument naming the field: domain_id > 232.
  Status Validate() const;
};

// Move-only RAII owner of a dds participant (see the lifetime note above).
class Participant {
 public:
  // Errors: InvalidArgument (options), NotFound / IoError (a profile file not readable), or the
  // failing call (dds_create_domain / dds_create_participant) with dds_strretcode, e.g.
  //   "dds_create_domain(domain 42, profile deploy/cyclonedds/loopback.xml): Error (rc -1)".
  // With DDS Security a missing or invalid certificate, key or signed document fails
  // dds_create_participant (Cyclone logs which one); a topic the permissions do not grant fails
  // the Writer / Reader (topic.hpp) with FailedPrecondition "... Not Allowed By Security (rc -15)".
  static Result<Participant> Create(const ParticipantOptions& options);

  Participant(Participant&&) noexcept = default;
  Participant& operator=(Participant&&) noexcept = default;
  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;
  ~Participant() = default;

  const ParticipantOptions& options() const { return options_; }
  uint32_t domain_id() const { return options_.domain_id; }
  const std::string& run_id() const { return options_.run_id; }

  // For the other classes of colon3r::transport only.
  const std::shared_ptr<internal::EntityRef>& internal_entity() const { return entity_; }

 private:
  Participant(ParticipantOptions options, std::shared_ptr<internal::EntityRef> entity)
      : options_(std::move(options)), entity_(std::move(entity)) {}

  ParticipantOptions options_;
  std::shared_ptr<internal::EntityRef> entity_;
};

}  // namespace colon3r::transport
