// `hazmap eval`'s metrics on small constructed cases with hand-computed values,
// and the pipeline's products on a simulated session, scored against its truth.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <sstream>

#include "eval/evaluate.h"
#include "eval/metrics.h"
#include "ingest/pcd.h"
#include "ingest/session.h"
#include "ingest/sha256.h"
#include "pipeline/process_session.h"
#include "sim/simulate.h"
#include "sim/truth.h"
#include "tests/support/test_support.h"

namespace hazmap::eval {
namespace {

using Eigen::Vector3d;
using Eigen::Vector3f;

sim::Scene UnitBox() {
  sim::Scene s;
  sim::Primitive p;
  p.lo_m = {0, 0, 0};
  p.hi_m = {1, 1, 1};
  s.primitives.push_back(p);
  s.Build();
  return s;
}

TEST(MetricsTest, SurfaceErrorRmsMeanAndP95) {
  const sim::Scene s = UnitBox();
  // 0.1, 0.2 and 0.3 m off the top face; one point inside, 0.25 m below the top.
  const std::vector<Vector3f> pts = {{0.5f, 0.5f, 1.1f}, {0.5f, 0.5f, 1.2f}, {0.5f, 0.5f, 1.3f}};
  const SurfaceError e = SurfaceErrorOf(s, pts);
  EXPECT_NEAR(e.rms_m, std::sqrt((0.01 + 0.04 + 0.09) / 3), 1e-6);
  EXPECT_NEAR(e.mean_m, 0.2, 1e-6);
  EXPECT_NEAR(e.p95_m, 0.3, 1e-6);
  EXPECT_EQ(e.points, 3u);
  EXPECT_NEAR(SurfaceErrorOf(s, {{0.5f, 0.5f, 0.75f}}).rms_m, 0.25, 1e-6);
  // Far points count at the cap.
  EXPECT_NEAR(SurfaceErrorOf(s, {{0.5f, 0.5f, 9.0f}}, 1.0).rms_m, 1.0, 1e-9);
  // Subsampling keeps every 2nd point.
  EXPECT_EQ(SurfaceErrorOf(s, pts, 1.0, 2).points, 2u);
}

TEST(MetricsTest, CompletenessCountsSamplesWithAMapPointWithinTheRadius) {
  const std::vector<Vector3f> truth = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {3, 0, 0}};
  const std::vector<Vector3f> map = {{0.01f, 0, 0}, {1.03f, 0, 0}, {2, 0.019f, 0}};
  EXPECT_DOUBLE_EQ(Completeness(truth, map, 0.02), 0.5);
  EXPECT_DOUBLE_EQ(Completeness(truth, map, 0.04), 0.75);
  EXPECT_DOUBLE_EQ(Completeness(truth, {}, 0.02), 0.0);
}

TEST(MetricsTest, AteAlignsRigidlyAndMeasuresTheResidual) {
  const double d = 0.05;
  std::vector<StampedPose> truth, est;
  const double x[4] = {-1.5, -0.5, 0.5, 1.5},
               y[4] = {d, -d, -d, d};  // symmetric: no rotation helps
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.rotate(Eigen::AngleAxisd(0.7, Vector3d::UnitZ()));
  T.pretranslate(Vector3d(10, -4, 2));
  for (int i = 0; i < 4; ++i) {
    StampedPose p;
    p.stamp_s = 100 + i;
    p.T_world_lidar.translation() = Vector3d(x[i], 0, 0);
    truth.push_back(p);
    p.stamp_s += 0.001;  // within the matching window
    p.T_world_lidar.translation() = T * Vector3d(x[i], y[i], 0);
    est.push_back(p);
  }
  Result<TrajectoryError> e = AbsoluteTrajectoryError(truth, est);
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->matched, 4u);
  EXPECT_NEAR(e->rmse_m, d, 1e-9);
  EXPECT_NEAR(e->max_m, d, 1e-9);
  // Stamps too far apart match nothing.
  for (StampedPose& p : est) p.stamp_s += 1.5;
  EXPECT_FALSE(AbsoluteTrajectoryError(truth, est, 0.005).ok());
}

