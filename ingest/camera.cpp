#include "ingest/camera.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "ingest/session.h"

namespace hazmap::ingest {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

}  // namespace

Result<std::optional<CameraModel>> ParseCameraModel(const std::string& text,
                                                    const std::string& name) {
  HAZMAP_RETURN_IF_ERROR(ValidateCalibrationJson(text, name));
  const json j = json::parse(text);
  if (!j.contains("camera")) return std::optional<CameraModel>();
  const json& c = j["camera"];
  CameraModel m;
  for (const char* k : {"width", "height"}) {
    const double v = c[k].get<double>();  // a positive number (validated above)
    if (v != std::floor(v) || v > 16384)
      return InvalidArgument(name + ": camera." + k + " must be a whole number of pixels <= 16384");
  }
  m.width = int(c["width"].get<double>());
  m.height = int(c["height"].get<double>());
  m.fx = c["fx"], m.fy = c["fy"], m.cx = c["cx"], m.cy = c["cy"];
  if (c.contains("distortion")) {
    const json& d = c["distortion"];
    if (!d.is_object() || (d.contains("model") && !d["model"].is_string()))
      return InvalidArgument(name +
                             ": camera.distortion must be {\"model\": NAME, \"coeffs\": [...]}");
    const std::string model = d.value("model", "none");
    const json coeffs = d.value("coeffs", json::array());
    if (model == "radtan" || model == "plumb_bob") {
      if (!coeffs.is_array() || coeffs.size() < 4 ||
          !std::all_of(coeffs.begin(), coeffs.end(), [](const json& v) { return v.is_number(); }))
        return InvalidArgument(name + ": camera.distortion.coeffs needs k1 k2 p1 p2 for radtan");
      m.k1 = coeffs[0], m.k2 = coeffs[1], m.p1 = coeffs[2], m.p2 = coeffs[3];
    } else if (model != "none") {
      return InvalidArgument(name + ": camera.distortion.model '" + model +
                             "' is not supported (use radtan, plumb_bob or none)");
    }
  }
  if (j.contains("T_lidar_camera")) {
    const json& t = j["T_lidar_camera"];
    Eigen::Matrix4d T;
    for (int k = 0; k < 16; ++k) T(k / 4, k % 4) = t[size_t(k)].get<double>();
    const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
    if ((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-3)
      return InvalidArgument(name + ": T_lidar_camera's rotation is not orthonormal");
    m.T_lidar_camera.matrix() = T;
  }
  return std::optional<CameraModel>(m);
}

Result<std::optional<CameraModel>> ReadCameraModel(const fs::path& dir) {
  std::ifstream in(dir / "calibration.json");
  if (!in) return NotFound("calibration.json: missing in " + dir.string());
  std::stringstream text;
  text << in.rdbuf();
  return ParseCameraModel(text.str(), "calibration.json");
}

Result<std::vector<CameraFrame>> ReadCameraFrames(const fs::path& dir) {
  std::ifstream in(dir / "camera" / "stamps.csv");
  if (!in) return NotFound("camera/stamps.csv: missing (the session has camera images)");
  std::string line;
  std::getline(in, line);
  if (line.rfind("index,stamp", 0) != 0)
    return InvalidArgument("camera/stamps.csv line 1: expected the header index,stamp");
  std::vector<CameraFrame> out;
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line == "\r") continue;
    CameraFrame f;
    unsigned index = 0;
    if (std::sscanf(line.c_str(), "%u,%lf", &index, &f.stamp_s) != 2 || !std::isfinite(f.stamp_s))
      return InvalidArgument("camera/stamps.csv line " + std::to_string(line_no) +
                             ": expected index,stamp");
    if (!out.empty() && !(f.stamp_s > out.back().stamp_s))
      return InvalidArgument("camera/stamps.csv line " + std::to_string(line_no) +
                             ": stamp not after the previous line's");
    f.index = index;
    char base[32];
    std::snprintf(base, sizeof base, "%06u", index);
    for (const char* ext : {".png", ".jpg"})
      if (fs::exists(dir / "camera" / (std::string(base) + ext)))
        f.image = "camera/" + std::string(base) + ext;
    if (f.image.empty())
      return InvalidArgument("camera/stamps.csv line " + std::to_string(line_no) + ": camera/" +
                             base + ".png or .jpg is missing");
    if (fs::exists(dir / "labels" / (std::string(base) + ".png")))
      f.label = "labels/" + std::string(base) + ".png";
    if (fs::exists(dir / "labels" / (std::string(base) + "_conf.png")))
      f.confidence = "labels/" + std::string(base) + "_conf.png";
    out.push_back(f);
  }
  return out;
}

