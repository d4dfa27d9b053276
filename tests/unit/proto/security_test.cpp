// Key files and the endpoint policy (proto/src/security.cpp).
#include "stagger/security.hpp"

#include <sys/stat.h>

#include <chrono>
#include <fstream>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "stagger/channel.hpp"
#include "stagger_core/error.hpp"
#include "test_support.hpp"

namespace stagger::wire {
namespace {

TEST(Security, PrivateEndpoints) {
  for (const char* ep : {"ipc:///tmp/stagger-x/dynamics", "inproc://a", "tcp://127.0.0.1:5555", "tcp://127.1.2.3:*",
                         "tcp://localhost:5555", "tcp://[::1]:5555", "tcp://127.0.0.1;127.0.0.1:5555",
                         "tcp://10.0.0.1;127.0.0.1:5555", "tcp://127.255.255.254:1"}) {
    EXPECT_TRUE(is_private_endpoint(ep)) << ep;
  }
  for (const char* ep : {"tcp://0.0.0.0:5555", "tcp://*:5555", "tcp://192.0.2.2:5555", "tcp://eth0:5555",
                         "tcp://[::]:5555", "tcp://127.0.0.1;10.0.0.1:5555", "tcp://localhost.example.com:1",
                         "tcp://127.0.0.1.example.com:5555", "tcp://127.attacker.net:1", "tcp://10.0.0.1;127.0.0.1;10.0.0.2:1",
                         "udp://127.0.0.1:5555", "ws://127.0.0.1:5555", ""}) {
    EXPECT_FALSE(is_private_endpoint(ep)) << ep;
  }
}

TEST(Security, KeyFilesRoundTrip) {
  const std::string dir = test::fresh_dir("keys");
  const CurveKeyPair key = make_key_pair();
  ASSERT_EQ(key.public_key.size(), 40u);
  ASSERT_EQ(key.secret_key.size(), 40u);
  write_key_files(dir + "/module", key);
  struct stat st {};
  ASSERT_EQ(::stat((dir + "/module.key").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  const CurveKeyPair back = read_key_pair(dir + "/module.key");
  EXPECT_EQ(back.public_key, key.public_key);
  EXPECT_EQ(back.secret_key, key.secret_key);
  EXPECT_EQ(read_public_key(dir + "/module.pub"), key.public_key);
  EXPECT_EQ(read_public_key(dir + "/module.key"), key.public_key);
  // An existing key file is never overwritten.
  try {
    write_key_files(dir + "/module", make_key_pair());
    ADD_FAILURE() << "overwrote an existing key file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("module.key: cannot create the key file (File exists; remove it first)"),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(read_key_pair(dir + "/module.key").secret_key, key.secret_key);
  // The .pub file holds no secret.
  EXPECT_EQ(test::slurp(dir + "/module.pub").find(key.secret_key), std::string::npos);
}

TEST(Security, AdmittedKeysFromAFileOrADirectory) {
  const std::string dir = test::fresh_dir("admitted");
  std::filesystem::create_directories(dir + "/clients");
  const CurveKeyPair a = make_key_pair(), b = make_key_pair();
  write_key_files(dir + "/clients/a", a);
  write_key_files(dir + "/clients/b", b);
  std::filesystem::remove(dir + "/clients/a.key");
  std::filesystem::remove(dir + "/clients/b.key");
  const auto keys = read_public_keys(dir + "/clients");
  ASSERT_EQ(keys.size(), 2u);
  EXPECT_EQ(keys[0], a.public_key);
  EXPECT_EQ(keys[1], b.public_key);
  std::ofstream(dir + "/list") << "# two coordinators\npublic-key = \"" << a.public_key << "\"\n  public-key=" << b.public_key
                               << "\n";
  EXPECT_EQ(read_public_keys(dir + "/list").size(), 2u);
}

// Each bad key file: the error names the file (and the line where there is one).
TEST(Security, BadKeyFilesNamed) {
  const std::string dir = test::fresh_dir("badkeys");
  const CurveKeyPair key = make_key_pair();
  auto error_of = [](auto&& f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string secret = dir + "/s.key";
  write_key_files(dir + "/s", key);
  ::chmod(secret.c_str(), 0644);
  EXPECT_EQ(error_of([&] { read_key_pair(secret); }),
            secret + ": the secret key file is open to others (mode 0644); chmod 600 it");

  const std::string bad = dir + "/bad.key";
  std::ofstream(bad) << "curve\n    public-key = \"" << key.public_key << "\"\n    secret-key = \"tooshort\"\n";
  ::chmod(bad.c_str(), 0600);
  EXPECT_EQ(error_of([&] { read_key_pair(bad); }), bad + ":3: secret-key is not a 40-character Z85 CURVE key");

  const std::string other = dir + "/other.key";
  std::ofstream(other) << "public-key = \"" << make_key_pair().public_key << "\"\nsecret-key = \"" << key.secret_key << "\"\n";
  ::chmod(other.c_str(), 0600);
  EXPECT_EQ(error_of([&] { read_key_pair(other); }), other + ": public-key does not belong to secret-key");

  const std::string pub_only = dir + "/s.pub";
  ::chmod(pub_only.c_str(), 0600);
  EXPECT_EQ(error_of([&] { read_key_pair(pub_only); }),
            pub_only + ": a key pair file needs one public-key and one secret-key line");
  EXPECT_EQ(error_of([&] { read_public_keys(dir + "/missing"); }), dir + "/missing: cannot read the key file");
  std::ofstream(dir + "/empty") << "# nothing\n";
  EXPECT_EQ(error_of([&] { read_public_keys(dir + "/empty"); }), dir + "/empty: no public-key line");
}

// The ZAP domains keep the admitted keys apart: the key admitted on the pass link at run time is
// refused on the module's own endpoint, and a key of --curve-clients is refused on the pass link.
TEST(Security, AdmittedKeysStayInTheirDomain) {
  const std::string dir = test::fresh_dir("domains");
  const CurveKeyPair server = make_key_pair(), coordinator = make_key_pair(), constraint = make_key_pair();
  zmq::context_t ctx(1);
  ModuleSecurity security{server, std::make_shared<Authenticator>(ctx, std::vector<std::string>{coordinator.public_key}, "test")};
  security.authenticator->admit(constraint.public_key, kPassLinkDomain);
  struct Served {
    std::string endpoint;
    std::thread thread;
  };
  std::vector<Served> served;
  for (const std::string* domain : {&kModuleDomain, &kPassLinkDomain}) {
    const std::string endpoint = "ipc://" + dir + "/" + *domain;
    auto socket = std::make_shared<zmq::socket_t>(open_server_socket(ctx, endpoint, true, &security, *domain));
    served.push_back({endpoint, std::thread([socket] {
                        const Handler ack = [](const Request&) {
                          Reply reply;
                          reply.mutable_ack();
                          return reply;
                        };
                        (void)serve(*socket, ack, std::chrono::milliseconds(3000));
                      })});
  }
  // Returns "ok" for an answered request, else the error.
  auto call = [&](const std::string& endpoint, const CurveKeyPair& key) {
    Client client(ctx, "module", endpoint, false, std::chrono::milliseconds(2000), CurveClient{key, server.public_key});
    Request request;
    request.mutable_shutdown();
    try {
      return client.call(request) ? std::string("ok") : std::string("timeout");
    } catch (const Error& e) {
      return std::string(e.what());
    }
  };
  const std::string refused = "refused by the peer's authenticator (ZAP status 400)";
  EXPECT_NE(call(served[0].endpoint, constraint).find(refused), std::string::npos) << "pass-link key on the module endpoint";
  EXPECT_NE(call(served[1].endpoint, coordinator).find(refused), std::string::npos) << "client key on the pass link";
  EXPECT_EQ(call(served[0].endpoint, coordinator), "ok");
  EXPECT_EQ(call(served[1].endpoint, constraint), "ok");
  EXPECT_GE(security.authenticator->refused(), 2);  // a client may retry its handshake before it gives up
  for (auto& s : served) s.thread.join();
}

}  // namespace
}  // namespace stagger::wire
