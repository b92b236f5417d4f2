// Integration tests against a real hazmapd on 127.0.0.1 (port 0) with a
// temporary data directory, through the real client library and CLI.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <atomic>
#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "clients/lib/client.h"
#include "ingest/importers.h"
#include "ingest/pcd.h"
#include "ingest/png.h"
#include "ingest/session.h"
#include "ingest/sha256.h"
#include "pipeline/process_session.h"
#include "pipeline/visible_points.h"
#include "processing/core/voxel_key.h"
#include "processing/ihm/hazard_materials.h"
#include "sim/ihm_sample.h"
#include "sim/truth.h"
#include "tests/support/test_support.h"

namespace hazmap {
namespace {

namespace fs = std::filesystem;
namespace pb = hazmap::v1;
using test::ServerProcess;
using test::TempDir;

std::string IntegrityCheck(const fs::path& catalog) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(catalog.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK)
    return "open failed";
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(db, "PRAGMA integrity_check", -1, &st, nullptr);
  std::string out = sqlite3_step(st) == SQLITE_ROW
                        ? reinterpret_cast<const char*>(sqlite3_column_text(st, 0))
                        : "no row";
  sqlite3_finalize(st);
  sqlite3_close(db);
  return out;
}

pb::PointsInRegionRequest BoxRequest(const std::string& session, Eigen::Vector3d lo,
                                     Eigen::Vector3d hi, uint64_t max_points = 0) {
  pb::PointsInRegionRequest req;
  req.set_session_id(session);
  req.set_max_points(max_points);
  auto* b = req.mutable_region()->mutable_aabb();
  b->mutable_min_m()->set_x(lo.x());
  b->mutable_min_m()->set_y(lo.y());
  b->mutable_min_m()->set_z(lo.z());
  b->mutable_max_m()->set_x(hi.x());
  b->mutable_max_m()->set_y(hi.y());
  b->mutable_max_m()->set_z(hi.z());
  return req;
}

uint64_t CountPoints(client::Client& c, const pb::PointsInRegionRequest& req,
                     Status* status = nullptr, bool* truncated = nullptr) {
  uint64_t n = 0;
  Status s = c.PointsInRegion(req, [&](const pb::PointChunk& chunk) {
    n += static_cast<uint64_t>(chunk.xyz_m_size()) / 3;
    if (truncated && chunk.last()) *truncated = chunk.truncated();
  });
  if (status) *status = s;
  return n;
}

class ServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    data_ = tmp_.path() / "data";
    server_ = std::make_unique<ServerProcess>(data_, ExtraArgs());
    ASSERT_TRUE(server_->Start()) << test::ReadFile(server_->log_path());
  }
  virtual std::vector<std::string> ExtraArgs() {
    return {"--insecure-no-auth", "--max-message-bytes", "2097152", "--max-result-points",
            "200000"};
  }
  client::Client MakeClient(const std::string& token = "") {
    client::ClientOptions o;
    o.server = server_->address();
    o.token = token;
    return client::Client(o);
  }
  // Uploads `dir`, waits for the job, returns the session id.
  std::string UploadAndProcess(client::Client& c, const fs::path& dir) {
    auto r = c.Upload(dir, {});
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    if (!r.ok()) return "";
    auto job = c.WatchJob(r->commit.job_id(), nullptr);
    EXPECT_TRUE(job.ok()) << job.status().ToString();
    EXPECT_EQ(job->state(), "succeeded") << job->error();
    return r->commit.session_id();
  }
  // `hazmap simulate --preset tiny` into `dir`, with `flags` added.
  static void SimulateTiny(const fs::path& dir, int frames, int seed,
                           const std::string& flags = "") {
    std::string out;
    ASSERT_EQ(
        test::RunCommand(std::string(HAZMAP_CLI_PATH) + " --json simulate --preset tiny --frames " +
                             std::to_string(frames) + " --seed " + std::to_string(seed) + " " +
                             flags + " --out " + dir.string(),
                         &out),
        0)
        << out;
  }
  // `hazmap process session --out map`: the same pipeline without a server.
  static void ProcessOffline(const fs::path& session, const fs::path& map) {
    std::string out;
    ASSERT_EQ(test::RunCommand(std::string(HAZMAP_CLI_PATH) + " --json process " +
                                   session.string() + " --out " + map.string(),
                               &out),
              0)
        << out;
  }
  size_t SessionCount(client::Client& c) {
    auto list = c.ListSessions("");
    return list.ok() ? static_cast<size_t>(list->sessions_size()) : 9999;
  }

  TempDir tmp_;
  fs::path data_;
  std::unique_ptr<ServerProcess> server_;
};

TEST_F(ServerTest, UploadProcessQueryAndCliPly) {
  const fs::path session = tmp_.path() / "sample";
  test::MakeSampleSession(session, 4);
  auto c = MakeClient();
  ASSERT_TRUE(*c.Health());
  const std::string id = UploadAndProcess(c, session);
  auto s = c.GetSession(id);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->state(), "ready");
  EXPECT_EQ(s->frame_count(), 4u);
  ASSERT_TRUE(s->map().available());
  const uint64_t all = s->map().point_count();
  EXPECT_GT(all, 20000u);
  // The room is 8 x 5 x 3 m: every point lies within 10 cm of it (noise sigma 1 cm).
  EXPECT_GT(s->map().bounds_min_m().x(), -0.1);
  EXPECT_LT(s->map().bounds_max_m().x(), 8.1);
  EXPECT_EQ(CountPoints(c, BoxRequest(id, {-1, -1, -1}, {9, 6, 4})), all);
  const uint64_t half = CountPoints(c, BoxRequest(id, {-1, -1, -1}, {4, 6, 4}));
  EXPECT_GT(half, 0u);
  EXPECT_LT(half, all);

  // The CLI writes a PLY whose header agrees with the reply.
  const fs::path ply = tmp_.path() / "half.ply";
  std::string out;
  ASSERT_EQ(test::RunCommand(std::string(HAZMAP_CLI_PATH) + " --server " + server_->address() +
                                 " query points --session " + id + " --box -1 -1 -1 4 6 4 --out " +
                                 ply.string() + " --json",
                             &out),
            0)
      << out;
  const auto reply = nlohmann::json::parse(out);
  EXPECT_EQ(reply["points"].get<uint64_t>(), half);
  EXPECT_EQ(reply["total_points"].get<uint64_t>(), half);
  const std::string bytes = test::ReadFile(ply);
  EXPECT_NE(bytes.find("element vertex " + std::to_string(half) + "\n"), std::string::npos);
  EXPECT_NE(bytes.find("property float intensity"), std::string::npos);
  EXPECT_NE(bytes.find("property float nx"), std::string::npos) << "the map has normals";
  const size_t header = bytes.find("end_header\n") + 11;
  EXPECT_EQ(bytes.size() - header, half * 28) << "x y z intensity nx ny nz, 4 bytes each";
}

TEST_F(ServerTest, RealBalmRecordingEndToEnd) {
  const fs::path balm = fs::path(HAZMAP_DATA_DIR) / "balm_realworld";
  if (!fs::exists(balm / "alidarPose.csv")) GTEST_SKIP() << "no " << balm;
  const fs::path session = tmp_.path() / "balm";
  ASSERT_TRUE(ingest::ImportBalm(balm, session).ok());
  auto c = MakeClient();
  const std::string id = UploadAndProcess(c, session);
  auto s = c.GetSession(id);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->frame_count(), 12u);
  // 12 frames of 73k-105k points overlap: de-duplication at 2 cm must merge many.
  EXPECT_GT(s->map().point_count(), 300000u);
  EXPECT_LT(s->map().point_count(), 1029996u);
  // A 10 m box around the walk (the poses stay within ~9 m of the origin).
  const uint64_t n = CountPoints(c, BoxRequest(id, {-5, -5, -2}, {5, 5, 3}));
  EXPECT_GT(n, 10000u);
  EXPECT_LT(n, 200000u);
  // The CLI's PLY agrees with the reply.
  const fs::path ply = tmp_.path() / "balm.ply";
  std::string out;
  ASSERT_EQ(test::RunCommand(std::string(HAZMAP_CLI_PATH) + " --server " + server_->address() +
                                 " --json query points --session " + id +
                                 " --box -5 -5 -2 5 5 3 --out " + ply.string(),
                             &out),
            0)
      << out;
  EXPECT_EQ(nlohmann::json::parse(out)["points"].get<uint64_t>(), n);
  const std::string bytes = test::ReadFile(ply);
  EXPECT_NE(bytes.find("element vertex " + std::to_string(n) + "\n"), std::string::npos);
  EXPECT_EQ(bytes.size() - (bytes.find("end_header\n") + 11), n * 28) << "x y z intensity nx ny nz";
  // More than the server's --max-result-points 200000 in the whole map.
  Status st;
  CountPoints(c, BoxRequest(id, {-1e3, -1e3, -1e3}, {1e3, 1e3, 1e3}), &st);
  EXPECT_EQ(st.code(), StatusCode::kResourceExhausted) << st.ToString();
  bool truncated = false;
  EXPECT_EQ(
      CountPoints(c, BoxRequest(id, {-1e3, -1e3, -1e3}, {1e3, 1e3, 1e3}, 5000), &st, &truncated),
      5000u);
  EXPECT_TRUE(st.ok());
  EXPECT_TRUE(truncated);
}

