# Generated protobuf code plus the transport edge shared by all processes (stagger_proto).
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/gen/stagger_proto)
add_library(stagger_proto
  ${CMAKE_CURRENT_SOURCE_DIR}/scene.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/messages.proto
  src/channel.cpp
  src/serve.cpp
  src/fault.cpp
  src/record.cpp
  src/security.cpp
  src/shm.cpp)
protobuf_generate(TARGET stagger_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen/stagger_proto)
target_include_directories(stagger_proto PUBLIC
  ${CMAKE_CURRENT_BINARY_DIR}/gen
  ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(stagger_proto PUBLIC stagger_core protobuf::libprotobuf cppzmq Eigen3::Eigen CLI11::CLI11)
