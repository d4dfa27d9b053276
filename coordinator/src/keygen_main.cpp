// stagger_keygen: makes a CURVE key pair for modules and coordinators that talk off loopback.
#include <cstdio>
#include <exception>
#include <string>

#include <CLI/CLI.hpp>

#include "stagger/security.hpp"

int main(int argc, char** argv) {
  CLI::App app{"Makes a ZeroMQ CURVE key pair: NAME.key (public and secret key, mode 0600) and NAME.pub "
               "(the public key, for the peers that admit this one: a module's --curve-clients, a "
               "coordinator's --dynamics-public-key / --constraint-public-key).",
               "stagger_keygen"};
  std::string name;
  app.add_option("NAME", name, "path prefix of the two files")->required();
  CLI11_PARSE(app, argc, argv);
  try {
    const stagger::wire::CurveKeyPair key = stagger::wire::make_key_pair();
    stagger::wire::write_key_files(name, key);
    std::printf("%s.key %s.pub %s\n", name.c_str(), name.c_str(), key.public_key.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "stagger_keygen: %s\n", e.what());
    return 2;
  }
}
