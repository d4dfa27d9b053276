# libFuzzer targets (clang only): bash scripts/fuzz builds and runs them.
foreach(target fuzz_scene fuzz_dynamics fuzz_constraint)
  if(target STREQUAL "fuzz_scene")
    add_executable(${target} fuzz_scene.cpp)
    target_link_libraries(${target} PRIVATE scene_model)
  else()
    add_executable(${target} fuzz_module.cpp)
    target_link_libraries(${target} PRIVATE dynamics constraint)
    target_compile_definitions(${target} PRIVATE STAGGER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
      FUZZ_ROLE_DYNAMICS=$<STREQUAL:${target},fuzz_dynamics>)
  endif()
  target_compile_options(${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
endforeach()
