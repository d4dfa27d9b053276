# The numeric core: the staggering algorithm (stepper), free of protobuf, ZeroMQ and CLI11.
add_library(stagger_core src/stepper.cpp)
target_include_directories(stagger_core PUBLIC include)
target_link_libraries(stagger_core PUBLIC scene_model Eigen3::Eigen PRIVATE stagger_warnings)
