// Internal: report.html, the page a user opens to see a run (or a sweep): one self-contained file, its
// JavaScript (report/*.js, and uPlot where the build fetched it from npm) and its data inlined.
// A run's report is made after the run from what it wrote (trajectory.csv) and the scene: per row, the
// world position of every point the picture needs (Model::point_position), so the page only draws.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "coordinator/run.hpp"
#include "scene_io/scene.hpp"

namespace stagger::coordinator {

/// trajectory.csv (or any CSV with a header) read back: the header's names and, per row, its cells as
/// numbers (`numbers`, NaN where a cell is not a number) and as text (`text`, kept for the columns named in
/// `text_columns` only, e.g. "events").
struct CsvTable {
  std::vector<std::string> columns;
  std::vector<std::vector<double>> numbers;   // rows x columns
  std::vector<std::vector<std::string>> text;  // rows x text_columns
  /// Index of a column, -1 when absent.
  int column(std::string_view name) const;
};

/// Reads `path`. Throws Error(io) when it cannot be read and Error(bad_scene) naming path:line when a row
/// has another number of cells than the header (a file cut mid-row ends on its last whole row: the rest is
/// ignored, as a reader of a running run's file sees it).
CsvTable read_csv(const std::string& path, const std::vector<std::string>& text_columns);

/// The most rows a run's report draws; longer runs are thinned to every k-th row, the rows where events fire,
/// the first and the last kept (the report says so).
inline constexpr std::size_t kReportMaxFrames = 20000;

/// The run report's data (JSON): the summary, the scene's picture (points, shapes, active sets), one frame per
/// kept row (t, the points' world positions, the active set) and the plotted series. Throws Error(bad_scene)
/// naming `csv_path` when its columns are not this scene's.
std::string run_report_json(const scene_model::LoadedScene& scene, const Summary& s, const CsvTable& trajectory,
                            const std::string& csv_path);

/// The run's summary in words (HTML-escaped), as the report's header shows it.
std::string summary_in_words(const scene_model::LoadedScene& scene, const Summary& s);

/// Writes out_dir/report.html from out_dir/trajectory.csv, the scene and the summary. Throws Error (io, or
/// bad_scene for a trajectory.csv that is not this scene's) naming the file; nothing else of the run is touched.
/// Returns the report's path.
std::string write_run_report(const std::string& out_dir, const scene_model::LoadedScene& scene, const Summary& s);

/// The coordinator's step after a run (main.cpp): with `enabled`, writes s.out_dir/report.html under the folder's
/// lock and returns its path; a report that cannot be made is said on stderr ("coordinator: warning: ...") and
/// changes nothing else: the run's files and status stand, "" is returned. Without `enabled`, an earlier run's
/// report.html in the folder is removed (it would show another run). A run that wrote no trajectory.csv gets none.
std::string report_after_run(bool enabled, const scene_model::LoadedScene& scene, const Summary& s);

/// Writes out_dir/report.html for a sweep from out_dir/sweep.csv: the work-precision diagrams, a point per
/// run configuration, its settings shown on hover. Throws Error naming the file. Returns the report's path.
std::string write_sweep_report(const std::string& out_dir);

/// A whole page: title, the header's HTML, the data as `const STAGGER_DATA = <json>;` and the page's script
/// (run or sweep), with the libraries the build inlined.
std::string report_page(const std::string& title, const std::string& header_html, const std::string& data_json, bool sweep);

/// A file the build embedded (report/*.js, report/report.css; uPlot.iife.min.js and uPlot.min.css where npm
/// fetched them; libs-note.txt: what the fetch said); empty when there is none.
std::string_view report_asset(std::string_view name);

/// Whether the build inlined uPlot (npm was there and `npm ci` worked), and what it said.
bool report_has_uplot();
std::string_view report_libs_note();

/// Text made safe inside HTML (&, <, >, ") and a JSON string literal that is safe inside a <script> (no "</").
std::string html_escape(std::string_view text);
std::string json_quote(std::string_view text);

}  // namespace stagger::coordinator
