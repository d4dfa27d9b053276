#include "output.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "coordinator/process.hpp"
#include "stagger_core/error.hpp"

namespace stagger::coordinator {

namespace {

std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

std::string json_number(double x) {
  if (!std::isfinite(x)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

std::string json_optional(const std::optional<double>& x) { return x ? json_number(*x) : "null"; }

std::string json_strings(const std::vector<std::string>& xs) {
  std::string out = "[";
  for (const std::string& x : xs) out += (out.size() > 1 ? ", " : "") + json_string(x);
  return out + "]";
}

std::string json_integers(const std::vector<std::int64_t>& xs) {
  std::string out = "[";
  for (std::int64_t x : xs) out += (out.size() > 1 ? ", " : "") + std::to_string(x);
  return out + "]";
}

std::string find_in_path(const std::string& program) {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "/usr/bin:/bin");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    const std::string candidate = dir + "/" + program;
    if (::access(candidate.c_str(), X_OK) == 0) return candidate;
  }
  return {};
}

}  // namespace

TrajectoryWriter::TrajectoryWriter(const std::string& path, const scene_model::Model& model, bool energy,
                                   double resume_after)
    : path_(path), energy_(energy) {
  std::string header = "t";
  for (const auto& name : model.coordinate_names()) header += "," + name;
  for (const auto& name : model.velocity_names()) header += "," + name;
  for (const auto& name : model.all_row_names()) header += ",lambda_" + name;
  for (const auto& name : model.all_row_names()) header += ",phi_" + name;
  header += ",max_abs_phi,passes,active_rows,cond_s,events";
  if (energy_) header += ",energy";
  header += "\n";
  all_rows_ = model.all_row_names().size();
  max_abs_phi_column_ = 2 + model.nq() + model.n() + 2 * static_cast<int>(all_rows_);
  if (resume_after >= 0.0) {
    // A resumed run keeps the header and the rows up to the checkpoint where they are (the file is cut
    // after them, never rewritten: a full disk cannot lose them) and appends after them.
    std::ifstream in(path);
    std::string line;
    std::size_t kept = 0, kept_lines = 0;
    if (std::getline(in, line) && line + "\n" == header) {
      kept = header.size();
      kept_lines = 1;
      while (std::getline(in, line) && !in.eof()) {  // a last line without its newline is not a whole row
        if (std::strtod(line.c_str(), nullptr) > resume_after + 1e-9 * std::max(1.0, resume_after)) break;
        kept += line.size() + 1;
        ++kept_lines;
      }
    }
    if (kept == 0) throw Error(ErrorCode::bad_scene, path + ": its header is not this scene's: nothing to resume");
    fd_ = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
    if (fd_ < 0 || ::ftruncate(fd_, static_cast<off_t>(kept)) != 0 || ::lseek(fd_, 0, SEEK_END) < 0) {
      throw Error(ErrorCode::io, path + ": cannot append to it: " + std::strerror(errno));
    }
    written_ = kept;
    lines_ = kept_lines;
    last_flush_ = std::chrono::steady_clock::now();
    return;
  }
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) throw Error(ErrorCode::io, path + ": cannot open for writing: " + std::strerror(errno));
  pending_.reserve(kFlushBytes + 4096);
  pending_ = header;
  pending_lines_ = 1;
  try {
    flush();
  } catch (const Error&) {
    ::close(fd_);  // no empty file left behind
    fd_ = -1;
    ::unlink(path.c_str());
    throw;
  }
}

TrajectoryWriter::~TrajectoryWriter() {
  if (fd_ < 0) return;
  try {
    flush();
  } catch (const Error& e) {
    std::fprintf(stderr, "coordinator: %s\n", e.what());  // a destructor must not throw: said, and the rows kept
  }
  ::close(fd_);
}

// The row is formatted in place at the end of pending_, which is first grown by a bound on its length (at most
// 25 characters a double, 21 an integer, a comma each). std::to_chars with a precision writes what printf's
// %.{precision}g writes in the C locale (C++ [charconv.to.chars]): the same bytes as the %.17g of before, several
// times faster than snprintf (no format parsing, no multiple-precision digits).
namespace {
char* put(char* p, char* end, double x, int precision = 17) {
  *p++ = ',';
  return std::to_chars(p, end, x, std::chars_format::general, precision).ptr;
}
char* put(char* p, char* end, long long x) {
  *p++ = ',';
  return std::to_chars(p, end, x).ptr;
}
}  // namespace

