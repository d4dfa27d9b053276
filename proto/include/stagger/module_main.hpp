// The command line shared by the module executables (dynamics_module, constraint_module).
#pragma once

#include <chrono>
#include <cstdio>
#include <exception>
#include <functional>
#include <string>

#include <CLI/CLI.hpp>
#include <zmq.hpp>

namespace stagger::wire {

using ServerFn = std::function<int(zmq::context_t&, const std::string& endpoint, bool bind,
                                   const std::string& scene_path, std::chrono::milliseconds idle_timeout)>;

inline int module_main(int argc, char** argv, const std::string& name, const std::string& about,
                       const ServerFn& server) {
  CLI::App app{about, name};
  std::string scene;
  std::string endpoint;
  bool bind = false;
  int idle_ms = 30000;
  app.add_option("--scene", scene, "scene file (.pbtxt or .json), the same the coordinator loaded")->required();
  app.add_option("--endpoint", endpoint,
                 "ZeroMQ endpoint: ipc://PATH, tcp://127.0.0.1:PORT or inproc://NAME")->required();
  app.add_flag("--bind", bind, "bind the endpoint and wait for a coordinator (default: connect to it)");
  app.add_option("--idle-timeout-ms", idle_ms, "exit when no request arrives for this long")->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);
  try {
    zmq::context_t ctx(1);
    return server(ctx, endpoint, bind, scene, std::chrono::milliseconds(idle_ms));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", name.c_str(), e.what());
    return 2;
  }
}

}  // namespace stagger::wire
