# Google Benchmark programs (speed targets live here, never in timed tests).
add_executable(messaging_bench messaging_bench.cpp)
target_link_libraries(messaging_bench PRIVATE coordinator dynamics constraint benchmark::benchmark stagger_warnings)
target_compile_definitions(messaging_bench PRIVATE STAGGER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  STAGGER_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")

add_executable(chain_bench chain_bench.cpp)
target_link_libraries(chain_bench PRIVATE coordinator dynamics constraint benchmark::benchmark stagger_warnings)
target_compile_definitions(chain_bench PRIVATE STAGGER_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
