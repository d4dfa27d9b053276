add_library(constraint src/solver.cpp src/staggered.cpp src/baumgarte.cpp src/penalty.cpp src/linalg.cpp
  src/constraint_wire.cpp src/pass_link.cpp)
target_include_directories(constraint PUBLIC include)
target_link_libraries(constraint PUBLIC scene_model stagger_proto PRIVATE stagger_core stagger_warnings)

add_executable(constraint_module src/main.cpp)
target_link_libraries(constraint_module PRIVATE constraint stagger_warnings)
