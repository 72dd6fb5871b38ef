// What one tenant and one request may ask of the server.
#pragma once

#include <cstdint>

#include "model/status.h"

namespace mocap {

struct ServiceLimits {
  int64_t max_upload_bytes = int64_t{4} << 30;      // archive size (bytes), default 4 GiB
  int64_t max_extracted_bytes = int64_t{16} << 30;  // sum of extracted files, default 16 GiB
  int max_archive_entries = 200000;                 // entries in one archive, default 200000
  int max_queued_jobs = 100;        // queued jobs per tenant, 0 = no limit; default 100
  int max_frames = 100000;          // frames a job's capture selection may span; default 100000
  int max_page_size = 1000;         // ListJobs page size, default 1000
  int max_idempotency_key = 128;    // characters of an idempotency key, default 128
  int max_display_name = 256;       // characters of a display name, default 256

  Status Validate() const;
};

}  // namespace mocap
