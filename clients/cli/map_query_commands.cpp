#include "clients/cli/map_query_commands.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "clients/cli/output.h"
#include "clients/cli/proto_output.h"
#include "clients/lib/ply.h"

namespace hazmap::cli {

namespace pb = hazmap::v1;

struct MapQueryCommands {
  CLI::App *points = nullptr, *visible = nullptr, *gas = nullptr;
  CLI::Option *pose_opt = nullptr, *stamp_opt = nullptr, *threshold_opt = nullptr,
              *min_volume_opt = nullptr;
  std::string session_id, out_path, species;
  std::vector<double> box;
  uint64_t max_points = 0;
  int64_t pose_index = -1;
  double pose_stamp = -1, max_range = 0, timeout_s = 60;
  double gas_threshold = 0, gas_min_volume = 0;
  std::vector<std::string> sample_at;
};

namespace {

// A chunk's points and attributes appended to those of a PLY.
void AppendChunk(const pb::PointChunk& chunk, client::PlyPoints& points) {
  points.xyz.insert(points.xyz.end(), chunk.xyz_m().begin(), chunk.xyz_m().end());
  points.intensity.insert(points.intensity.end(), chunk.intensity().begin(),
                          chunk.intensity().end());
  points.normal.insert(points.normal.end(), chunk.normal().begin(), chunk.normal().end());
  points.rgb.insert(points.rgb.end(), chunk.rgb().begin(), chunk.rgb().end());
  points.label.insert(points.label.end(), chunk.label().begin(), chunk.label().end());
  points.label_confidence.insert(points.label_confidence.end(), chunk.label_confidence().begin(),
                                 chunk.label_confidence().end());
}

int RunQueryGas(client::Client& c, const std::string& session_id, const std::string& species,
                bool has_threshold, double threshold, bool has_min_volume, double min_volume,
                const std::vector<std::string>& at) {
  if (!at.empty()) {
    pb::SampleGasRequest req;
    req.set_session_id(session_id);
    if (!species.empty()) req.add_species(species);
    for (const std::string& text : at) {
      double x, y, z;
      char tail;
      if (std::sscanf(text.c_str(), "%lf,%lf,%lf%c", &x, &y, &z, &tail) != 3)
        return Fail(
            InvalidArgument("--at '" + text + "': expected x,y,z in metres, e.g. 3.5,-1,1.2"));
      pb::Vec3* p = req.add_points_m();
      p->set_x(x), p->set_y(y), p->set_z(z);
    }
    Result<pb::SampleGasResponse> r = c.SampleGas(req);
    if (!r.ok()) return Fail(r.status());
    if (g_json) {
      std::cout << Json(*r) << "\n";
      return 0;
    }
    for (const pb::GasSamples& g : r->samples())
      for (int i = 0; i < g.mean_size(); ++i)
        std::printf("%-10s at %-24s mean %8.2f %s  sd %7.2f  confidence %.2f\n",
                    g.species().c_str(), Xyz(req.points_m(i)).c_str(), g.mean(i), g.unit().c_str(),
                    std::sqrt(std::max(0.f, g.variance(i))), g.confidence(i));
    return 0;
  }
  pb::GasHotspotsRequest req;
  req.set_session_id(session_id);
  req.set_species(species);
  if (has_threshold) req.set_threshold(threshold);
  if (has_min_volume) req.set_min_volume_m3(min_volume);
  Result<pb::GasHotspotsResponse> r = c.GasHotspots(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  for (const pb::GasSpecies& s : r->species())
    std::printf("%s: background %.2f %s, noise %.2f, %llu cells of %.2f m, lag T90 %.0f s\n",
                s.name().c_str(), s.background(), s.unit().c_str(), s.noise(),
                static_cast<unsigned long long>(s.cells()), s.cell_m(), s.t90_s());
  if (r->hotspots_size() == 0) std::printf("no hotspots\n");
  for (const pb::GasHotspot& h : r->hotspots())
    std::printf(
        "hotspot %s #%u: source at %s +- %.2f m (%.0f fitted), peak %.1f at %s, %.2f m³ above "
        "%.1f, %d readings, confidence %.2f\n",
        h.species().c_str(), h.rank(), Xyz(h.source_m()).c_str(), h.source_uncertainty_m(),
        h.source_value(), h.peak_value(), Xyz(h.peak_cell_m()).c_str(), h.volume_m3(),
        h.threshold(), h.readings_size(), h.confidence());
  return 0;
}

}  // namespace

std::shared_ptr<MapQueryCommands> AddMapQueryCommands(CLI::App& query) {
  auto c = std::make_shared<MapQueryCommands>();
  c->points = query.add_subcommand("points", "map points in a box, to a binary PLY");
  c->points->add_option("--session", c->session_id)->required();
  c->points->add_option("--box", c->box, "x0 y0 z0 x1 y1 z1 (world frame, m)")
      ->expected(6)
      ->required();
  c->points->add_option("--out", c->out_path, "output .ply")->required();
  c->points->add_option("--max-points", c->max_points,
                        "cut the reply after N points (0 = server limit)");

  c->visible = query.add_subcommand("visible",
                                    "the map points a pose saw (its lidar frame's visible volume)");
  c->visible->add_option("--session", c->session_id)->required();
  c->pose_opt = c->visible->add_option("--pose", c->pose_index, "lidar frame index");
  c->stamp_opt =
      c->visible->add_option("--stamp", c->pose_stamp, "any time, s (e.g. a camera image's)");
  c->pose_opt->excludes(c->stamp_opt);
  c->visible->add_option("--max-range", c->max_range, "m (0 = the lidar's range)");
  c->visible->add_option("--timeout", c->timeout_s, "s: the server stops the work after this")
      ->capture_default_str();
  c->visible->add_option("--out", c->out_path, "output .ply")->required();

  c->gas = query.add_subcommand(
      "gas", "gas hotspots (fitted source, extent, confidence), or concentrations --at points");
  c->gas->add_option("--session", c->session_id)->required();
  c->gas->add_option("--species", c->species, "e.g. CH4 or CH4_ppm (default: all)");
  c->threshold_opt =
      c->gas->add_option("--threshold", c->gas_threshold,
                         "hot above this, in the species' unit (default: background + 8 noise)");
  c->min_volume_opt = c->gas->add_option("--min-volume", c->gas_min_volume, "m³ a hotspot needs");
  c->gas->add_option("--at", c->sample_at,
                     "x,y,z (m, world): sample the maps there instead (repeat)");
  return c;
}

std::optional<int> RunMapQueryCommand(const MapQueryCommands& o, client::Client& c) {
  if (*o.points) {
    pb::PointsInRegionRequest req;
    req.set_session_id(o.session_id);
    req.set_max_points(o.max_points);
    auto* aabb = req.mutable_region()->mutable_aabb();
    aabb->mutable_min_m()->set_x(o.box[0]);
    aabb->mutable_min_m()->set_y(o.box[1]);
    aabb->mutable_min_m()->set_z(o.box[2]);
    aabb->mutable_max_m()->set_x(o.box[3]);
    aabb->mutable_max_m()->set_y(o.box[4]);
    aabb->mutable_max_m()->set_z(o.box[5]);
    client::PlyPoints points;
    uint64_t total = 0;
    bool truncated = false;
    std::vector<std::string> attributes;
    Status s = c.PointsInRegion(req, [&](const pb::PointChunk& chunk) {
      if (chunk.attributes_size() || chunk.total_points()) {
        total = chunk.total_points();
        attributes.assign(chunk.attributes().begin(), chunk.attributes().end());
      }
      AppendChunk(chunk, points);
      truncated = truncated || chunk.truncated();
    });
    if (!s.ok()) return Fail(s);
    if (Status w = client::WritePly(o.out_path, points); !w.ok()) return Fail(w);
    if (g_json) {
      std::cout << JsonLine({{"points", points.size()},
                             {"total_points", total},
                             {"truncated", truncated},
                             {"attributes", attributes},
                             {"out", o.out_path}})
                << "\n";
    } else {
      std::cout << "wrote " << points.size() << " points to " << o.out_path
                << (truncated
                        ? " (cut at --max-points; the box holds " + std::to_string(total) + ")"
                        : "")
                << "\n";
    }
    return 0;
  }
  if (*o.gas)
    return RunQueryGas(c, o.session_id, o.species, o.threshold_opt->count() > 0, o.gas_threshold,
                       o.min_volume_opt->count() > 0, o.gas_min_volume, o.sample_at);
  if (*o.visible) {
    if (o.pose_opt->count() == 0 && o.stamp_opt->count() == 0)
      return Fail(InvalidArgument("query visible: give --pose FRAME or --stamp SECONDS"));
    pb::VisiblePointsRequest req;
    req.set_session_id(o.session_id);
    if (o.pose_opt->count())
      req.set_frame_index(static_cast<uint32_t>(o.pose_index));
    else
      req.set_stamp_s(o.pose_stamp);
    req.set_max_range_m(o.max_range);
    client::PlyPoints points;
    pb::VisiblePointsChunk header;
    uint64_t tested = 0;
    const auto t0 = std::chrono::steady_clock::now();
    Status s = c.VisiblePoints(req, o.timeout_s, [&](const pb::VisiblePointsChunk& chunk) {
      if (chunk.t_world_lidar_size() == 16) header = chunk;
      if (chunk.points().last()) tested = chunk.tested_points();
      AppendChunk(chunk.points(), points);
    });
    if (!s.ok()) return Fail(s);
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (Status w = client::WritePly(o.out_path, points); !w.ok()) return Fail(w);
    std::vector<double> T(header.t_world_lidar().begin(), header.t_world_lidar().end());
    Say({{"points", points.size()},
         {"tested_points", tested},
         {"frame_index", header.frame_index()},
         {"frame_stamp_s", header.frame_stamp_s()},
         {"stamp_s", header.stamp_s()},
         {"T_world_lidar", T},
         {"refined_trajectory", header.refined_trajectory()},
         {"seconds", secs},
         {"out", o.out_path}},
        "wrote " + std::to_string(points.size()) + " visible points (of " + std::to_string(tested) +
            " tested) from frame " + std::to_string(header.frame_index()) + " to " + o.out_path);
    return 0;
  }
  return std::nullopt;
}

}  // namespace hazmap::cli
