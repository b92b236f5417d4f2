#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <tuple>

#include "ingest/camera.h"
#include "ingest/importers.h"
#include "ingest/imu.h"
#include "ingest/pcd.h"
#include "ingest/png.h"
#include "ingest/session.h"
#include "ingest/sha256.h"
#include "tests/support/test_support.h"

namespace hazmap::ingest {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

void ExpectError(const Status& s, StatusCode code, const std::string& needle) {
  EXPECT_EQ(s.code(), code) << s.ToString();
  EXPECT_NE(s.message().find(needle), std::string::npos) << s.message();
}

TEST(Sha256, KnownVector) {
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_TRUE(IsSha256Hex(Sha256Hex("")));
  EXPECT_FALSE(IsSha256Hex("ABC"));
}

TEST(Paths, RefusesEscapesAndOddNames) {
  EXPECT_TRUE(ValidateRelativePath("lidar/000001.pcd").ok());
  for (const char* bad : {"../x", "lidar/../../etc/passwd", "/etc/passwd", "a//b", "./a", "a/",
                          ".hidden", "a\\b", ""}) {
    EXPECT_EQ(ValidateRelativePath(bad).code(), StatusCode::kInvalidArgument) << bad;
  }
}

TEST(Trajectory, ParsesAndNamesBadLines) {
  auto ok = ParseTumTrajectory("# header\n1.0 0 0 0 0 0 0 1\n1.1 1 2 3 0 0 0.7071068 0.7071068\n",
                               "trajectory.txt");
  ASSERT_TRUE(ok.ok());
  ASSERT_EQ(ok->size(), 2u);
  EXPECT_NEAR((*ok)[1].T_world_lidar.translation().z(), 3.0, 1e-12);
  ExpectError(ParseTumTrajectory("1 0 0 0 0 0 0 1\n2 nan 0 0 0 0 0 1\n", "trajectory.txt").status(),
              StatusCode::kInvalidArgument, "trajectory.txt line 2: NaN");
  ExpectError(ParseTumTrajectory("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "trajectory.txt").status(),
              StatusCode::kInvalidArgument, "line 2: stamp");
  ExpectError(ParseTumTrajectory("1 0 0 0 0 0 0 2\n", "trajectory.txt").status(),
              StatusCode::kInvalidArgument, "quaternion norm");
  ExpectError(ParseTumTrajectory("1 0 0 0 0 0 1\n", "trajectory.txt").status(),
              StatusCode::kInvalidArgument, "expected 8 values");
  ExpectError(ParseTumTrajectory("1 0 0 x 0 0 0 1\n", "trajectory.txt").status(),
              StatusCode::kInvalidArgument, "'x' is not a number");
}

TEST(Calibration, LidarFieldOfViewAndItsErrors) {
  Result<visibility::LidarFov> fov = ParseLidarFov(
      R"({"lidar": {"fov_deg": {"horizontal": 70.4, "vertical_min": -38.6, "vertical_max": 38.6},
                    "range_m": {"min": 1.0, "max": 450}}})",
      "calibration.json");
  ASSERT_TRUE(fov.ok()) << fov.status().ToString();
  EXPECT_DOUBLE_EQ(fov->horizontal_deg, 70.4);
  EXPECT_DOUBLE_EQ(fov->elevation_min_deg, -38.6);
  EXPECT_DOUBLE_EQ(fov->max_range_m, 450);
  EXPECT_TRUE(fov->Contains({1, 0.5, 0.2}));
  EXPECT_FALSE(fov->Contains({0, 1, 0})) << "90 deg left of a 70 deg wide view";
  Result<visibility::LidarFov> defaults = ParseLidarFov(R"({"lidar": {}})", "calibration.json");
  ASSERT_TRUE(defaults.ok());
  EXPECT_DOUBLE_EQ(defaults->elevation_max_deg, 52.0) << "MID-360 when not given";
  ExpectError(
      ParseLidarFov(R"({"lidar": {"fov_deg": {"vertical_min": "low"}}})", "calibration.json")
          .status(),
      StatusCode::kInvalidArgument, "lidar.fov_deg.vertical_min must be a number");
  ExpectError(ParseLidarFov(R"({"lidar": {"fov_deg": {"vertical_min": 10, "vertical_max": 5}}})",
                            "calibration.json")
                  .status(),
              StatusCode::kInvalidArgument, "vertical_min < vertical_max");
  ExpectError(
      ParseLidarFov(R"({"lidar": {"range_m": {"min": 5, "max": 1}}})", "calibration.json").status(),
      StatusCode::kInvalidArgument, "lidar.range_m needs 0 <= min < max");
}

