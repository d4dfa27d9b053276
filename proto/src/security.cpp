#include "stagger/security.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <map>
#include <fstream>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include "stagger_core/error.hpp"

namespace stagger::wire {

namespace {

constexpr std::size_t kZ85KeyLength = 40;

bool valid_z85_key(const std::string& key) {
  if (key.size() != kZ85KeyLength) return false;
  std::array<std::uint8_t, 32> binary{};
  return zmq_z85_decode(binary.data(), key.c_str()) != nullptr;
}

std::string z85_of(const void* binary32) {
  std::array<char, kZ85KeyLength + 1> text{};
  if (!zmq_z85_encode(text.data(), static_cast<const std::uint8_t*>(binary32), 32)) return {};
  return std::string(text.data(), kZ85KeyLength);
}

std::string short_key(const std::string& key) { return key.substr(0, 8) + "..."; }

// The value of `name = "VALUE"` (quotes optional) on `line`, or nullopt if the line is another.
std::optional<std::string> key_line(const std::string& line, const std::string& name) {
  const auto start = line.find_first_not_of(" \t");
  if (start == std::string::npos || line.compare(start, name.size(), name) != 0) return std::nullopt;
  auto rest = line.substr(start + name.size());
  const auto eq = rest.find('=');
  if (eq == std::string::npos || rest.find_first_not_of(" \t") != eq) return std::nullopt;
  rest = rest.substr(eq + 1);
  rest.erase(0, rest.find_first_not_of(" \t"));
  while (!rest.empty() && (rest.back() == ' ' || rest.back() == '\t' || rest.back() == '\r')) rest.pop_back();
  if (rest.size() >= 2 && rest.front() == '"' && rest.back() == '"') rest = rest.substr(1, rest.size() - 2);
  return rest;
}

KeyLines read_key_lines(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(ErrorCode::io, path + ": cannot read the key file");
  std::stringstream text;
  text << in.rdbuf();
  return parse_key_text(text.str(), path);
}

}  // namespace

KeyLines parse_key_text(const std::string& text, const std::string& origin) {
  const std::string& path = origin;
  std::istringstream in(text);
  KeyLines keys;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    for (const char* name : {"public-key", "secret-key"}) {
      const auto value = key_line(line, name);
      if (!value) continue;
      if (!valid_z85_key(*value)) {
        throw Error(ErrorCode::io, path + ":" + std::to_string(number) + ": " + name +
                                       " is not a 40-character Z85 CURVE key");
      }
      if (name[0] == 'p') keys.public_keys.push_back(*value);
      else keys.secret_key = *value;
    }
  }
  return keys;
}

bool is_private_endpoint(const std::string& endpoint) {
  if (endpoint.rfind("ipc://", 0) == 0 || endpoint.rfind("inproc://", 0) == 0) return true;
  if (endpoint.rfind("tcp://", 0) != 0) return false;
  std::string host = endpoint.substr(6);
  // tcp://source;host:port: the address that listens or is reached is after the last ';' (as libzmq
  // splits it).
  if (const auto semicolon = host.rfind(';'); semicolon != std::string::npos) host = host.substr(semicolon + 1);
  if (!host.empty() && host.front() == '[') {
    const auto close = host.find(']');
    return close != std::string::npos && host.substr(1, close - 1) == "::1";
  }
  host = host.substr(0, host.rfind(':'));
  if (host == "localhost") return true;
  // A numeric IPv4 address in 127.0.0.0/8 only: "127.0.0.1.example.com" is a DNS name, resolved anywhere.
  in_addr address{};
  return ::inet_pton(AF_INET, host.c_str(), &address) == 1 && (ntohl(address.s_addr) >> 24) == 127;
}

CurveKeyPair make_key_pair() {
  std::array<char, kZ85KeyLength + 1> pub{}, sec{};
  if (zmq_curve_keypair(pub.data(), sec.data()) != 0) {
    throw Error(ErrorCode::io, "cannot make a CURVE key pair: this libzmq was built without CURVE");
  }
  return {std::string(pub.data(), kZ85KeyLength), std::string(sec.data(), kZ85KeyLength)};
}

