// Record and replay (debugging a module, a user's own constraint solver in particular):
// `coordinator --record` writes every exchange to messages.rec; `<module> --replay FILE --scene S`
// feeds the module's recorded requests to a fresh module and checks that it answers bit for bit.
#pragma once

#include <cstdio>
#include <string>

#include "stagger/channel.hpp"

namespace stagger::wire {

class Recorder {
 public:
  /// Opens `path` for writing; throws stagger::Error(io).
  explicit Recorder(const std::string& path);
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;
  void write(const std::string& role, const Request& request, const Reply& reply);

 private:
  std::FILE* file_;
  std::string path_;
};

/// Replays the records of `role` in `path` through `handler`. Returns 0 when every reply is
/// reproduced bit for bit (HelloReply.pid aside), 1 at the first difference (printed), 2 on a bad file.
int replay(const std::string& path, const std::string& role, const Handler& handler);

}  // namespace stagger::wire
