# A user's own constraint solver, built on its own: it needs only Stagger's .proto files,
# protobuf and cppzmq (no Stagger library). Build:
#   cmake -S examples/penalty_solver -B build-example && cmake --build build-example
# Run:   coordinator --scene scenes/pendulum.pbtxt --constraint-solver penalty --eps 1e-3 \
#          --constraint-module build-example/penalty_solver
cmake_minimum_required(VERSION 3.25)
project(StaggerPenaltyExample LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Protobuf REQUIRED)
find_package(cppzmq REQUIRED)

set(STAGGER_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../../proto CACHE PATH "Stagger's proto/ folder")
set(GEN ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${GEN})
add_custom_command(
  OUTPUT ${GEN}/scene.pb.cc ${GEN}/scene.pb.h ${GEN}/messages.pb.cc ${GEN}/messages.pb.h
  COMMAND protobuf::protoc --cpp_out=${GEN} -I ${STAGGER_PROTO_DIR}
          ${STAGGER_PROTO_DIR}/scene.proto ${STAGGER_PROTO_DIR}/messages.proto
  DEPENDS ${STAGGER_PROTO_DIR}/scene.proto ${STAGGER_PROTO_DIR}/messages.proto)
add_executable(penalty_solver main.cpp ${GEN}/scene.pb.cc ${GEN}/messages.pb.cc)
target_include_directories(penalty_solver PRIVATE ${GEN})
target_link_libraries(penalty_solver PRIVATE protobuf::libprotobuf cppzmq)
target_compile_options(penalty_solver PRIVATE -Wall -Wextra)
