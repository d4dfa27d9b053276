// Issue 12, item 1: a full disk (a 64 KiB tmpfs of the test's own) or a file size limit stops the run
// with a status naming the file and errno, summary.json written, trajectory.csv ending on a whole row;
// a disk full before the start leaves no empty file behind; a checkpoint that cannot be written stops
// the run and keeps the last one, from which the run resumes.
#include <sys/mount.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fs = std::filesystem;

// Every row has the header's number of fields and the file ends with a newline; returns the rows.
std::size_t expect_whole_rows(const std::string& path) {
  const std::string text = slurp(path);
  EXPECT_FALSE(text.empty()) << path;
  if (text.empty()) return 0;
  EXPECT_EQ(text.back(), '\n') << path;
  std::istringstream in(text);
  std::string header;
  std::getline(in, header);
  const auto fields = std::count(header.begin(), header.end(), ',');
  std::size_t rows = 0;
  for (std::string line; std::getline(in, line); ++rows) {
    EXPECT_EQ(std::count(line.begin(), line.end(), ','), fields) << "row " << rows + 1 << ": " << line;
  }
  return rows;
}

void fill(const std::string& path, std::size_t bytes) {
  std::ofstream out(path, std::ios::binary);
  out << std::string(bytes, '\0');
  ASSERT_TRUE(out.good()) << path;
}

// A 64 KiB tmpfs (16 pages of 4 KiB) of the test's own. Skipped, saying why, where mounting is not
// allowed (not root, no CAP_SYS_ADMIN): there FileSizeLimit below still drives the same write path.
class FullDisk : public ::testing::Test {
 protected:
  void SetUp() override {
    disk_ = fresh_dir("full-disk-" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    if (::mount("tmpfs", disk_.c_str(), "tmpfs", 0, "size=64k") != 0) {
      GTEST_SKIP() << "cannot mount a 64 KiB tmpfs on " << disk_ << " (" << std::strerror(errno)
                   << "): run as root, or in a user namespace that may mount";
    }
    mounted_ = true;
  }
  void TearDown() override {
    if (mounted_) ::umount2(disk_.c_str(), MNT_DETACH);
    std::error_code ec;
    fs::remove_all(disk_, ec);
  }
  std::string disk_;
  bool mounted_ = false;
};

TEST_F(FullDisk, MidRunStopsNamingTheFileAndErrnoWithWholeRowsAndASummary) {
  // 10 s of the crank with a row every step (~300 bytes each) fills the disk after about 100 rows.
  const std::string out = disk_ + "/run";
  const CommandResult r = run_coordinator("--end-time 10 --output-interval 0.01", out);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(r.output.find("terminate called"), std::string::npos) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.text("status").rfind("io: " + out + "/trajectory.csv: cannot write: No space left on device (errno 28)", 0), 0u)
      << s.text("status");
  EXPECT_NE(r.output.find("No space left on device"), std::string::npos) << r.output;
  const std::size_t rows = expect_whole_rows(out + "/trajectory.csv");
  EXPECT_GT(rows, 20u);
  EXPECT_LE(static_cast<double>(rows), s.number("steps") + 1);  // row 0 and one per step at most
  EXPECT_NE(s.text("status").find("(" + std::to_string(rows) + " rows after the header)"), std::string::npos)
      << s.text("status");
}

TEST_F(FullDisk, FullBeforeTheStartLeavesNoEmptyFileBehind) {
  fill(disk_ + "/filler", 50 * 1024);  // 12 KiB left: less than summary.json's reserved 16 KiB
  const std::string out = disk_ + "/run";
  const CommandResult r = run_coordinator("--end-time 1", out);
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find(out + "/summary.json: cannot reserve its 16384 bytes: No space left on device (errno 28)"),
            std::string::npos)
      << r.output;
  for (const char* file : {"summary.json", "scene.pbtxt", "trajectory.csv", "pids"}) {
    EXPECT_FALSE(fs::exists(out + "/" + file)) << file;
  }
}

TEST_F(FullDisk, ACheckpointThatCannotBeWrittenStopsTheRunAndKeepsTheLastOne) {
  // During the run: .lock, summary.json (16 KiB reserved), scene.pbtxt, pids, trajectory.csv (two
  // rows) take 8 pages; the filler leaves 9. The first checkpoint (1 page) fits; the second needs
  // checkpoint.pb.tmp beside checkpoint.pb and does not.
  fill(disk_ + "/filler", 7 * 4096);
  const std::string out = disk_ + "/run";
  const std::string args = "--end-time 1 --output-interval 1 --checkpoint-every 10";
  const CommandResult r = run_coordinator(args, out);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.text("status"), "io: " + out + "/checkpoint.pb.tmp: cannot write: No space left on device (errno 28)");
  EXPECT_EQ(s.number("steps"), 20);
  EXPECT_FALSE(fs::exists(out + "/checkpoint.pb.tmp"));
  ASSERT_TRUE(fs::exists(out + "/checkpoint.pb"));
  expect_whole_rows(out + "/trajectory.csv");

  // With room again, the run resumes from the step-10 checkpoint and ends as a run never stopped.
  fs::remove(disk_ + "/filler");
  const CommandResult resumed = run_command(bin_path("coordinator") + " --no-plot --resume " + out);
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  const std::string whole = fresh_dir("full-disk-whole");
  ASSERT_EQ(run_coordinator(args, whole).exit_code, 0);
  EXPECT_EQ(slurp(out + "/trajectory.csv"), slurp(whole + "/trajectory.csv"));
  fs::remove_all(whole);
}

// A file size limit (ulimit -f) makes write fail with EFBIG instead of a full disk: the same path,
// with no mount needed. Without the coordinator ignoring SIGXFSZ the signal would kill it.
TEST(FileSizeLimit, StopsTheRunNamingTheFileAndErrno) {
  const std::string out = fresh_dir("file-size-limit");
  const CommandResult r =
      run_command("bash -c 'ulimit -f 32 && exec " + bin_path("coordinator") + " --no-plot --end-time 10 --output-interval 0.01 --out " + out + "'");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  const Summary s(out + "/summary.json");
  EXPECT_EQ(s.text("status").rfind("io: " + out + "/trajectory.csv: cannot write: File too large (errno 27)", 0), 0u)
      << s.text("status");
  EXPECT_GT(expect_whole_rows(out + "/trajectory.csv"), 20u);
  fs::remove_all(out);
}

}  // namespace
}  // namespace stagger::test
