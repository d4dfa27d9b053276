// The command line shared by the module executables (dynamics_module, constraint_module).
#pragma once

#include <chrono>
#include <cstdio>
#include <exception>
#include <functional>
#include <string>

#include <CLI/CLI.hpp>
#include <zmq.hpp>

#include "stagger/cli_checks.hpp"
#include "stagger/record.hpp"
#include "stagger/security.hpp"

namespace stagger::wire {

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
  app.add_option("--idle-timeout-ms", idle_ms, "exit when no request arrives for this long (1 ms to 1 day)")
      ->check(whole_number(1, kMaxTimeoutMs, "milliseconds"));
  std::string curve_key, curve_clients;
  app.add_option("--curve-key", curve_key,
                 "be the CURVE server of the link, with this key pair (stagger_keygen NAME writes NAME.key): with "
                 "--bind required off loopback; a coordinator launching modules over tcp hands each its per-run key "
                 "pair and its own public key this way");
  app.add_option("--curve-clients", curve_clients,
                 "the public keys admitted with --curve-key: a file of public-key lines or a directory of them");
  CLI11_PARSE(app, argc, argv);
  try {
    if (!replay_file.empty()) return replay(replay_file, role, make_handler(scene));
    if (endpoint.empty()) {
      std::fprintf(stderr, "%s: --endpoint is required (or --replay)\n", name.c_str());
      return 2;
    }
    if (curve_key.empty() != curve_clients.empty()) {
      std::fprintf(stderr, "%s: --curve-key and --curve-clients go together\n", name.c_str());
      return 2;
    }
    zmq::context_t ctx(1);
    ServeOptions options;
    options.endpoint = endpoint;
    options.bind = bind;
    options.scene_path = scene;
    options.idle_timeout = std::chrono::milliseconds(idle_ms);
    if (!curve_key.empty()) {
      auto security = std::make_shared<ModuleSecurity>();
      security->key = read_key_pair(curve_key);
      security->authenticator = std::make_shared<Authenticator>(ctx, read_public_keys(curve_clients), name);
      options.security = std::move(security);
    }
    const int status = server(ctx, options);
    if (options.security && options.security->authenticator->refused() > 0) {
      std::fprintf(stderr, "%s: refused %d client(s) without an admitted key\n", name.c_str(),
                   options.security->authenticator->refused());
    }
    return status;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", name.c_str(), e.what());
    return 2;
  }
}

}  // namespace stagger::wire
