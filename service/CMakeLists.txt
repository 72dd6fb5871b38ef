# The capture-job server and its client: job store, artifact store, workers, auth, limits,
# uploads, and the conversion between the wire messages and the C++ types.
find_package(OpenSSL REQUIRED)
find_package(LibArchive REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(gRPC CONFIG REQUIRED)

mocap_add_library(mocap_service
  SOURCES
    job.cc
    sqlite_job_store.cc
    artifact_store.cc
    auth.cc
    capture_roots.cc
    limits.cc
    sha256.cc
    archive_extract.cc
    archive_pack.cc
    proto_convert.cc
    job_events.cc
    service_log.cc
    worker_pool.cc
    server.cc
    client.cc
  PUBLIC_DEPS
    mocap_recon
    mocap_api
  PRIVATE_DEPS
    gRPC::grpc++_reflection
    OpenSSL::Crypto
    LibArchive::LibArchive
    SQLite::SQLite3
)
