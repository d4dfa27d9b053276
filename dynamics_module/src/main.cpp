// dynamics_module: the displacement solver process.
#include "dynamics_module/server.hpp"
#include "stagger/module_main.hpp"

int main(int argc, char** argv) {
  return stagger::wire::module_main(argc, argv, "dynamics_module",
                                    "Stagger dynamics module: trapezoidal displacement solver, "
                                    "driven by a coordinator over ZeroMQ.",
                                    stagger::dynamics::run_server, stagger::dynamics::make_handler, "dynamics");
}
