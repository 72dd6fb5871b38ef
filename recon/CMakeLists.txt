# Reconstruction: cameras, captures, silhouettes, hulls, fitting, tracking, synthetic captures.
# One library; sources listed per sub-folder.
mocap_add_library(mocap_recon
  SOURCES
    # camera/: the camera model, calibration files, synthetic rigs
    camera/camera.cc
    camera/calibration_io.cc
    camera/rig.cc
    camera/calibration_import.cc
    # raycast/: Embree ray casting and closest points
    raycast/ray_caster.cc
    raycast/mesh_raster.cc
    # synth/: synthetic captures with known truth
    synth/procedural_motion.cc
    synth/renderer.cc
    synth/image_effects.cc
    synth/capture_check.cc
    synth/synth_capture.cc
    # capture/: capture folders, checked on opening and read frame by frame
    capture/capture.cc
    # hull/: the visual hull, carved coarse to fine from the masks, and its surface
    hull/visual_hull.cc
    hull/hull_stage.cc
    hull/mask_support.cc
    # silhouette/: background differencing, learned background models, mask cleaning
    silhouette/silhouette.cc
    silhouette/silhouette_stage.cc
    silhouette/frame_masks.cc
    # fit/: silhouette scoring, overlays, pose refinement, pose from nothing, the subject's shape
    fit/silhouette_score.cc
    fit/overlay.cc
    fit/pose_refine.cc
    fit/pose_init.cc
    fit/shape_fit.cc
    fit/fit_stage.cc
    # track/: frame-to-frame tracking with floor contacts, key frames and recovery
    track/track_stage.cc
    track/image_motion.cc
    track/drift_correction.cc
    # pipeline/: the stages in order, as the command line and the service run them
    pipeline/pipeline.cc
    # export/: the motion outputs of a result folder, written whole or not at all
    export/atomic_file.cc
    export/motion_export.cc
    # eval/: a result compared with a synthetic capture's truth
    eval/eval.cc
  PUBLIC_DEPS
    mocap_model
    mocap::opencv
    OpenMP::OpenMP_CXX
  PRIVATE_DEPS
    mocap::embree
    Ceres::ceres
    nlohmann_json::nlohmann_json
)
