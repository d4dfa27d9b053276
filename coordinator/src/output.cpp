#include "output.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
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
  std::string kept;  // a resumed run: the rows up to the checkpoint
  if (resume_after >= 0.0) {
    std::ifstream in(path);
    std::string line;
    std::getline(in, line);  // the header, written again below
    while (std::getline(in, line)) {
      if (std::strtod(line.c_str(), nullptr) > resume_after + 1e-9 * std::max(1.0, resume_after)) break;
      kept += line + "\n";
    }
  }
  file_ = std::fopen(path.c_str(), "w");
  if (!file_) throw Error(ErrorCode::io, path + ": cannot open for writing");
  std::setvbuf(file_, nullptr, _IONBF, 0);
  last_flush_ = std::chrono::steady_clock::now();
  std::string header = "t";
  for (const auto& name : model.coordinate_names()) header += "," + name;
  for (const auto& name : model.velocity_names()) header += "," + name;
  for (const auto& name : model.all_row_names()) header += ",lambda_" + name;
  for (const auto& name : model.all_row_names()) header += ",phi_" + name;
  header += ",max_abs_phi,passes,active_rows,cond_s,events";
  if (energy_) header += ",energy";
  all_rows_ = model.all_row_names().size();
  max_abs_phi_column_ = 2 + 2 * model.n() + 2 * static_cast<int>(all_rows_);
  pending_ = header + "\n" + kept;
  flush();
}

TrajectoryWriter::~TrajectoryWriter() {
  if (file_) {
    flush();
    std::fclose(file_);
  }
}

void TrajectoryWriter::append(const char* format, double x) {
  char buf[40];
  const int len = std::snprintf(buf, sizeof buf, format, x);
  pending_.append(buf, static_cast<std::size_t>(len));
}

void TrajectoryWriter::row(double t, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
                           const Eigen::VectorXd& lambda, const Eigen::VectorXd& phi, const std::vector<int>& row_ids,
                           int passes, double cond_s, const std::string& events, double energy) {
  std::vector<double> all_lambda(all_rows_, 0.0), all_phi(all_rows_, 0.0);
  for (std::size_t i = 0; i < row_ids.size(); ++i) {
    all_lambda[static_cast<std::size_t>(row_ids[i])] = lambda[static_cast<Eigen::Index>(i)];
    all_phi[static_cast<std::size_t>(row_ids[i])] = phi[static_cast<Eigen::Index>(i)];
  }
  append("%.17g", t);
  for (double x : q) append(",%.17g", x);
  for (double x : v) append(",%.17g", x);
  for (double x : all_lambda) append(",%.17g", x);
  for (double x : all_phi) append(",%.17g", x);
  append(",%.17g", phi.size() ? phi.cwiseAbs().maxCoeff() : 0.0);
  pending_ += "," + std::to_string(passes) + "," + std::to_string(row_ids.size());
  append(",%.6g", cond_s);
  pending_ += "," + events;
  if (energy_) append(",%.17g", energy);
  pending_ += '\n';
  // Whole rows only, at most 0.1 s or 1 MB behind: a reader (or a crash) never sees half a row.
  if (pending_.size() > (1u << 20) || std::chrono::steady_clock::now() - last_flush_ > std::chrono::milliseconds(100)) {
    flush();
  }
}

void TrajectoryWriter::flush() {
  if (!pending_.empty() && std::fwrite(pending_.data(), 1, pending_.size(), file_) != pending_.size()) {
    throw Error(ErrorCode::io, path_ + ": write failed");
  }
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

void write_summary(const std::string& path, const Summary& s) {
  std::ofstream out(path);
  if (!out) throw Error(ErrorCode::io, path + ": cannot open for writing");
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
      << "  \"m\": " << s.m << ",\n"
      << "  \"steps\": " << s.steps << ",\n"
      << "  \"passes_mean\": " << json_number(s.passes_mean) << ",\n"
      << "  \"passes_max\": " << s.passes_max << ",\n"
      << "  \"nonconverged_steps\": " << s.nonconverged_steps << ",\n"
      << "  \"projection_iterations_mean\": " << json_number(s.projection_iterations_mean) << ",\n"
      << "  \"projection_iterations_max\": " << s.projection_iterations_max << ",\n"
      << "  \"max_constraint_violation\": " << json_number(s.max_constraint_violation) << ",\n"
      << "  \"max_cond_s\": " << json_number(s.max_cond_s) << ",\n"
      << "  \"max_energy_drift\": " << json_optional(s.max_energy_drift) << ",\n"
      << "  \"trajectory_error_max\": " << json_optional(s.trajectory_error_max) << ",\n"
      << "  \"trajectory_error_end\": " << json_optional(s.trajectory_error_end) << ",\n"
      << "  \"wall_time_s\": " << json_number(s.wall_time_s) << ",\n"
      << "  \"setup_time_s\": " << json_number(s.setup_time_s) << ",\n"
      << "  \"messages\": " << s.messages << ",\n"
      << "  \"bytes\": " << s.bytes << ",\n"
      << "  \"dynamics_pid\": " << s.dynamics_pid << ",\n"
      << "  \"constraint_pid\": " << s.constraint_pid << ",\n"
      << "  \"plot\": " << json_string(s.plot) << ",\n"
      << "  \"status\": " << json_string(s.status) << "\n"
      << "}\n";
  if (!out) throw Error(ErrorCode::io, path + ": write failed");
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
