// Key files and the endpoint policy (proto/src/security.cpp).
#include "stagger/security.hpp"

#include <sys/stat.h>

#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "stagger/error.hpp"
#include "test_support.hpp"

namespace stagger::wire {
namespace {

TEST(Security, PrivateEndpoints) {
  for (const char* ep : {"ipc:///tmp/stagger-x/dynamics", "inproc://a", "tcp://127.0.0.1:5555", "tcp://127.1.2.3:*",
                         "tcp://localhost:5555", "tcp://[::1]:5555", "tcp://127.0.0.1;127.0.0.1:5555"}) {
    EXPECT_TRUE(is_private_endpoint(ep)) << ep;
  }
  for (const char* ep : {"tcp://0.0.0.0:5555", "tcp://*:5555", "tcp://192.0.2.2:5555", "tcp://eth0:5555",
                         "tcp://[::]:5555", "tcp://127.0.0.1;10.0.0.1:5555", "tcp://localhost.example.com:1",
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
            secret + ": the secret key file is readable by others (mode 0644); chmod 600 it");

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

}  // namespace
}  // namespace stagger::wire