TEST(MetricsTest, LabelIouIgnoresUnlabelledTruth) {
  LabelConfusion c;
  const uint16_t truth[] = {1, 1, 1, 2, 2, 0}, pred[] = {1, 1, 2, 2, 0, 3};
  for (int i = 0; i < 6; ++i) c.Add(truth[i], pred[i]);
  const auto iou = c.PerClassIou();
  EXPECT_NEAR(iou.at(1), 2.0 / 3.0, 1e-12);  // tp 2, fn 1
  EXPECT_NEAR(iou.at(2), 1.0 / 3.0, 1e-12);  // tp 1, fp 1, fn 1
  EXPECT_FALSE(iou.count(3)) << "a prediction where the truth has no label is not scored";
  ASSERT_TRUE(c.MeanIou().has_value());
  EXPECT_NEAR(*c.MeanIou(), 0.5, 1e-12);
  EXPECT_FALSE(LabelConfusion().MeanIou().has_value());
}

TEST(MetricsTest, DetectionsColourAndFlags) {
  const DetectionScore s = ScoreDetections({{0, 0, 0}, {10, 0, 0}}, {{0.5, 0, 0}, {20, 0, 0}}, 1.0);
  EXPECT_DOUBLE_EQ(s.median_error_m, 5.0);  // errors 0.5 and 9.5
  EXPECT_DOUBLE_EQ(s.precision, 0.5);
  EXPECT_DOUBLE_EQ(s.recall, 0.5);
  EXPECT_TRUE(std::isinf(ScoreDetections({{0, 0, 0}}, {}).median_error_m));
  EXPECT_DOUBLE_EQ(MeanAbsColorError({{0, 0, 0}}, {{3, 6, 9}}), 6.0);
  const PrecisionRecall pr = ScoreFlags({true, true, false, false}, {true, false, true, false});
  EXPECT_DOUBLE_EQ(pr.precision, 0.5);
  EXPECT_DOUBLE_EQ(pr.recall, 0.5);
}

class EvaluateTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new test::TempDir;
    Result<sim::SimulateOptions> o = sim::PresetOptions("tiny");
    o->frames = 30;
    ASSERT_TRUE(sim::Simulate(*o, dir_->path() / "sim").ok());
  }
  static void TearDownTestSuite() { delete dir_; }
  static std::filesystem::path Sim() { return dir_->path() / "sim"; }
  static test::TempDir* dir_;
};
test::TempDir* EvaluateTest::dir_ = nullptr;

TEST_F(EvaluateTest, ThePerfectMapScoresPerfectlyAndAShiftedOneDoesNot) {
  Result<sim::Truth> truth = sim::LoadTruth(Sim());
  ASSERT_TRUE(truth.ok());
  MapProducts perfect;
  perfect.points_m = truth->observed_surface_m;  // noise-free points on the true surfaces
  perfect.refined_trajectory = truth->trajectory;
  Result<nlohmann::json> r = Evaluate(Sim(), perfect);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_LT((*r)["raw"]["surface_rms_m"].get<double>(), 1e-4);
  EXPECT_DOUBLE_EQ((*r)["completeness"].get<double>(), 1.0);
  EXPECT_LT((*r)["trajectory"]["ate_refined_m"].get<double>(), 1e-6);
  const double ate_input = (*r)["trajectory"]["ate_input_m"];
  EXPECT_GT(ate_input, 0.001) << "the session's trajectory carries drift and jitter";
  EXPECT_LT(ate_input, 0.05);
  const double miou = (*r)["labels"]["miou_masks"];
  EXPECT_GT(miou, 0.4) << "faulty masks are mostly right";
  EXPECT_LT(miou, 0.98) << "but not perfect";
  EXPECT_TRUE((*r)["denoised"]["surface_rms_m"].is_null());
  EXPECT_TRUE((*r)["unavailable"].contains("denoised.surface_rms_m"));
  EXPECT_TRUE((*r)["gas"]["source_error_m"].is_null());

  MapProducts shifted = perfect;
  // 5 cm along every axis moves each (axis-aligned) surface's points 5 cm off it,
  // or into and through its 5 cm plate onto the far face, so the RMS is below 5 cm.
  for (Vector3f& p : shifted.points_m) p += Vector3f::Constant(0.05f);
  r = Evaluate(Sim(), shifted);
  ASSERT_TRUE(r.ok());
  EXPECT_LT((*r)["completeness"].get<double>(), 0.2);
  EXPECT_GT((*r)["raw"]["surface_rms_m"].get<double>(), 0.02);
  EXPECT_LT((*r)["raw"]["surface_rms_m"].get<double>(), 0.05 + 1e-6);
}

