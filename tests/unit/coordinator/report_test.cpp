// Unit tests of coordinator/src/report.cpp: reading trajectory.csv back, the report's data from a scene and a
// trajectory, refusals that name the file, and the page's script safety. The browser tests are in
// tests/integration/report_test.cpp.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "../../../coordinator/src/report.hpp"
#include "scene_io/scene.hpp"
#include "stagger_core/error.hpp"
#include "test_support.hpp"

namespace stagger::coordinator {
namespace {

std::string write_text(const std::string& name, const std::string& text) {
  const std::string path = test::fresh_dir("report-unit-" + name) + "/trajectory.csv";
  std::ofstream(path) << text;
  return path;
}

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(no exception)";
}

TEST(ReadCsv, ReadsNumbersAndTextAndIgnoresACutLastRow) {
  const std::string path = write_text("csv", "t,x,events\n0,1.5,\n0.5,-2,lock;release\n1,3");  // the last row is cut
  const CsvTable table = read_csv(path, {"events"});
  ASSERT_EQ(table.columns.size(), 3u);
  ASSERT_EQ(table.numbers.size(), 2u);
  EXPECT_EQ(table.numbers[1][1], -2.0);  // exact: strtod of "-2"
  EXPECT_EQ(table.text[1][0], "lock;release");
  EXPECT_EQ(table.text[0][0], "");
  EXPECT_TRUE(std::isnan(table.numbers[1][2]));  // text is not a number
  EXPECT_EQ(table.column("x"), 1);
  EXPECT_EQ(table.column("y"), -1);
}

TEST(ReadCsv, ARaggedRowIsNamedByFileAndLine) {
  const std::string path = write_text("ragged", "t,x\n0,1\n0.5,1,2\n");
  const std::string what = message_of([&] { (void)read_csv(path, {}); });
  EXPECT_NE(what.find(path + ":3: 3 cells, expected 2"), std::string::npos) << what;
  const std::string missing = message_of([] { (void)read_csv("/nonexistent/trajectory.csv", {}); });
  EXPECT_NE(missing.find("/nonexistent/trajectory.csv: cannot open for reading"), std::string::npos) << missing;
}

// The crank's data from a two-row trajectory at theta = 0 and pi/2: the frames hold the crank pin at (0.1, 0)
// and (0, 0.1) (closed form: r = 0.1 m), the points in the order they were tracked.
TEST(RunReportJson, FramesHoldThePointsWorldPositions) {
  const scene_model::LoadedScene crank = scene_model::load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const std::string header = "t,theta,phi,x,y,dtheta,dphi,dx,dy,lambda_crank_pin.1,lambda_crank_pin.2,lambda_slider,"
                             "phi_crank_pin.1,phi_crank_pin.2,phi_slider,max_abs_phi,passes,active_rows,cond_s,events,energy\n";
  const std::string path = write_text("frames", header + "0,0,0,0.3,0,0,0,0,0,0,0,0,0,0,0,0,0,3,0,,1\n" +
                                                    "0.5,1.5707963267948966,0,0.2,0.1,0,0,0,0,0,0,0,0,0,0,0,2,3,0,,1.5\n");
  const CsvTable table = read_csv(path, {"events"});
  Summary s;
  s.scene = "slider_crank";
  const std::string json = run_report_json(crank, s, table, path);
  // Points: crank (pivot) 0, crank.pin 1, rod 2, rod.crank_end 3, rod.slider_end 4.
  EXPECT_NE(json.find("\"points\":[\"crank\",\"crank.pin\",\"rod\",\"rod.crank_end\",\"rod.slider_end\""), std::string::npos) << json;
  EXPECT_NE(json.find("\"xy\":[[0,0,0.1,0,0.3,0,0.1,0,0.5,0]"), std::string::npos) << json;
  EXPECT_NE(json.find("[0,0,6.123234e-18,0.1,0.2,0.1,0,0.1,0.4,0.1]"), std::string::npos) << json;
  EXPECT_NE(json.find("\"energy_drift\":[0,0.5]"), std::string::npos) << json;  // E - E(0)
}

TEST(RunReportJson, ATrajectoryWithoutTheScenesColumnsIsNamed) {
  const scene_model::LoadedScene crank = scene_model::load_scene_file(test::source_path("scenes/slider_crank.pbtxt"));
  const std::string pendulum = write_text("other", "t,x,y,vx,vy,lambda_rod,phi_rod,max_abs_phi,passes,active_rows,cond_s,events\n"
                                                   "0,1,0,0,0,0,0,0,0,1,0,\n");
  const std::string what = message_of([&] { (void)run_report_json(crank, Summary{}, read_csv(pendulum, {"events"}), pendulum); });
  EXPECT_NE(what.find(pendulum + ": has no column 'theta'"), std::string::npos) << what;

  const scene_model::LoadedScene three = scene_model::load_scene_file(test::source_path("scenes/three_link_deploy_a.pbtxt"));
  std::string header = "t";
  for (const char* c : {"x1", "y1", "th1", "x2", "y2", "th2", "x3", "y3", "th3"}) header += std::string(",") + c;
  std::string row = "0,0,0,0,0,0,0,0,0,0";
  const std::string path = write_text("event", header + ",max_abs_phi,passes,active_rows,events\n" + row + ",0,0,6,\n" + row +
                                                   ",0,0,6,no_such_event\n");
  // Without lambda columns: refused for the first missing one.
  const std::string missing = message_of([&] { (void)run_report_json(three, Summary{}, read_csv(path, {"events"}), path); });
  EXPECT_NE(missing.find("has no column 'lambda_"), std::string::npos) << missing;
}

// A split run's summary in words names its subsystems and their modules' pids (escaped: names come from the scene).
TEST(ReportPage, TheSummaryNamesTheSubsystems) {
  const scene_model::LoadedScene crank = scene_model::load_scene_file(test::source_path("scenes/slider_crank_subsystems.pbtxt"));
  Summary s;
  s.subsystems = {"crank", "<rod>"};
  s.subsystem_pids = {101, 102};
  const std::string words = summary_in_words(crank, s);
  EXPECT_NE(words.find("In 2 subsystems, each integrated by a dynamics module of its own: crank (pid 101), &lt;rod&gt; (pid 102)"),
            std::string::npos) << words;
  EXPECT_EQ(summary_in_words(crank, Summary{}).find("each integrated by a dynamics module"), std::string::npos);
}

// Names come from scene files: none can end the data's <script> or inject markup.
TEST(ReportPage, DataAndNamesCannotEndTheScript) {
  EXPECT_EQ(json_quote("a</script>b\"c\\"), "\"a\\u003c/script\\u003eb\\\"c\\\\\"");
  EXPECT_EQ(html_escape("<b>&\"x\""), "&lt;b&gt;&amp;&quot;x&quot;");
  const std::string page = report_page("t", "<p>h</p>", "{\"x\":" + json_quote("</script><script>alert(1)") + "}", false);
  std::size_t opened = 0, closed = 0;
  for (std::size_t p = page.find("<script"); p != std::string::npos; p = page.find("<script", p + 1)) ++opened;
  for (std::size_t p = page.find("</script"); p != std::string::npos; p = page.find("</script", p + 1)) ++closed;
  EXPECT_EQ(opened, closed);
  EXPECT_NE(page.find("\\u003cscript\\u003ealert(1)\"}"), std::string::npos);  // the name is there, as data
  EXPECT_FALSE(report_asset("run_report.js").empty());
  EXPECT_FALSE(report_libs_note().empty()) << "the build says whether npm fetched uPlot";
}

}  // namespace
}  // namespace stagger::coordinator
