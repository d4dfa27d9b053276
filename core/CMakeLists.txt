# The numeric core (stagger_core): the model (M, Q, Phi, B, dPhi/dt, g, events, the consistent
# initial state) built from a plain C++ scene description, the integrator, the constraint solvers
# and their linear algebra, and the error base every part uses. No protobuf, ZeroMQ or CLI11.
add_library(stagger_core STATIC
  src/error.cpp
  src/stepper.cpp
  src/subsystems.cpp
  src/scene_error.cpp
  src/model.cpp
  src/layout.cpp
  src/spatial.cpp
  src/spatial_elements.cpp
  src/constraints.cpp
  src/forces.cpp
  src/events.cpp
  src/integrator.cpp
  src/solver.cpp
  src/staggered.cpp
  src/baumgarte.cpp
  src/penalty.cpp
  src/linalg.cpp
  src/tolerance.cpp
  src/expression.cpp
  src/assemble.cpp)
target_include_directories(stagger_core PUBLIC include)
target_link_libraries(stagger_core PUBLIC Eigen3::Eigen PRIVATE stagger_warnings)
# Enforcement: poison headers for protobuf, ZeroMQ and CLI11 come first on the core's own include
# path (PRIVATE: consumers are unaffected), so including one fails with a clear #error instead of
# finding /usr/include; the core links none of those libraries, so the generated stagger_proto/*.pb.h
# are not on its path at all. scripts/check-architecture (ctest architecture) checks every arrow.
target_include_directories(stagger_core BEFORE PRIVATE forbidden)