TEST_F(EvaluateTest, ProcessedMapFromTheSessionIsScored) {
  Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(Sim());
  ASSERT_TRUE(info.ok());
  std::vector<storage::FrameRecord> frames;
  for (size_t i = 0; i < info->frame_paths.size(); ++i)
    frames.push_back({uint32_t(i), info->frame_paths[i], info->trajectory[i]});
  ASSERT_TRUE(pipeline::ProcessSession(Sim(), frames, dir_->path() / "map", {}, {}).ok());
  Result<MapProducts> map = LoadMapDir(dir_->path() / "map");
  ASSERT_TRUE(map.ok()) << map.status().message();
  EXPECT_EQ(map->stages,
            (std::vector<std::string>{"deskew", "refine", "accumulate", "denoise", "outliers",
                                      "normals", "fusion", "labels", "gas"}));
  ASSERT_TRUE(map->gas_hotspots.has_value()) << "the session has gas.csv";
  ASSERT_TRUE(map->refined_trajectory.has_value());
  EXPECT_TRUE(map->denoised);
  EXPECT_FALSE(map->raw_points_m.empty());
  Result<nlohmann::json> r = Evaluate(Sim(), *map);
  ASSERT_TRUE(r.ok());
  const double rms = (*r)["raw"]["surface_rms_m"];
  EXPECT_GT(rms, 0.01) << "noise, drift and outliers are in the raw map";
  EXPECT_LT(rms, 0.2);
  EXPECT_LT((*r)["denoised"]["surface_rms_m"].get<double>(), 0.5 * rms);
  EXPECT_GT((*r)["completeness"].get<double>(), 0.5);
  EXPECT_LT((*r)["trajectory"]["ate_refined_m"].get<double>(),
            0.7 * (*r)["trajectory"]["ate_input_m"].get<double>())
      << "refinement removes much of the injected drift and jitter";
  EXPECT_EQ((*r)["gas"]["hotspots"].get<int>(), int(map->gas_hotspots->size()));
  EXPECT_TRUE((*r)["gas"].contains("false_hotspots"));

  // The fused layers are scored against the surfaces the points show.
  ASSERT_EQ(map->label.size(), map->points_m.size());
  ASSERT_EQ(map->rgb.size(), map->points_m.size());
  EXPECT_GT((*r)["labels"]["fused_points_scored"].get<uint64_t>(), 1000u);
  const double fused = (*r)["labels"]["miou_fused"];
  EXPECT_GT(fused, 0.3) << "faulty masks, fused over many views";
  EXPECT_FALSE((*r)["labels"]["iou_fused_per_class"].empty());
  const double colour = (*r)["colour"]["mean_abs_error_8bit"];
  EXPECT_GT(colour, 0.0);
  EXPECT_LT(colour, 60.0) << "lit, noisy images of the true albedo";
  EXPECT_FALSE((*r)["unavailable"].contains("labels.miou_fused"));
  // Labels moved to the wrong class score lower; the same map without its
  // layers says they are missing.
  MapProducts wrong = *map;
  for (uint16_t& l : wrong.label) l = l == 0 ? 0 : uint16_t(l % (sim::kClassCount - 1) + 1);
  Result<nlohmann::json> w = Evaluate(Sim(), wrong);
  ASSERT_TRUE(w.ok());
  EXPECT_LT((*w)["labels"]["miou_fused"].get<double>(), 0.5 * fused);
  MapProducts bare = *map;
  bare.label.clear(), bare.rgb.clear();
  Result<nlohmann::json> b = Evaluate(Sim(), bare);
  ASSERT_TRUE(b.ok());
  EXPECT_TRUE((*b)["labels"]["miou_fused"].is_null());
  EXPECT_EQ((*b)["unavailable"]["colour.mean_abs_error_8bit"], "the map has no colour layer");
}

