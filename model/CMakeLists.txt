# The body model: geometry, skeleton, kinematics, skinning, template, model file formats.
mocap_add_library(mocap_model
  SOURCES
    status.cc
    geometry.cc
    skeleton.cc
    kinematics.cc
    skinning.cc
    canonical_skeleton.cc
    body_model.cc
  PUBLIC_DEPS
    Eigen3::Eigen
)
