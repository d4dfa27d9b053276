include(GoogleTest)

# Paths the tests need: the source tree (scenes, reference CSVs) and the built executables.
add_library(stagger_test_support INTERFACE)
target_include_directories(stagger_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/support)
target_compile_definitions(stagger_test_support INTERFACE
  STAGGER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  STAGGER_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
  STAGGER_EXAMPLES_DIR="${CMAKE_BINARY_DIR}/examples")

# Unit tests: one <file>_test.cpp per source file, under tests/unit/<module>/.
file(GLOB_RECURSE UNIT_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*_test.cpp)
if(UNIT_TEST_SOURCES)
  add_executable(unit_tests ${UNIT_TEST_SOURCES})
  target_link_libraries(unit_tests PRIVATE stagger_core scene_io dynamics constraint coordinator stagger_test_support
    GTest::gtest_main stagger_warnings)
  gtest_discover_tests(unit_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)
endif()

# The include arrows between the parts (docs/architecture.md), and a self-test of that check: a copy of
# the tree with one forbidden include must fail, naming file:line.
add_test(NAME architecture COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/check-architecture ${PROJECT_SOURCE_DIR})
add_test(NAME architecture_selftest COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/check-architecture --self-test)
set_tests_properties(architecture architecture_selftest PROPERTIES LABELS unit)

# Integration tests: the coordinator and its two module processes over real local sockets.
file(GLOB INTEGRATION_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/*_test.cpp)
add_executable(integration_tests ${INTEGRATION_TEST_SOURCES})
target_link_libraries(integration_tests PRIVATE scene_io stagger_proto stagger_test_support GTest::gtest_main stagger_warnings)
add_dependencies(integration_tests coordinator_exe dynamics_module constraint_module)
if(STAGGER_BUILD_EXAMPLES)
  add_dependencies(integration_tests penalty_solver_example)
  target_compile_definitions(integration_tests PRIVATE STAGGER_HAVE_EXAMPLES=1)
endif()
gtest_discover_tests(integration_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS integration TIMEOUT 300)
