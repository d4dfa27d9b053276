# The shared model library: scenes -> M, Q, Phi, B, dPhi/dt, g.
file(READ ${PROJECT_SOURCE_DIR}/scenes/slider_crank.pbtxt SCENE_TEXT)
configure_file(src/embedded.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/embedded_scene.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/scenes/slider_crank.pbtxt)

add_library(scene_model
  src/scene.cpp
  src/model.cpp
  src/layout.cpp
  src/constraints.cpp
  src/forces.cpp
  src/events.cpp
  src/describe.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/embedded_scene.cpp)
target_include_directories(scene_model PUBLIC include)
target_link_libraries(scene_model PUBLIC stagger_proto Eigen3::Eigen PRIVATE stagger_warnings)
