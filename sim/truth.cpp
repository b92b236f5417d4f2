#include "sim/truth.h"

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "ingest/pcd.h"
#include "ingest/session.h"
#include "storage/files.h"

namespace hazmap::sim {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

json Vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }
Eigen::Vector3d Vec(const json& j) {
  return {j[0].get<double>(), j[1].get<double>(), j[2].get<double>()};
}

Result<json> ReadJson(const fs::path& path) {
  std::ifstream in(path);
  if (!in) return NotFound(path.string() + ": missing (is this a `hazmap simulate` directory?)");
  try {
    return json::parse(in);
  } catch (const json::exception& e) {
    return InvalidArgument(path.string() + ": " + e.what());
  }
}

}  // namespace

Status WriteSceneJson(const fs::path& path, const Scene& scene) {
  json classes = json::array();
  for (const ClassInfo& c : Classes())
    classes.push_back(
        {{"id", c.id}, {"name", c.name}, {"color", {c.color[0], c.color[1], c.color[2]}}});
  json prims = json::array();
  for (const Primitive& p : scene.primitives) {
    prims.push_back({{"shape", p.shape == Primitive::Shape::kBox ? "box" : "cylinder"},
                     {"lo_m", Vec(p.lo_m)},
                     {"hi_m", Vec(p.hi_m)},
                     {"axis", p.axis},
                     {"class", p.class_id},
                     {"instance", p.instance_id},
                     {"color", {p.color[0], p.color[1], p.color[2]}},
                     {"texture", p.texture}});
  }
  json comps = json::array();
  for (const Compartment& c : scene.compartments)
    comps.push_back({{"name", c.name},
                     {"kind", c.kind},
                     {"deck", c.deck},
                     {"lo_m", Vec(c.lo_m)},
                     {"hi_m", Vec(c.hi_m)}});
  json openings = json::array();
  for (const Opening& o : scene.openings)
    openings.push_back({{"kind", o.kind},
                        {"center_m", Vec(o.center_m)},
                        {"width_m", o.width_m},
                        {"height_m", o.height_m},
                        {"normal_axis", o.normal_axis},
                        {"from", o.from},
                        {"to", o.to}});
  const json j = {{"format", "hazmap-sim-scene/1"},
                  {"classes", classes},
                  {"primitives", prims},
                  {"compartments", comps},
                  {"openings", openings}};
  return storage::WriteFileAtomic(path, j.dump() + "\n");
}

Result<Scene> ReadSceneJson(const fs::path& path) {
  HAZMAP_ASSIGN_OR_RETURN(json parsed, ReadJson(path));
  const json& j = parsed;
  Scene s;
  try {
    if (j.at("format") != "hazmap-sim-scene/1")
      return InvalidArgument(path.string() + ": format is not hazmap-sim-scene/1");
    for (const json& p : j.at("primitives")) {
      Primitive prim;
      prim.shape = p.at("shape") == "box" ? Primitive::Shape::kBox : Primitive::Shape::kCylinder;
      prim.lo_m = Vec(p.at("lo_m"));
      prim.hi_m = Vec(p.at("hi_m"));
      prim.axis = p.at("axis");
      prim.class_id = p.at("class");
      prim.instance_id = p.at("instance");
      for (int c = 0; c < 3; ++c) prim.color[c] = p.at("color")[c];
      prim.texture = p.at("texture");
      if (prim.class_id == 0 || prim.class_id >= kClassCount)
        return InvalidArgument(path.string() + ": primitive with unknown class " +
                               std::to_string(prim.class_id));
      s.primitives.push_back(prim);
    }
    for (const json& c : j.at("compartments"))
      s.compartments.push_back(
          {c.at("name"), c.at("kind"), c.at("deck"), Vec(c.at("lo_m")), Vec(c.at("hi_m"))});
    for (const json& o : j.at("openings"))
      s.openings.push_back({o.at("kind"), Vec(o.at("center_m")), o.at("width_m"), o.at("height_m"),
                            o.at("normal_axis"), o.at("from"), o.at("to")});
  } catch (const json::exception& e) {
    return InvalidArgument(path.string() + ": " + e.what());
  }
  s.Build();
  return s;
}

