// Reading scene files: Protocol Buffers text format (.pbtxt) or JSON (.json).
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "stagger_proto/scene.pb.h"

namespace google::protobuf {
class TextFormat;
}

namespace stagger::scene_model {

/// A path to a field of the scene, e.g. constraints[2].revolute.a.body.
struct FieldPath {
  std::vector<std::pair<std::string, int>> parts;  // field name, index (-1: not repeated)
  FieldPath child(std::string name, int index = -1) const;
  std::string str() const;
};

/// A semantic error in a scene: which field, and what is wrong with it.
class SceneError : public std::invalid_argument {
 public:
  SceneError(FieldPath path, const std::string& what);
  const FieldPath& path() const { return path_; }
  const std::string& detail() const { return detail_; }

 private:
  FieldPath path_;
  std::string detail_;
};

struct ParseLocations;  // where each field was written (text format only)

struct LoadedScene {
  scene::Scene scene;
  std::string source;  // file name, or "<embedded slider_crank>"
  std::shared_ptr<const ParseLocations> locations;

  /// "source:line:col" for a field path (as far as the locations go), else "source".
  std::string where(const FieldPath& path) const;
};

/// Parses a scene. format "json" uses protobuf's JSON mapping, anything else text format.
/// Throws stagger::Error(bad_scene) naming source, line and column of a syntax error.
LoadedScene parse_scene(const std::string& text, const std::string& source,
                        const std::string& format = "pbtxt");

/// The generated N-link pendulum chain (scaling benchmarks): N particles of mass 1/N on links of
/// length 1/N (squared distance rows), the first pinned to the origin by its link, horizontal at
/// rest under gravity. n = 2N, m = N; S is tridiagonal. Name "chain_N".
LoadedScene chain_scene(int links);

/// The generated closed N-bar loop: N particles (mass 1/N) hanging between two ground points on a
/// half circle of radius 1/pi, N + 1 equal links (squared distance rows). n = 2N, m = N + 1, N - 1
/// degrees of freedom; S is tridiagonal. Name "loop_N". "loop:N" in load_scene_file.
LoadedScene loop_scene(int particles);

/// Reads and parses a file (format from its extension), or generates "chain:N".
/// Throws stagger::Error(bad_scene).
LoadedScene load_scene_file(const std::string& path);

/// The slider-crank scene compiled into the binary (scenes/slider_crank.pbtxt).
LoadedScene embedded_slider_crank();

/// 64-bit FNV-1a digest of the scene's model (bodies, constraints, forces; not solver settings).
std::uint64_t scene_digest(const scene::Scene& scene);

/// The scene in text format.
std::string to_text(const scene::Scene& scene);

}  // namespace stagger::scene_model