void TrajectoryWriter::row(double t, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                           const Eigen::VectorXd& lambda, const Eigen::VectorXd& phi, const std::vector<int>& row_ids,
                           int passes, double cond_s, const std::string& events, double energy) {
  std::vector<double>& all_lambda = all_lambda_;
  std::vector<double>& all_phi = all_phi_;
  all_lambda.assign(all_rows_, 0.0);
  all_phi.assign(all_rows_, 0.0);
  for (std::size_t i = 0; i < row_ids.size(); ++i) {
    all_lambda[static_cast<std::size_t>(row_ids[i])] = lambda[static_cast<Eigen::Index>(i)];
    all_phi[static_cast<std::size_t>(row_ids[i])] = phi[static_cast<Eigen::Index>(i)];
  }
  const std::size_t doubles = static_cast<std::size_t>(q.size() + v.size()) + 2 * all_rows_ + 4;
  const std::size_t start = pending_.size();
  pending_.resize(start + 26 * doubles + 2 * 22 + events.size() + 2);
  char* const first = pending_.data() + start;
  char* const end = pending_.data() + pending_.size();
  char* p = std::to_chars(first, end, t, std::chars_format::general, 17).ptr;  // the first cell, without a comma
  for (double x : q) p = put(p, end, x);
  for (double x : v) p = put(p, end, x);
  for (double x : all_lambda) p = put(p, end, x);
  for (double x : all_phi) p = put(p, end, x);
  p = put(p, end, phi.size() ? phi.cwiseAbs().maxCoeff() : 0.0);
  p = put(p, end, static_cast<long long>(passes));
  p = put(p, end, static_cast<long long>(row_ids.size()));
  p = put(p, end, cond_s, 6);
  *p++ = ',';
  p = std::copy(events.begin(), events.end(), p);
  if (energy_) p = put(p, end, energy);
  *p++ = '\n';
  pending_.resize(static_cast<std::size_t>(p - pending_.data()));
  ++pending_lines_;
  // Whole rows only, at most 0.1 s or 64 KB behind: a reader (or a crash) never sees half a row. (1 MB made the
  // buffer grow past malloc's mmap threshold, each growth a fresh mapping: a page fault per 4 KB, 10 us each on
  // this VM, half the cost of a row of the pendulum.)
  if (pending_.size() > kFlushBytes || std::chrono::steady_clock::now() - last_flush_ > std::chrono::milliseconds(100)) {
    flush();
  }
}

// Writes the pending rows. A write that fails part-way (a full disk, a file size limit) is undone
// to the last whole row, the pending rows are dropped, and the error names the file and errno; later
// calls do nothing, so the file ends on a whole row whatever happens next.
void TrajectoryWriter::flush() {
  if (failed_) return;
  std::size_t done = 0;
  while (done < pending_.size()) {
    const ssize_t wrote = ::write(fd_, pending_.data() + done, pending_.size() - done);
    if (wrote < 0 && errno == EINTR) continue;
    if (wrote <= 0) {
      const int err = wrote < 0 ? errno : ENOSPC;
      failed_ = true;
      const std::size_t whole = pending_.rfind('\n', done == 0 ? 0 : done - 1);  // of what got written
      if (done > 0 && whole != std::string::npos) {
        lines_ += static_cast<std::size_t>(std::count(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(whole) + 1, '\n'));
        written_ += whole + 1;
      }
      const bool undone = ::ftruncate(fd_, static_cast<off_t>(written_)) == 0;
      pending_.clear();
      pending_lines_ = 0;
      throw Error(ErrorCode::io, path_ + ": cannot write: " + std::strerror(err) + " (errno " + std::to_string(err) +
                                     "); the file " + (undone ? "ends on a whole row" : "may end mid-row") + " (" +
                                     std::to_string(lines_ == 0 ? 0 : lines_ - 1) + " rows after the header)");
    }
    done += static_cast<std::size_t>(wrote);
  }
  written_ += pending_.size();
  lines_ += pending_lines_;
  pending_lines_ = 0;
  pending_.clear();
  last_flush_ = std::chrono::steady_clock::now();
}

