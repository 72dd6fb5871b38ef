#include "service/limits.h"

#include <string>

namespace mocap {

Status ServiceLimits::Validate() const {
  if (max_upload_bytes <= 0) return InvalidArgument("limits: max_upload_bytes must be > 0");
  if (max_extracted_bytes <= 0) return InvalidArgument("limits: max_extracted_bytes must be > 0");
  if (max_archive_entries <= 0) return InvalidArgument("limits: max_archive_entries must be > 0");
  if (max_queued_jobs < 0) return InvalidArgument("limits: max_queued_jobs must be >= 0");
  if (max_frames <= 0) return InvalidArgument("limits: max_frames must be > 0");
  if (max_page_size <= 0) return InvalidArgument("limits: max_page_size must be > 0");
  if (max_idempotency_key <= 0 || max_display_name <= 0) {
    return InvalidArgument("limits: string limits must be > 0");
  }
  return Status::Ok();
}

}  // namespace mocap
