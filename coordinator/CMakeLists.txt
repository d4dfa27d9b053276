# report.html's page (report/): its own JavaScript and CSS, and the libraries of report/package-lock.json
# (uPlot) fetched with npm at build time by scripts/report-libs, which never fails: without npm, offline, or
# with STAGGER_REPORT_NPM=OFF the page draws its own SVG plots. All of it is embedded into the executables
# (report/embed.cmake), so a report is one file.
option(STAGGER_REPORT_NPM "fetch uPlot from the npm registry for report.html (without it: the page's own SVG plots)" ON)
set(REPORT_DIR ${PROJECT_SOURCE_DIR}/report)
set(REPORT_LIBS_DIR ${CMAKE_BINARY_DIR}/report-libs)
set(REPORT_SOURCES ${REPORT_DIR}/plot.js ${REPORT_DIR}/run_report.js ${REPORT_DIR}/sweep_report.js ${REPORT_DIR}/errors.js
  ${REPORT_DIR}/report.css)
if(STAGGER_REPORT_NPM)
  set(REPORT_NPM_MODE on)
else()
  set(REPORT_NPM_MODE off)
endif()
add_custom_command(OUTPUT ${REPORT_LIBS_DIR}/stamp
  COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/report-libs ${REPORT_DIR} ${REPORT_LIBS_DIR} ${REPORT_NPM_MODE}
  DEPENDS ${REPORT_DIR}/package.json ${REPORT_DIR}/package-lock.json ${PROJECT_SOURCE_DIR}/scripts/report-libs
  COMMENT "report.html: the libraries of report/package-lock.json (npm ci; optional)" VERBATIM)
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/report_assets.cpp
  COMMAND ${CMAKE_COMMAND} -DREPORT_DIR=${REPORT_DIR} -DLIBS_DIR=${REPORT_LIBS_DIR}
    -DOUT=${CMAKE_CURRENT_BINARY_DIR}/report_assets.cpp -P ${REPORT_DIR}/embed.cmake
  DEPENDS ${REPORT_LIBS_DIR}/stamp ${REPORT_SOURCES} ${REPORT_DIR}/embed.cmake
  COMMENT "report.html: embedding its scripts" VERBATIM)

add_library(coordinator src/report.cpp ${CMAKE_CURRENT_BINARY_DIR}/report_assets.cpp src/run.cpp src/command.cpp src/sweep.cpp src/interrupt.cpp src/module_link.cpp src/modules.cpp src/ports.cpp src/checkpoint.cpp src/extrapolate.cpp src/settings.cpp src/output.cpp src/process.cpp)
target_include_directories(coordinator PUBLIC include)
target_link_libraries(coordinator PUBLIC stagger_core scene_io stagger_proto PRIVATE stagger_warnings)

# The executable links the module libraries only to run them as threads (transport inproc).
add_executable(coordinator_exe src/main.cpp)
set_target_properties(coordinator_exe PROPERTIES OUTPUT_NAME coordinator)
target_link_libraries(coordinator_exe PRIVATE coordinator dynamics constraint CLI11::CLI11 stagger_warnings)

add_executable(sweep src/sweep_main.cpp src/sweep_parallel.cpp)
target_link_libraries(sweep PRIVATE coordinator dynamics constraint CLI11::CLI11 stagger_warnings)
if(TARGET ida_peer)
  target_link_libraries(sweep PRIVATE ida_peer)
  target_compile_definitions(sweep PRIVATE STAGGER_HAVE_IDA=1)
endif()

add_executable(stagger_keygen src/keygen_main.cpp)
target_link_libraries(stagger_keygen PRIVATE stagger_proto CLI11::CLI11 stagger_warnings)
