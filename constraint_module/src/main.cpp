// constraint_module: the lambda-equation solver process.
#include "constraint_module/server.hpp"
#include "stagger/module_main.hpp"

int main(int argc, char** argv) {
  return stagger::wire::module_main(argc, argv, "constraint_module",
                                    "Stagger constraint module: staggered lambda-equation solver, "
                                    "driven by a coordinator over ZeroMQ.",
                                    stagger::constraint::run_server, stagger::constraint::make_handler, "constraint");
}
