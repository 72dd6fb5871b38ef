add_library(mocap_test_support STATIC support/test_data.cc)
target_include_directories(mocap_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(mocap_test_support PRIVATE
  MOCAP_SOURCE_DIR_DEFAULT="${PROJECT_SOURCE_DIR}")
target_link_libraries(mocap_test_support PUBLIC GTest::gtest)

mocap_add_test(model_kinematics_test SOURCES model/kinematics_test.cc DEPS mocap_model)