void write_key_files(const std::string& path, const CurveKeyPair& key) {
  const std::string secret_path = path + ".key", public_path = path + ".pub";
  {
    // Created with mode 0600 (never readable by others, not even for a moment); an existing file is
    // not overwritten.
    const int fd = ::open(secret_path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
    if (fd < 0) {
      throw Error(ErrorCode::io, secret_path + ": cannot create the key file (" + std::strerror(errno) +
                                     (errno == EEXIST ? "; remove it first" : "") + ")");
    }
    std::FILE* f = ::fdopen(fd, "w");
    if (!f) {
      ::close(fd);
      throw Error(ErrorCode::io, secret_path + ": cannot write the key file");
    }
    std::fprintf(f,
                 "#   Stagger CURVE key pair (CZMQ certificate layout). Keep this file secret: mode 0600.\n"
                 "metadata\ncurve\n    public-key = \"%s\"\n    secret-key = \"%s\"\n",
                 key.public_key.c_str(), key.secret_key.c_str());
    if (std::fclose(f) != 0) throw Error(ErrorCode::io, secret_path + ": cannot write the key file");
  }
  std::ofstream pub(public_path);
  pub << "#   Stagger CURVE public key: give it to the peers that admit this one (--curve-clients).\n"
      << "metadata\ncurve\n    public-key = \"" << key.public_key << "\"\n";
  if (!pub) throw Error(ErrorCode::io, public_path + ": cannot write the key file");
}

CurveKeyPair read_key_pair(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw Error(ErrorCode::io, path + ": cannot read the key file");
  if (st.st_mode & 077) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
    throw Error(ErrorCode::io, path + ": the secret key file is open to others (mode " + mode +
                                   "); chmod 600 it");
  }
  const KeyLines keys = read_key_lines(path);
  if (keys.public_keys.size() != 1 || keys.secret_key.empty()) {
    throw Error(ErrorCode::io, path + ": a key pair file needs one public-key and one secret-key line");
  }
  // The public key must be the secret key's.
  std::array<char, kZ85KeyLength + 1> derived{};
  if (zmq_curve_public(derived.data(), keys.secret_key.c_str()) != 0 ||
      std::string(derived.data(), kZ85KeyLength) != keys.public_keys.front()) {
    throw Error(ErrorCode::io, path + ": public-key does not belong to secret-key");
  }
  return {keys.public_keys.front(), keys.secret_key};
}

std::vector<std::string> read_public_keys(const std::string& path) {
  std::vector<std::string> keys;
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    std::vector<std::string> files;
    for (const auto& entry : std::filesystem::directory_iterator(path, ec)) {
      if (entry.is_regular_file()) files.push_back(entry.path().string());
    }
    std::sort(files.begin(), files.end());
    for (const auto& file : files) {
      const auto more = read_key_lines(file).public_keys;
      keys.insert(keys.end(), more.begin(), more.end());
    }
  } else {
    keys = read_key_lines(path).public_keys;
  }
  if (keys.empty()) throw Error(ErrorCode::io, path + ": no public-key line");
  return keys;
}

std::string read_public_key(const std::string& path) {
  const auto keys = read_key_lines(path).public_keys;
  if (keys.size() != 1) throw Error(ErrorCode::io, path + ": expected one public-key line, found " + std::to_string(keys.size()));
  return keys.front();
}

void make_curve_server(zmq::socket_t& socket, const CurveKeyPair& key, const std::string& domain) {
  socket.set(zmq::sockopt::curve_server, true);
  socket.set(zmq::sockopt::curve_secretkey, key.secret_key);
  socket.set(zmq::sockopt::zap_domain, domain);
}

void make_curve_client(zmq::socket_t& socket, const CurveKeyPair& key, const std::string& server_public_key) {
  socket.set(zmq::sockopt::curve_serverkey, server_public_key);
  socket.set(zmq::sockopt::curve_publickey, key.public_key);
  socket.set(zmq::sockopt::curve_secretkey, key.secret_key);
}

// ---- Authenticator: the ZAP handler (RFC 27), in a thread of its own ------------------------

struct Authenticator::State {
  std::mutex mutex;
  std::map<std::string, std::set<std::string>> admitted;  // ZAP domain -> public keys
  std::string log_name;
  std::atomic<bool> stop{false};
  std::atomic<int> refused{0};
  std::thread thread;

  // One ZAP request (RFC 27): version, request id, domain, address, routing id, mechanism,
  // credentials. Returns the six reply frames.
  std::vector<std::string> answer(const std::vector<zmq::message_t>& frames) {
    auto frame = [&frames](std::size_t i) { return i < frames.size() ? frames[i].to_string() : std::string(); };
    const std::string request_id = frame(1), domain = frame(2), address = frame(3), mechanism = frame(5);
    if (frame(0) != "1.0") return {"1.0", request_id, "500", "ZAP version is not 1.0", "", ""};
    std::string client_key;
    if (mechanism == "CURVE" && frames.size() >= 7 && frames[6].size() == 32) client_key = z85_of(frames[6].data());
    bool ok = false;
    {
      std::lock_guard<std::mutex> lock(mutex);
      const auto keys = admitted.find(domain);
      ok = !client_key.empty() && keys != admitted.end() && keys->second.count(client_key) > 0;
    }
    if (!ok) {
      ++refused;
      std::fprintf(stderr, "%s: refused a %s client from %s on %s%s\n", log_name.c_str(), mechanism.c_str(),
                   address.c_str(), domain == kPassLinkDomain ? "the pass link" : "its endpoint",
                   client_key.empty() ? "" : (" (public key " + short_key(client_key) + " is not admitted)").c_str());
      return {"1.0", request_id, "400", "public key not admitted", "", ""};
    }
    return {"1.0", request_id, "200", "OK", short_key(client_key), ""};
  }
};

