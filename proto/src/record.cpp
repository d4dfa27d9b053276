#include "stagger/record.hpp"

#include <fstream>
#include <sstream>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl.h>

#include "stagger_core/error.hpp"

namespace stagger::wire {

Recorder::Recorder(const std::string& path) : file_(std::fopen(path.c_str(), "wb")), path_(path) {
  if (!file_) throw Error(ErrorCode::io, path + ": cannot open the recording for writing");
}

Recorder::~Recorder() {
  if (file_) std::fclose(file_);
}

void Recorder::write(const std::string& role, const Request& request, const Reply& reply) {
  Recorded r;
  r.set_role(role);
  r.set_request(request.SerializeAsString());
  r.set_reply(reply.SerializeAsString());
  std::string bytes;
  {
    google::protobuf::io::StringOutputStream stream(&bytes);
    google::protobuf::io::CodedOutputStream coded(&stream);
    coded.WriteVarint32(static_cast<std::uint32_t>(r.ByteSizeLong()));
    r.SerializeToCodedStream(&coded);
  }
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size()) throw Error(ErrorCode::io, path_ + ": write failed");
  std::fflush(file_);  // a run that dies keeps its recording up to the last exchange
}

int replay(const std::string& path, const std::string& role, const Handler& handler) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    std::fprintf(stderr, "replay: %s: cannot open\n", path.c_str());
    return 2;
  }
  google::protobuf::io::IstreamInputStream stream(&in);
  google::protobuf::io::CodedInputStream coded(&stream);
  coded.SetTotalBytesLimit(1 << 30);
  long count = 0, index = 0;
  std::uint32_t size = 0;
  while (coded.ReadVarint32(&size)) {
    ++index;
    Recorded r;
    const auto limit = coded.PushLimit(static_cast<int>(size));
    if (!r.ParseFromCodedStream(&coded) || !coded.ConsumedEntireMessage()) {
      std::fprintf(stderr, "replay: %s: record %ld does not parse\n", path.c_str(), index);
      return 2;
    }
    coded.PopLimit(limit);
    if (r.role() != role) continue;
    bool shutdown = false;
    Reply got, want;
    if (!got.ParseFromString(handle_bytes(handler, r.request().data(), r.request().size(), &shutdown)) ||
        !want.ParseFromString(r.reply())) {
      std::fprintf(stderr, "replay: record %ld: a reply does not parse\n", index);
      return 2;
    }
    if (got.has_hello()) got.mutable_hello()->clear_pid();  // another process
    if (want.has_hello()) want.mutable_hello()->clear_pid();
    if (want.has_hello()) want.mutable_hello()->clear_session();  // the recorded session's random token
    ++count;
    if (got.SerializeAsString() != want.SerializeAsString()) {
      Request request;
      request.ParseFromString(r.request());
      const auto* field = Request::descriptor()->FindFieldByNumber(static_cast<int>(request.body_case()));
      std::fprintf(stderr, "replay: message %ld of the %s module (record %ld, seq %llu, %s) differs:\n  recorded: %s\n  replayed: %s\n",
                   count, role.c_str(), index, static_cast<unsigned long long>(request.seq()), field ? field->name().c_str() : "?",
                   want.ShortDebugString().substr(0, 300).c_str(), got.ShortDebugString().substr(0, 300).c_str());
      return 1;
    }
  }
  std::printf("replay: %ld messages of the %s module reproduced bit for bit\n", count, role.c_str());
  return 0;
}

}  // namespace stagger::wire