// A frame whose fit is rejected keeps the input's motion from the fits before
// it, not the raw input pose: here the input jumps 15 cm after frame 5, the
// fits take the jump out, and frame 15 (its points lifted 30 m: nothing to
// fit) must stay on the corrected track.
TEST_F(EvaluateTest, ARejectedFrameStaysOnTheRefinedTrack) {
  const std::filesystem::path dir = dir_->path() / "jump";
  std::filesystem::copy(Sim(), dir, std::filesystem::copy_options::recursive);
  std::istringstream lines(test::ReadFile(dir / "trajectory.txt"));
  std::string line, out;
  for (int frame = 0; std::getline(lines, line);) {
    if (line.empty() || line[0] == '#') {
      out += line + "\n";
      continue;
    }
    std::istringstream v(line);
    std::string stamp;
    double x;
    v >> stamp >> x;
    std::string rest;
    std::getline(v, rest);
    std::ostringstream shifted;
    shifted.precision(17);
    shifted << stamp << " " << (frame >= 5 ? x + 0.15 : x) << rest << "\n";
    out += shifted.str();
    ++frame;
  }
  test::WriteFile(dir / "trajectory.txt", out);
  Result<ingest::SessionInfo> info =
      ingest::ValidateSessionDir(dir, {.known_sha256 = {}, .verify_checksums = false});
  ASSERT_TRUE(info.ok()) << info.status().message();
  const std::filesystem::path frame15 = dir / info->frame_paths[15];
  Result<PointCloud> lifted = ingest::ReadPcd(frame15, "frame 15");
  ASSERT_TRUE(lifted.ok()) << lifted.status().message();
  for (Vector3f& p : lifted->xyz_m) p.z() += 30.0f;  // above every deck: nothing to match
  ASSERT_TRUE(ingest::WritePcdBinary(frame15, *lifted).ok());
  // The two changed files' checksums, the rest of session.json as it was.
  nlohmann::json manifest = nlohmann::json::parse(test::ReadFile(dir / "session.json"));
  for (const std::string& name : {std::string("trajectory.txt"), info->frame_paths[15]})
    manifest["files"][name] = *ingest::Sha256File(dir / name);
  test::WriteFile(dir / "session.json", manifest.dump());
  info = ingest::ValidateSessionDir(dir);
  ASSERT_TRUE(info.ok()) << info.status().message();
  std::vector<storage::FrameRecord> frames;
  for (size_t i = 0; i < info->frame_paths.size(); ++i)
    frames.push_back({uint32_t(i), info->frame_paths[i], info->trajectory[i]});
  pipeline::ProcessOptions o;
  o.fusion = o.evidence = o.gas = false;
  ASSERT_TRUE(pipeline::ProcessSession(dir, frames, dir_->path() / "jump_map", o, {}).ok());
  Result<MapProducts> map = LoadMapDir(dir_->path() / "jump_map");
  ASSERT_TRUE(map.ok() && map->refined_trajectory.has_value());
  Result<sim::Truth> truth = sim::LoadTruth(dir);
  ASSERT_TRUE(truth.ok());
  const auto& refined = *map->refined_trajectory;
  ASSERT_EQ(refined.size(), frames.size());
  auto off_m = [&](size_t k) {
    for (const StampedPose& t : truth->trajectory)
      if (std::abs(t.stamp_s - refined[k].stamp_s) < 1e-6)
        return (refined[k].T_world_lidar.translation() - t.T_world_lidar.translation()).norm();
    ADD_FAILURE() << "no true pose at frame " << k << "'s stamp";
    return 1e9;
  };
  for (size_t k = 8; k < 15; ++k)
    EXPECT_LT(off_m(k), 0.06) << "frame " << k << ": the jump is fitted out";
  EXPECT_LT(off_m(15), 0.06) << "the rejected frame, not at its input pose (0.15 m off)";
}