Authenticator::Authenticator(zmq::context_t& ctx, std::vector<std::string> admitted, std::string log_name)
    : state_(std::make_unique<State>()) {
  state_->admitted[kModuleDomain].insert(admitted.begin(), admitted.end());
  state_->log_name = std::move(log_name);
  zmq::socket_t socket(ctx, zmq::socket_type::rep);
  socket.set(zmq::sockopt::linger, 0);
  socket.bind("inproc://zeromq.zap.01");  // bound here, before any CURVE server can handshake
  state_->thread = std::thread([state = state_.get(), socket = std::move(socket)]() mutable {
    while (!state->stop) {
      try {
        zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
        if (zmq::poll(&item, 1, std::chrono::milliseconds(100)) <= 0) continue;
        std::vector<zmq::message_t> frames;
        for (;;) {
          zmq::message_t frame;
          if (!socket.recv(frame, zmq::recv_flags::dontwait)) break;
          const bool more = frame.more();
          frames.push_back(std::move(frame));
          if (!more) break;
        }
        if (frames.empty()) continue;  // nothing received: nothing to answer
        const std::vector<std::string> reply = state->answer(frames);
        for (std::size_t i = 0; i < reply.size(); ++i) {
          socket.send(zmq::buffer(reply[i]), i + 1 < reply.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
        }
      } catch (const zmq::error_t& e) {
        if (e.num() == ETERM) break;  // the context is closing
        if (e.num() == EINTR) continue;
        std::fprintf(stderr, "%s: CURVE authenticator: %s\n", state->log_name.c_str(), e.what());
        break;  // handshakes then fail (no ZAP answer): refused, never admitted
      }
    }
  });
}

Authenticator::~Authenticator() {
  state_->stop = true;
  if (state_->thread.joinable()) state_->thread.join();
}

void Authenticator::admit(const std::string& public_key, const std::string& domain) {
  if (!valid_z85_key(public_key)) throw Error(ErrorCode::bad_message, "not a 40-character Z85 CURVE public key");
  std::lock_guard<std::mutex> lock(state_->mutex);
  state_->admitted[domain].insert(public_key);
}

int Authenticator::refused() const { return state_->refused; }

// ---- HandshakeMonitor ---------------------------------------------------------------------------

HandshakeMonitor::HandshakeMonitor(zmq::context_t& ctx, zmq::socket_t& socket) {
  static std::atomic<int> counter{0};
  const std::string address = "inproc://stagger-monitor-" + std::to_string(counter++);
  if (zmq_socket_monitor(socket.handle(), address.c_str(),
                         ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                             ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) != 0) {
    throw Error(ErrorCode::io, "cannot monitor a socket: " + std::string(zmq_strerror(zmq_errno())));
  }
  pair_ = zmq::socket_t(ctx, zmq::socket_type::pair);
  pair_.set(zmq::sockopt::linger, 0);
  pair_.connect(address);
}

std::string HandshakeMonitor::failure() {
  std::string description;
  for (;;) {
    zmq::message_t event, endpoint;
    if (!pair_.recv(event, zmq::recv_flags::dontwait)) break;
    if (event.more()) (void)pair_.recv(endpoint, zmq::recv_flags::dontwait);
    if (event.size() < 6 || !description.empty()) continue;
    std::uint16_t id = 0;
    std::uint32_t value = 0;
    std::memcpy(&id, event.data(), 2);
    std::memcpy(&value, static_cast<const char*>(event.data()) + 2, 4);
    std::ostringstream what;
    what << "the handshake with " << endpoint.to_string() << " failed: ";
    if (id == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) {
      what << "refused by the peer's authenticator (ZAP status " << value << "): this side's CURVE key is not admitted";
    } else if (id == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL && value == ZMQ_PROTOCOL_ERROR_ZMTP_MECHANISM_MISMATCH) {
      what << "security mechanism mismatch: one side uses CURVE and the other does not";
    } else if (id == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL && value == ZMQ_PROTOCOL_ERROR_ZMTP_CRYPTOGRAPHIC) {
      what << "CURVE cryptographic error (keys that do not match)";
    } else if (id == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) {
      what << "the peer closed the connection (" << zmq_strerror(static_cast<int>(value))
           << "): with CURVE, most often a wrong server public key or CURVE on one side only";
    } else {
      what << "ZMTP protocol error 0x" << std::hex << value;
    }
    description = what.str();
  }
  return description;
}

}  // namespace stagger::wire
