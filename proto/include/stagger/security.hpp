// Who may talk to a module: private endpoints by default, ZeroMQ CURVE for anything else.
//
// An endpoint is private when it is ipc://, inproc:// or tcp on a loopback address. A module that
// listens anywhere else must have a CURVE key pair (--curve-key) and the public keys of the peers
// it admits (--curve-clients); the coordinator connects to a module off loopback only with CURVE
// (--curve-key, --dynamics-public-key, --constraint-public-key). Key files use the CZMQ certificate
// layout (`public-key = "..."`, `secret-key = "..."`), so certificates made by zcert work too.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <zmq.hpp>

namespace stagger::wire {

/// A CURVE key pair, both keys Z85-encoded (40 characters).
struct CurveKeyPair {
  std::string public_key;
  std::string secret_key;
};

/// A connecting socket's CURVE settings: its own key pair and the server's public key.
struct CurveClient {
  CurveKeyPair key;
  std::string server_public_key;
};

/// The keys in the text of a key file: its `public-key` lines and its `secret-key` line, if any.
struct KeyLines {
  std::vector<std::string> public_keys;
  std::string secret_key;
};

/// Parses a key file's text; throws Error(io) "ORIGIN:LINE: ..." for a key that is not 40 Z85
/// characters. Other lines (comments, metadata) are ignored.
KeyLines parse_key_text(const std::string& text, const std::string& origin);

/// True for ipc://, inproc:// and tcp:// on 127.0.0.0/8, ::1 or "localhost".
bool is_private_endpoint(const std::string& endpoint);

/// A fresh key pair (zmq_curve_keypair).
CurveKeyPair make_key_pair();

/// Writes PATH.key (both keys, created with mode 0600; an existing file is refused) and PATH.pub
/// (the public key only).
void write_key_files(const std::string& path, const CurveKeyPair& key);

/// Reads a key pair from a file with `public-key` and `secret-key` lines. Throws Error(io) naming
/// the file and line for a malformed key, and refuses a file others can read or write.
CurveKeyPair read_key_pair(const std::string& path);

/// Every `public-key` line of a file, or of every file in a directory (a set of certificates).
std::vector<std::string> read_public_keys(const std::string& path);

/// The one public key of a file (PATH.pub or PATH.key).
std::string read_public_key(const std::string& path);

/// ZAP domains: a module's own endpoint (the keys of --curve-clients) and the dynamics module's
/// pass link (the one key the coordinator names in Hello.peer_client_key). A key admitted on one
/// is not admitted on the other.
inline const std::string kModuleDomain = "stagger";
inline const std::string kPassLinkDomain = "stagger-pass";

/// Makes `socket` a CURVE server with `key`; its clients are checked by the context's Authenticator
/// against the keys admitted in `domain`.
void make_curve_server(zmq::socket_t& socket, const CurveKeyPair& key, const std::string& domain = kModuleDomain);

/// Makes `socket` a CURVE client with its own `key`, talking to the server with `server_public_key`.
void make_curve_client(zmq::socket_t& socket, const CurveKeyPair& key, const std::string& server_public_key);

/// The ZAP handler of a context: admits CURVE clients whose public key is in its set and refuses
/// (and logs to stderr) every other one. One per context, created before any CURVE server binds.
class Authenticator {
 public:
  Authenticator(zmq::context_t& ctx, std::vector<std::string> admitted, std::string log_name);
  ~Authenticator();
  Authenticator(const Authenticator&) = delete;
  Authenticator& operator=(const Authenticator&) = delete;

  /// Admits one more public key (Z85) in `domain`: the constraint module's on the pass link.
  void admit(const std::string& public_key, const std::string& domain = kPassLinkDomain);
  /// Clients refused so far.
  int refused() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

/// A module's CURVE identity: its key pair and the Authenticator of its context.
struct ModuleSecurity {
  CurveKeyPair key;
  std::shared_ptr<Authenticator> authenticator;
};

/// Watches a socket's handshakes (zmq_socket_monitor) and describes the first one that failed.
class HandshakeMonitor {
 public:
  HandshakeMonitor(zmq::context_t& ctx, zmq::socket_t& socket);
  /// A description of a failed handshake since the last call ("" if none); never blocks.
  std::string failure();

 private:
  zmq::socket_t pair_;
};

}  // namespace stagger::wire
