# The constraint module's wire edge (Request -> the core's Solver -> Reply).
add_library(constraint src/constraint_wire.cpp src/pass_link.cpp)
target_include_directories(constraint PUBLIC include)
target_link_libraries(constraint PUBLIC stagger_core scene_io stagger_proto PRIVATE stagger_warnings)

add_executable(constraint_module src/main.cpp)
target_link_libraries(constraint_module PRIVATE constraint stagger_warnings)