// Every real recording under HAZMAP_DATA_DIR converts to a session and goes
// through hazmapd: upload, commit, processing, a stored map.
TEST_F(ServerTest, EveryRealRecordingConvertsAndIngests) {
  const fs::path data(HAZMAP_DATA_DIR);
  if (!fs::exists(data / "gicp_pair")) GTEST_SKIP() << "no " << data;
  struct Case {
    std::string name;
    Status imported;
    uint32_t frames;
    bool has_points;
  };
  std::vector<Case> cases;
  auto out = [&](const std::string& name) { return tmp_.path() / ("import-" + name); };
  cases.push_back({"gicp", ingest::ImportGicpPair(data / "gicp_pair", out("gicp")), 2, true});
  cases.push_back({"office",
                   ingest::ImportPcdFrames({data / "pcl_kinect/office1.pcd"}, out("office"), {}), 1,
                   true});
  std::vector<fs::path> grabber;
  for (const auto& e : fs::directory_iterator(data / "pcl_kinect"))
    if (e.path().filename().string().rfind("frame_", 0) == 0 && e.path().extension() == ".pcd")
      grabber.push_back(e.path());
  std::sort(grabber.begin(), grabber.end());
  ingest::PcdFramesOptions kinect;  // the grabber sequence's own intrinsics (its .xml)
  kinect.cx = 320;
  kinect.cy = 240;
  cases.push_back({"grabber", ingest::ImportPcdFrames(grabber, out("grabber"), kinect), 3, true});
  cases.push_back({"fountain",
                   ingest::ImportRgbdSequence(data / "fountain_rgbd", out("fountain"), {}), 33,
                   true});
  int flights = 0;
  for (const char* run : {"A", "A_invers", "B", "B_invers"})
    for (const auto& e : fs::directory_iterator(data / "dronepilot_gas" / run)) {
      const std::string name = "gas-" + e.path().stem().string();
      Case k{name, ingest::ImportDronePilotGas(e.path(), out(name)), 0, false};
      Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(out(name));
      if (info.ok()) k.frames = uint32_t(info->frame_paths.size());
      cases.push_back(k);
      ++flights;
    }
  EXPECT_EQ(flights, 15);
  auto c = MakeClient();
  for (const Case& k : cases) {
    SCOPED_TRACE(k.name);
    ASSERT_TRUE(k.imported.ok()) << k.imported.ToString();
    const std::string id = UploadAndProcess(c, out(k.name));
    auto s = c.GetSession(id);
    ASSERT_TRUE(s.ok());
    EXPECT_EQ(s->state(), "ready");
    EXPECT_EQ(s->frame_count(), k.frames);
    EXPECT_GT(k.frames, 0u);
    EXPECT_TRUE(s->map().available());
    if (k.name == "fountain") {
      // Its frames are the RGB-D camera's own: the images fall back to the
      // camera depth test and still colour the map.
      const auto& stages = s->map().stages();
      EXPECT_NE(std::find(stages.begin(), stages.end(), "fusion"), stages.end());
      const auto& attrs = s->map().attributes();
      EXPECT_NE(std::find(attrs.begin(), attrs.end(), "rgb"), attrs.end());
    }
    if (k.has_points) {
      EXPECT_GT(s->map().point_count(), 1000u);
    } else {
      EXPECT_EQ(s->map().point_count(), 0u) << "a gas-only flight has no geometry";
    }
  }
}

// `hazmap eval --server --session` scores the stored map exactly as `--map`
// scores the same pipeline run offline.
TEST_F(ServerTest, EvalOfAStoredSessionMatchesTheOfflineMap) {
  const fs::path sim = tmp_.path() / "sim";
  const std::string cli = HAZMAP_CLI_PATH;
  ASSERT_NO_FATAL_FAILURE(SimulateTiny(sim, 30, 4));
  ASSERT_NO_FATAL_FAILURE(ProcessOffline(sim, tmp_.path() / "map"));
  auto c = MakeClient();
  const std::string id = UploadAndProcess(c, sim);
  std::string offline, online;
  ASSERT_EQ(test::RunCommand(cli + " --json eval --truth " + sim.string() + " --map " +
                                 (tmp_.path() / "map").string(),
                             &offline),
            0)
      << offline;
  ASSERT_EQ(test::RunCommand(cli + " --json eval --truth " + sim.string() + " --server " +
                                 server_->address() + " --session " + id,
                             &online),
            0)
      << online;
  const auto a = nlohmann::json::parse(offline), b = nlohmann::json::parse(online);
  // The server keeps the final (denoised) points only; their scores agree.
  EXPECT_EQ(a["denoised"]["points"], b["denoised"]["points"]) << "the whole map came over";
  EXPECT_NEAR(a["denoised"]["surface_rms_m"].get<double>(),
              b["denoised"]["surface_rms_m"].get<double>(), 1e-9);
  EXPECT_NEAR(a["completeness"].get<double>(), b["completeness"].get<double>(), 1e-12);
  EXPECT_EQ(a["trajectory"]["ate_input_m"], b["trajectory"]["ate_input_m"]);
  EXPECT_TRUE(b["raw"]["surface_rms_m"].is_null()) << "not served: the points before denoising";
  // The fused layers come over with the points (their normals, colours, labels).
  ASSERT_TRUE(a["labels"]["miou_fused"].is_number()) << offline;
  EXPECT_EQ(a["labels"]["fused_points_scored"], b["labels"]["fused_points_scored"]);
  EXPECT_NEAR(a["labels"]["miou_fused"].get<double>(), b["labels"]["miou_fused"].get<double>(),
              1e-12);
  EXPECT_NEAR(a["colour"]["mean_abs_error_8bit"].get<double>(),
              b["colour"]["mean_abs_error_8bit"].get<double>(), 1e-9);
}