// A number no double holds makes the JSON parser throw out_of_range rather
// than parse_error; found by fuzzing, once an abort of the server's commit.
TEST(Calibration, NumbersPastADoublesRangeAreInvalidArgument) {
  const std::string calib = R"({"lidar": {"fov_deg": {"horizontal": 1e999}}})";
  ExpectError(ValidateCalibrationJson(calib, "calibration.json"), StatusCode::kInvalidArgument,
              "calibration.json: invalid JSON");
  ExpectError(ParseLidarFov(calib, "calibration.json").status(), StatusCode::kInvalidArgument,
              "number overflow");
  ExpectError(ParseCameraModel(calib, "calibration.json").status(), StatusCode::kInvalidArgument,
              "calibration.json: invalid JSON");
  ExpectError(
      ParseSessionJson(R"({"format": "hazmap-session/1", "x": -2e400})", "session.json").status(),
      StatusCode::kInvalidArgument, "session.json: invalid JSON");
}

TEST(Calibration, CameraModelAndItsErrors) {
  const std::string lidar = R"("lidar": {"model": "x"})";
  const std::string camera =
      R"("camera": {"width": 640, "height": 400, "fx": 330, "fy": 331, "cx": 319.5, "cy": 199.5,
                    "distortion": {"model": "radtan", "coeffs": [-0.06, 0.012, 0.0005, -0.0003]}})";
  const std::string mount =
      R"("T_lidar_camera": [0, 0, 1, 0.05,  -1, 0, 0, 0,  0, -1, 0, -0.08,  0, 0, 0, 1])";
  Result<std::optional<CameraModel>> c =
      ingest::ParseCameraModel("{" + lidar + "," + camera + "," + mount + "}", "calibration.json");
  ASSERT_TRUE(c.ok()) << c.status().message();
  ASSERT_TRUE(c->has_value());
  EXPECT_EQ((*c)->width, 640);
  EXPECT_EQ((*c)->fy, 331);
  EXPECT_EQ((*c)->k1, -0.06);
  EXPECT_EQ((*c)->p2, -0.0003);
  EXPECT_EQ((*c)->T_lidar_camera.translation(), Eigen::Vector3d(0.05, 0, -0.08));
  EXPECT_EQ((*c)->T_lidar_camera.linear().col(2), Eigen::Vector3d(1, 0, 0)) << "row-major";
  Result<std::optional<CameraModel>> none = ingest::ParseCameraModel("{" + lidar + "}", "c");
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());
  std::string fisheye = camera;
  fisheye.replace(fisheye.find("radtan"), 6, "kannala_brandt");
  Result<std::optional<CameraModel>> bad =
      ingest::ParseCameraModel("{" + lidar + "," + fisheye + "}", "calibration.json");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("kannala_brandt"), std::string::npos);
  std::string skew = mount;
  skew.replace(skew.find("[0, 0, 1"), 8, "[0, 0, 2");
  EXPECT_FALSE(ingest::ParseCameraModel("{" + lidar + "," + camera + "," + skew + "}", "c").ok());
  // Found by fuzzing: each once an uncaught nlohmann exception or an int overflow.
  for (const auto& [from, to, needle] :
       {std::tuple{"\"width\": 640", "\"width\": 1e12", "camera.width must be a whole number"},
        std::tuple{"\"height\": 400", "\"height\": 400.5", "camera.height must be a whole number"},
        std::tuple{"{\"model\": \"radtan\", \"coeffs\": [-0.06, 0.012, 0.0005, -0.0003]}", "5",
                   "camera.distortion must be"},
        std::tuple{"\"model\": \"radtan\"", "\"model\": 3", "camera.distortion must be"}}) {
    std::string spoilt = camera;
    spoilt.replace(spoilt.find(from), std::string(from).size(), to);
    ExpectError(
        ingest::ParseCameraModel("{" + lidar + "," + spoilt + "}", "calibration.json").status(),
        StatusCode::kInvalidArgument, needle);
  }

  test::TempDir dir;
  std::filesystem::create_directories(dir.path() / "camera");
  std::ofstream(dir.path() / "camera/stamps.csv") << "index,stamp\n0,10.5\n1,11.0\n";
  std::ofstream(dir.path() / "camera/000000.png") << "x";
  Result<std::vector<ingest::CameraFrame>> frames = ingest::ReadCameraFrames(dir.path());
  ASSERT_FALSE(frames.ok());
  EXPECT_NE(frames.status().message().find("line 3"), std::string::npos);
  EXPECT_NE(frames.status().message().find("000001"), std::string::npos);
  std::ofstream(dir.path() / "camera/000001.jpg") << "x";
  frames = ingest::ReadCameraFrames(dir.path());
  ASSERT_TRUE(frames.ok()) << frames.status().message();
  EXPECT_EQ((*frames)[1].image, "camera/000001.jpg");
  EXPECT_EQ((*frames)[1].stamp_s, 11.0);
  EXPECT_TRUE((*frames)[0].label.empty());
}