std::string GasFieldJson(const GasField& f) {
  json sources = json::array();
  for (const GasSource& s : f.sources)
    sources.push_back({{"species", s.species},
                       {"position_m", Vec(s.position_m)},
                       {"peak_ppm", s.peak_ppm},
                       {"length_m", s.length_m},
                       {"compartment", s.compartment},
                       {"phase_rad", s.phase_rad}});
  json bg = json::object();
  for (const auto& [name, level] : f.background_ppm) bg[name] = level;
  return json{{"sources", sources},
              {"background_ppm", bg},
              {"leak_factor", f.leak_factor},
              {"fluctuation", f.fluctuation}}
             .dump(2) +
         "\n";
}

Result<Truth> LoadTruth(const fs::path& dir) {
  const fs::path t = dir / kTruthDir;
  Truth truth;
  HAZMAP_ASSIGN_OR_RETURN(json sim, ReadJson(t / "simulation.json"));
  try {
    truth.preset = sim.at("preset");
    truth.seed = sim.at("seed");
    const json& l = sim.at("lidar");
    truth.lidar.min_range_m = l.at("min_range_m");
    truth.lidar.max_range_m = l.at("max_range_m");
    truth.lidar.elevation_min_deg = l.at("elevation_min_deg");
    truth.lidar.elevation_max_deg = l.at("elevation_max_deg");
    truth.observed_surface_voxel_m = sim.at("observed_surface_voxel_m");
  } catch (const json::exception& e) {
    return InvalidArgument((t / "simulation.json").string() + ": " + e.what());
  }
  Result<Scene> scene = ReadSceneJson(t / "scene.json");
  if (!scene.ok()) return scene.status();
  truth.scene = std::move(scene).value();

  std::ifstream traj(t / "trajectory.txt");
  if (!traj) return NotFound((t / "trajectory.txt").string() + ": missing");
  std::stringstream ss;
  ss << traj.rdbuf();
  Result<std::vector<StampedPose>> poses =
      ingest::ParseTumTrajectory(ss.str(), "truth/trajectory.txt");
  if (!poses.ok()) return poses.status();
  truth.trajectory = std::move(poses).value();

  std::ifstream flags(t / "point_flags.csv");
  std::string line;
  std::getline(flags, line);  // header
  while (std::getline(flags, line)) {
    PointFlag f;
    char kind[16] = {0};
    if (std::sscanf(line.c_str(), "%u,%u,%15s", &f.frame, &f.index, kind) != 3)
      return InvalidArgument("truth/point_flags.csv: bad line '" + line + "'");
    f.kind = kind[0];
    truth.flags.push_back(f);
  }

  Result<PointCloud> observed =
      ingest::ReadPcd(t / "observed_surface.pcd", "truth/observed_surface.pcd");
  if (!observed.ok()) return observed.status();
  truth.observed_surface_m = std::move(observed->xyz_m);

  if (fs::exists(t / "gas.json")) {
    HAZMAP_ASSIGN_OR_RETURN(json g, ReadJson(t / "gas.json"));
    try {
      truth.gas.background_ppm.clear();
      for (const auto& [name, level] : g.at("background_ppm").items())
        truth.gas.background_ppm.emplace_back(name, level.get<double>());
      truth.gas.leak_factor = g.at("leak_factor");
      truth.gas.fluctuation = g.at("fluctuation");
      for (const json& s : g.at("sources")) {
        GasSource src;
        src.species = s.at("species");
        src.position_m = Vec(s.at("position_m"));
        src.peak_ppm = s.at("peak_ppm");
        src.length_m = s.at("length_m");
        src.compartment = s.at("compartment");
        src.phase_rad = s.at("phase_rad");
        truth.gas.sources.push_back(src);
      }
      truth.has_gas = true;
    } catch (const json::exception& e) {
      return InvalidArgument("truth/gas.json: " + std::string(e.what()));
    }
  }
  std::error_code ec;
  if (fs::is_directory(t / "labels", ec)) {
    for (const auto& e : fs::directory_iterator(t / "labels"))
      truth.label_images.push_back(e.path().filename().string());
    std::sort(truth.label_images.begin(), truth.label_images.end());
  }
  return truth;
}

}  // namespace hazmap::sim
