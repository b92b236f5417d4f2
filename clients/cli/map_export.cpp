#include "clients/cli/map_export.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "clients/cli/output.h"
#include "clients/lib/ply.h"
#include "clients/lib/progress.h"
#include "pipeline/label_layer.h"
#include "pipeline/process_session.h"
#include "storage/point_grid.h"

namespace hazmap::cli {

struct ExportCommand {
  CLI::App* app = nullptr;
  std::string map_dir, out, by = "colour";
  std::vector<double> box;
};

namespace {

uint32_t Pack(uint8_t r, uint8_t g, uint8_t b) {
  return uint32_t(r) << 16 | uint32_t(g) << 8 | uint32_t(b);
}

// Blue (0) through green to yellow (1), close to viridis.
uint32_t ConfidenceRgb(float t) {
  static constexpr std::array<std::array<float, 3>, 5> kStops = {
      {{68, 1, 84}, {59, 82, 139}, {33, 145, 140}, {94, 201, 98}, {253, 231, 37}}};
  const float x = std::clamp(t, 0.f, 1.f) * 4.f;
  const int i = std::min(3, int(x));
  const float f = x - float(i);
  uint8_t c[3];
  for (int k = 0; k < 3; ++k)
    c[k] = uint8_t(
        std::lround(kStops[size_t(i)][size_t(k)] * (1 - f) + kStops[size_t(i) + 1][size_t(k)] * f));
  return Pack(c[0], c[1], c[2]);
}

}  // namespace

std::shared_ptr<ExportCommand> AddExportCommand(CLI::App& app) {
  auto c = std::make_shared<ExportCommand>();
  c->app = app.add_subcommand("export",
                              "a map's points as a coloured binary PLY (CloudCompare, "
                              "MeshLab): by fused colour, class or label confidence");
  c->app->add_option("MAPDIR", c->map_dir, "from hazmap process, or DATA_DIR/sessions/ID/map")
      ->required();
  c->app->add_option("--out", c->out, "output .ply")->required();
  c->app->add_option("--by", c->by, "colour | label | confidence")->capture_default_str();
  c->app->add_option("--box", c->box, "x0 y0 z0 x1 y1 z1 (world frame, m): only these points")
      ->expected(6);
  return c;
}

std::optional<int> RunExportCommand(const ExportCommand& c) {
  if (!*c.app) return std::nullopt;
  if (c.by != "colour" && c.by != "label" && c.by != "confidence")
    return Fail(InvalidArgument("export: --by is colour, label or confidence, not '" + c.by + "'"));
  const std::filesystem::path map_dir = c.map_dir;
  Result<std::shared_ptr<const storage::PointGrid>> grid = pipeline::OpenMapPoints(map_dir);
  if (!grid.ok()) return Fail(grid.status());
  const std::vector<std::string> attrs = (*grid)->attributes();
  auto has = [&](const char* a) { return std::find(attrs.begin(), attrs.end(), a) != attrs.end(); };
  if (c.by == "colour" && !has("rgb"))
    return Fail(FailedPrecondition(c.map_dir + " has no fused colour: the session had no camera "
                                               "images or was processed with --no-fusion"));
  if (c.by != "colour" && !has("label"))
    return Fail(FailedPrecondition(c.map_dir + " has no fused labels: the session had no label "
                                               "masks or was processed with --no-fusion"));
  std::vector<ingest::SurfaceClass> classes;
  if (Result<std::optional<pipeline::LabelManifest>> m = pipeline::ReadLabelManifest(map_dir);
      m.ok() && *m)
    classes = (*m)->classes;
  else if (!m.ok())
    return Fail(m.status());
  auto class_rgb = [&](uint16_t label) {
    if (label == 0) return Pack(160, 160, 160);
    for (const ingest::SurfaceClass& k : classes)
      if (k.id == label) return Pack(k.colour[0], k.colour[1], k.colour[2]);
    return Pack(uint8_t(label * 67), uint8_t(label * 131), uint8_t(label * 29));
  };
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(-1e7), hi = Eigen::Vector3d::Constant(1e7);
  if (c.box.size() == 6) lo = {c.box[0], c.box[1], c.box[2]}, hi = {c.box[3], c.box[4], c.box[5]};
  Result<Region> region = Region::FromAxisAligned({lo, hi});
  if (!region.ok()) return Fail(region.status());
  const uint64_t total = (*grid)->CountInRegion(*region);
  client::ProgressBar bar("export");
  client::PlyPoints ply;
  ply.xyz.reserve(3 * total);
  (*grid)->VisitRegion(*region, 1 << 16, UINT64_MAX, [&](const PointCloud& chunk) {
    for (size_t i = 0; i < chunk.size(); ++i) {
      for (int k = 0; k < 3; ++k) ply.xyz.push_back(chunk.xyz_m[i][k]);
      if (chunk.has_normal())
        for (int k = 0; k < 3; ++k) ply.normal.push_back(chunk.normal[i][k]);
      if (chunk.has_label()) {
        ply.label.push_back(chunk.label[i]);
        ply.label_confidence.push_back(chunk.label_confidence[i]);
      }
      if (c.by == "colour")
        ply.rgb.push_back(Pack(chunk.rgb[i][0], chunk.rgb[i][1], chunk.rgb[i][2]));
      else if (c.by == "label")
        ply.rgb.push_back(class_rgb(chunk.label[i]));
      else
        ply.rgb.push_back(chunk.label[i] ? ConfidenceRgb(chunk.label_confidence[i])
                                         : Pack(160, 160, 160));
    }
    if (!g_json && total > 0)
      bar.Update(double(ply.size()) / double(total), std::to_string(ply.size()) + " points");
    return true;
  });
  bar.Done();
  if (Status s = client::WritePly(c.out, ply); !s.ok()) return Fail(s);
  Say({{"out", c.out}, {"points", ply.size()}, {"by", c.by}},
      "wrote " + c.out + ": " + std::to_string(ply.size()) + " points coloured by " + c.by);
  return 0;
}

}  // namespace hazmap::cli
