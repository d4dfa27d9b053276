add_library(coordinator src/run.cpp src/interrupt.cpp src/module_link.cpp src/modules.cpp src/ports.cpp src/checkpoint.cpp src/extrapolate.cpp src/settings.cpp src/output.cpp src/process.cpp)
target_include_directories(coordinator PUBLIC include)
target_link_libraries(coordinator PUBLIC stagger_core scene_io stagger_proto PRIVATE stagger_warnings)

# The executable links the module libraries only to run them as threads (transport inproc).
add_executable(coordinator_exe src/main.cpp)
set_target_properties(coordinator_exe PROPERTIES OUTPUT_NAME coordinator)
target_link_libraries(coordinator_exe PRIVATE coordinator dynamics constraint CLI11::CLI11 stagger_warnings)

add_executable(sweep src/sweep_main.cpp)
target_link_libraries(sweep PRIVATE coordinator dynamics constraint CLI11::CLI11 stagger_warnings)
if(TARGET ida_peer)
  target_link_libraries(sweep PRIVATE ida_peer)
  target_compile_definitions(sweep PRIVATE STAGGER_HAVE_IDA=1)
endif()

add_executable(stagger_keygen src/keygen_main.cpp)
target_link_libraries(stagger_keygen PRIVATE stagger_proto CLI11::CLI11 stagger_warnings)