TEST(Calibration, ImageSizesComeFromTheHeadersAlone) {
  // A real JPEG (the fountain recording's 640 x 480 frames), a PNG of ours.
  const fs::path jpeg = fs::path(HAZMAP_DATA_DIR) / "fountain_rgbd/image/0000412-000056120680.jpg";
  Result<ingest::ImageSize> j = ingest::ReadImageSize(jpeg, "image.jpg");
  ASSERT_TRUE(j.ok()) << j.status().ToString();
  EXPECT_EQ(j->width, 640);
  EXPECT_EQ(j->height, 480);
  TempDir dir;
  const std::vector<uint16_t> labels(7 * 3, 2);
  ASSERT_TRUE(
      ingest::WritePng(dir.path() / "l.png", 7, 3, ingest::PngPixels::kGray16, labels.data()).ok());
  Result<ingest::ImageSize> p = ingest::ReadImageSize(dir.path() / "l.png", "l.png");
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_EQ(p->width, 7);
  EXPECT_EQ(p->height, 3);
  // A progressive frame header (C2) behind an APP0 segment and fill bytes.
  const unsigned char header[] = {0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, 'a',  'b',  0xFF, 0xFF,
                                  0xC2, 0x00, 0x11, 0x08, 0x01, 0x90, 0x03, 0x20, 0x03, 0x01};
  const std::string progressive =
      std::string(reinterpret_cast<const char*>(header), sizeof header) + std::string(12, '\0');
  test::WriteFile(dir.path() / "p.jpg", progressive);
  Result<ingest::ImageSize> g = ingest::ReadImageSize(dir.path() / "p.jpg", "p.jpg");
  ASSERT_TRUE(g.ok()) << g.status().ToString();
  EXPECT_EQ(g->width, 800);
  EXPECT_EQ(g->height, 400);
  // Its frame header behind 10 kB of EXIF: past the first 4 KiB read.
  const unsigned char app1[] = {0xFF, 0xD8, 0xFF, 0xE1, 0x27, 0x12};  // a 10,002-byte segment
  const unsigned char sof0[] = {0xFF, 0xC0, 0x00, 0x11, 0x08, 0x00, 0x30, 0x00, 0x40, 0x03};
  test::WriteFile(
      dir.path() / "e.jpg",
      std::string(reinterpret_cast<const char*>(app1), sizeof app1) + std::string(10000, 'x') +
          std::string(reinterpret_cast<const char*>(sof0), sizeof sof0) + std::string(12, '\0'));
  Result<ingest::ImageSize> e = ingest::ReadImageSize(dir.path() / "e.jpg", "e.jpg");
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_EQ(e->width, 64);
  EXPECT_EQ(e->height, 48);
  test::WriteFile(dir.path() / "x.jpg", "GIF89a");
  ExpectError(ingest::ReadImageSize(dir.path() / "x.jpg", "camera/000001.jpg").status(),
              StatusCode::kInvalidArgument, "camera/000001.jpg: not a PNG or JPEG image");
  test::WriteFile(dir.path() / "cut.jpg", progressive.substr(0, 12));
  EXPECT_EQ(ingest::ReadImageSize(dir.path() / "cut.jpg", "c").status().code(),
            StatusCode::kInvalidArgument);
}

