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
# The IDA peer's tests only where the peer is built (SUNDIALS installed: scripts/setup-peer.sh).
if(NOT TARGET ida_peer)
  list(FILTER UNIT_TEST_SOURCES EXCLUDE REGEX "/unit/ida_peer/")
endif()
if(UNIT_TEST_SOURCES)
  add_executable(unit_tests ${UNIT_TEST_SOURCES})
  target_link_libraries(unit_tests PRIVATE stagger_core scene_io dynamics constraint coordinator stagger_test_support
    GTest::gtest_main stagger_warnings)
  if(TARGET ida_peer)
    target_link_libraries(unit_tests PRIVATE ida_peer)
  endif()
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

# Bit-for-bit trajectories against the hashes stored before the house was rebuilt (issue 9): the GCC
# release build only (another compiler or sanitizer rounds differently).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_BUILD_TYPE STREQUAL "Release")
  add_test(NAME golden_trajectories COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/golden ${CMAKE_RUNTIME_OUTPUT_DIRECTORY})
  set_tests_properties(golden_trajectories PROPERTIES LABELS integration TIMEOUT 600)
endif()

# No function in the coordinator or the modules longer than 150 lines (issue 9); the check must
# catch one of 151 lines.
add_test(NAME function_size COMMAND python3 ${PROJECT_SOURCE_DIR}/scripts/check-function-size ${PROJECT_SOURCE_DIR}
  coordinator dynamics_module constraint_module python examples)
add_test(NAME function_size_selftest COMMAND bash -c
  "d=$(mktemp -d) && mkdir $d/x && { echo 'int f(int a) {'; for i in $(seq 149); do echo '  a += 1;'; done; echo '  return a; }'; } > $d/x/f.cpp && ! python3 ${PROJECT_SOURCE_DIR}/scripts/check-function-size $d x 2>/dev/null && rm -rf $d")
add_test(NAME function_size_selftest_python COMMAND bash -c
  "d=$(mktemp -d) && mkdir $d/x && { echo 'def f(a):'; for i in $(seq 149); do echo '    a += 1'; done; echo '    return a'; } > $d/x/f.py && ! python3 ${PROJECT_SOURCE_DIR}/scripts/check-function-size $d x 2>/dev/null && rm -rf $d")
set_tests_properties(function_size function_size_selftest function_size_selftest_python PROPERTIES LABELS unit)

# report.html's libraries are optional: without npm, or offline, the build goes on (scripts/report-libs).
add_test(NAME report_libs_without_npm COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report_libs_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(report_libs_without_npm PROPERTIES LABELS unit)

# The Python module stagger and the constraint module written in Python (tests/python/, pytest from Debian run
# by the interpreter the module was built for, docs/decisions.md 36). Where pybind11 or Python's headers are
# absent, or the module is off (the sanitized build: an ASan runtime cannot be loaded into python3), one test
# says so and is skipped.
if(STAGGER_PYTHON_FOUND)
  set(parts run sweep example)
  if(TARGET python_solver_example)
    list(APPEND parts solver)  # examples/python_solver is built with the examples (STAGGER_BUILD_EXAMPLES)
  endif()
  foreach(part ${parts})
    add_test(NAME python_${part} COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider
      ${CMAKE_CURRENT_SOURCE_DIR}/python/test_${part}.py)
    set_tests_properties(python_${part} PROPERTIES LABELS python TIMEOUT 300 ENVIRONMENT
      "PYTHONDONTWRITEBYTECODE=1;STAGGER_SOURCE_DIR=${PROJECT_SOURCE_DIR};STAGGER_BIN_DIR=${CMAKE_RUNTIME_OUTPUT_DIRECTORY};STAGGER_PYTHON_DIR=${STAGGER_PYTHON_DIR};STAGGER_EXAMPLES_DIR=${CMAKE_BINARY_DIR}/examples")
  endforeach()
else()
  if(STAGGER_PYTHON)
    set(why "pybind11 or Python 3's headers not found (Debian: apt-get install pybind11-dev python3-dev, or bash scripts/setup.sh)")
  else()
    set(why "STAGGER_PYTHON is OFF in this build")
  endif()
  add_test(NAME python_tests COMMAND ${CMAKE_COMMAND} -E echo "python tests skipped: the module stagger is not built: ${why}")
  set_tests_properties(python_tests PROPERTIES LABELS python SKIP_REGULAR_EXPRESSION "python tests skipped")
endif()
