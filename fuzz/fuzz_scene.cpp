// libFuzzer target: arbitrary bytes as a scene (text format and JSON), then the model and its
// events built from it, and one evaluation of M, Q, Phi, B, g at the scene's initial state. Every
// bad input must end in a named error (stagger::Error, SceneError, std::invalid_argument), never a
// crash or a sanitizer report.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "scene_io/scene.hpp"
#include "stagger_core/error.hpp"
#include "stagger_core/events.hpp"
#include "stagger_core/model.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  for (const char* format : {"pbtxt", "json"}) {
    try {
      const auto loaded = stagger::scene_model::parse_scene(text, "fuzz", format);
      if (loaded.scene.bodies_size() > 200 || loaded.scene.constraints_size() > 200) continue;  // keep runs short
      stagger::scene_model::Model model(loaded.description());
      stagger::scene_model::EventMonitor events(loaded.description(), model);
      const auto q = model.initial_q();
      const auto v = model.initial_v();
      (void)model.Q(q, v, 0.0);
      (void)model.phi(q, v, 0.0);
      (void)model.B(q, 0.0);
      (void)model.g(q, v, 0.0);
      (void)events.update(q, q, model);
      (void)stagger::scene_model::scene_digest(loaded.scene);
    } catch (const stagger::Error&) {
    } catch (const std::invalid_argument&) {  // SceneError and size errors
    }
  }
  return 0;
}