TEST(Pcd, RoundTripThroughPcl) {
  TempDir dir;
  PointCloud c;
  c.xyz_m = {{1, 2, 3}, {-4, 5.5f, 6}};
  c.intensity = {7, 8};
  c.t_s = {0.01f, 0.02f};
  ASSERT_TRUE(WritePcdBinary(dir.path() / "a.pcd", c).ok());
  auto back = ReadPcd(dir.path() / "a.pcd", "a.pcd");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->size(), 2u);
  EXPECT_EQ(back->xyz_m[1], c.xyz_m[1]);
  EXPECT_EQ(back->intensity, c.intensity);
  EXPECT_EQ(back->t_s, c.t_s);
}

TEST(Pcd, TruncatedBodyAndFieldCountAreNamed) {
  TempDir dir;
  PointCloud c;
  for (int i = 0; i < 100; ++i) c.xyz_m.emplace_back(float(i), 0.f, 0.f);
  const fs::path p = dir.path() / "000001.pcd";
  ASSERT_TRUE(WritePcdBinary(p, c).ok());
  const std::string bytes = test::ReadFile(p);
  test::WriteFile(p, bytes.substr(0, bytes.size() - 100));
  ExpectError(ReadPcdHeader(p, "lidar/000001.pcd").status(), StatusCode::kInvalidArgument,
              "lidar/000001.pcd: truncated body");
  ExpectError(ReadPcd(p, "lidar/000001.pcd").status(), StatusCode::kInvalidArgument, "truncated");

  std::string header = bytes.substr(0, bytes.find("DATA"));
  header.replace(header.find("SIZE 4 4 4"), 10, "SIZE 4 4");
  test::WriteFile(p, header + "DATA binary\n");
  ExpectError(ReadPcdHeader(p, "lidar/000001.pcd").status(), StatusCode::kInvalidArgument,
              "field count mismatch");
  test::WriteFile(p,
                  "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 2\nTYPE F F F\nWIDTH 0\nHEIGHT 1\n"
                  "POINTS 0\nDATA binary\n");
  ExpectError(ReadPcdHeader(p, "f.pcd").status(), StatusCode::kInvalidArgument,
              "field 'z' has TYPE F with SIZE 2");
  test::WriteFile(p, "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F X\n");
  ExpectError(ReadPcdHeader(p, "f.pcd").status(), StatusCode::kInvalidArgument, "f.pcd line 4");
  // A tiny body that claims billions of points: PCL would size its buffer
  // by the claim (std::bad_alloc from a 12-byte ascii body).
  const std::string head =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 4000000000\nHEIGHT 1\n";
  test::WriteFile(p, head + "DATA ascii\n1 2 3\n4 5 6\n");
  ExpectError(ReadPcdHeader(p, "f.pcd").status(), StatusCode::kInvalidArgument,
              "4000000000 ascii points need at least 24000000000 bytes, the file has 12");
  const uint32_t sizes[2] = {8, 4000000000u};  // 8 compressed bytes said to expand to 4 GB
  test::WriteFile(p, head + "DATA binary_compressed\n" +
                         std::string(reinterpret_cast<const char*>(sizes), sizeof sizes) +
                         std::string(8, '\0'));
  ExpectError(ReadPcdHeader(p, "f.pcd").status(), StatusCode::kInvalidArgument,
              "compressed body: 8 bytes that expand to 4000000000");
  // Past uint64 (once an uncaught std::stoull), and past PCL's 32 bits.
  for (const char* width : {"123456789012345678901234", "4294967296"}) {
    test::WriteFile(p, std::string("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH ") +
                           width + "\nHEIGHT 1\nDATA binary\n");
    ExpectError(ReadPcdHeader(p, "f.pcd").status(), StatusCode::kInvalidArgument,
                "f.pcd line 5: WIDTH needs one integer in [0, 2^32)");
  }
}

