# The numeric core: the error base (stagger::Error, ErrorCode) for every part, the scene description.
add_library(stagger_core STATIC
  src/error.cpp
  src/scene_error.cpp)
target_include_directories(stagger_core PUBLIC include)
target_link_libraries(stagger_core PUBLIC Eigen3::Eigen PRIVATE stagger_warnings)
