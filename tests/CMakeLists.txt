add_library(mocap_test_support STATIC support/test_data.cc support/random_pose.cc)
target_include_directories(mocap_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(mocap_test_support PRIVATE
  MOCAP_SOURCE_DIR_DEFAULT="${PROJECT_SOURCE_DIR}")
target_link_libraries(mocap_test_support PUBLIC GTest::gtest mocap_model)

mocap_add_test(model_kinematics_test SOURCES model/kinematics_test.cc DEPS mocap_model)
mocap_add_test(model_mesh_io_test SOURCES model/mesh_io_test.cc DEPS mocap_model)
mocap_add_test(model_makehuman_test SOURCES model/makehuman_test.cc
  DEPS mocap_model nlohmann_json::nlohmann_json)
mocap_add_test(model_joint_map_test SOURCES model/joint_map_test.cc DEPS mocap_model)
mocap_add_test(model_bvh_test SOURCES model/bvh_test.cc DEPS mocap_model)
mocap_add_test(model_iso_surface_test SOURCES model/iso_surface_test.cc DEPS mocap_model)
mocap_add_test(model_mesh_cgal_test SOURCES model/mesh_cgal_test.cc DEPS mocap_model)
mocap_add_test(model_body_template_test SOURCES model/body_template_test.cc DEPS mocap_model)
mocap_add_test(model_shape_deform_test SOURCES model/shape_deform_test.cc DEPS mocap_model)
mocap_add_test(recon_camera_test SOURCES recon/camera_test.cc DEPS mocap_recon)
mocap_add_test(recon_calibration_io_test SOURCES recon/calibration_io_test.cc DEPS mocap_recon)
mocap_add_test(recon_calibration_import_test SOURCES recon/calibration_import_test.cc DEPS mocap_recon)
mocap_add_test(recon_rig_test SOURCES recon/rig_test.cc DEPS mocap_recon)
mocap_add_test(model_retarget_test SOURCES model/retarget_test.cc DEPS mocap_model)
mocap_add_test(model_gltf_io_test SOURCES model/gltf_io_test.cc
  DEPS mocap_model TinyGLTF::TinyGLTF)
# The same source with the Khronos glTF validator's tests (needs node and
# `npm ci --prefix tools/gltf-validator`; skips with that message otherwise).
mocap_add_test(model_gltf_validator_test SOURCES model/gltf_io_test.cc
  DEPS mocap_model TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json LABELS validator)
target_compile_definitions(model_gltf_validator_test PRIVATE MOCAP_GLTF_VALIDATOR_TEST=1)
mocap_add_test(recon_ray_caster_test SOURCES recon/ray_caster_test.cc DEPS mocap_recon)
mocap_add_test(recon_renderer_test SOURCES recon/renderer_test.cc DEPS mocap_recon)
mocap_add_test(recon_synth_capture_test SOURCES recon/synth_capture_test.cc DEPS mocap_recon nlohmann_json::nlohmann_json)
mocap_add_test(recon_procedural_motion_test SOURCES recon/procedural_motion_test.cc DEPS mocap_recon)
mocap_add_test(recon_capture_test SOURCES recon/capture_test.cc DEPS mocap_recon)
mocap_add_test(recon_silhouette_test SOURCES recon/silhouette_test.cc DEPS mocap_recon)
mocap_add_test(recon_silhouette_stage_test SOURCES recon/silhouette_stage_test.cc DEPS mocap_recon)
mocap_add_test(recon_silhouette_reference_test SOURCES recon/silhouette_reference_test.cc
  DEPS mocap_recon)

add_test(NAME cli_test
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh $<TARGET_FILE:mocap>
          ${CMAKE_BINARY_DIR}/tests/scratch/cli)
set_tests_properties(cli_test PROPERTIES TIMEOUT 300)
mocap_add_test(recon_visual_hull_test SOURCES recon/visual_hull_test.cc DEPS mocap_recon)
mocap_add_test(recon_real_hull_test SOURCES recon/real_hull_test.cc DEPS mocap_recon)
mocap_add_test(recon_real_fit_test SOURCES recon/real_fit_test.cc DEPS mocap_recon)
mocap_add_test(recon_real_run_test SOURCES recon/real_run_test.cc
  DEPS mocap_recon nlohmann_json::nlohmann_json)
mocap_add_test(recon_silhouette_score_test SOURCES recon/silhouette_score_test.cc DEPS mocap_recon)
mocap_add_test(recon_pose_refine_test SOURCES recon/pose_refine_test.cc DEPS mocap_recon)
mocap_add_test(recon_pose_init_test SOURCES recon/pose_init_test.cc DEPS mocap_recon)
mocap_add_test(recon_fit_stage_test SOURCES recon/fit_stage_test.cc DEPS mocap_recon nlohmann_json::nlohmann_json)
mocap_add_test(recon_mask_support_test SOURCES recon/mask_support_test.cc DEPS mocap_recon)
mocap_add_test(recon_track_stage_test SOURCES recon/track_stage_test.cc DEPS mocap_recon nlohmann_json::nlohmann_json)
mocap_add_test(recon_image_motion_test SOURCES recon/image_motion_test.cc DEPS mocap_recon)
mocap_add_test(recon_drift_correction_test SOURCES recon/drift_correction_test.cc DEPS mocap_recon)
mocap_add_test(recon_motion_export_test SOURCES recon/motion_export_test.cc
  DEPS mocap_recon TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json)
mocap_add_test(recon_eval_test SOURCES recon/eval_test.cc DEPS mocap_recon nlohmann_json::nlohmann_json)
# Blender's BVH import of motion.bvh (needs `blender` on PATH, tools/debian-packages-optional.txt;
# skips with that message otherwise).
mocap_add_test(tools_blender_bvh_test SOURCES tools/blender_bvh_test.cc
  DEPS mocap_recon nlohmann_json::nlohmann_json LABELS blender)
find_package(LibArchive REQUIRED)
mocap_add_test(service_units_test SOURCES service/service_units_test.cc
  DEPS mocap_service LibArchive::LibArchive)
mocap_add_test(service_server_test SOURCES service/service_server_test.cc DEPS mocap_service
  TIMEOUT 300)
add_test(NAME service_process_test
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/service/service_process_test.sh $<TARGET_FILE:mocap>
          ${PROJECT_SOURCE_DIR}/api ${CMAKE_BINARY_DIR}/tests/scratch/service_process)
set_tests_properties(service_process_test PROPERTIES TIMEOUT 300)
