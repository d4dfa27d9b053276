// The command line shared by the module executables (dynamics_module, constraint_module).
#pragma once

#include <chrono>
#include <cstdio>
#include <exception>
#include <functional>
#include <string>

#include <CLI/CLI.hpp>
#include <zmq.hpp>

#include "stagger/record.hpp"

namespace stagger::wire {

using ServerFn = std::function<int(zmq::context_t&, const std::string& endpoint, bool bind,
                                   const std::string& scene_path, std::chrono::milliseconds idle_timeout)>;

/// Makes the module's handler for a scene file (for --replay).
using HandlerFn = std::function<Handler(const std::string& scene_path)>;

inline int module_main(int argc, char** argv, const std::string& name, const std::string& about,
                       const ServerFn& server, const HandlerFn& make_handler, const std::string& role) {
  CLI::App app{about, name};
  std::string scene;
  std::string endpoint;
  bool bind = false;
  int idle_ms = 30000;
  app.add_option("--scene", scene, "scene file (.pbtxt or .json), the same the coordinator loaded")->required();
  std::string replay_file;
  app.add_option("--endpoint", endpoint, "ZeroMQ endpoint: ipc://PATH, tcp://127.0.0.1:PORT or inproc://NAME");
  app.add_option("--replay", replay_file,
                 "replay this module's messages from a coordinator --record file (messages.rec) and check its "
                 "replies bit for bit, instead of serving");
  app.add_flag("--bind", bind, "bind the endpoint and wait for a coordinator (default: connect to it)");
  app.add_option("--idle-timeout-ms", idle_ms, "exit when no request arrives for this long")->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);
  try {
    if (!replay_file.empty()) return replay(replay_file, role, make_handler(scene));
    if (endpoint.empty()) {
      std::fprintf(stderr, "%s: --endpoint is required (or --replay)\n", name.c_str());
      return 2;
    }
    zmq::context_t ctx(1);
    return server(ctx, endpoint, bind, scene, std::chrono::milliseconds(idle_ms));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", name.c_str(), e.what());
    return 2;
  }
}

}  // namespace stagger::wire