TEST(LoadMapDirTest, ADirectoryWithoutAMapIsNotFoundAndSaysHowToWriteOne) {
  test::TempDir dir;
  Result<MapProducts> map = LoadMapDir(dir.path());
  ASSERT_FALSE(map.ok());
  EXPECT_EQ(map.status().code(), StatusCode::kNotFound);
  EXPECT_NE(map.status().message().find("points.vdb"), std::string::npos);
  EXPECT_NE(map.status().message().find("hazmap process"), std::string::npos);
}

// The options a job records come back from their JSON; a wrong one is an
// error naming the key, and refinement's voxel sizes are checked.
TEST(ProcessOptionsTest, RoundTripAndNameWhatIsWrong) {
  pipeline::ProcessOptions o;
  o.refine_options.map_cell_m = 0.07;
  o.refine_options.map_faces = 3;
  Result<pipeline::ProcessOptions> back =
      pipeline::ProcessOptionsFromJson(pipeline::ProcessOptionsToJson(o));
  ASSERT_TRUE(back.ok()) << back.status().message();
  EXPECT_EQ(back->refine_options.map_cell_m, 0.07);
  EXPECT_EQ(back->refine_options.map_faces, 3);
  auto error = [](const std::string& json) {
    Result<pipeline::ProcessOptions> r = pipeline::ProcessOptionsFromJson(json);
    EXPECT_FALSE(r.ok()) << json;
    return r.ok() ? std::string() : r.status().message();
  };
  EXPECT_NE(error(R"({"refine_map_cel_m": 0.1})").find("refine_map_cel_m"), std::string::npos);
  EXPECT_NE(error(R"({"refine_map_cell_m": true})").find("must be a number"), std::string::npos);
  EXPECT_NE(error(R"({"refine_map_cell_m": 0.3})").find("below refine_map_voxel_m"),
            std::string::npos);
  EXPECT_NE(error(R"({"refine_map_cell_m": -0.1})").find("refine_map_cell_m"), std::string::npos);
  EXPECT_NE(error(R"({"refine_map_voxel_m": 0})").find("refine_map_voxel_m"), std::string::npos);
  EXPECT_NE(error(R"({"refine_map_faces": 0})").find("refine_map_faces must be in 1 .. 4"),
            std::string::npos);
  EXPECT_NE(error(R"({"refine_map_faces": 5})").find("refine_map_faces"), std::string::npos);
  EXPECT_TRUE(pipeline::ProcessOptionsFromJson(R"({"refine_map_cell_m": 0})").ok())
      << "0: every point joins the map";
  // A stage's options are checked before the job runs, when the stage is on.
  EXPECT_NE(error(R"({"denoise_window": 4})").find("gaussian_window must be odd"),
            std::string::npos);
  EXPECT_TRUE(pipeline::ProcessOptionsFromJson(R"({"denoise_window": 4, "denoise": false})").ok());
  EXPECT_NE(error(R"({"outlier_k": 0})").find("outliers: k in [1, 256]"), std::string::npos);
  EXPECT_NE(error(R"({"normal_k": 999})").find("normals: k in [1, 256]"), std::string::npos);
  // Integers that do not fit, and integers where a number with a fraction is given.
  EXPECT_NE(error(R"({"outlier_k": 4294967312})").find("'outlier_k' is out of range"),
            std::string::npos);
  EXPECT_NE(error(R"({"outlier_k": 16.5})").find("'outlier_k' must be an integer"),
            std::string::npos);
  EXPECT_NE(error("[1]").find("must be a JSON object"), std::string::npos);
}

}  // namespace
}  // namespace hazmap::eval
