# The SUNDIALS IDA peer (optional: bash scripts/setup-peer.sh installs libsundials-dev).
add_library(ida_peer src/ida_ggl.cpp)
target_include_directories(ida_peer PUBLIC include)
target_link_libraries(ida_peer PUBLIC stagger_core scene_io
  PRIVATE SUNDIALS::ida_shared SUNDIALS::nvecserial_shared SUNDIALS::sunmatrixdense_shared
          SUNDIALS::sunlinsoldense_shared stagger_warnings)
