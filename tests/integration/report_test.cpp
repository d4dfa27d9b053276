// Issue 15: report.html (coordinator/src/report.cpp, report/*.js), opened in a real browser: Debian's
// chromium, headless, on the reports of real coordinator runs (the crank, the three-link deployment A)
// and of a sweep. The page writes what it drew, read back from its SVG, into <pre id="drawn">, and every
// JavaScript error into <pre id="js-errors">; --dump-dom after the page ran gives both. The browser tests
// skip, saying so, where chromium is not installed (scripts/setup.sh installs it).
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <regex>
#include <sstream>
#include <tuple>

#include "scene_io/scene.hpp"
#include "test_support.hpp"

namespace stagger::test {
namespace {

namespace fs = std::filesystem;

// The report prints positions with 9 significant digits (%.9g) and the page draws them as they are: over
// coordinates below 2 m the rounding is below 1e-9 m. 1e-8 m leaves 10x of it.
constexpr double kDrawnTol = 1e-8;

std::string chromium() {
  for (const char* path : {"/usr/bin/chromium", "/usr/bin/chromium-browser"}) {
    if (::access(path, X_OK) == 0) return path;
  }
  return {};
}

#define SKIP_WITHOUT_CHROMIUM()                                                                                   \
  if (chromium().empty()) GTEST_SKIP() << "chromium is not installed (/usr/bin/chromium): the report is not tested " \
                                          "in a browser here; bash scripts/setup.sh installs it"

// Headless chromium on `url`, a fresh profile each time: the page's DOM after its scripts ran (--dump-dom), and
// a screenshot of 1400 x 1100 pixels into `screenshot` where one is asked for (the same load).
std::string browse(const std::string& url, const std::string& dir, const std::string& screenshot = "",
                   const std::string& flags = "") {
  static int count = 0;
  const std::string profile = dir + "/profile" + std::to_string(count++);
  const std::string out = dir + "/dom" + std::to_string(count) + ".html";
  const std::string command = "timeout 60 " + chromium() +
                              " --headless --no-sandbox --disable-gpu --disable-quic --no-first-run"
                              " --disable-background-networking --disable-component-update --disable-sync"
                              " --window-size=1400,1100 --user-data-dir=" + profile +
                              (screenshot.empty() ? "" : " --screenshot=" + screenshot) + " " + flags + " --dump-dom '" + url + "' >" +
                              out + " 2>" + dir + "/chromium.log";
  const int status = std::system(command.c_str());
  EXPECT_EQ(status, 0) << command << "\n" << slurp(dir + "/chromium.log");
  fs::remove_all(profile);
  return slurp(out);
}

// The text of the element with this id in a dumped DOM (its HTML entities as they are).
std::string element_text(const std::string& dom, const std::string& id) {
  const std::regex pattern("<pre id=\"" + id + "\"[^>]*>([\\s\\S]*?)</pre>");
  std::smatch m;
  return std::regex_search(dom, m, pattern) ? m[1].str() : std::string("(no element #" + id + ")");
}

// #drawn: "KIND NAME x y [x y ...]" per shape (or "KIND NAME hidden"), after "frame F t T".
struct Drawn {
  int frame = -1;
  double t = NAN;
  std::map<std::string, std::vector<double>> shapes;  // "body rod" -> coordinates
  std::map<std::string, bool> hidden;
};

Drawn parse_drawn(const std::string& text) {
  Drawn d;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream words(line);
    std::string kind, name;
    words >> kind >> name;
    if (kind == "frame") {
      d.frame = std::stoi(name);
      std::string t;
      words >> t >> d.t;
      continue;
    }
    std::vector<double> xy;
    std::string cell;
    while (words >> cell) {
      if (cell == "hidden") d.hidden[kind + " " + name] = true;
      else xy.push_back(std::strtod(cell.c_str(), nullptr));
    }
    d.shapes[kind + " " + name] = xy;
  }
  return d;
}

// What a page must show on every load: the script ran to its end (data-ready) and no JavaScript error.
void expect_clean(const std::string& dom, const std::string& url) {
  EXPECT_NE(dom.find("data-ready=\"1\""), std::string::npos) << url << ": the page's script did not finish";
  EXPECT_EQ(dom.find("data-js-errors=\""), std::string::npos) << url << ": " << element_text(dom, "js-errors");
  EXPECT_EQ(element_text(dom, "js-errors"), "") << url;
}

void expect_point(const Drawn& d, const std::string& shape, std::size_t at, double x, double y) {
  ASSERT_TRUE(d.shapes.count(shape)) << "no shape " << shape << " drawn";
  const std::vector<double>& xy = d.shapes.at(shape);
  ASSERT_GE(xy.size(), 2 * at + 2) << shape;
  EXPECT_LE(std::hypot(xy[2 * at] - x, xy[2 * at + 1] - y), kDrawnTol)
      << shape << " point " << at << ": drawn (" << xy[2 * at] << ", " << xy[2 * at + 1] << "), expected (" << x << ", " << y << ")";
}

// Whether a shape was drawn hidden (inactive); a shape not drawn at all fails the test.
bool hidden(const Drawn& d, const std::string& shape) {
  EXPECT_TRUE(d.shapes.count(shape)) << "no shape " << shape << " drawn";
  return d.hidden.count(shape) != 0;
}

bool is_png(const std::string& bytes) { return bytes.size() > 8 && bytes.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0; }

// Independent of the model: a body's point at its (x, y, angle) or a rotor's at its angle, the closed form.
struct Pose {
  double x, y, th;
};
std::pair<double, double> at(const Pose& p, double lx, double ly) {
  return {p.x + std::cos(p.th) * lx - std::sin(p.th) * ly, p.y + std::sin(p.th) * lx + std::cos(p.th) * ly};
}

// The crank (scenes/slider_crank.pbtxt): crank pivot (0, 0), pin at 0.1 m; rod ends at -/+0.2 m from its centre;
// q = (theta, phi, x, y).
void expect_crank_at(const Drawn& d, double theta, double phi, double x, double y) {
  const auto pin = at({0, 0, theta}, 0.1, 0), crank_end = at({x, y, phi}, -0.2, 0), slider_end = at({x, y, phi}, 0.2, 0);
  expect_point(d, "body crank", 0, 0, 0);
  expect_point(d, "body crank", 1, pin.first, pin.second);
  expect_point(d, "body rod", 0, crank_end.first, crank_end.second);
  expect_point(d, "body rod", 1, slider_end.first, slider_end.second);
  expect_point(d, "joint crank_pin", 0, pin.first, pin.second);
  expect_point(d, "slider slider", 0, slider_end.first, slider_end.second);
}

std::vector<double> initial_position(const scene_model::LoadedScene& scene, const std::string& body) {
  for (const auto& b : scene.scene.bodies()) {
    if (b.name() == body) return {b.initial_position().begin(), b.initial_position().end()};
  }
  ADD_FAILURE() << "no body " << body;
  return {0, 0, 0};
}

std::string file_url(const std::string& path, const std::string& hash) { return "file://" + path + "#" + hash; }

// Without a browser: the default run writes report.html beside its results, one file that loads nothing.
TEST(Report, DefaultRunWritesOneSelfContainedFile) {
  const std::string out = fresh_dir("report-default");
  const CommandResult r = run_coordinator("--end-time 1", out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("report: " + out + "/report.html"), std::string::npos) << r.output;
  const std::string html = slurp(out + "/report.html");
  ASSERT_GT(html.size(), 10000u) << "report.html is missing or nearly empty";
  EXPECT_LT(html.size(), 2000000u) << "a 1 s crank run's report should be well below 2 MB";
  // Nothing from outside: no src or href attributes, no stylesheets, no imports.
  for (const char* external : {"src=", "href=", "<link", "@import", "import("}) {
    EXPECT_EQ(html.find(external), std::string::npos) << "report.html refers to something outside it: " << external;
  }
  // Every <script> is closed once: no data or library ends a script early.
  std::size_t opened = 0, closed = 0;
  for (std::size_t p = html.find("<script>"); p != std::string::npos; p = html.find("<script>", p + 1)) ++opened;
  for (std::size_t p = html.find("</script>"); p != std::string::npos; p = html.find("</script>", p + 1)) ++closed;
  EXPECT_EQ(opened, closed);
  EXPECT_GE(opened, 4u);
  EXPECT_NE(html.find("Status: ok"), std::string::npos);
  // 101 rows: t = 0, 0.01, ..., 1 (the frames' times).
  const Csv c(out + "/trajectory.csv");
  EXPECT_EQ(c.rows(), 101u);
  EXPECT_NE(html.find("\"rows_total\":101,\"rows_kept\":101"), std::string::npos);
}

// --no-report writes none and removes an earlier run's (it would show another run); a report that cannot be
// written (report.html is a folder) is a warning on stderr: the run's status, exit code and files stand.
TEST(Report, NoReportAndAnUnwritableReportLeaveTheRunAsItIs) {
  const std::string out = fresh_dir("report-off");
  ASSERT_EQ(run_coordinator("--end-time 0.2", out).exit_code, 0);
  ASSERT_TRUE(fs::exists(out + "/report.html"));
  const CommandResult off = run_coordinator("--end-time 0.2 --no-report", out);
  ASSERT_EQ(off.exit_code, 0) << off.output;
  EXPECT_FALSE(fs::exists(out + "/report.html"));
  EXPECT_EQ(off.output.find("report:"), std::string::npos) << off.output;

  fs::create_directories(out + "/report.html/blocked");
  const CommandResult blocked = run_coordinator("--end-time 0.2", out);
  EXPECT_EQ(blocked.exit_code, 0) << blocked.output;
  EXPECT_NE(blocked.output.find("coordinator: warning: no report.html: " + out + "/report.html"), std::string::npos)
      << blocked.output;
  EXPECT_EQ(Summary(out + "/summary.json").text("status"), "ok");
  EXPECT_EQ(Csv(out + "/trajectory.csv").rows(), 21u);
  EXPECT_TRUE(fs::is_directory(out + "/report.html/blocked"));  // nothing of the user's removed
}

// A run refused before it starts (the folder holds another scene's results) writes no report and leaves the one there.
TEST(Report, ARefusedRunWritesNoReport) {
  const std::string out = fresh_dir("report-other");
  ASSERT_EQ(run_coordinator("--end-time 0.1", out).exit_code, 0);
  // The same folder with the pendulum: refused at once as another scene's (the output lock), so no report either.
  const CommandResult other = run_coordinator("--scene " + source_path("scenes/pendulum.pbtxt") + " --end-time 0.1", out);
  EXPECT_EQ(other.exit_code, 2) << other.output;
  EXPECT_EQ(other.output.find("report.html"), std::string::npos) << other.output;
  EXPECT_TRUE(fs::exists(out + "/report.html"));  // the crank's own report stays
}

// The crank in chromium: at t = 0 the drawn mechanism is the scene's initial state; at t = 0.5 s it is
// trajectory.csv's row there, the pin has moved, and the screenshots differ. Both plot kinds, no JS errors.
TEST(ReportInBrowser, CrankDrawnAtTheSlidersTime) {
  SKIP_WITHOUT_CHROMIUM();
  const std::string out = fresh_dir("report-crank");
  const CommandResult r = run_coordinator("--end-time 1", out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string page = out + "/report.html";

  const std::string dom0 = browse(file_url(page, "t=0&view=1"), out, out + "/shot0.png");
  expect_clean(dom0, "t=0&view=1");
  const Drawn d0 = parse_drawn(element_text(dom0, "drawn"));
  EXPECT_EQ(d0.frame, 0);
  const auto crank = scene_model::load_scene_file(source_path("scenes/slider_crank.pbtxt"));
  const std::vector<double> theta = initial_position(crank, "crank"), rod = initial_position(crank, "rod");
  expect_crank_at(d0, theta[0], rod[0], rod[1], rod[2]);

  const std::string dom5 = browse(file_url(page, "t=0.5&view=1"), out, out + "/shot5.png");
  expect_clean(dom5, "t=0.5&view=1");
  const Drawn d5 = parse_drawn(element_text(dom5, "drawn"));
  EXPECT_EQ(d5.frame, 50);
  EXPECT_NEAR(d5.t, 0.5, 1e-12);
  const Csv c(out + "/trajectory.csv");
  expect_crank_at(d5, c.at(50, "theta"), c.at(50, "phi"), c.at(50, "x"), c.at(50, "y"));
  const std::vector<double>& pin0 = d0.shapes.at("joint crank_pin");
  const std::vector<double>& pin5 = d5.shapes.at("joint crank_pin");
  EXPECT_GT(std::hypot(pin5[0] - pin0[0], pin5[1] - pin0[1]), 0.01) << "the crank pin did not move (m)";

  // The plots: uPlot where the build inlined it, else the page's own SVG; #plain=1 forces the SVG.
  const bool uplot = slurp(page).find("plots: uPlot (npm, inlined)") != std::string::npos;
  EXPECT_NE(dom0.find(uplot ? "data-plots=\"uplot\"" : "data-plots=\"svg\""), std::string::npos);
  if (uplot) {
    // The plots' cursors follow the slider: at t = 0 on the left edge of each plot, at 0.5 s (T = 1 s) far from it.
    const std::regex cursor("class=\"tcursor\" style=\"left: ([-0-9.e]+)px");
    for (const auto& [dom, lo, hi] : {std::tuple{&dom0, -1.0, 1.0}, std::tuple{&dom5, 100.0, 1000.0}}) {
      std::size_t count = 0;
      for (std::sregex_iterator it(dom->begin(), dom->end(), cursor), end; it != end; ++it, ++count) {
        const double left = std::stod((*it)[1].str());
        EXPECT_TRUE(left >= lo && left <= hi) << "a uPlot cursor at " << left << " px, expected " << lo << " to " << hi;
      }
      EXPECT_GE(count, 4u);
    }
  }
  const std::string plain = browse(file_url(page, "t=0.5&plain=1"), out);
  expect_clean(plain, "t=0.5&plain=1");
  EXPECT_NE(plain.find("data-plots=\"svg\""), std::string::npos);
  std::size_t svg_plots = 0;
  for (std::size_t p = plain.find("class=\"svgplot\""); p != std::string::npos; p = plain.find("class=\"svgplot\"", p + 1)) ++svg_plots;
  EXPECT_GE(svg_plots, 4u) << "max |Phi|, passes, lambda and energy drift";
  // Each SVG plot's cursor at t = 0.5 s of 0..1 s: halfway across its frame (to 1 %; the x axis spans the run).
  const std::regex frame("<rect x=\"([0-9.]+)\" y=\"[0-9.]+\" width=\"([0-9.]+)\" height=\"[0-9.]+\" class=\"frame\"");
  const std::regex cursor("<line x1=\"([-0-9.e]+)\" x2=\"[-0-9.e]+\" y1=\"[0-9.]+\" y2=\"[0-9.]+\" class=\"cursor\"");
  std::smatch f, at_cursor;
  ASSERT_TRUE(std::regex_search(plain, f, frame) && std::regex_search(plain, at_cursor, cursor)) << "no plot frame or cursor";
  const double fraction = (std::stod(at_cursor[1].str()) - std::stod(f[1].str())) / std::stod(f[2].str());
  EXPECT_NEAR(fraction, 0.5, 0.01) << "the plot's cursor is not at t = 0.5 s";
  EXPECT_EQ(parse_drawn(element_text(plain, "drawn")).shapes, d5.shapes) << "the plots changed the picture";

  const std::string shot0 = slurp(out + "/shot0.png"), shot5 = slurp(out + "/shot5.png");
  ASSERT_TRUE(is_png(shot0) && is_png(shot5)) << "screenshots missing: " << slurp(out + "/chromium.log");
  // #view=1 shows the picture alone: the screenshots differ only where the drawing does.
  EXPECT_NE(shot0, shot5) << "the picture did not change between t = 0 and t = 0.5";
}

// Opened without a time, the report plays: after 2 s of the browser's virtual time (rendering frames run on it)
// the frame has moved on from t = 0 and the button offers to pause.
TEST(ReportInBrowser, PlaysWhenOpened) {
  SKIP_WITHOUT_CHROMIUM();
  const std::string out = fresh_dir("report-play");
  ASSERT_EQ(run_coordinator("--end-time 1", out).exit_code, 0);
  const std::string dom = browse("file://" + out + "/report.html", out, "", "--virtual-time-budget=2000");
  expect_clean(dom, "no hash");
  const Drawn d = parse_drawn(element_text(dom, "drawn"));
  EXPECT_GT(d.frame, 0) << "the animation did not advance";
  EXPECT_GT(d.t, 0.0);
  EXPECT_NE(dom.find(">Pause</button>"), std::string::npos);
}

// The three-link deployment A: the folded start as the scene gives it, no lock drawn; at the end the three
// locks (events at 0.37, 0.73, 1.20 s) are drawn and listed, their frames marked on the slider.
TEST(ReportInBrowser, ThreeLinkDeploymentShowsItsLocks) {
  SKIP_WITHOUT_CHROMIUM();
  const std::string out = fresh_dir("report-three-link");
  const CommandResult r = run_coordinator("--scene " + source_path("scenes/three_link_deploy_a.pbtxt") + " --end-time 1.5", out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string page = out + "/report.html";
  const auto scene = scene_model::load_scene_file(source_path("scenes/three_link_deploy_a.pbtxt"));

  const std::string dom0 = browse(file_url(page, "t=0&view=1"), out, out + "/shot0.png");
  expect_clean(dom0, "t=0&view=1");
  const Drawn d0 = parse_drawn(element_text(dom0, "drawn"));
  for (const char* link : {"link1", "link2", "link3"}) {
    const std::vector<double> q = initial_position(scene, link);
    const auto base = at({q[0], q[1], q[2]}, -0.5, 0), tip = at({q[0], q[1], q[2]}, 0.5, 0);
    expect_point(d0, std::string("body ") + link, 0, base.first, base.second);
    expect_point(d0, std::string("body ") + link, 1, tip.first, tip.second);
  }
  expect_point(d0, "joint wall_pin", 0, 0, 0);  // the wall pin at the origin, the scene's ground point
  for (const char* lock : {"lock lock_wall", "lock lock_12", "lock lock_23"}) EXPECT_TRUE(hidden(d0, lock)) << lock;
  for (const char* spring : {"torsion spring_wall", "torsion spring_12", "torsion spring_23"}) {
    EXPECT_FALSE(hidden(d0, spring)) << spring;
  }
  std::size_t ticks = 0;
  for (std::size_t p = dom0.find("class=\"tick\""); p != std::string::npos; p = dom0.find("class=\"tick\"", p + 1)) ++ticks;
  EXPECT_EQ(ticks, 3u) << "one mark on the slider per event";

  const std::string end = browse(file_url(page, "t=1.5&view=1"), out, out + "/shot1.png");
  expect_clean(end, "t=1.5&view=1");
  const Drawn d1 = parse_drawn(element_text(end, "drawn"));
  for (const char* lock : {"lock lock_wall", "lock lock_12", "lock lock_23"}) EXPECT_FALSE(hidden(d1, lock)) << lock;
  for (const char* spring : {"torsion spring_wall", "torsion spring_12", "torsion spring_23"}) {
    EXPECT_TRUE(hidden(d1, spring)) << spring << ": removed by its event";
  }
  EXPECT_NE(end.find("Active: 9 rows (wall_pin, pin_12, pin_23, lock_wall, lock_12, lock_23)"), std::string::npos)
      << element_text(end, "active");
  const Csv c(out + "/trajectory.csv");
  const std::size_t last = c.rows() - 1;
  const auto tip3 = at({c.at(last, "x3"), c.at(last, "y3"), c.at(last, "th3")}, 0.5, 0);
  expect_point(d1, "body link3", 1, tip3.first, tip3.second);

  const std::string shot0 = slurp(out + "/shot0.png"), shot1 = slurp(out + "/shot1.png");
  ASSERT_TRUE(is_png(shot0) && is_png(shot1)) << slurp(out + "/chromium.log");
  EXPECT_NE(shot0, shot1);
}

// The other kinds of shape, each where a shipped scene has it: particles as dots, a distance row as a segment,
// a spring as a zigzag between its points (scenes/stiff_spring.pbtxt at t = 0: bob (1, 0), ball (1.5, 0), the
// rod to the ground point (0, 0)); a knife edge as a blade through the body's origin along its angle
// (scenes/knife_edge.pbtxt at t = 0.5 s: trajectory.csv's x, y, theta there).
TEST(ReportInBrowser, ParticlesSpringsAndAKnifeEdge) {
  SKIP_WITHOUT_CHROMIUM();
  const std::string out = fresh_dir("report-shapes");
  ASSERT_EQ(run_coordinator("--scene " + source_path("scenes/stiff_spring.pbtxt") + " --end-time 0.1", out + "/spring").exit_code, 0);
  const std::string spring_dom = browse(file_url(out + "/spring/report.html", "t=0"), out);
  expect_clean(spring_dom, "stiff_spring t=0");
  const Drawn spring = parse_drawn(element_text(spring_dom, "drawn"));
  expect_point(spring, "body bob", 0, 1, 0);
  expect_point(spring, "body ball", 0, 1.5, 0);
  expect_point(spring, "distance rod", 0, 1, 0);
  expect_point(spring, "distance rod", 1, 0, 0);
  const std::vector<double> zigzag = spring.shapes.count("spring stiff") ? spring.shapes.at("spring stiff") : std::vector<double>{};
  ASSERT_GE(zigzag.size(), 8u);
  EXPECT_LE(std::hypot(zigzag[0] - 1, zigzag[1]), kDrawnTol);
  EXPECT_LE(std::hypot(zigzag[zigzag.size() - 2] - 1.5, zigzag.back()), kDrawnTol);

  ASSERT_EQ(run_coordinator("--scene " + source_path("scenes/knife_edge.pbtxt") + " --end-time 0.5", out + "/knife").exit_code, 0);
  const std::string knife_dom = browse(file_url(out + "/knife/report.html", "t=0.5"), out);
  expect_clean(knife_dom, "knife_edge t=0.5");
  const std::vector<double> blade = parse_drawn(element_text(knife_dom, "drawn")).shapes["knife no_side_slip"];
  ASSERT_EQ(blade.size(), 4u);
  const Csv c(out + "/knife/trajectory.csv");
  const std::size_t last = c.rows() - 1;
  EXPECT_LE(std::hypot(0.5 * (blade[0] + blade[2]) - c.at(last, "x"), 0.5 * (blade[1] + blade[3]) - c.at(last, "y")), kDrawnTol);
  // The report keeps the angle to 6 digits (%.6g): 1e-6 rad relative, here about 1 rad.
  EXPECT_NEAR(std::atan2(blade[3] - blade[1], blade[2] - blade[0]), c.at(last, "theta"), 2e-6);
}

// A sweep's report: one point per configuration in the work-precision diagrams; hovering one (#hover=K)
// shows its settings.
TEST(ReportInBrowser, SweepPointsShowTheirConfiguration) {
  const std::string out = fresh_dir("report-sweep");
  const CommandResult r = run_command(bin_path("sweep") + " --scene " + source_path("scenes/pendulum.pbtxt") +
                                      " --reference-dir " + source_path("tests/reference") +
                                      " --step 0.01,0.005 --end-time 0.5 --repeat 1 --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ASSERT_TRUE(fs::exists(out + "/report.html")) << r.output;
  SKIP_WITHOUT_CHROMIUM();
  const std::string dom = browse(file_url(out + "/report.html", "hover=1"), out);
  expect_clean(dom, "hover=1");
  EXPECT_NE(dom.find("data-points=\"2\""), std::string::npos) << "two configurations, h = 0.005 and 0.01";
  std::size_t points = 0;
  for (std::size_t p = dom.find("sweep-point"); p != std::string::npos; p = dom.find("sweep-point", p + 1)) ++points;
  EXPECT_GE(points, 4u) << "each configuration in the error and the max |Phi| diagram";
  // Point 1 is h = 0.01 (sorted by h): its details name it.
  const std::regex details("<div id=\"details\" data-index=\"1\">([\\s\\S]*?)</div>");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(dom, m, details)) << "no details shown for point 1";
  EXPECT_NE(m[1].str().find("<td>h</td><td>0.01</td>"), std::string::npos) << m[1].str();
  EXPECT_NE(m[1].str().find("<td>method</td><td>staggered</td>"), std::string::npos) << m[1].str();
}

}  // namespace
}  // namespace stagger::test
