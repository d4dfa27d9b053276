# The dynamics module's wire edge (Request -> the core's Integrator -> Reply).
add_library(dynamics src/dynamics_wire.cpp)
target_include_directories(dynamics PUBLIC include)
target_link_libraries(dynamics PUBLIC stagger_core scene_io stagger_proto PRIVATE stagger_warnings)

add_executable(dynamics_module src/main.cpp)
target_link_libraries(dynamics_module PRIVATE dynamics stagger_warnings)