// GasHotspots and SampleGas serve the gas layer the pipeline writes, and the
// hotspots found again at another threshold; clear errors otherwise.
TEST_F(ServerTest, GasHotspotsAndSamplesServeTheStoredGasLayer) {
  const fs::path sim = tmp_.path() / "gas", map = tmp_.path() / "gas_map";
  std::string out;
  const std::string cli = HAZMAP_CLI_PATH;
  ASSERT_NO_FATAL_FAILURE(SimulateTiny(sim, 200, 2, "--no-camera"));
  ASSERT_NO_FATAL_FAILURE(ProcessOffline(sim, map));
  Result<std::optional<pipeline::GasLayer>> offline = pipeline::ReadGasLayer(map);
  ASSERT_TRUE(offline.ok() && offline->has_value()) << offline.status().ToString();
  const pipeline::SpeciesLayer* h2 = (*offline)->Find("H2");
  ASSERT_NE(h2, nullptr);
  ASSERT_EQ(h2->hotspots.size(), 1u) << "seed 2 walks past an H2 source";
  ASSERT_TRUE((*offline)->Find("CH4")->hotspots.empty());

  auto c = MakeClient();
  const std::string id = UploadAndProcess(c, sim);
  pb::GasHotspotsRequest req;
  req.set_session_id(id);
  Result<pb::GasHotspotsResponse> all = c.GasHotspots(req);
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  ASSERT_EQ(all->species_size(), 2);
  EXPECT_EQ(all->species(0).name(), "CH4_ppm");
  EXPECT_EQ(all->species(1).t90_s(), 15.0);
  ASSERT_EQ(all->hotspots_size(), 1) << "from the catalog, as processing found them";
  const pb::GasHotspot& h = all->hotspots(0);
  const gas::GasHotspot& want = h2->hotspots[0];
  EXPECT_EQ(h.species(), "H2_ppm");
  EXPECT_NEAR(h.source_m().x(), want.source_m.x(), 1e-9);
  EXPECT_NEAR(h.source_m().y(), want.source_m.y(), 1e-9);
  EXPECT_NEAR(h.peak_value(), want.peak_value, 1e-6);
  EXPECT_NEAR(h.volume_m3(), want.volume_m3, 1e-9);
  ASSERT_EQ(size_t(h.readings_size()), want.readings.size());
  for (const pb::GasReading& r : h.readings()) EXPECT_GT(r.value(), h.threshold());
  EXPECT_LE(h.bounds().min_m().x(), h.peak_cell_m().x());

  req.set_species("H2");
  req.set_threshold(1e6);
  Result<pb::GasHotspotsResponse> none = c.GasHotspots(req);
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(none->species_size(), 1);
  EXPECT_EQ(none->hotspots_size(), 0) << "nothing reaches a million ppm";
  req.set_threshold(0.5 * h.peak_value());
  Result<pb::GasHotspotsResponse> half = c.GasHotspots(req);
  ASSERT_TRUE(half.ok());
  ASSERT_EQ(half->hotspots_size(), 1);
  EXPECT_LT(half->hotspots(0).volume_m3(), h.volume_m3()) << "a higher threshold, a smaller region";

  pb::SampleGasRequest sample;
  sample.set_session_id(id);
  *sample.add_points_m() = h.peak_cell_m();
  sample.add_points_m()->set_x(1000);
  Result<pb::SampleGasResponse> at = c.SampleGas(sample);
  ASSERT_TRUE(at.ok()) << at.status().ToString();
  ASSERT_EQ(at->samples_size(), 2);
  const pb::GasSamples& s = at->samples(1);
  EXPECT_EQ(s.species(), "H2_ppm");
  EXPECT_NEAR(s.mean(0), h.peak_value(), 0.02 * h.peak_value()) << "trilinear at a cell centre";
  EXPECT_GT(s.confidence(0), 0.9f);
  EXPECT_EQ(s.confidence(1), 0.f) << "far from the walk nothing is known";
  EXPECT_NEAR(s.mean(1), all->species(1).background(), 1e-4);

  req.set_species("H2S");
  Result<pb::GasHotspotsResponse> unknown = c.GasHotspots(req);
  ASSERT_FALSE(unknown.ok());
  EXPECT_EQ(unknown.status().code(), StatusCode::kNotFound);
  EXPECT_NE(unknown.status().message().find("CH4_ppm, H2_ppm"), std::string::npos);
  req.set_species("");
  req.set_threshold(std::nan(""));
  EXPECT_EQ(c.GasHotspots(req).status().code(), StatusCode::kInvalidArgument);

  ASSERT_EQ(
      test::RunCommand(
          cli + " --json --server " + server_->address() + " query gas --session " + id, &out),
      0)
      << out;
  EXPECT_EQ(nlohmann::json::parse(out)["hotspots"].size(), 1u);
  ASSERT_EQ(test::RunCommand(cli + " --server " + server_->address() + " query gas --session " +
                                 id + " --species H2 --at 1,2,x 2>&1",
                             &out),
            1);
  EXPECT_NE(out.find("expected x,y,z"), std::string::npos) << out;

  // A session without gas.csv has no gas layer to query.
  const fs::path plain = tmp_.path() / "plain";
  ASSERT_EQ(test::RunCommand(cli + " sample --out " + plain.string(), &out), 0) << out;
  const std::string plain_id = UploadAndProcess(c, plain);
  req.set_session_id(plain_id);
  req.clear_threshold();
  Result<pb::GasHotspotsResponse> no_layer = c.GasHotspots(req);
  EXPECT_EQ(no_layer.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(no_layer.status().message().find("gas.csv"), std::string::npos);
}

// The fused label layer through gRPC: region counts agree with the stored
// points' labels voxel by voxel, whole-map counts with the class summary, and
// evidence names images whose masks saw the instance's class.
TEST_F(ServerTest, LabelQueriesAgreeWithTheFusedPointsAndShowEvidence) {
  const fs::path sim = tmp_.path() / "cam";
  std::string out;
  const std::string cli = HAZMAP_CLI_PATH;
  ASSERT_NO_FATAL_FAILURE(SimulateTiny(sim, 200, 2));
  auto c = MakeClient();
  const std::string id = UploadAndProcess(c, sim);

  pb::ClassSummaryRequest sreq;
  sreq.set_session_id(id);
  sreq.set_instances(true);
  Result<pb::ClassSummaryResponse> summary = c.ClassSummary(sreq);
  ASSERT_TRUE(summary.ok()) << summary.status().ToString();
  EXPECT_DOUBLE_EQ(summary->voxel_m(), 0.05);
  ASSERT_GE(summary->classes_size(), 5);
  EXPECT_GE(summary->known_size(), summary->classes_size()) << "classes.json lists them all";
  ASSERT_GE(summary->instances_size(), 10);
  const pb::LabelInstance* largest = &summary->instances(0);
  for (const pb::LabelInstance& i : summary->instances())
    if (i.voxels() > largest->voxels()) largest = &i;

  // The whole map: node aggregation gives the summary's totals.
  pb::LabelsInRegionRequest lreq;
  lreq.set_session_id(id);
  pb::AxisAlignedBox* everything = lreq.mutable_region()->mutable_aabb();
  everything->mutable_min_m()->set_x(-1e4), everything->mutable_min_m()->set_y(-1e4);
  everything->mutable_min_m()->set_z(-1e4);
  everything->mutable_max_m()->set_x(1e4), everything->mutable_max_m()->set_y(1e4);
  everything->mutable_max_m()->set_z(1e4);
  lreq.set_instances(true);
  Result<pb::LabelsInRegionResponse> all = c.LabelsInRegion(lreq);
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  ASSERT_EQ(all->classes_size(), summary->classes_size());
  uint64_t labelled = 0, in_instances = 0;
  for (int k = 0; k < all->classes_size(); ++k) {
    EXPECT_EQ(all->classes(k).voxels(), summary->classes(k).voxels());
    EXPECT_EQ(all->classes(k).points(), summary->classes(k).points());
    labelled += all->classes(k).voxels();
  }
  for (const pb::LabelInstance& i : all->instances()) in_instances += i.voxels_in_region();
  EXPECT_EQ(in_instances + all->unassigned_voxels(), labelled);
  EXPECT_EQ(all->instances_size(), summary->instances_size());

  // A box on the 5 cm lattice around the largest instance's centroid: the
  // stored points' labels, voxelised by brute force, give the same counts.
  auto snap = [](double v) { return std::round(v / 0.05) * 0.05; };
  const pb::Vec3& at = largest->centroid_m();
  pb::LabelsInRegionRequest box = lreq;
  box.set_instances(false);
  pb::AxisAlignedBox* b = box.mutable_region()->mutable_aabb();
  b->mutable_min_m()->set_x(snap(at.x() - 0.8)), b->mutable_min_m()->set_y(snap(at.y() - 0.8));
  b->mutable_min_m()->set_z(snap(at.z() - 0.8));
  b->mutable_max_m()->set_x(snap(at.x() + 0.8)), b->mutable_max_m()->set_y(snap(at.y() + 0.8));
  b->mutable_max_m()->set_z(snap(at.z() + 0.8));
  Result<pb::LabelsInRegionResponse> here = c.LabelsInRegion(box);
  ASSERT_TRUE(here.ok()) << here.status().ToString();
  pb::PointsInRegionRequest preq;
  preq.set_session_id(id);
  *preq.mutable_region() = box.region();
  std::map<uint64_t, std::map<uint32_t, std::pair<int, double>>> voxels;  // label: count, conf
  Status st = c.PointsInRegion(preq, [&](const pb::PointChunk& chunk) {
    for (int i = 0; i < chunk.label_size(); ++i) {
      if (chunk.label(i) == 0) continue;
      const uint64_t key = VoxelKeyOf(
          Eigen::Vector3d(chunk.xyz_m(3 * i), chunk.xyz_m(3 * i + 1), chunk.xyz_m(3 * i + 2)),
          0.05);
      auto& [n, conf] = voxels[key][chunk.label(i)];
      ++n;
      conf += chunk.label_confidence(i);
    }
  });
  ASSERT_TRUE(st.ok()) << st.ToString();
  std::map<uint32_t, uint64_t> want;
  for (const auto& [key, labels] : voxels) {
    uint32_t best = 0;
    std::pair<int, double> top{-1, 0};
    for (const auto& [l, v] : labels)
      if (v.first > top.first || (v.first == top.first && v.second > top.second)) best = l, top = v;
    ++want[best];
  }
  ASSERT_FALSE(want.empty());
  ASSERT_EQ(size_t(here->classes_size()), want.size());
  for (const pb::ClassCount& k : here->classes())
    EXPECT_EQ(k.voxels(), want[k.label()]) << k.name();

  // Evidence of the largest instance: images whose masks mostly say its class.
  pb::EvidenceRequest ereq;
  ereq.set_session_id(id);
  ereq.set_instance(largest->id());
  Result<pb::EvidenceResponse> ev = c.Evidence(ereq);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  ASSERT_GE(ev->images_size(), 2);
  EXPECT_LE(ev->images_size(), 8);
  int agree = 0;
  for (const pb::ImageEvidence& e : ev->images()) {
    EXPECT_LE(e.u_min(), e.u_max());
    EXPECT_TRUE(fs::exists(sim / e.path())) << e.path();
    agree += e.mask_label() == largest->label();
  }
  EXPECT_GT(agree, ev->images_size() / 2) << "the masks that saw it mostly say " << largest->name();
  // A point on the instance: the same images are among its evidence.
  pb::LabelsInRegionRequest one = box;
  one.add_classes(largest->name());
  one.set_max_voxels(1);
  Result<pb::LabelsInRegionResponse> v = c.LabelsInRegion(one);
  ASSERT_TRUE(v.ok() && v->voxels_size() == 1);
  pb::EvidenceRequest preq2;
  preq2.set_session_id(id);
  *preq2.mutable_point_m() = v->voxels(0).center_m();
  Result<pb::EvidenceResponse> pev = c.Evidence(preq2);
  ASSERT_TRUE(pev.ok()) << pev.status().ToString();
  EXPECT_GE(pev->target_voxels(), 1u);
  EXPECT_GE(pev->images_size(), 1) << test::ReadFile(server_->log_path());

  // Errors that say what is wrong.
  one.clear_classes();
  one.add_classes("unobtainium");
  Result<pb::LabelsInRegionResponse> unknown = c.LabelsInRegion(one);
  EXPECT_EQ(unknown.status().code(), StatusCode::kNotFound);
  EXPECT_NE(unknown.status().message().find("pipe"), std::string::npos)
      << unknown.status().message();
  ereq.set_instance(100000);
  EXPECT_EQ(c.Evidence(ereq).status().code(), StatusCode::kNotFound);
  ereq.clear_instance();
  EXPECT_EQ(c.Evidence(ereq).status().code(), StatusCode::kInvalidArgument);
  lreq.set_max_voxels(uint64_t(1) << 40);
  EXPECT_EQ(c.LabelsInRegion(lreq).status().code(), StatusCode::kResourceExhausted);

  ASSERT_EQ(
      test::RunCommand(
          cli + " --json --server " + server_->address() + " query classes --session " + id, &out),
      0)
      << out;
  EXPECT_EQ(int(nlohmann::json::parse(out)["classes"].size()), summary->classes_size());
  ASSERT_EQ(
      test::RunCommand(cli + " --server " + server_->address() + " query evidence --session " + id +
                           " --instance " + std::to_string(largest->id()),
                       &out),
      0)
      << out;
  EXPECT_NE(out.find("mask says " + largest->name()), std::string::npos) << out;

  // Pictures and a coloured PLY of the stored map.
  const fs::path map_dir = data_ / "sessions" / id / "map";
  const fs::path png = tmp_.path() / "labels.png", ply = tmp_.path() / "labels.ply";
  ASSERT_EQ(test::RunCommand(cli + " --json render " + map_dir.string() + " --out " + png.string() +
                                 " --layer labels --slab 0.3 2.2",
                             &out),
            0)
      << out;
  const nlohmann::json rendered = nlohmann::json::parse(out);
  EXPECT_GE(rendered["classes"].get<int>(), 3) << "the legend names the classes drawn";
  EXPECT_GT(rendered["voxels"].get<uint64_t>(), 1000u);
  EXPECT_GT(fs::file_size(png), 10'000u);
  ASSERT_EQ(test::RunCommand(cli + " --json export " + map_dir.string() + " --out " + ply.string() +
                                 " --by confidence",
                             &out),
            0)
      << out;
  const std::string header = test::ReadFile(ply).substr(0, 400);
  EXPECT_NE(header.find("element vertex " +
                        std::to_string(nlohmann::json::parse(out)["points"].get<uint64_t>())),
            std::string::npos);
  EXPECT_NE(header.find("property uchar red"), std::string::npos);
  EXPECT_NE(header.find("property ushort label"), std::string::npos);
}

// VisiblePoints through gRPC gives exactly what the pipeline computes offline
// for the same session and map, streamed in bounded chunks, with clear errors.
// Planning on a simulated deck, judged by the simulator's scene: openings at
// true doors and manholes, a path clear of structure, a trajectory's breach
// at the true time, a cut that meets a hazard class stopped, the cutting-plan
// client's report, and errors.
TEST_F(ServerTest, PlanningFindsOpeningsPlansPathsAndChecksTrajectoriesAndCuts) {
  const fs::path sim = tmp_.path() / "plan";
  std::string out;
  const std::string cli = HAZMAP_CLI_PATH;
  ASSERT_NO_FATAL_FAILURE(SimulateTiny(sim, 400, 3));
  Result<sim::Truth> truth = sim::LoadTruth(sim);
  ASSERT_TRUE(truth.ok()) << truth.status().ToString();
  auto c = MakeClient();
  const std::string id = UploadAndProcess(c, sim);

  pb::CompartmentsRequest creq;
  creq.set_session_id(id);
  creq.mutable_deck()->set_floor_z_m(0.0);
  Result<pb::CompartmentsResponse> rooms = c.Compartments(creq);
  ASSERT_TRUE(rooms.ok()) << rooms.status().ToString();
  ASSERT_GE(rooms->compartments_size(), 2);
  ASSERT_GE(rooms->openings_size(), 1);
  for (const pb::Opening& o : rooms->openings()) {
    double nearest = INFINITY;
    for (const sim::Opening& t : truth->scene.openings)
      if (t.kind != "stair")
        nearest = std::min(
            nearest, std::hypot(t.center_m.x() - o.xy_m().x(), t.center_m.y() - o.xy_m().y()));
    EXPECT_LE(nearest, 0.6) << "opening " << o.id() << " at " << o.xy_m().x() << ", "
                            << o.xy_m().y();
    EXPECT_GT(o.width_m(), 0.4);
    EXPECT_LT(o.width_m(), 1.1);
  }
  {  // stored in the catalog
    auto catalog = storage::Catalog::Open((data_ / "catalog.sqlite").string());
    ASSERT_TRUE(catalog.ok());
    Result<std::vector<storage::DeckRecord>> decks = (*catalog)->ListDecks(id);
    ASSERT_TRUE(decks.ok());
    ASSERT_EQ(decks->size(), 1u);
    EXPECT_EQ(int((*decks)[0].deck.openings.size()), rooms->openings_size());
  }

  // A path through the first opening, between the rooms it joins.
  const pb::Opening& door = rooms->openings(0);
  pb::PlanPathRequest preq;
  preq.set_session_id(id);
  preq.mutable_deck()->set_floor_z_m(0.0);
  *preq.mutable_start_m() = rooms->compartments(int(door.from()) - 1).centroid_m();
  *preq.mutable_goal_m() = rooms->compartments(int(door.to()) - 1).centroid_m();
  preq.set_clearance_m(0.2);
  Result<pb::PlanPathResponse> path = c.PlanPath(preq);
  if (!path.ok()) {
    // A centroid can sit on an obstacle; the opening's own sides then.
    ASSERT_EQ(path.status().code(), StatusCode::kNotFound) << path.status().ToString();
  } else {
    EXPECT_GE(path->min_clearance_m(), 0.2);
    ASSERT_GE(path->waypoints_m_size(), 2);
    for (int k = 1; k < path->waypoints_m_size(); ++k) {
      const pb::Vec2 &a = path->waypoints_m(k - 1), &b = path->waypoints_m(k);
      for (double t = 0; t <= 1; t += 0.02) {
        const Eigen::Vector3d p(a.x() + t * (b.x() - a.x()), a.y() + t * (b.y() - a.y()), 0.9);
        const std::optional<sim::Scene::Nearest> near = truth->scene.NearestSurface(p, 2.0);
        // In the slice, the floor is 0.9 m below and does not count.
        if (near && near->distance_m < 0.85) {
          EXPECT_GE(near->distance_m, 0.2) << p.transpose();
        }
      }
    }
  }
  pb::PlanPathRequest off = preq;
  off.mutable_start_m()->set_x(-50);
  Result<pb::PlanPathResponse> bad = c.PlanPath(off);
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("start"), std::string::npos);
  pb::CompartmentsRequest nowhere = creq;
  nowhere.mutable_deck()->set_floor_z_m(40);
  EXPECT_NE(c.Compartments(nowhere).status().message().find("floor height"), std::string::npos);
  // A floor that is not a number: refused before the map is read (it once
  // ended hazmapd there), as is a cell so fine the grid would not fit.
  nowhere.mutable_deck()->set_floor_z_m(NAN);
  EXPECT_NE(c.Compartments(nowhere).status().message().find("floor_z_m must be a finite"),
            std::string::npos);
  nowhere = creq;
  nowhere.mutable_deck()->set_cell_m(1e-300);
  EXPECT_EQ(c.Compartments(nowhere).status().code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(*c.Health());

  // A sphere driven at 0.5 m/s from a room's centre along +x: it breaches
  // where the scene says, within a sample and the map's error.
  const pb::Vec2 from = rooms->compartments(0).centroid_m();
  pb::CheckTrajectoryRequest treq;
  treq.set_session_id(id);
  treq.mutable_envelope()->set_shape(pb::Envelope::SPHERE);
  treq.mutable_envelope()->set_radius_m(0.25);
  treq.set_safe_distance_m(0.4);
  treq.set_horizon_s(2.0);
  std::optional<double> true_breach;
  for (int i = 0; i < 200; ++i) {
    pb::TimedPose* s = treq.add_samples();
    s->set_t_s(0.1 * i);
    s->mutable_position_m()->set_x(from.x() + 0.05 * i);
    s->mutable_position_m()->set_y(from.y());
    s->mutable_position_m()->set_z(1.0);
    const std::optional<sim::Scene::Nearest> near =
        truth->scene.NearestSurface({from.x() + 0.05 * i, from.y(), 1.0}, 5.0);
    if (!true_breach && near && near->distance_m - 0.25 < 0.4) true_breach = 0.1 * i;
  }
  Result<pb::CheckTrajectoryResponse> check = c.CheckTrajectory(treq);
  ASSERT_TRUE(check.ok()) << check.status().ToString();
  ASSERT_TRUE(true_breach.has_value()) << "the line leaves the room";
  ASSERT_FALSE(check->clear());
  ASSERT_GE(check->warnings_size(), 1);
  EXPECT_NEAR(check->warnings(0).breach_s(), *true_breach, 0.25);
  EXPECT_GE(check->warnings(0).lead_s(), std::min(2.0, *true_breach) - 1e-9);
  // The same motion as a frame chain: a fixed base and a moving link.
  pb::CheckTrajectoryRequest chain = treq;
  chain.clear_samples();
  pb::FrameLink* base = chain.add_chain();
  base->set_name("base");
  base->add_motion()->mutable_position_m()->set_x(from.x());
  pb::FrameLink* arm = chain.add_chain();
  arm->set_name("carriage");
  for (int i : {0, 199}) {
    pb::TimedPose* m = arm->add_motion();
    m->set_t_s(0.1 * i);
    m->mutable_position_m()->set_x(0.05 * i);
    m->mutable_position_m()->set_y(from.y());
    m->mutable_position_m()->set_z(1.0);
  }
  for (int i = 0; i < 200; ++i) chain.add_chain_times_s(0.1 * i);
  Result<pb::CheckTrajectoryResponse> chained = c.CheckTrajectory(chain);
  ASSERT_TRUE(chained.ok()) << chained.status().ToString();
  EXPECT_NEAR(chained->min_clearance_m(), check->min_clearance_m(), 1e-6);
  EXPECT_NEAR(chained->warnings(0).breach_s(), check->warnings(0).breach_s(), 1e-6);

  // A cut across the largest instance: its class as the hazard stops it.
  pb::ClassSummaryRequest sreq;
  sreq.set_session_id(id);
  sreq.set_instances(true);
  Result<pb::ClassSummaryResponse> summary = c.ClassSummary(sreq);
  ASSERT_TRUE(summary.ok());
  const pb::LabelInstance* largest = &summary->instances(0);
  for (const pb::LabelInstance& i : summary->instances())
    if (i.voxels() > largest->voxels()) largest = &i;
  pb::CheckCutRequest cut;
  cut.set_session_id(id);
  for (double dx : {-0.3, 0.3}) {
    pb::Vec3* p = cut.add_polyline_m();
    *p = largest->centroid_m();
    p->set_x(p->x() + dx);
  }
  cut.add_hazard_classes(largest->name());
  Result<pb::CheckCutResponse> verdict = c.CheckCut(cut);
  ASSERT_TRUE(verdict.ok()) << verdict.status().ToString();
  EXPECT_FALSE(verdict->go());
  ASSERT_GE(verdict->reasons_size(), 1);
  bool named = false;
  for (const std::string& r : verdict->reasons())
    named = named || r.find(largest->name()) != std::string::npos;
  EXPECT_TRUE(named) << verdict->reasons(0);
  bool listed = false;
  for (const pb::LabelInstance& i : verdict->instances())
    listed = listed || i.id() == largest->id();
  EXPECT_TRUE(listed) << "the instance cut through is reported";
  EXPECT_GT(verdict->samples(), 10u);
  pb::CheckCutRequest unknown = cut;
  unknown.set_hazard_classes(0, "unobtainium");
  EXPECT_EQ(c.CheckCut(unknown).status().code(), StatusCode::kNotFound);

  // The cutting-plan client: exit 2 on a no-go, the report names it.
  const fs::path plan = tmp_.path() / "cuts.json";
  {
    std::ofstream f(plan);
    const pb::Vec3& a = cut.polyline_m(0);
    const pb::Vec3& b = cut.polyline_m(1);
    f << "{\"session\": \"" << id << "\", \"cuts\": [{\"name\": \"through " << largest->name()
      << "\", \"polyline_m\": [[" << a.x() << ", " << a.y() << ", " << a.z() << "], [" << b.x()
      << ", " << b.y() << ", " << b.z() << "]], \"hazard_classes\": [\"" << largest->name()
      << "\"]}]}";
  }
  const std::string cutplan = fs::path(HAZMAP_CLI_PATH).parent_path() / "hazmap-cutplan";
  const fs::path report = tmp_.path() / "cuts.md";
  EXPECT_EQ(test::RunCommand(cutplan + " " + plan.string() + " --server " + server_->address() +
                                 " --report " + report.string(),
                             &out),
            2)
      << out;
  EXPECT_NE(out.find("NO-GO"), std::string::npos) << out;
  EXPECT_NE(test::ReadFile(report).find("**NO-GO**"), std::string::npos);
  {
    std::ofstream f(plan);
    f << "{\"session\": \"" << id << "\", \"cuts\": [{\"polyline_m\": [[0, 0, 0]]}]}";
  }
  EXPECT_EQ(test::RunCommand(
                cutplan + " " + plan.string() + " --server " + server_->address() + " 2>&1", &out),
            1);
  EXPECT_NE(out.find("cut 1"), std::string::npos) << out;

  // The CLI and the picture.
  ASSERT_EQ(test::RunCommand(cli + " --json --server " + server_->address() +
                                 " plan compartments --session " + id + " --floor 0",
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("openings"), std::string::npos);
  const fs::path png = tmp_.path() / "deck.png";
  ASSERT_EQ(test::RunCommand(cli + " --json render " + (data_ / "sessions" / id / "map").string() +
                                 " --layer skeleton --floor 0 --out " + png.string(),
                             &out),
            0)
      << out;
  EXPECT_GT(fs::file_size(png), 10000u);
}

// The simulator's sample IHM linked to the scan of its ship, judged by the
// scene: every item placed or told why not, evidence of the right class in
// the right compartment, queries by compartment, deck, frames and material,
// the forgotten hazard reported, listed-but-absent items without evidence,
// bad rows refused by row, hand links kept with who made them, the report.
TEST_F(ServerTest, IhmLinksTheSampleInventoryToTheScanJudgedByTruth) {
  const fs::path sim = tmp_.path() / "ihm";
  std::string out;
  const std::string cli = HAZMAP_CLI_PATH;
  const std::string ship = "sim-tiny-3";
  ASSERT_NO_FATAL_FAILURE(SimulateTiny(sim, 400, 3));
  Result<sim::Truth> truth = sim::LoadTruth(sim);
  ASSERT_TRUE(truth.ok()) << truth.status().ToString();
  const nlohmann::json ihm_truth =
      nlohmann::json::parse(test::ReadFile(sim / "truth" / "ihm.json"));
  auto c = MakeClient();
  const std::string id = UploadAndProcess(c, sim);
  const std::string server = " --server " + server_->address() + " ";
  // Protobuf's JSON writes 64-bit integers as strings.
  auto num = [](const nlohmann::json& v) {
    return v.is_string() ? std::stod(v.get<std::string>()) : v.get<double>();
  };
  auto run = [&](const std::string& args) {
    out.clear();
    return test::RunCommand(cli + server + args + " 2>&1", &out);
  };

  ASSERT_EQ(run("ihm ship " + (sim / "ihm" / "ship.json").string()), 0) << out;
  // The drawings' marks picked in the map (for the simulator the map frame is
  // the world's, up to the walk's drift).
  const nlohmann::json ship_json = nlohmann::json::parse(test::ReadFile(sim / "ihm" / "ship.json"));
  std::string points_csv, two_points;
  for (const auto& m : ship_json["reference_points"]) {
    const double wx = m["ship_m"][0].get<double>() - sim::kAftPerpendicularX_m,
                 wy = m["ship_m"][1].get<double>(),
                 wz = m["ship_m"][2].get<double>() - sim::kDoubleBottom_m;
    char line[256];
    std::snprintf(line, sizeof line, "%s,%.4f,%.4f,%.4f\n", m["name"].get<std::string>().c_str(),
                  wx, wy, wz);
    points_csv += line;
    if (two_points.size() < 2 * 50 && std::count(two_points.begin(), two_points.end(), '\n') < 2)
      two_points += line;
  }
  test::WriteFile(tmp_.path() / "two.csv", two_points);
  EXPECT_EQ(run("ihm register --session " + id + " --points " + (tmp_.path() / "two.csv").string()),
            1);
  EXPECT_NE(out.find("3 or more"), std::string::npos) << out;
  test::WriteFile(tmp_.path() / "marks.csv", points_csv);
  ASSERT_EQ(run("--json ihm register --session " + id + " --points " +
                (tmp_.path() / "marks.csv").string()),
            0)
      << out;
  EXPECT_LT(num(nlohmann::json::parse(out)["rms_m"]), 1e-6) << "marks fit exactly";

  // Bad rows: nothing imported, each named; then the good row alone.
  const fs::path bad = tmp_.path() / "bad.csv";
  test::WriteFile(bad,
                  "Part,No.,Name,Location,Materials,Approximate quantity\n"
                  "I-2,X.01,Gasket,\"Engine room, tank top\",Asbestos,2\n"
                  "I-2,X.02,Cable,\"Engine room, tank top\",Kryptonite,1\n"
                  "I-2,X.03,Panel,\"Engine room, tank top\",PCB,lots\n");
  EXPECT_EQ(run("ihm import " + bad.string() + " --ship " + ship), 1);
  EXPECT_NE(out.find("nothing imported"), std::string::npos) << out;
  EXPECT_NE(out.find("row 3 (Materials)"), std::string::npos) << out;
  EXPECT_NE(out.find("row 4 (Approximate quantity)"), std::string::npos) << out;
  // Saved as Windows-1252 ("ü" one byte): refused by line, as its names could
  // not go out in protobuf strings or JSON.
  const fs::path latin = tmp_.path() / "latin.csv";
  test::WriteFile(latin,
                  "No.,Name,Location,Materials\n"
                  "X.04,Dichtung,\"Maschinenraum, Fr. 8, R\xfc"
                  "ckseite\",Asbestos\n");
  EXPECT_EQ(run("ihm import " + latin.string() + " --ship " + ship), 1);
  EXPECT_NE(out.find("line 2: the IHM file is not UTF-8"), std::string::npos) << out;
  pb::QueryHazardsRequest all;
  all.set_ship(ship);
  all.set_include_unresolved(true);
  ASSERT_EQ(c.QueryHazards(all)->items_size(), 0) << "nothing stored";
  ASSERT_EQ(run("--json ihm import " + (sim / "ihm" / "ihm.csv").string() + " --ship " + ship), 0)
      << out;
  {
    const nlohmann::json j = nlohmann::json::parse(out);
    EXPECT_EQ(size_t(num(j["imported"])), ihm_truth["rows"].size());
    EXPECT_EQ(num(j["unresolved"]), 3);
  }
  ASSERT_EQ(run("--json ihm import " + bad.string() + " --ship " + ship + " --skip-bad-rows"), 0)
      << out;
  EXPECT_EQ(num(nlohmann::json::parse(out)["imported"]), 1);
  EXPECT_EQ(nlohmann::json::parse(out)["errors"].size(), 2u);

  Result<pb::LinkByRulesResponse> linked = c.LinkByRules(ship);
  ASSERT_TRUE(linked.ok()) << linked.status().ToString();
  EXPECT_GT(linked->links_added(), 5u);

  Result<pb::QueryHazardsResponse> full = c.QueryHazards(all);
  ASSERT_TRUE(full.ok()) << full.status().ToString();
  ASSERT_EQ(size_t(full->items_size()), ihm_truth["rows"].size() + 1);
  std::map<std::string, pb::HazardItem> by_number;
  for (const pb::HazardItem& h : full->items()) by_number[h.item().number()] = h;
  const sim::Scene& scene = truth->scene;
  auto compartment = [&](const std::string& name) -> const sim::Compartment* {
    for (const sim::Compartment& k : scene.compartments)
      if (k.name == name) return &k;
    return nullptr;
  };
  auto world = [](const pb::Vec3& p) {
    return Eigen::Vector3d(p.x() - sim::kAftPerpendicularX_m, p.y(), p.z() - sim::kDoubleBottom_m);
  };
  auto vec = [](const nlohmann::json& a) {
    return Eigen::Vector3d(a[0].get<double>(), a[1].get<double>(), a[2].get<double>());
  };
  auto inside = [](const Eigen::Vector3d& p, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi,
                   double margin) {
    return ((p.array() >= lo.array() - margin) && (p.array() <= hi.array() + margin)).all();
  };
  int observed_with_evidence = 0;
  for (const auto& row : ihm_truth["rows"]) {
    const std::string number = row["number"], expect = row["expect"];
    ASSERT_TRUE(by_number.count(number)) << number;
    const pb::HazardItem& h = by_number[number];
    if (expect == "unresolved") {
      EXPECT_FALSE(h.location().resolved()) << number;
      EXPECT_FALSE(h.location().reason().empty()) << number;
      continue;
    }
    EXPECT_TRUE(h.location().resolved()) << number << ": " << h.location().reason();
    const sim::Compartment* k = compartment(row["compartment"]);
    ASSERT_NE(k, nullptr);
    for (const pb::Observation& o : h.evidence()) {
      // In the row's true compartment (walls are 5 cm; fittings sit on them).
      EXPECT_TRUE(inside(world(o.position_ship_m()), k->lo_m, k->hi_m, 0.35))
          << number << " evidence " << o.kind() << " " << o.instance() << " at " << o.where()
          << " is not in " << k->name;
      if (o.kind() == "instance") {
        const ihm::HazardMaterial* m = ihm::MaterialByKey(h.item().material());
        ASSERT_NE(m, nullptr);
        EXPECT_NE(std::find(m->suspect_classes.begin(), m->suspect_classes.end(), o.class_name()),
                  m->suspect_classes.end())
            << number << ": " << o.class_name() << " is no sign of " << m->key;
      }
    }
    if (expect == "observed" && h.evidence_size() > 0) ++observed_with_evidence;
    if (expect == "absent") {
      EXPECT_EQ(h.evidence_size(), 0) << number << " lists a hazard the scene does not have";
    }
    if (expect == "gas") {
      bool hotspot = false;
      for (const pb::Observation& o : h.evidence())
        hotspot |=
            o.kind() == "hotspot" && o.species().rfind(row["species"].get<std::string>(), 0) == 0;
      EXPECT_TRUE(hotspot) << number << ": the gas source's hotspot is its evidence";
    }
  }
  EXPECT_GE(observed_with_evidence, 4);
  // The hazard the IHM forgot is reported; listed hazards that were seen are not.
  const auto& omitted = ihm_truth["omitted"];
  const Eigen::Vector3d om_lo = vec(omitted["lo_world_m"]), om_hi = vec(omitted["hi_world_m"]);
  bool forgotten = false;
  for (const pb::Observation& u : full->unlisted()) {
    if (u.kind() != "instance") continue;
    const Eigen::Vector3d p = world(u.position_ship_m());
    forgotten |= u.class_name() == omitted["class"] && inside(p, om_lo, om_hi, 0.5);
    for (const auto& row : ihm_truth["rows"]) {
      if (row["expect"] != "observed" || row["class"] != u.class_name()) continue;
      const Eigen::Vector3d lo = vec(row["lo_world_m"]), hi = vec(row["hi_world_m"]);
      EXPECT_FALSE(inside(p, lo, hi, 0.1))
          << u.class_name() << " #" << u.instance() << " is listed as " << row["number"];
    }
  }
  EXPECT_TRUE(forgotten) << "the " << omitted["class"] << " in " << omitted["compartment"]
                         << " is not in the IHM and must be reported";

  // Queries, against the rows' true places.
  auto numbers = [&](const pb::QueryHazardsRequest& q) {
    Result<pb::QueryHazardsResponse> r = c.QueryHazards(q);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    std::set<std::string> n;
    if (r.ok())
      for (const pb::HazardItem& h : r->items()) n.insert(h.item().number());
    return n;
  };
  auto row_of = [&](const std::string& number) -> const nlohmann::json* {
    for (const auto& row : ihm_truth["rows"])
      if (row["number"] == number) return &row;
    return nullptr;
  };
  {
    pb::QueryHazardsRequest q;
    q.set_ship(ship);
    q.set_compartment("Engine room");
    q.set_deck("tank top");
    std::set<std::string> want;
    for (const auto& row : ihm_truth["rows"])
      if (row.value("compartment", "") == "deck1 engine room" && row["expect"] != "unresolved")
        want.insert(row["number"]);
    want.insert("X.01");
    EXPECT_EQ(numbers(q), want);
  }
  {
    pb::QueryHazardsRequest q;
    q.set_ship(ship);
    q.set_deck("2nd deck");
    const std::set<std::string> got = numbers(q);
    EXPECT_FALSE(got.empty());
    for (const std::string& n : got) {
      const nlohmann::json* row = row_of(n);
      ASSERT_NE(row, nullptr) << n;
      EXPECT_EQ((*row)["compartment"].get<std::string>().rfind("deck2", 0), 0u) << n;
    }
  }
  {
    pb::QueryHazardsRequest q;
    q.set_ship(ship);
    q.set_deck("tank top");
    q.set_has_frames(true);
    q.set_frame_lo(20);
    q.set_frame_hi(22);
    const std::set<std::string> got = numbers(q);
    for (const auto& row : ihm_truth["rows"]) {
      if (row["expect"] != "observed") continue;
      const bool deck1 = row["compartment"].get<std::string>().rfind("deck1", 0) == 0;
      const bool overlaps =
          row["frames"][0].get<double>() < 22 && row["frames"][1].get<double>() > 20;
      EXPECT_EQ(got.count(row["number"]) > 0, deck1 && overlaps)
          << row["number"] << " " << row["location"];
    }
  }
  {
    pb::QueryHazardsRequest q;
    q.set_ship(ship);
    q.add_materials("asbestos");
    q.set_include_unresolved(true);
    size_t want = 0;
    for (const pb::HazardItem& h : full->items()) want += h.item().material() == "asbestos";
    const std::set<std::string> got = numbers(q);
    EXPECT_EQ(got.size(), want);
    for (const std::string& n : got) EXPECT_EQ(by_number[n].item().material(), "asbestos") << n;
  }

  // By hand: the unplaceable "Corridor" item into the tank top's corridor.
  int64_t corridor = 0;
  for (const pb::ShipCompartment& k : full->ship().compartments())
    if (k.name() == "Corridor" && k.deck() == "tank top") corridor = k.id();
  ASSERT_NE(corridor, 0);
  const pb::HazardItem* penetrations = nullptr;
  for (const pb::HazardItem& h : full->items())
    if (h.item().location() == "Corridor") penetrations = &h;
  ASSERT_NE(penetrations, nullptr);
  ASSERT_EQ(run("ihm link --ship " + ship + " --item " + std::to_string(penetrations->item().id()) +
                " --compartment " + std::to_string(corridor) + " --note \"seen on site\""),
            0)
      << out;
  ASSERT_TRUE(c.LinkByRules(ship).ok());
  // A rule link the expert rejects stays rejected when the rules run again.
  const pb::HazardItem& first = by_number[ihm_truth["rows"][0]["number"]];
  ASSERT_GT(first.links_size(), 0);
  const int64_t rejected = first.links(0).id();
  ASSERT_EQ(run("ihm link --ship " + ship + " --reject " + std::to_string(rejected) +
                " --note \"mineral wool\""),
            0)
      << out;
  Result<pb::LinkByRulesResponse> again = c.LinkByRules(ship);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->links_added(), 0u);
  Result<pb::QueryHazardsResponse> after = c.QueryHazards(all);
  ASSERT_TRUE(after.ok());
  for (const pb::HazardItem& h : after->items()) {
    if (h.item().id() == penetrations->item().id()) {
      EXPECT_TRUE(h.location().resolved());
      EXPECT_EQ(h.location().compartment(), "Corridor");
      bool hand = false;
      for (const pb::IhmLink& l : h.links())
        hand |= l.kind() == "compartment" && l.method() == "hand" && l.linked_by() == "anonymous" &&
                l.note() == "seen on site";
      EXPECT_TRUE(hand) << "who placed it, and why";
    }
    for (const pb::IhmLink& l : h.links())
      if (l.id() == rejected) {
        EXPECT_EQ(l.state(), "rejected");
        EXPECT_EQ(l.note(), "mineral wool");
      }
  }
  EXPECT_EQ(after->items(0).evidence_size() + 1, first.evidence_size());

  // The report, with the deck pictures from the map.
  const fs::path report = tmp_.path() / "report" / "ihm.html";
  ASSERT_EQ(run("--json ihm report --ship " + ship + " --out " + report.string() + " --map-dir " +
                (data_ / "sessions" / id / "map").string()),
            0)
      << out;
  const nlohmann::json rep = nlohmann::json::parse(out);
  EXPECT_EQ(rep["unresolved"].get<int>(), 2);
  EXPECT_GE(rep["unlisted"].get<int>(), 1);
  const std::string html = test::ReadFile(report);
  EXPECT_NE(html.find("Observed hazards missing from the IHM"), std::string::npos);
  EXPECT_NE(html.find("IHM items without supporting observation"), std::string::npos);
  EXPECT_NE(html.find("Engine room (tank top)"), std::string::npos);
  EXPECT_NE(html.find("<img src=\"ihm_tank_top.png\""), std::string::npos);
  EXPECT_GT(fs::file_size(report.parent_path() / "ihm_tank_top.png"), 2000u);
  ASSERT_EQ(run("ihm unresolved --ship " + ship), 0) << out;
  EXPECT_NE(out.find("Various locations"), std::string::npos) << out;
  EXPECT_NE(out.find("Pump room"), std::string::npos) << out;

  // A compartment of the planning segmentation, named.
  pb::CompartmentsRequest creq;
  creq.set_session_id(id);
  creq.mutable_deck()->set_floor_z_m(0.0);
  Result<pb::CompartmentsResponse> rooms = c.Compartments(creq);
  ASSERT_TRUE(rooms.ok()) << rooms.status().ToString();
  ASSERT_GE(rooms->compartments_size(), 1);
  ASSERT_EQ(run("--json ihm name-compartment --session " + id + " --floor 0 --id " +
                std::to_string(rooms->compartments(0).id()) +
                " --name \"Scanned space\" --deck \"tank top\""),
            0)
      << out;
  Result<pb::Ship> named = c.GetShip(ship);
  ASSERT_TRUE(named.ok());
  bool found = false;
  for (const pb::ShipCompartment& k : named->compartments())
    found |= k.name() == "Scanned space" && k.source() == "planning" && k.z_lo_m() == 1.2;
  EXPECT_TRUE(found);

  // A second walk of the same ship, registered by aligning its map to the first's.
  const fs::path sim2 = tmp_.path() / "ihm2";
  ASSERT_NO_FATAL_FAILURE(SimulateTiny(sim2, 150, 3));
  const std::string id2 = UploadAndProcess(c, sim2);
  EXPECT_EQ(run("ihm register --session " + id2 + " --to-session " + id2), 1) << "not to itself";
  ASSERT_EQ(run("--json ihm register --session " + id2 + " --to-session " + id), 0) << out;
  {
    const nlohmann::json j = nlohmann::json::parse(out);
    EXPECT_EQ(j["method"], "map");
    EXPECT_EQ(j["reference_session"], id);
    // Both maps are the world up to drift: the ship frame is 3 m forward, 1.2 m up.
    const auto& t = j["t_ship_map"];
    EXPECT_NEAR(num(t[3]), sim::kAftPerpendicularX_m, 0.05);
    EXPECT_NEAR(num(t[7]), 0.0, 0.05);
    EXPECT_NEAR(num(t[11]), sim::kDoubleBottom_m, 0.05);
    EXPECT_NEAR(num(t[0]), 1.0, 1e-3);
  }

  // Errors name what is wrong.
  pb::QueryHazardsRequest wrong = all;
  wrong.set_deck("poop deck");
  EXPECT_EQ(c.QueryHazards(wrong).status().code(), StatusCode::kNotFound);
  wrong = all;
  wrong.set_ship("no such ship");
  EXPECT_EQ(c.QueryHazards(wrong).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(run("ihm import " + bad.string() + " --ship " + ship + " --format xml"), 1);
}

TEST_F(ServerTest, VisiblePointsStreamsWhatThePoseSaw) {
  const fs::path sim = tmp_.path() / "sim", map = tmp_.path() / "map";
  std::string out;
  const std::string cli = HAZMAP_CLI_PATH;
  ASSERT_NO_FATAL_FAILURE(SimulateTiny(sim, 30, 6));
  ASSERT_NO_FATAL_FAILURE(ProcessOffline(sim, map));
  auto c = MakeClient();
  const std::string id = UploadAndProcess(c, sim);

  // Offline: the same frame, trajectory and map.
  Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(sim);
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  std::vector<storage::FrameRecord> frames;
  for (size_t i = 0; i < info->frame_paths.size(); ++i)
    frames.push_back({uint32_t(i), info->frame_paths[i], info->trajectory[i]});
  Result<pipeline::PoseVolume> pose =
      pipeline::LoadPoseVolume(sim, frames, map, pipeline::PoseSelector{12, std::nullopt}, 0.0);
  ASSERT_TRUE(pose.ok()) << pose.status().ToString();
  EXPECT_TRUE(pose->refined_trajectory);
  auto grid = storage::PointGrid::Open(map / pipeline::kPointsGrid);
  ASSERT_TRUE(grid.ok());
  Result<pipeline::VisibleCounts> offline =
      pipeline::VisitVisiblePoints(**grid, *pose, 4096, {}, [](const PointCloud&) { return true; });
  ASSERT_TRUE(offline.ok());
  ASSERT_GT(offline->visible, 1000u);
  ASSERT_LT(offline->visible, (*grid)->point_count()) << "the pose cannot see everything";

  struct Reply {
    Status status;
    pb::VisiblePointsChunk header;
    std::vector<Eigen::Vector3f> points;
    size_t largest_chunk = 0, intensities = 0;
    uint64_t tested = 0, total = 0;
  };
  auto ask = [&](const pb::VisiblePointsRequest& req, double timeout_s = 60) {
    Reply r;
    r.status = c.VisiblePoints(req, timeout_s, [&](const pb::VisiblePointsChunk& m) {
      if (m.t_world_lidar_size() == 16) r.header = m;
      const auto& xyz = m.points().xyz_m();
      for (int i = 0; i + 2 < xyz.size(); i += 3)
        r.points.emplace_back(xyz[i], xyz[i + 1], xyz[i + 2]);
      r.largest_chunk = std::max<size_t>(r.largest_chunk, xyz.size() / 3);
      r.intensities += m.points().intensity_size();
      if (m.points().last()) r.tested = m.tested_points(), r.total = m.points().total_points();
    });
    return r;
  };
  pb::VisiblePointsRequest req;
  req.set_session_id(id);
  req.set_frame_index(12);
  req.set_chunk_points(5000);
  const Reply r = ask(req);
  ASSERT_TRUE(r.status.ok()) << r.status.ToString();
  EXPECT_EQ(r.header.frame_index(), 12u);
  EXPECT_TRUE(r.header.refined_trajectory());
  EXPECT_EQ(r.points.size(), offline->visible);
  EXPECT_EQ(r.total, offline->visible);
  EXPECT_EQ(r.tested, offline->tested);
  EXPECT_LE(r.largest_chunk, 5000u);
  EXPECT_EQ(r.intensities, r.points.size()) << "all attributes by default";
  std::vector<uint8_t> inside(r.points.size());
  EXPECT_EQ(
      pose->volume.Classify(r.points.data(), r.points.size(), pose->T_world_lidar, inside.data()),
      r.points.size());

  // A camera time between frames: the nearest frame's volume at that time's pose.
  pb::VisiblePointsRequest at = req;
  at.set_stamp_s(frames[12].pose.stamp_s + 0.04);
  const Reply rs = ask(at);
  ASSERT_TRUE(rs.status.ok()) << rs.status.ToString();
  EXPECT_EQ(rs.header.frame_index(), 12u);
  EXPECT_DOUBLE_EQ(rs.header.stamp_s(), frames[12].pose.stamp_s + 0.04);
  const Eigen::Vector3d moved(rs.header.t_world_lidar(3) - r.header.t_world_lidar(3),
                              rs.header.t_world_lidar(7) - r.header.t_world_lidar(7),
                              rs.header.t_world_lidar(11) - r.header.t_world_lidar(11));
  EXPECT_GT(moved.norm(), 1e-4);
  EXPECT_LT(moved.norm(), 0.05) << "40 ms of walking";
  EXPECT_GT(rs.points.size(), offline->visible / 2);

  // A shorter reach keeps only points within it; intensity asked for by name comes along.
  pb::VisiblePointsRequest near = req;
  near.set_max_range_m(2.0);
  near.add_attributes("intensity");
  const Reply rn = ask(near);
  ASSERT_TRUE(rn.status.ok());
  EXPECT_LT(rn.points.size(), r.points.size());
  EXPECT_GT(rn.points.size(), 0u);
  const Eigen::Vector3f eye = pose->T_world_lidar.translation().cast<float>();
  for (const auto& p : rn.points) ASSERT_LE((p - eye).norm(), 2.0f + 1e-3f);
  EXPECT_EQ(rn.intensities, rn.points.size());

  // Errors name what is wrong.
  pb::VisiblePointsRequest bad = req;
  bad.add_attributes("colour");
  Reply e = ask(bad);
  EXPECT_EQ(e.status.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(e.status.message().find("'colour'"), std::string::npos) << e.status.message();
  bad = req;
  bad.set_frame_index(30);
  e = ask(bad);
  EXPECT_EQ(e.status.code(), StatusCode::kOutOfRange);
  EXPECT_NE(e.status.message().find("0..29"), std::string::npos) << e.status.message();
  bad = req;
  bad.clear_frame_index();
  EXPECT_EQ(ask(bad).status.code(), StatusCode::kInvalidArgument);
  bad = req;
  bad.set_session_id("nope");
  EXPECT_EQ(ask(bad).status.code(), StatusCode::kNotFound);
  // A deadline that passes stops the call; the server serves the next one.
  EXPECT_EQ(ask(req, 1e-6).status.code(), StatusCode::kDeadlineExceeded);
  EXPECT_EQ(ask(req).points.size(), offline->visible);

  // The CLI writes the answer as a PLY.
  const fs::path ply = tmp_.path() / "visible.ply";
  ASSERT_EQ(test::RunCommand(cli + " --server " + server_->address() +
                                 " --json query visible --session " + id + " --pose 12 --out " +
                                 ply.string(),
                             &out),
            0)
      << out;
  const auto reply = nlohmann::json::parse(out);
  EXPECT_EQ(reply["points"].get<uint64_t>(), offline->visible);
  EXPECT_EQ(reply["frame_index"].get<int>(), 12);
  EXPECT_NE(test::ReadFile(ply).find("element vertex " + std::to_string(offline->visible) + "\n"),
            std::string::npos);
}

// Sends one raw chunk stream and returns the status.
Status SendChunks(client::Client& c, const std::vector<pb::UploadChunk>& chunks) {
  auto stub = pb::SessionService::NewStub(c.channel());
  grpc::ClientContext ctx;
  pb::UploadStatus reply;
  auto w = stub->UploadFiles(&ctx, &reply);
  for (const auto& ch : chunks) {
    if (!w->Write(ch)) break;
  }
  w->WritesDone();
  return client::FromGrpc(w->Finish());
}

// Gives a sample session's calibration.json a "camera" with these members.
void AddCamera(const fs::path& session_dir, const std::string& members) {
  std::string t = test::ReadFile(session_dir / "calibration.json");
  t.insert(t.rfind('}'), ", \"camera\": {" + members + "}");
  test::WriteFile(session_dir / "calibration.json", t);
}

TEST_F(ServerTest, BadUploadsGetTheirCodesAndChangeNothing) {
  auto c = MakeClient();
  const fs::path good = tmp_.path() / "good";
  test::MakeSampleSession(good, 2);
  const std::string kept = UploadAndProcess(c, good);
  auto stub = pb::SessionService::NewStub(c.channel());

  // A path with '..' is refused at StartUpload.
  {
    grpc::ClientContext ctx;
    pb::StartUploadRequest req;
    auto* f = req.add_files();
    f->set_path("../../etc/passwd");
    f->set_size_bytes(3);
    f->set_sha256(ingest::Sha256Hex("abc"));
    req.add_files()->CopyFrom(*f);
    req.mutable_files(1)->set_path("session.json");
    pb::StartUploadResponse resp;
    auto s = client::FromGrpc(stub->StartUpload(&ctx, req, &resp));
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
    EXPECT_NE(s.message().find("escapes"), std::string::npos) << s.message();
  }
  // Wrong sha256, a chunk past the declared size, a commit of an incomplete upload.
  {
    grpc::ClientContext ctx;
    pb::StartUploadRequest req;
    auto* f = req.add_files();
    f->set_path("session.json");
    f->set_size_bytes(5);
    f->set_sha256(ingest::Sha256Hex("12345"));
    pb::StartUploadResponse resp;
    ASSERT_TRUE(stub->StartUpload(&ctx, req, &resp).ok());
    const std::string uid = resp.upload_id();
    pb::UploadChunk ch;
    ch.set_upload_id(uid);
    ch.set_path("session.json");
    ch.set_offset(0);
    ch.set_data("abcde");
    Status s = SendChunks(c, {ch});
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
    EXPECT_NE(s.message().find("sha256"), std::string::npos) << s.message();
    ch.set_data("1234567");
    s = SendChunks(c, {ch});
    EXPECT_EQ(s.code(), StatusCode::kOutOfRange) << s.ToString();
    ch.set_data("12");
    EXPECT_TRUE(SendChunks(c, {ch}).ok());
    ch.set_offset(0);  // not where the server's copy ends
    EXPECT_EQ(SendChunks(c, {ch}).code(), StatusCode::kFailedPrecondition);
    grpc::ClientContext cctx;
    pb::CommitUploadRequest creq;
    creq.set_upload_id(uid);
    pb::CommitUploadResponse cresp;
    s = client::FromGrpc(stub->CommitUpload(&cctx, creq, &cresp));
    EXPECT_EQ(s.code(), StatusCode::kFailedPrecondition);
    EXPECT_NE(s.message().find("incomplete"), std::string::npos) << s.message();
    // The good bytes are still held: the status says 2 of 5.
    grpc::ClientContext gctx;
    pb::GetUploadStatusRequest greq;
    greq.set_upload_id(uid);
    pb::UploadStatus st;
    ASSERT_TRUE(stub->GetUploadStatus(&gctx, greq, &st).ok());
    EXPECT_EQ(st.received_bytes(), 2u);
  }
  // A request over the message size limit (2 MiB here).
  {
    pb::UploadChunk big;
    big.set_upload_id("whatever");
    big.set_path("session.json");
    big.set_data(std::string(3u << 20, 'x'));
    EXPECT_EQ(SendChunks(c, {big}).code(), StatusCode::kResourceExhausted);
  }
  // Sessions whose content is bad: the commit names the file; nothing is kept.
  struct Case {
    const char* what;
    std::function<void(const fs::path&)> spoil;
    const char* needle;
  };
  const std::vector<Case> cases = {
      {"truncated pcd",
       [](const fs::path& d) {
         const std::string b = test::ReadFile(d / "lidar/000001.pcd");
         test::WriteFile(d / "lidar/000001.pcd", b.substr(0, b.size() / 2));
       },
       "lidar/000001.pcd: truncated body"},
      {"wrong field count",
       [](const fs::path& d) {
         std::string b = test::ReadFile(d / "lidar/000000.pcd");
         b.replace(b.find("COUNT 1 1 1 1"), 13, "COUNT 1 1 1");
         test::WriteFile(d / "lidar/000000.pcd", b);
       },
       "lidar/000000.pcd: field count mismatch"},
      {"NaN pose",
       [](const fs::path& d) {
         std::string t = test::ReadFile(d / "trajectory.txt");
         const size_t line2 = t.find('\n', t.find('\n') + 1) + 1;
         t.replace(t.find(' ', line2) + 1, 1, "nan ");
         test::WriteFile(d / "trajectory.txt", t);
       },
       "trajectory.txt line 3: NaN"},
      {"non-monotonic stamps",
       [](const fs::path& d) {
         test::WriteFile(d / "trajectory.txt", "5 0 0 1 0 0 0 1\n4 1 0 1 0 0 0 1\n");
       },
       "trajectory.txt line 2: stamp"},
      {"a number past a double's range",  // nlohmann throws out_of_range, not parse_error
       [](const fs::path& d) {
         std::string t = test::ReadFile(d / "calibration.json");
         t.replace(t.find("360"), 3, "1e999");
         test::WriteFile(d / "calibration.json", t);
       },
       "calibration.json: invalid JSON"},
      {"a camera's distortion that is not an object",  // once thrown in the processing job
       [](const fs::path& d) {
         AddCamera(d, R"("width": 640, "height": 400, "fx": 300, "fy": 300, "cx": 320, "cy": 200,
                         "distortion": 5)");
       },
       "calibration.json: camera.distortion must be"},
      {"an image of another size than the calibration's camera",  // once found only by the job
       [](const fs::path& d) {
         AddCamera(d, R"("width": 64, "height": 48, "fx": 60, "fy": 60, "cx": 32, "cy": 24)");
         fs::create_directories(d / "camera");
         test::WriteFile(d / "camera/stamps.csv", "index,stamp\n0,1700000000.05\n");
         const std::vector<uint8_t> grey(32 * 24, 100);
         ASSERT_TRUE(ingest::WritePng(d / "camera/000000.png", 32, 24, ingest::PngPixels::kGray8,
                                      grey.data())
                         .ok());
       },
       "camera/000000.png: 32 x 24 pixels, but calibration.json's camera is 64 x 48"},
      {"frames without poses",
       [](const fs::path& d) { test::WriteFile(d / "trajectory.txt", "5 0 0 1 0 0 0 1\n"); },
       "lidar/000001.pcd: frame has no pose"},
  };
  for (const Case& k : cases) {
    const fs::path dir = tmp_.path() / (std::string("bad-") + std::to_string(&k - cases.data()));
    test::MakeSampleSession(dir, 2);
    k.spoil(dir);
    test::ResealSession(dir);
    auto r = c.Upload(dir, {});
    ASSERT_FALSE(r.ok()) << k.what;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << k.what;
    EXPECT_NE(r.status().message().find(k.needle), std::string::npos)
        << k.what << ": " << r.status().message();
  }
  // Nothing was left behind: one session, no upload directories but none open.
  EXPECT_EQ(SessionCount(c), 1u);
  size_t upload_dirs = 0;
  for (auto& e : fs::directory_iterator(data_ / "uploads")) upload_dirs += e.is_directory();
  EXPECT_EQ(upload_dirs, 1u);  // the incomplete sha256 test upload above, still open

  // Query errors.
  Status st;
  CountPoints(c, BoxRequest(kept, {1, 0, 0}, {0, 1, 1}), &st);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  CountPoints(c, BoxRequest(kept, {0, 0, 0}, {1, NAN, 1}), &st);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  CountPoints(c, BoxRequest("no-such-session", {0, 0, 0}, {1, 1, 1}), &st);
  EXPECT_EQ(st.code(), StatusCode::kNotFound);
  EXPECT_EQ(c.GetSession("no-such-session").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(c.GetJob("no-such-job").status().code(), StatusCode::kNotFound);

  // The server is still up and the good session intact.
  EXPECT_TRUE(*c.Health());
  EXPECT_EQ(c.GetSession(kept)->state(), "ready");
  EXPECT_GT(CountPoints(c, BoxRequest(kept, {-1, -1, -1}, {9, 6, 4})), 0u);
}

TEST_F(ServerTest, DroppedUploadResumesAndDeleteRemovesEverything) {
  const fs::path session = tmp_.path() / "sample";
  test::MakeSampleSession(session, 6);
  auto c = MakeClient();
  client::UploadOptions drop;
  drop.chunk_bytes = 64 << 10;
  drop.drop_after_bytes = 1 << 20;
  // A slow link: the server keeps up, so little is in flight when the stream drops.
  drop.on_progress = [](uint64_t, uint64_t, const std::string&) {
    std::this_thread::sleep_for(std::chrono::milliseconds(3));
  };
  auto dropped = c.Upload(session, drop);
  ASSERT_EQ(dropped.status().code(), StatusCode::kAborted) << dropped.status().ToString();
  auto resumed = c.Upload(session, {});
  ASSERT_TRUE(resumed.ok()) << resumed.status().ToString();
  // How much the server wrote before the drop depends on its load; any of it is kept.
  EXPECT_GT(resumed->resumed_from_bytes, 0u);
  EXPECT_LE(resumed->resumed_from_bytes, (1u << 20) + (64u << 10));  // + one chunk in flight
  EXPECT_LT(resumed->resumed_from_bytes, resumed->total_bytes);
  auto job = c.WatchJob(resumed->commit.job_id(), nullptr);
  ASSERT_EQ(job->state(), "succeeded");
  const std::string id = resumed->commit.session_id();
  EXPECT_TRUE(fs::exists(data_ / "sessions" / id / "map" / "points.vdb"));

  // Uploading the same session again after commit starts a new upload.
  ASSERT_TRUE(c.DeleteSession(id).ok());
  EXPECT_EQ(c.GetSession(id).status().code(), StatusCode::kNotFound);
  EXPECT_FALSE(fs::exists(data_ / "sessions" / id));
  EXPECT_EQ(c.DeleteSession(id).code(), StatusCode::kNotFound);
}

TEST_F(ServerTest, RestartKeepsDataAndSigkillRecovers) {
  auto c = MakeClient();
  const fs::path sample = tmp_.path() / "sample";
  test::MakeSampleSession(sample, 3);
  const std::string id = UploadAndProcess(c, sample);
  const uint64_t before = CountPoints(c, BoxRequest(id, {-1, -1, -1}, {9, 6, 4}));

  // Graceful restart.
  EXPECT_EQ(server_->Stop(), 0);
  ASSERT_TRUE(server_->Start());
  auto c2 = MakeClient();
  EXPECT_EQ(CountPoints(c2, BoxRequest(id, {-1, -1, -1}, {9, 6, 4})), before);

  // SIGKILL in the middle of an upload, once the server holds 1 MiB of it: the
  // upload resumes after restart.
  const fs::path big = tmp_.path() / "big";
  test::MakeSampleSession(big, 12);
  std::atomic<bool> killed{false};
  std::atomic<bool> started{false};
  std::string upload_id;
  client::UploadOptions o;
  o.chunk_bytes = 32 << 10;
  o.on_progress = [&](uint64_t, uint64_t, const std::string&) {
    started = true;
    std::this_thread::sleep_for(std::chrono::milliseconds(3));
  };
  std::thread killer([&] {
    auto stub = pb::SessionService::NewStub(c2.channel());
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (!killed && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      if (!started) continue;
      // The newest upload is the only open one.
      for (auto& e : fs::directory_iterator(data_ / "uploads")) upload_id = e.path().filename();
      grpc::ClientContext ctx;
      pb::GetUploadStatusRequest req;
      req.set_upload_id(upload_id);
      pb::UploadStatus st;
      if (stub->GetUploadStatus(&ctx, req, &st).ok() && st.received_bytes() >= (1u << 20)) {
        server_->Kill();
        killed = true;
      }
    }
  });
  auto r = c2.Upload(big, o);
  killer.join();
  ASSERT_FALSE(r.ok());
  ASSERT_TRUE(killed);
  EXPECT_EQ(IntegrityCheck(data_ / "catalog.sqlite"), "ok");
  // The kill may also land after a file's last bytes were written and before
  // they were verified: give one unfinished file all its bytes that way. The
  // resumed upload must verify it, not wait for bytes that will never come.
  bool filled = false;
  for (const auto& e : fs::recursive_directory_iterator(big)) {
    if (filled || !e.is_regular_file()) continue;
    const fs::path held = data_ / "uploads" / upload_id / fs::relative(e.path(), big);
    if (fs::exists(held) && fs::file_size(held) == e.file_size()) continue;
    fs::create_directories(held.parent_path());
    fs::copy_file(e.path(), held, fs::copy_options::overwrite_existing);
    filled = true;
  }
  ASSERT_TRUE(filled);
  ASSERT_TRUE(server_->Start());
  auto c3 = MakeClient();
  auto again = c3.Upload(big, {});
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_GE(again->resumed_from_bytes, 1u << 20);
  EXPECT_EQ(again->upload_id, upload_id);

  // SIGKILL while the job runs: after restart the job is resumed and succeeds.
  bool saw_running = false;
  auto watched = c3.WatchJob(again->commit.job_id(), [&](const pb::Job& j) {
    if (!saw_running && j.state() == "running") {
      saw_running = true;
      server_->Kill();
    }
  });
  ASSERT_TRUE(saw_running);
  EXPECT_EQ(IntegrityCheck(data_ / "catalog.sqlite"), "ok");
  ASSERT_TRUE(server_->Start());
  auto c4 = MakeClient();
  auto done = c4.WatchJob(again->commit.job_id(), nullptr);
  ASSERT_TRUE(done.ok()) << done.status().ToString();
  EXPECT_EQ(done->state(), "succeeded") << done->error();
  EXPECT_EQ(done->attempts(), 2u);
  EXPECT_EQ(c4.GetSession(again->commit.session_id())->state(), "ready");
  // The first session is still intact.
  EXPECT_EQ(CountPoints(c4, BoxRequest(id, {-1, -1, -1}, {9, 6, 4})), before);
  EXPECT_EQ(IntegrityCheck(data_ / "catalog.sqlite"), "ok");
}

TEST_F(ServerTest, CancelRunningJob) {
  const fs::path session = tmp_.path() / "cancel";
  test::MakeSampleSession(session, 24);
  auto c = MakeClient();
  auto r = c.Upload(session, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  bool cancelled = false;
  auto job = c.WatchJob(r->commit.job_id(), [&](const pb::Job& j) {
    if (!cancelled && j.state() == "running") {
      cancelled = c.CancelJob(j.job_id()).ok();
    }
  });
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  ASSERT_TRUE(cancelled);
  EXPECT_EQ(job->state(), "cancelled") << job->message();
  EXPECT_EQ(c.GetSession(r->commit.session_id())->state(), "failed");
  EXPECT_FALSE(c.GetSession(r->commit.session_id())->map().available());
  EXPECT_EQ(c.CancelJob(r->commit.job_id())->state(), "cancelled");  // terminal: unchanged
  EXPECT_EQ(c.CancelJob("no-such-job").status().code(), StatusCode::kNotFound);
}

class TlsServerTest : public ServerTest {
 protected:
  std::vector<std::string> ExtraArgs() override {
    cert_ = tmp_.path() / "cert.pem";
    key_ = tmp_.path() / "key.pem";
    const std::string cmd =
        "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost"
        " -addext subjectAltName=IP:127.0.0.1,DNS:localhost -keyout " +
        key_.string() + " -out " + cert_.string() + " 2>&1";
    std::string out;
    EXPECT_EQ(test::RunCommand(cmd, &out), 0) << out;
    return {"--insecure-no-auth", "--tls-cert", cert_.string(), "--tls-key", key_.string()};
  }
  fs::path cert_, key_;
};

TEST_F(TlsServerTest, ServesOnlyOverTls) {
  client::ClientOptions o;
  o.server = server_->address();
  o.tls_ca = cert_.string();
  client::Client tls(o);
  auto ok = tls.Health();
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_TRUE(*ok);
  EXPECT_TRUE(tls.ListSessions("").ok());
  auto plain = MakeClient();
  EXPECT_EQ(plain.ListSessions("").status().code(), StatusCode::kUnavailable);
}

class AuthServerTest : public ServerTest {
 protected:
  std::vector<std::string> ExtraArgs() override {
    const fs::path tokens = tmp_.path() / "tokens.txt";
    test::WriteFile(tokens, "reader " + ingest::Sha256Hex("r-secret") + " planner\nuploader " +
                                ingest::Sha256Hex("u-secret") + " rig\nadmin " +
                                ingest::Sha256Hex("a-secret") + " ops\n");
    return {"--tokens-file", tokens.string()};
  }
};

TEST_F(AuthServerTest, TokensAndRoles) {
  const fs::path sample = tmp_.path() / "sample";
  test::MakeSampleSession(sample, 2);
  auto anonymous = MakeClient();
  auto wrong = MakeClient("guess");
  auto reader = MakeClient("r-secret");
  auto uploader = MakeClient("u-secret");
  auto admin = MakeClient("a-secret");
  EXPECT_TRUE(*anonymous.Health());  // the health service needs no token
  EXPECT_EQ(anonymous.ListSessions("").status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(wrong.ListSessions("").status().code(), StatusCode::kUnauthenticated);
  EXPECT_TRUE(reader.ListSessions("").ok());
  const Status denied = reader.Upload(sample, {}).status();
  EXPECT_EQ(denied.code(), StatusCode::kPermissionDenied);
  EXPECT_NE(denied.message().find("needs uploader"), std::string::npos) << denied.message();
  EXPECT_EQ(anonymous.Upload(sample, {}).status().code(), StatusCode::kUnauthenticated);
  auto r = uploader.Upload(sample, {});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(reader.WatchJob(r->commit.job_id(), nullptr)->state(), "succeeded");
  EXPECT_EQ(uploader.DeleteSession(r->commit.session_id()).code(), StatusCode::kPermissionDenied);
  EXPECT_TRUE(admin.DeleteSession(r->commit.session_id()).ok());
}

}  // namespace
}  // namespace hazmap
