// Reading scene files: Protocol Buffers text format (.pbtxt) or JSON (.json), and their conversion
// to the numeric core's plain description (describe).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "stagger_core/description.hpp"
#include "stagger_proto/scene.pb.h"

namespace google::protobuf {
class TextFormat;
}

namespace stagger::scene_model {

struct ParseLocations;  // where each field was written (text format only)

struct LoadedScene {
  scene::Scene scene;
  std::string source;  // file name, or "<embedded slider_crank>"
  std::shared_ptr<const ParseLocations> locations;

  /// "source:line:col" for a field path (as far as the locations go), else "source".
  std::string where(const FieldPath& path) const;
  /// describe(scene): what the core's Model and EventMonitor are built from.
  SceneDescription description() const;
};

/// The scene as the core's plain description, field by field (an unset sub-message reads as its
/// defaults, except where the description keeps an std::optional).
SceneDescription describe(const scene::Scene& scene);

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

/// 64-bit FNV-1a of bytes (standard offset basis and prime).
std::uint64_t fnv1a64(std::string_view bytes);

/// fnv1a64 of the message's deterministic serialization (the scene digest, the checkpoint's checksum).
std::uint64_t message_digest(const google::protobuf::Message& message);

/// The scene in text format.
std::string to_text(const scene::Scene& scene);

}  // namespace stagger::scene_model
