#include "colon3r/core/logging.hpp"
#include "entity.hpp"

namespace colon3r::transport::internal {

EntityRef::~EntityRef() {
  if (handle_ <= 0) return;
  const dds_return_t rc = dds_delete(handle_);
  // ALREADY_DELETED happens when Cyclone tore the entity down with its parent at exit.
  if (rc < 0 && rc != DDS_RETCODE_ALREADY_DELETED) {
    GetLogger("transport")->warn("dds_delete({}): {} (rc {})", what_, dds_strretcode(rc), rc);
  }
}

Status DdsError(const std::string& what, dds_return_t rc) {
  std::string message = what + ": " + dds_strretcode(rc) + " (rc " + std::to_string(rc) + ")";
  switch (rc) {
    case DDS_RETCODE_BAD_PARAMETER:
    case DDS_RETCODE_INCONSISTENT_POLICY:
    case DDS_RETCODE_IMMUTABLE_POLICY:
      return InvalidArgumentError(std::move(message));
    case DDS_RETCODE_TIMEOUT:
    case DDS_RETCODE_OUT_OF_RESOURCES:
    case DDS_RETCODE_NO_DATA:
      return UnavailableError(std::move(message));
    case DDS_RETCODE_PRECONDITION_NOT_MET:
    case DDS_RETCODE_ALREADY_DELETED:
    case DDS_RETCODE_NOT_ENABLED:
    case DDS_RETCODE_ILLEGAL_OPERATION:
    // DDS Security: the participant's signed permissions do not grant the topic (no retry helps).
    case DDS_RETCODE_NOT_ALLOWED_BY_SECURITY:
      return FailedPreconditionError(std::move(message));
    case DDS_RETCODE_UNSUPPORTED:
      return UnimplementedError(std::move(message));
    default:
      return InternalError(std::move(message));
  }
}

Status RequireEntity(const std::shared_ptr<EntityRef>& ref, const std::string& what) {
  if (ref == nullptr) return FailedPreconditionError(what + ": used after being moved from");
  return OkStatus();
}

}  // namespace colon3r::transport::internal
