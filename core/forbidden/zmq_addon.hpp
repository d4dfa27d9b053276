// Poison header: core/forbidden/ is first on stagger_core's own include path (PRIVATE, so its
// consumers are unaffected). The numeric core includes no protobuf, ZeroMQ or CLI11; the wire
// edges (dynamics_module/src/*_wire.cpp, constraint_module/src/*_wire.cpp) and scene_io do.
#error "stagger_core includes <zmq_addon.hpp> (ZeroMQ): the numeric core must not include protobuf, ZeroMQ or CLI11; move this code to scene_io or a wire edge (docs/architecture.md)"
