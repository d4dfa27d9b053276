# Reading scenes (text format, JSON, the generated chain and loop, the embedded slider-crank), the
# digest, and the conversion to the core's scene description.
file(READ ${PROJECT_SOURCE_DIR}/scenes/slider_crank.pbtxt SCENE_TEXT)
configure_file(src/embedded.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/embedded_scene.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/scenes/slider_crank.pbtxt)

add_library(scene_io
  src/scene.cpp
  src/describe.cpp
  src/reference.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/embedded_scene.cpp)
target_include_directories(scene_io PUBLIC include)
target_link_libraries(scene_io PUBLIC stagger_core stagger_proto PRIVATE stagger_warnings)