class SessionDir : public ::testing::Test {
 protected:
  void SetUp() override { test::MakeSampleSession(session_, 3); }
  TempDir tmp_;
  fs::path session_ = tmp_.path() / "s";
};

TEST_F(SessionDir, SampleIsValid) {
  auto info = ValidateSessionDir(session_);
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_EQ(info->frame_paths.size(), 3u);
  EXPECT_EQ(info->trajectory.size(), 3u);
  EXPECT_GT(info->total_points, 10000u);
  EXPECT_EQ(info->manifest.ship, "sample-ship");
}

TEST_F(SessionDir, FrameWithoutPose) {
  const std::string traj = test::ReadFile(session_ / "trajectory.txt");
  test::WriteFile(session_ / "trajectory.txt",
                  traj.substr(0, traj.rfind('\n', traj.size() - 2) + 1));
  test::ResealSession(session_);
  ExpectError(ValidateSessionDir(session_).status(), StatusCode::kInvalidArgument,
              "lidar/000002.pcd: frame has no pose");
}

TEST_F(SessionDir, ChecksumMismatchAndUnlistedFile) {
  test::WriteFile(session_ / "calibration.json", "{\"lidar\": {\"model\": \"x\"}}");
  ExpectError(ValidateSessionDir(session_).status(), StatusCode::kInvalidArgument,
              "calibration.json: sha256");
  test::ResealSession(session_);
  test::WriteFile(session_ / "extra.txt", "x");
  ExpectError(ValidateSessionDir(session_).status(), StatusCode::kInvalidArgument,
              "extra.txt: not listed");
}

TEST_F(SessionDir, SymlinkIsRefused) {
  fs::create_symlink("/etc/hostname", session_ / "link");
  ExpectError(ValidateSessionDir(session_).status(), StatusCode::kInvalidArgument,
              "symbolic links");
}

TEST_F(SessionDir, MissingRequiredFile) {
  fs::remove(session_ / "trajectory.txt");
  test::ResealSession(session_);
  ExpectError(ValidateSessionDir(session_).status(), StatusCode::kNotFound, "trajectory.txt");
}

TEST(ImuCsv, ParsesAndNamesTheBadCell) {
  Result<std::vector<ingest::ImuSample>> ok = ingest::ParseImuCsv(
      "stamp,ax,ay,az,gx,gy,gz\n1.000,0,0,9.81,0.1,0,0\r\n1.005,0.5,0,9.8,0.1,0,-0.2\n", "imu.csv");
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  ASSERT_EQ(ok->size(), 2u);
  EXPECT_DOUBLE_EQ((*ok)[1].stamp_s, 1.005);
  EXPECT_DOUBLE_EQ((*ok)[1].accel_mps2.x(), 0.5);
  EXPECT_DOUBLE_EQ((*ok)[1].gyro_rad_s.z(), -0.2);
  const std::pair<std::string, std::string> bad[] = {
      {"stamp,ax,ay,az\n1,0,0,9.8\n", "line 1: the header must be"},
      {"stamp,ax,ay,az,gx,gy,gz\n1,0,0,9.8,0,0,x\n", "line 2, column \"gz\": \"x\""},
      {"stamp,ax,ay,az,gx,gy,gz\n1,0,0,9.8,0,0,0\n1,0,0,9.8,0,0,0\n", "line 3: stamp is not after"},
      {"stamp,ax,ay,az,gx,gy,gz\n1,0,0,9.8,0,0\n", "line 2: 6 cells"},
      {"stamp,ax,ay,az,gx,gy,gz\n1,0,0,nan,0,0,0\n", "column \"az\""}};
  for (const auto& [text, says] : bad) {
    Result<std::vector<ingest::ImuSample>> r = ingest::ParseImuCsv(text, "imu.csv");
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find(says), std::string::npos) << r.status().ToString();
  }
}