OutputLock::OutputLock(const std::string& dir, const std::string& scene, bool resume) {
  const std::string path = dir + "/.lock";
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd_ < 0) throw Error(ErrorCode::io, path + ": cannot open the output folder's lock: " + std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    char pid[32] = {};
    const ssize_t got = ::pread(fd_, pid, sizeof pid - 1, 0);
    ::close(fd_);
    fd_ = -1;
    const std::string holder = got > 0 ? std::string(pid, static_cast<std::size_t>(got)) : std::string("?\n");
    throw Error(ErrorCode::io, dir + ": in use by another run (coordinator pid " + holder.substr(0, holder.find('\n')) +
                                   "): choose another --out, or wait for it to end");
  }
  const std::string own = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, own.data(), own.size(), 0) != static_cast<ssize_t>(own.size())) {
    throw Error(ErrorCode::io, path + ": cannot write the lock: " + std::strerror(errno));
  }
  if (resume) return;
  // Results already there: another scene's are refused, the same scene's replaced (and said so).
  std::ifstream summary(dir + "/summary.json");
  const std::string text((std::istreambuf_iterator<char>(summary)), std::istreambuf_iterator<char>());
  const std::string key = "\"scene\": ";
  const auto at = text.find(key);
  if (at == std::string::npos) return;
  const std::string same = key + json_string(scene);
  if (text.compare(at, same.size(), same) != 0) {
    const auto end = text.find('\n', at);
    const std::string earlier = text.substr(at + key.size(), end == std::string::npos ? 0 : end - at - key.size() - 1);
    throw Error(ErrorCode::io, dir + ": holds the results of another scene (" + earlier + ", this one is " +
                                   json_string(scene) + "): choose another --out, or remove the folder");
  }
  std::fprintf(stderr, "coordinator: replacing the results of an earlier run of '%s' in %s\n", scene.c_str(), dir.c_str());
}

OutputLock::~OutputLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the flock
}

std::string summary_json(const Summary& s) {
  std::ostringstream out;
  out << "{\n"
      << "  \"scene\": " << json_string(s.scene) << ",\n"
      << "  \"method\": " << json_string(s.method) << ",\n"
      << "  \"transport\": " << json_string(s.transport) << ",\n"
      << "  \"extrapolation\": " << json_string(s.extrapolation.empty() ? "none" : s.extrapolation) << ",\n"
      << "  \"h\": " << json_number(s.h) << ",\n"
      << "  \"end_time\": " << json_number(s.end_time) << ",\n"
      << "  \"eps\": " << json_number(s.eps) << ",\n"
      << "  \"tol\": " << json_number(s.tol) << ",\n"
      << "  \"max_passes\": " << s.max_passes << ",\n"
      << "  \"predictor\": " << s.predictor << ",\n"
      << "  \"iteration\": " << json_string(s.iteration) << ",\n"
      << "  \"pass_link\": " << (s.pass_link ? "true" : "false") << ",\n"
      << "  \"n\": " << s.n << ",\n"
      << "  \"nq\": " << s.nq << ",\n"
      << "  \"m\": " << s.m << ",\n"
      << "  \"steps\": " << s.steps << ",\n"
      << "  \"passes_mean\": " << json_number(s.passes_mean) << ",\n"
      << "  \"passes_max\": " << s.passes_max << ",\n"
      << "  \"nonconverged_steps\": " << s.nonconverged_steps << ",\n"
      << "  \"rejected_steps\": " << s.rejected_steps << ",\n"
      << "  \"rtol\": " << json_number(s.rtol) << ",\n"
      << "  \"atol\": " << json_number(s.atol) << ",\n"
      << "  \"h_min_used\": " << json_number(s.h_min_used) << ",\n"
      << "  \"h_max_used\": " << json_number(s.h_max_used) << ",\n"
      << "  \"min_h_steps\": " << s.min_h_steps << ",\n"
      << "  \"nonconverged_retakes\": " << s.nonconverged_retakes << ",\n"
      << "  \"event_retakes\": " << s.event_retakes << ",\n"
      << "  \"eps_choice\": " << json_string(s.eps_choice) << ",\n"
      << "  \"tol_choice\": " << json_string(s.tol_choice) << ",\n"
      << "  \"cond_s0\": " << json_number(s.cond_s0) << ",\n"
      << "  \"constraint_rank\": " << (s.constraint_rank ? std::to_string(*s.constraint_rank) : std::string("null")) << ",\n"
      << "  \"projection_iterations_mean\": " << json_number(s.projection_iterations_mean) << ",\n"
      << "  \"projection_iterations_max\": " << s.projection_iterations_max << ",\n"
      << "  \"max_constraint_violation\": " << json_number(s.max_constraint_violation) << ",\n"
      << "  \"max_cond_s\": " << json_number(s.max_cond_s) << ",\n"
      << "  \"max_energy_drift\": " << json_optional(s.max_energy_drift) << ",\n"
      << "  \"max_kinetic_energy\": " << json_optional(s.max_kinetic_energy) << ",\n"
      << "  \"max_velocity_violation\": " << json_number(s.max_velocity_violation) << ",\n"
      << "  \"velocity_scale\": " << json_number(s.velocity_scale) << ",\n"
      << "  \"first_velocity_warning_step\": " << s.first_velocity_step << ",\n"
      << "  \"trajectory_error_max\": " << json_optional(s.trajectory_error_max) << ",\n"
      << "  \"trajectory_error_end\": " << json_optional(s.trajectory_error_end) << ",\n"
      << "  \"wall_time_s\": " << json_number(s.wall_time_s) << ",\n"
      << "  \"setup_time_s\": " << json_number(s.setup_time_s) << ",\n"
      << "  \"model_setup_time_s\": " << json_number(s.model_setup_time_s) << ",\n"
      << "  \"handshake_time_s\": " << json_number(s.handshake_time_s) << ",\n"
      << "  \"messages\": " << s.messages << ",\n"
      << "  \"bytes\": " << s.bytes << ",\n"
      << "  \"dynamics_pid\": " << s.dynamics_pid << ",\n"
      << "  \"constraint_pid\": " << s.constraint_pid << ",\n"
      << "  \"subsystems\": " << json_strings(s.subsystems) << ",\n"
      << "  \"subsystem_pids\": " << json_integers(s.subsystem_pids) << ",\n"
      << "  \"plot\": " << json_string(s.plot) << ",\n"
      << "  \"status\": " << json_string(s.status) << "\n"
      << "}\n";
  return out.str();
}

