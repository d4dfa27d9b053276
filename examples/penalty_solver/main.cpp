// A penalty constraint solver (Park and Chiou Eq. 23: lambda = Phi/eps) that speaks Stagger's
// protocol (docs/protocol.md), written against the .proto files only. It supports the one element
// the pendulum needs: a squared distance between a particle and a ground point,
//   Phi = |p - p0|^2 - L^2 (m^2),  B = 2 (p - p0)^T on the particle's (x, y).
// Usage (as the coordinator starts it): penalty_solver --scene FILE --endpoint ENDPOINT
#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/text_format.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <zmq.hpp>

#include "messages.pb.h"
#include "scene.pb.h"

namespace {

// The scene digest of docs/protocol.md: FNV-1a 64 of the deterministic serialization of the scene
// without name, description and solver.
std::uint64_t digest(stagger::scene::Scene scene) {
  scene.clear_solver();
  scene.clear_name();
  scene.clear_description();
  std::string bytes;
  {
    google::protobuf::io::StringOutputStream stream(&bytes);
    google::protobuf::io::CodedOutputStream coded(&stream);
    coded.SetSerializationDeterministic(true);
    scene.SerializeToCodedStream(&coded);
  }
  std::uint64_t h = 14695981039346656037ULL;  // the FNV-1a 64 offset basis
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  return h;
}

struct Row {
  int ix = 0;          // index of the particle's x in q (y is ix + 1)
  double x0 = 0, y0 = 0, length = 1;
};

}  // namespace

int main(int argc, char** argv) {
  std::string scene_path, endpoint;
  for (int i = 1; i + 1 < argc; ++i) {
    if (std::strcmp(argv[i], "--scene") == 0) scene_path = argv[++i];
    else if (std::strcmp(argv[i], "--endpoint") == 0) endpoint = argv[++i];
  }
  if (scene_path.empty() || endpoint.empty()) {
    std::fprintf(stderr, "usage: penalty_solver --scene FILE --endpoint ENDPOINT\n");
    return 2;
  }
  std::ifstream in(scene_path);
  std::stringstream text;
  text << in.rdbuf();
  stagger::scene::Scene scene;
  if (!google::protobuf::TextFormat::ParseFromString(text.str(), &scene)) {
    std::fprintf(stderr, "penalty_solver: %s does not parse\n", scene_path.c_str());
    return 2;
  }
  // Coordinates: particles 2, rotors 1, planar bodies 3, in scene order.
  std::vector<int> offset;
  int n = 0;
  for (const auto& b : scene.bodies()) {
    offset.push_back(n);
    n += b.has_particle() ? 2 : b.has_rotor() ? 1 : 3;
  }
  std::vector<Row> rows;
  for (const auto& c : scene.constraints()) {
    const auto& d = c.distance();
    int body = -1;
    for (int i = 0; i < scene.bodies_size(); ++i) {
      if (scene.bodies(i).name() == d.a().body()) body = i;
    }
    const bool ground_b = (d.b().body().empty() || d.b().body() == "ground") && !d.b().has_at_t();  // a fixed ground point
    if (!c.has_distance() || d.form() != stagger::scene::Distance::SQUARED || body < 0 ||
        !scene.bodies(body).has_particle() || !ground_b) {
      std::fprintf(stderr, "penalty_solver: constraint '%s': only squared particle-ground distances are supported\n",
                   c.name().c_str());
      return 2;
    }
    rows.push_back(Row{offset[body], d.b().at().x(), d.b().at().y(), d.length()});
  }
  const int m = static_cast<int>(rows.size());

  zmq::context_t ctx(1);
  zmq::socket_t socket(ctx, zmq::socket_type::rep);
  socket.set(zmq::sockopt::linger, 0);
  socket.connect(endpoint);
  double eps = 0.0;
  for (;;) {
    zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
    if (zmq::poll(&item, 1, std::chrono::milliseconds(30000)) == 0) return 3;  // no coordinator
    zmq::message_t msg;
    if (!socket.recv(msg)) return 3;
    stagger::wire::Request request;
    stagger::wire::Reply reply;
    if (!request.ParseFromArray(msg.data(), static_cast<int>(msg.size()))) {
      reply.mutable_error()->set_message("request does not parse");
    } else if (request.has_hello()) {
      const auto& hello = request.hello();
      if (hello.expected_role() != "constraint" || hello.n() != n || hello.m() != m ||
          hello.scene_digest() != digest(scene) || !(hello.solver().eps() > 0.0)) {
        reply.mutable_error()->set_message("penalty_solver: Hello does not match this scene (or eps <= 0)");
        reply.mutable_error()->set_code(stagger::wire::ErrorReply::HANDSHAKE);
      } else {
        eps = hello.solver().eps();
        auto* r = reply.mutable_hello();
        r->set_protocol_version(2);
        r->set_role("constraint");
        r->set_scene_digest(digest(scene));
        r->set_n(n);
        r->set_m(m);
        r->set_pid(::getpid());
      }
    } else if (request.has_init() || request.has_shutdown()) {
      reply.mutable_ack();
    } else if (request.has_pass()) {
      const auto& q = request.pass().point().q();
      auto* force = reply.mutable_force();
      std::vector<double> f(static_cast<std::size_t>(n), 0.0);
      for (const Row& row : rows) {
        const double dx = q[row.ix] - row.x0, dy = q[row.ix + 1] - row.y0;
        const double lambda = (dx * dx + dy * dy - row.length * row.length) / eps;  // Eq. (23)
        force->add_lambda(lambda);
        f[static_cast<std::size_t>(row.ix)] += 2.0 * dx * lambda;  // B^T lambda
        f[static_cast<std::size_t>(row.ix) + 1] += 2.0 * dy * lambda;
      }
      for (double x : f) force->add_f(x);
    } else if (request.has_con_commit()) {
      reply.mutable_committed();
    } else {
      reply.mutable_error()->set_message("penalty_solver: unexpected request");
      reply.mutable_error()->set_code(stagger::wire::ErrorReply::BAD_MESSAGE);
    }
    reply.set_seq(request.seq());
    const std::string out = reply.SerializeAsString();
    if (!socket.send(zmq::buffer(out), zmq::send_flags::none)) return 3;
    if (request.has_shutdown()) return 0;
  }
}