TEST(Balm, ImportedRealRecordingValidates) {
  const fs::path balm = fs::path(HAZMAP_DATA_DIR) / "balm_realworld";
  if (!fs::exists(balm / "alidarPose.csv")) GTEST_SKIP() << "no " << balm;
  TempDir dir;
  ASSERT_TRUE(ImportBalm(balm, dir.path() / "s").ok());
  auto info = ValidateSessionDir(dir.path() / "s");
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_EQ(info->frame_paths.size(), 12u);
  // SOURCE.md: 73k-105k points per frame.
  EXPECT_GT(info->total_points, 12u * 73000u);
  EXPECT_LT(info->total_points, 12u * 106000u);
  // Frames 26..48 are 0.5 s apart in the source sequence, every 2nd frame copied.
  EXPECT_NEAR(info->trajectory[1].stamp_s - info->trajectory[0].stamp_s, 1.0, 0.1);
  EXPECT_EQ(ImportBalm(balm, dir.path() / "s").code(), StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace hazmap::ingest

namespace hazmap::ingest {
namespace {

std::vector<Eigen::Vector3d> ReadAsciiPlyVertices(const fs::path& path) {
  std::ifstream in(path);
  std::string line;
  size_t n = 0;
  while (std::getline(in, line) && line != "end_header")
    if (line.rfind("element vertex ", 0) == 0) n = std::stoul(line.substr(15));
  std::vector<Eigen::Vector3d> v(n);
  for (size_t i = 0; i < n && std::getline(in, line); ++i) {
    std::istringstream ss(line);
    ss >> v[i].x() >> v[i].y() >> v[i].z();
  }
  return v;
}

// The fountain's depth frames, placed by key.log through the importer, lie on
// the mesh reconstructed from the same recording.
TEST(RealImportTest, FountainDepthFramesLandOnTheReconstructedMesh) {
  const fs::path src = fs::path(HAZMAP_DATA_DIR) / "fountain_rgbd";
  if (!fs::exists(src / "scene/mesh.ply")) GTEST_SKIP() << "no " << src;
  test::TempDir dir;
  ASSERT_TRUE(ImportRgbdSequence(src, dir.path() / "s", {}).ok());
  Result<SessionInfo> info = ValidateSessionDir(dir.path() / "s");
  ASSERT_TRUE(info.ok()) << info.status().message();
  EXPECT_EQ(info->frame_paths.size(), 33u);
  EXPECT_TRUE(info->manifest.files.count("camera/000032.jpg"));
  const std::vector<Eigen::Vector3d> mesh = ReadAsciiPlyVertices(src / "scene/mesh.ply");
  ASSERT_GT(mesh.size(), 40000u);
  std::vector<double> dist;
  for (size_t f : {0u, 16u, 32u}) {
    Result<PointCloud> c = ReadPcd(dir.path() / "s" / info->frame_paths[f], "frame");
    ASSERT_TRUE(c.ok());
    for (size_t i = 0; i < c->size(); i += 97) {
      const Eigen::Vector3d p = info->trajectory[f].T_world_lidar * c->xyz_m[i].cast<double>();
      double best = 1e9;
      for (const Eigen::Vector3d& v : mesh) best = std::min(best, (v - p).squaredNorm());
      dist.push_back(std::sqrt(best));
    }
  }
  std::sort(dist.begin(), dist.end());
  EXPECT_LT(dist[dist.size() / 2], 0.03) << "median distance to the mesh's vertices";
}

// A GLIM-style dump and a KITTI sequence built from the sample session import
// back to the same poses and points.
TEST(RealImportTest, GlimDumpAndKittiSequenceRoundTrip) {
  test::TempDir dir;
  SampleSessionOptions so;
  so.frames = 4;
  ASSERT_TRUE(WriteSampleSession(dir.path() / "sample", so).ok());
  Result<SessionInfo> orig = ValidateSessionDir(dir.path() / "sample");
  ASSERT_TRUE(orig.ok());

  const fs::path glim = dir.path() / "glim";
  fs::create_directories(glim / "frames");
  fs::copy_file(dir.path() / "sample/trajectory.txt", glim / "traj_lidar.txt");
  for (size_t i = 0; i < 4; ++i)
    fs::copy_file(dir.path() / "sample" / orig->frame_paths[i],
                  glim / "frames" / fs::path(orig->frame_paths[i]).filename());
  ASSERT_TRUE(ImportGlimDump(glim, dir.path() / "from_glim").ok());
  Result<SessionInfo> g = ValidateSessionDir(dir.path() / "from_glim");
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->total_points, orig->total_points);

  // KITTI: poses of camera 0 with Tr (velodyne -> camera) a rotation and offset.
  const fs::path seq = dir.path() / "kitti/sequences/00";
  fs::create_directories(seq / "velodyne");
  Eigen::Isometry3d Tr = Eigen::Isometry3d::Identity();
  Tr.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  Tr.translation() << 0.27, -0.08, -0.06;
  std::ofstream times(seq / "times.txt"), poses(dir.path() / "kitti/00.txt"),
      calib(seq / "calib.txt");
  calib << "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr:";
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) calib << ' ' << Tr.matrix()(r, c);
  calib << "\n";
  calib.close();
  for (size_t i = 0; i < 4; ++i) {
    Result<PointCloud> c = ReadPcd(dir.path() / "sample" / orig->frame_paths[i], "f");
    ASSERT_TRUE(c.ok());
    std::ofstream bin(seq / "velodyne" / (std::string("00000") + char('0' + i) + ".bin"),
                      std::ios::binary);
    for (size_t k = 0; k < c->size(); ++k) {
      bin.write(reinterpret_cast<const char*>(c->xyz_m[k].data()), 12);
      bin.write(reinterpret_cast<const char*>(&c->intensity[k]), 4);
    }
    times << std::setprecision(12) << (orig->trajectory[i].stamp_s - orig->trajectory[0].stamp_s)
          << "\n";
    const Eigen::Matrix4d P = (Tr * orig->trajectory[0].T_world_lidar.inverse() *
                               orig->trajectory[i].T_world_lidar * Tr.inverse())
                                  .matrix();
    for (int r = 0; r < 3; ++r)
      for (int col = 0; col < 4; ++col)
        poses << std::setprecision(17) << P(r, col) << (r == 2 && col == 3 ? "\n" : " ");
  }
  times.close();
  poses.close();
  ASSERT_TRUE(ImportKitti(seq, dir.path() / "kitti/00.txt", dir.path() / "from_kitti").ok());
  Result<SessionInfo> k = ValidateSessionDir(dir.path() / "from_kitti");
  ASSERT_TRUE(k.ok()) << k.status().message();
  EXPECT_EQ(k->total_points, orig->total_points);
  for (size_t i = 0; i < 4; ++i) {
    // World = the first velodyne frame.
    const Eigen::Isometry3d want =
        orig->trajectory[0].T_world_lidar.inverse() * orig->trajectory[i].T_world_lidar;
    EXPECT_LT((k->trajectory[i].T_world_lidar.matrix() - want.matrix()).norm(), 1e-6) << i;
  }
  // A truncated scan is refused with its name.
  std::ofstream(seq / "velodyne/000001.bin", std::ios::binary | std::ios::app) << "xy";
  Status bad = ImportKitti(seq, dir.path() / "kitti/00.txt", dir.path() / "bad");
  EXPECT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("000001.bin"), std::string::npos) << bad.message();
}

}  // namespace
}  // namespace hazmap::ingest