namespace {

// Writes all of text at offset 0 of fd and cuts the file there; errno on failure, 0 on success.
int write_whole(int fd, const std::string& text) {
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t wrote = ::pwrite(fd, text.data() + done, text.size() - done, static_cast<off_t>(done));
    if (wrote < 0 && errno == EINTR) continue;
    if (wrote <= 0) return wrote < 0 ? errno : ENOSPC;
    done += static_cast<std::size_t>(wrote);
  }
  return ::ftruncate(fd, static_cast<off_t>(text.size())) == 0 ? 0 : errno;
}

}  // namespace

void write_file(const std::string& path, const std::string& text) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw Error(ErrorCode::io, path + ": cannot open for writing: " + std::strerror(errno));
  int err = write_whole(fd, text);
  if (::close(fd) != 0 && err == 0) err = errno;
  if (err != 0) {
    ::unlink(path.c_str());
    throw Error(ErrorCode::io, path + ": cannot write: " + std::strerror(err) + " (errno " + std::to_string(err) + ")");
  }
}

SummaryFile::SummaryFile(std::string path, const std::string& scene) : path_(std::move(path)) {
  fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) throw Error(ErrorCode::io, path_ + ": cannot open for writing: " + std::strerror(errno));
  std::string text = "{\n  \"scene\": " + json_string(scene) + ",\n  \"status\": \"running\",\n  \"coordinator_pid\": " +
                     std::to_string(::getpid()) + "\n}\n";
  if (text.size() < kReserve) text.append(kReserve - text.size(), ' ');
  if (const int err = write_whole(fd_, text)) {
    ::close(fd_);
    fd_ = -1;
    ::unlink(path_.c_str());
    throw Error(ErrorCode::io, path_ + ": cannot reserve its " + std::to_string(kReserve) +
                                   " bytes: " + std::strerror(err) + " (errno " + std::to_string(err) + ")");
  }
}

SummaryFile::~SummaryFile() {
  if (fd_ >= 0) ::close(fd_);
}

void SummaryFile::write(const Summary& s) {
  const std::string text = summary_json(s);
  if (const int err = write_whole(fd_, text)) {
    throw Error(ErrorCode::io, path_ + ": cannot write: " + std::strerror(err) + " (errno " + std::to_string(err) + ")");
  }
}

void write_summary(const std::string& path, const Summary& s) {
  SummaryFile(path, s.scene).write(s);
}

std::string plot_violation(const std::string& out_dir, const std::string& title, int column) {
  const std::string gnuplot = find_in_path("gnuplot");
  if (gnuplot.empty()) return "skipped: gnuplot not found on PATH (Debian package gnuplot-nox)";
  const std::string script = out_dir + "/constraint_violation.gp";
  const std::string png = out_dir + "/constraint_violation.png";
  {
    std::ofstream gp(script);
    gp << "set terminal pngcairo size 960,540 noenhanced\n"
       << "set output '" << png << "'\n"
       << "set datafile separator ','\n"
       << "set logscale y\n"
       << "set format y '%.0e'\n"
       << "set grid\n"
       << "set xlabel 't (s)'\n"
       << "set ylabel 'max_k |Phi_k|'\n"
       << "set title '" << title << "'\n"
       << "plot '" << out_dir << "/trajectory.csv' every ::1 using 1:(column(" << column
       << ") > 0 ? column(" << column << ") : 1/0) with lines lw 2 title 'max |Phi|'\n";
  }
  ChildProcess child("gnuplot", {gnuplot, script});
  const std::string how = child.stop(std::chrono::milliseconds(30000));
  if (how != "exited with status 0") return "failed: gnuplot " + how;
  return png;
}

}  // namespace stagger::coordinator
