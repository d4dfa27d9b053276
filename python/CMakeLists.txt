# The Python module `stagger` (docs/decisions.md 36): _stagger (pybind11) calls the coordinator library's
# run_command, the command line's own run; the package's Python files read its trajectory.csv and
# summary.json into numpy arrays and a dict. Built only where pybind11 and Python 3's headers are found
# (Debian: pybind11-dev python3-dev, installed by scripts/setup.sh); else the Python tests say why they skip.
#
# The interpreter: Debian's /usr/bin/python3, whose packages (python3-numpy, python3-pytest, ...) the module
# and its tests use; a python3 earlier on PATH (pyenv, a venv) may lack them. -DPython_EXECUTABLE=... (or
# -DPython3_EXECUTABLE=...) overrides. pybind11 then builds for that interpreter (FindPython, pybind11's new mode).
set(STAGGER_PYTHON_FOUND OFF)
if(STAGGER_PYTHON)
  if(NOT DEFINED Python_EXECUTABLE)
    if(DEFINED Python3_EXECUTABLE)
      set(Python_EXECUTABLE ${Python3_EXECUTABLE})  # FindPython3's name for it, as given
    elseif(EXISTS /usr/bin/python3)
      set(Python_EXECUTABLE /usr/bin/python3)
    endif()
  endif()
  find_package(Python 3 COMPONENTS Interpreter Development.Module QUIET)
  if(Python_FOUND)
    find_package(pybind11 2.6 CONFIG QUIET)
  endif()
  if(Python_FOUND AND pybind11_FOUND)
    set(STAGGER_PYTHON_FOUND ON)
  else()
    if(NOT Python_FOUND)
      set(missing "Python 3's headers (for ${Python_EXECUTABLE})")
    else()
      set(missing "pybind11")
    endif()
    message(STATUS "Python module stagger: not built, ${missing} not found (Debian: apt-get install pybind11-dev python3-dev)")
  endif()
endif()
set(STAGGER_PYTHON_FOUND ${STAGGER_PYTHON_FOUND} PARENT_SCOPE)
set(Python_EXECUTABLE ${Python_EXECUTABLE} PARENT_SCOPE)
if(NOT STAGGER_PYTHON_FOUND)
  return()
endif()

set(STAGGER_PYTHON_DIR ${CMAKE_BINARY_DIR}/python)
set(STAGGER_PYTHON_DIR ${STAGGER_PYTHON_DIR} PARENT_SCOPE)
# NO_EXTRAS: no link-time optimization (the arithmetic is in the libraries, built as for the executables).
pybind11_add_module(stagger_python MODULE NO_EXTRAS src/module.cpp)
set_target_properties(stagger_python PROPERTIES OUTPUT_NAME _stagger LIBRARY_OUTPUT_DIRECTORY ${STAGGER_PYTHON_DIR}/stagger)
target_link_libraries(stagger_python PRIVATE coordinator dynamics constraint stagger_warnings)
# The module processes of transports ipc, shm and tcp are the built executables.
target_compile_definitions(stagger_python PRIVATE STAGGER_MODULE_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(stagger_python dynamics_module constraint_module)

# The package's Python files beside the extension (build/python/stagger/), copied whenever they change.
file(GLOB STAGGER_PY_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/stagger/*.py)
set(STAGGER_PY_COPIES)
foreach(f ${STAGGER_PY_FILES})
  get_filename_component(name ${f} NAME)
  add_custom_command(OUTPUT ${STAGGER_PYTHON_DIR}/stagger/${name}
    COMMAND ${CMAKE_COMMAND} -E copy ${f} ${STAGGER_PYTHON_DIR}/stagger/${name} DEPENDS ${f} VERBATIM)
  list(APPEND STAGGER_PY_COPIES ${STAGGER_PYTHON_DIR}/stagger/${name})
endforeach()
add_custom_target(stagger_python_files ALL DEPENDS ${STAGGER_PY_COPIES})
add_dependencies(stagger_python stagger_python_files)
