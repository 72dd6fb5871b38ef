# The `mocap` command-line program (build/bin/mocap) and the benchmarks.
mocap_add_executable(mocap
  SOURCES
    mocap/main.cc
    mocap/synth_command.cc
    mocap/calib_command.cc
    mocap/capture_flags.cc
    mocap/silhouettes_command.cc
    mocap/hull_command.cc
    mocap/fit_command.cc
    mocap/run_command.cc
    mocap/eval_command.cc
    mocap/terminal_progress.cc
    mocap/serve_command.cc
    mocap/client_commands.cc
    mocap/client_batch.cc
  DEPS
    mocap_recon
    mocap_service
    CLI11::CLI11
)
target_compile_definitions(mocap PRIVATE
  MOCAP_VERSION="${PROJECT_VERSION}"
  MOCAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_include_directories(mocap PRIVATE ${PROJECT_SOURCE_DIR})

if(MOCAP_BUILD_BENCHMARKS)
  mocap_add_executable(synth_benchmark
    SOURCES benchmarks/synth_benchmark.cc
    DEPS mocap_recon benchmark::benchmark)
  target_include_directories(synth_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
  mocap_add_executable(hull_benchmark
    SOURCES benchmarks/hull_benchmark.cc
    DEPS mocap_recon benchmark::benchmark)
  target_include_directories(hull_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
  mocap_add_executable(fit_benchmark
    SOURCES benchmarks/fit_benchmark.cc
    DEPS mocap_recon benchmark::benchmark)
  target_include_directories(fit_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
  mocap_add_executable(track_benchmark
    SOURCES benchmarks/track_benchmark.cc
    DEPS mocap_recon benchmark::benchmark)
  target_include_directories(track_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
  mocap_add_executable(masks_benchmark
    SOURCES benchmarks/masks_benchmark.cc
    DEPS mocap_recon benchmark::benchmark)
  target_include_directories(masks_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
endif()
