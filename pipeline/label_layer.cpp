#include "pipeline/label_layer.h"

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "storage/files.h"
#include "storage/label_grid.h"

namespace hazmap::pipeline {
namespace {

using nlohmann::json;

json Vec(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }
Eigen::Vector3d VecOf(const json& j) {
  return Eigen::Vector3d(j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>());
}

json EvidenceJson(const fusion::ImageEvidence& e) {
  return {{"image", e.image},           {"path", e.image_path},
          {"stamp_s", e.stamp_s},       {"box_px", {e.u_min, e.v_min, e.u_max, e.v_max}},
          {"voxels", e.voxels},         {"mask_label", e.mask_label},
          {"mask_share", e.mask_share}, {"mask_confidence", e.mask_confidence}};
}

fusion::ImageEvidence EvidenceOf(const json& j) {
  fusion::ImageEvidence e;
  e.image = j.at("image");
  e.image_path = j.at("path");
  e.stamp_s = j.at("stamp_s");
  const json& b = j.at("box_px");
  e.u_min = b.at(0), e.v_min = b.at(1), e.u_max = b.at(2), e.v_max = b.at(3);
  e.voxels = j.at("voxels");
  e.mask_label = j.at("mask_label");
  e.mask_share = j.at("mask_share");
  e.mask_confidence = j.at("mask_confidence");
  return e;
}

}  // namespace

std::string ClassName(const std::vector<ingest::SurfaceClass>& classes, uint16_t label) {
  for (const ingest::SurfaceClass& c : classes)
    if (c.id == label) return c.name;
  return "class " + std::to_string(label);
}

Status WriteLabelLayer(const std::filesystem::path& map_dir, const fusion::LabelMap& map,
                       const LabelManifest& m) {
  HAZMAP_RETURN_IF_ERROR(storage::WriteLabelGrids(map_dir / kLabelGrids, map));
  json classes = json::array();
  for (const ingest::SurfaceClass& c : m.classes)
    classes.push_back({{"id", c.id}, {"name", c.name}, {"color", c.colour}});
  json instances = json::array();
  for (size_t k = 0; k < m.instances.size(); ++k) {
    const storage::InstanceRecord& r = m.instances[k];
    json evidence = json::array();
    if (k < m.evidence.size())
      for (const fusion::ImageEvidence& e : m.evidence[k]) evidence.push_back(EvidenceJson(e));
    instances.push_back({{"id", r.instance.id},
                         {"label", r.instance.label},
                         {"class", r.class_name},
                         {"min_m", Vec(r.instance.bounds_m.min_m)},
                         {"max_m", Vec(r.instance.bounds_m.max_m)},
                         {"centroid_m", Vec(r.instance.centroid_m)},
                         {"points", r.instance.points},
                         {"voxels", r.instance.voxels},
                         {"mean_confidence", r.instance.mean_confidence},
                         {"evidence", evidence}});
  }
  const json manifest = {{"format", "hazmap-labels/1"},
                         {"grids", kLabelGrids},
                         {"voxel_m", map.voxel_m},
                         {"voxels", map.voxels.size()},
                         {"views_per_voxel", map.views_per_voxel},
                         {"classes", classes},
                         {"instances", instances}};
  return storage::WriteFileAtomic(map_dir / kLabelManifest, manifest.dump(1) + "\n");
}

Result<std::optional<LabelManifest>> ReadLabelManifest(const std::filesystem::path& map_dir) {
  const std::filesystem::path path = map_dir / kLabelManifest;
  std::ifstream in(path);
  if (!in) return std::optional<LabelManifest>();
  std::stringstream text;
  text << in.rdbuf();
  LabelManifest m;
  try {
    const json j = json::parse(text.str());
    m.voxel_m = j.at("voxel_m");
    for (const json& c : j.at("classes")) {
      ingest::SurfaceClass sc;
      sc.id = c.at("id");
      sc.name = c.at("name");
      sc.colour = c.at("color");
      m.classes.push_back(sc);
    }
    for (const json& i : j.at("instances")) {
      storage::InstanceRecord r;
      r.instance.id = i.at("id");
      r.instance.label = i.at("label");
      r.class_name = i.at("class");
      r.instance.bounds_m = {VecOf(i.at("min_m")), VecOf(i.at("max_m"))};
      r.instance.centroid_m = VecOf(i.at("centroid_m"));
      r.instance.points = i.at("points");
      r.instance.voxels = i.at("voxels");
      r.instance.mean_confidence = i.at("mean_confidence");
      m.instances.push_back(std::move(r));
      std::vector<fusion::ImageEvidence> evidence;
      for (const json& e : i.at("evidence")) evidence.push_back(EvidenceOf(e));
      m.evidence.push_back(std::move(evidence));
    }
  } catch (const json::exception& e) {
    return DataLoss(path.string() + ": " + e.what());
  }
  return std::optional<LabelManifest>(std::move(m));
}

Result<fusion::LabelMap> ReadLabelGridsOf(const std::filesystem::path& map_dir) {
  std::error_code ec;
  if (!std::filesystem::exists(map_dir / kLabelGrids, ec))
    return FailedPrecondition("the map has no label layer (" + std::string(kLabelGrids) +
                              "): the session had no camera images, or fusion was off");
  return storage::ReadLabelGrids(map_dir / kLabelGrids);
}

std::vector<ClassTotals> SummariseClasses(const fusion::LabelMap& map) {
  std::map<uint16_t, ClassTotals> by;
  for (const fusion::LabelVoxel& v : map.voxels) {
    if (v.label == 0) continue;
    ClassTotals& t = by[v.label];
    const Eigen::Vector3d c = map.Center(v), half = Eigen::Vector3d::Constant(0.5 * map.voxel_m);
    if (t.voxels == 0) t.bounds_m = {c - half, c + half};
    t.label = v.label;
    ++t.voxels;
    t.points += v.label_points;
    t.mean_confidence += double(v.confidence) * double(v.label_points);
    t.bounds_m.min_m = t.bounds_m.min_m.cwiseMin(c - half);
    t.bounds_m.max_m = t.bounds_m.max_m.cwiseMax(c + half);
  }
  for (const fusion::LabelInstance& i : map.instances)
    if (by.count(i.label)) ++by[i.label].instances;
  std::vector<ClassTotals> out;
  for (auto& [label, t] : by) {
    if (t.points > 0) t.mean_confidence /= double(t.points);
    out.push_back(t);
  }
  return out;
}

}  // namespace hazmap::pipeline