Result<ImageSize> ReadImageSize(const fs::path& path, const std::string& name) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(name + ": cannot open");
  // 4 KiB hold a PNG's header and most JPEGs' frame headers; the marker walk
  // reads on, to 64 KiB, when tables (an EXIF thumbnail) come first.
  constexpr size_t kFirst = 4096, kMost = 1 << 16;
  std::string head;
  const auto read_to = [&](size_t size) {
    const size_t had = head.size();
    head.resize(size);
    in.read(head.data() + had, std::streamsize(size - had));
    head.resize(had + size_t(in.gcount()));
    return head.size() > had;
  };
  read_to(kFirst);
  const auto byte = [&](size_t i) { return i < head.size() ? uint8_t(head[i]) : 0u; };
  const auto be16 = [&](size_t i) { return (unsigned(byte(i)) << 8) | byte(i + 1); };
  if (head.size() >= 24 && head.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0 &&
      head.compare(12, 4, "IHDR") == 0) {
    const uint64_t w = (uint64_t(be16(16)) << 16) | be16(18),
                   h = (uint64_t(be16(20)) << 16) | be16(22);
    if (w == 0 || h == 0 || w > (1u << 30) || h > (1u << 30))
      return InvalidArgument(name + ": PNG header gives " + std::to_string(w) + " x " +
                             std::to_string(h));
    return ImageSize{int(w), int(h)};
  }
  if (byte(0) == 0xFF && byte(1) == 0xD8) {  // JPEG: walk the markers to the frame header
    for (size_t i = 2;;) {
      if (i + 9 >= head.size() && (head.size() >= kMost || !read_to(kMost))) break;
      if (byte(i) != 0xFF) return InvalidArgument(name + ": corrupt JPEG header");
      const unsigned marker = byte(i + 1);
      if (marker == 0xFF) {  // fill byte
        ++i;
        continue;
      }
      if (marker == 0xD8 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) {
        i += 2;
        continue;
      }
      const bool frame =
          marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
      if (frame) return ImageSize{int(be16(i + 7)), int(be16(i + 5))};
      if (marker == 0xDA || marker == 0xD9) break;  // scan or end before any frame header
      i += 2 + be16(i + 2);
    }
    return InvalidArgument(name + ": JPEG without a frame header in its first 64 KiB");
  }
  return InvalidArgument(name + ": not a PNG or JPEG image");
}

Status ValidateCameraFiles(const fs::path& dir, const CameraModel& camera) {
  HAZMAP_ASSIGN_OR_RETURN(std::vector<CameraFrame> frames, ReadCameraFrames(dir));
  for (const CameraFrame& f : frames)
    for (const std::string* file : {&f.image, &f.label, &f.confidence}) {
      if (file->empty()) continue;
      HAZMAP_ASSIGN_OR_RETURN(ImageSize size, ReadImageSize(dir / *file, *file));
      if (size.width != camera.width || size.height != camera.height)
        return InvalidArgument(
            *file + ": " + std::to_string(size.width) + " x " + std::to_string(size.height) +
            " pixels, but calibration.json's camera is " + std::to_string(camera.width) + " x " +
            std::to_string(camera.height));
    }
  return ReadSurfaceClasses(dir).status();
}

Result<std::vector<SurfaceClass>> ReadSurfaceClasses(const fs::path& dir) {
  std::vector<SurfaceClass> out;
  std::ifstream in(dir / "classes.json");
  if (!in) return out;
  std::stringstream text;
  text << in.rdbuf();
  const json j = json::parse(text.str(), nullptr, /*allow_exceptions=*/false);
  if (!j.is_array()) return InvalidArgument("classes.json: expected an array of {id, name, color}");
  for (size_t k = 0; k < j.size(); ++k) {
    const json& c = j[k];
    const std::string where = "classes.json entry " + std::to_string(k);
    if (!c.is_object() || !c.contains("id") || !c["id"].is_number_integer() ||
        !c.contains("name") || !c["name"].is_string())
      return InvalidArgument(where + ": needs an integer id and a name");
    const int64_t id = c["id"].get<int64_t>();
    if (id < 1 || id > 65535) return InvalidArgument(where + ": id must be in 1..65535");
    SurfaceClass sc;
    sc.id = uint16_t(id);
    sc.name = c["name"].get<std::string>();
    if (sc.name.empty()) return InvalidArgument(where + ": empty name");
    if (c.contains("color")) {
      const json& rgb = c["color"];
      if (!rgb.is_array() || rgb.size() != 3)
        return InvalidArgument(where + ": color must be [r, g, b]");
      for (size_t a = 0; a < 3; ++a) {
        if (!rgb[a].is_number_integer() || rgb[a].get<int>() < 0 || rgb[a].get<int>() > 255)
          return InvalidArgument(where + ": color components must be 0..255");
        sc.colour[a] = uint8_t(rgb[a].get<int>());
      }
    }
    for (const SurfaceClass& other : out)
      if (other.id == sc.id)
        return InvalidArgument(where + ": id " + std::to_string(id) + " twice");
    out.push_back(sc);
  }
  return out;
}

}  // namespace hazmap::ingest
