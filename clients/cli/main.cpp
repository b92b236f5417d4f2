// hazmap: the command-line client. Server commands speak gRPC through the
// client library; offline commands (clients/cli/offline.cpp) call the libraries.
#include <google/protobuf/util/json_util.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <nlohmann/json.hpp>

#include "clients/cli/ihm_commands.h"
#include "clients/cli/label_queries.h"
#include "clients/cli/map_export.h"
#include "clients/cli/offline.h"
#include "clients/cli/output.h"
#include "clients/cli/plan_commands.h"
#include "clients/cli/proto_output.h"
#include "clients/lib/client.h"
#include "clients/lib/ply.h"
#include "clients/lib/progress.h"

namespace {

using namespace hazmap;
using namespace hazmap::cli;
namespace pb = hazmap::v1;

std::string Env(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? v : fallback;
}

void PrintJob(const pb::Job& j) {
  std::cout << "job " << j.job_id() << "  session " << j.session_id() << "  " << j.state() << "  "
            << j.stage() << " " << static_cast<int>(j.fraction() * 100) << "%  " << j.message()
            << (j.error().empty() ? "" : "  error: " + j.error()) << "\n";
}

void PrintSession(const pb::Session& s) {
  std::cout << s.session_id() << "  ship=" << s.ship() << "  name=" << s.name()
            << "  state=" << s.state() << "  frames=" << s.frame_count()
            << "  raw=" << Bytes(s.raw_bytes());
  if (s.map().available()) {
    const auto& m = s.map();
    std::cout << "\n    map: " << m.point_count() << " points at " << m.voxel_size_m()
              << " m, bounds [" << m.bounds_min_m().x() << ", " << m.bounds_min_m().y() << ", "
              << m.bounds_min_m().z() << "] .. [" << m.bounds_max_m().x() << ", "
              << m.bounds_max_m().y() << ", " << m.bounds_max_m().z() << "] m";
    if (m.attributes_size() > 0) {
      std::cout << ", attributes:";
      for (const auto& a : m.attributes()) std::cout << " " << a;
    }
  }
  std::cout << "\n";
}

Result<pb::Job> Watch(client::Client& c, const std::string& job_id) {
  client::ProgressBar bar("process");
  auto job = c.WatchJob(job_id, [&](const pb::Job& j) {
    if (!g_json) bar.Update(j.fraction(), j.stage() + ": " + j.message());
  });
  bar.Done();
  return job;
}

int Finished(const Result<pb::Job>& job) {
  if (!job.ok()) return Fail(job.status());
  if (g_json) {
    std::cout << Json(*job) << "\n";
  } else {
    PrintJob(*job);
  }
  return job->state() == "succeeded" ? 0 : 1;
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

int main(int argc, char** argv) {
  CLI::App app{"hazmap - client of the hazmap spatial hazard database"};
  app.require_subcommand(1);
  app.fallthrough();  // global flags (--json, --server) may follow the subcommand
  client::ClientOptions copt;
  copt.server = Env("HAZMAP_SERVER", copt.server);
  copt.token = Env("HAZMAP_TOKEN", "");
  app.add_option("--server", copt.server, "HOST:PORT of hazmapd (env HAZMAP_SERVER)")
      ->capture_default_str();
  app.add_option("--token", copt.token, "bearer token (env HAZMAP_TOKEN)");
  app.add_option("--tls-ca", copt.tls_ca, "PEM CA certificate: use TLS");
  app.add_flag("--json", g_json, "machine-readable output");

  auto* health = app.add_subcommand("health", "is the server serving?");

  std::string upload_dir;
  bool wait = false;
  auto* upload = app.add_subcommand("upload", "upload a session directory (resumes)");
  upload->add_option("DIR", upload_dir, "session directory")->required();
  upload->add_flag("--wait", wait, "follow the processing job to its end");

  std::string job_id;
  auto* jobs = app.add_subcommand("jobs", "processing jobs");
  jobs->require_subcommand(1);
  jobs->fallthrough();
  auto* jobs_watch = jobs->add_subcommand("watch", "follow a job with a progress bar");
  jobs_watch->add_option("JOB", job_id)->required();
  auto* jobs_show = jobs->add_subcommand("show", "one job");
  jobs_show->add_option("JOB", job_id)->required();
  auto* jobs_cancel = jobs->add_subcommand("cancel", "cancel a job");
  jobs_cancel->add_option("JOB", job_id)->required();

  std::string session_id, ship;
  auto* sessions = app.add_subcommand("sessions", "stored sessions");
  sessions->require_subcommand(1);
  sessions->fallthrough();
  auto* s_list = sessions->add_subcommand("list", "all sessions");
  s_list->add_option("--ship", ship, "only this ship");
  auto* s_show = sessions->add_subcommand("show", "one session and its map");
  s_show->add_option("SESSION", session_id)->required();
  auto* s_delete = sessions->add_subcommand("delete", "delete a session and its map (admin)");
  s_delete->add_option("SESSION", session_id)->required();

  std::vector<double> box;
  std::string out_path;
  uint64_t max_points = 0;
  auto* query = app.add_subcommand("query", "spatial queries");
  query->require_subcommand(1);
  query->fallthrough();
  auto* q_points = query->add_subcommand("points", "map points in a box, to a binary PLY");
  q_points->add_option("--session", session_id)->required();
  q_points->add_option("--box", box, "x0 y0 z0 x1 y1 z1 (world frame, m)")->expected(6)->required();
  q_points->add_option("--out", out_path, "output .ply")->required();
  q_points->add_option("--max-points", max_points,
                       "cut the reply after N points (0 = server limit)");

  int64_t pose_index = -1;
  double pose_stamp = -1, max_range = 0, timeout_s = 60;
  auto* q_visible = query->add_subcommand(
      "visible", "the map points a pose saw (its lidar frame's visible volume)");
  q_visible->add_option("--session", session_id)->required();
  auto* pose_opt = q_visible->add_option("--pose", pose_index, "lidar frame index");
  auto* stamp_opt =
      q_visible->add_option("--stamp", pose_stamp, "any time, s (e.g. a camera image's)");
  pose_opt->excludes(stamp_opt);
  q_visible->add_option("--max-range", max_range, "m (0 = the lidar's range)");
  q_visible->add_option("--timeout", timeout_s, "s: the server stops the work after this")
      ->capture_default_str();
  q_visible->add_option("--out", out_path, "output .ply")->required();

  std::string species;
  double gas_threshold = 0, gas_min_volume = 0;
  std::vector<std::string> sample_at;
  auto* q_gas = query->add_subcommand(
      "gas", "gas hotspots (fitted source, extent, confidence), or concentrations --at points");
  q_gas->add_option("--session", session_id)->required();
  q_gas->add_option("--species", species, "e.g. CH4 or CH4_ppm (default: all)");
  auto* threshold_opt =
      q_gas->add_option("--threshold", gas_threshold,
                        "hot above this, in the species' unit (default: background + 8 noise)");
  auto* min_volume_opt = q_gas->add_option("--min-volume", gas_min_volume, "m³ a hotspot needs");
  q_gas->add_option("--at", sample_at, "x,y,z (m, world): sample the maps there instead (repeat)");

  const std::shared_ptr<LabelCommands> label_commands = AddLabelCommands(*query);
  const std::shared_ptr<OfflineCommands> offline = AddOfflineCommands(app, &copt);
  const std::shared_ptr<ExportCommand> export_command = AddExportCommand(app);
  const std::shared_ptr<PlanCommands> plan_commands = AddPlanCommands(app);
  const std::shared_ptr<IhmCommands> ihm_commands = AddIhmCommands(app);

  CLI11_PARSE(app, argc, argv);

  if (std::optional<int> rc = RunOfflineCommand(*offline)) return *rc;
  if (std::optional<int> rc = RunExportCommand(*export_command)) return *rc;
  if (std::optional<int> rc = RunIhmOfflineCommand(*ihm_commands)) return *rc;

  client::Client c(copt);
  if (*health) {
    Result<bool> ok = c.Health();
    if (!ok.ok()) return Fail(ok.status());
    Say({{"serving", *ok}}, (*ok ? "SERVING " : "NOT_SERVING ") + copt.server);
    return *ok ? 0 : 1;
  }
  if (*upload) {
    client::ProgressBar bar("upload");
    client::UploadOptions uopt;
    uopt.on_progress = [&](uint64_t done, uint64_t total, const std::string& file) {
      if (!g_json)
        bar.Update(total ? double(done) / double(total) : 1.0,
                   Bytes(done) + "/" + Bytes(total) + " " + file);
    };
    Result<client::UploadResult> r = c.Upload(upload_dir, uopt);
    bar.Done();
    if (!r.ok()) return Fail(r.status());
    if (!g_json) {
      std::cout << "uploaded " << Bytes(r->total_bytes)
                << (r->resumed_from_bytes ? " (resumed at " + Bytes(r->resumed_from_bytes) + ")"
                                          : "")
                << ": session " << r->commit.session_id() << ", job " << r->commit.job_id() << "\n";
    }
    if (!wait) {
      if (g_json) std::cout << Json(r->commit) << "\n";
      return 0;
    }
    const int rc = Finished(Watch(c, r->commit.job_id()));
    if (rc == 0 && !g_json) {
      Result<pb::Session> s = c.GetSession(r->commit.session_id());
      if (!s.ok()) return Fail(s.status());
      PrintSession(*s);
    }
    return rc;
  }
  if (*jobs_watch) return Finished(Watch(c, job_id));
  if (*jobs_show || *jobs_cancel) {
    Result<pb::Job> j = *jobs_show ? c.GetJob(job_id) : c.CancelJob(job_id);
    if (!j.ok()) return Fail(j.status());
    if (g_json)
      std::cout << Json(*j) << "\n";
    else
      PrintJob(*j);
    return 0;
  }
  if (*s_list) {
    Result<pb::ListSessionsResponse> list = c.ListSessions(ship);
    if (!list.ok()) return Fail(list.status());
    if (g_json) {
      std::cout << Json(*list) << "\n";
    } else {
      if (list->sessions_size() == 0) std::cout << "no sessions\n";
      for (const auto& s : list->sessions()) PrintSession(s);
    }
    return 0;
  }
  if (*s_show) {
    Result<pb::Session> s = c.GetSession(session_id);
    if (!s.ok()) return Fail(s.status());
    if (g_json)
      std::cout << Json(*s) << "\n";
    else
      PrintSession(*s);
    return 0;
  }
  if (*s_delete) {
    Status s = c.DeleteSession(session_id);
    if (!s.ok()) return Fail(s);
    Say({{"deleted", session_id}}, "deleted session " + session_id);
    return 0;
  }
  if (*q_points) {
    pb::PointsInRegionRequest req;
    req.set_session_id(session_id);
    req.set_max_points(max_points);
    auto* aabb = req.mutable_region()->mutable_aabb();
    aabb->mutable_min_m()->set_x(box[0]);
    aabb->mutable_min_m()->set_y(box[1]);
    aabb->mutable_min_m()->set_z(box[2]);
    aabb->mutable_max_m()->set_x(box[3]);
    aabb->mutable_max_m()->set_y(box[4]);
    aabb->mutable_max_m()->set_z(box[5]);
    client::PlyPoints points;
    uint64_t total = 0;
    bool truncated = false;
    std::vector<std::string> attributes;
    Status s = c.PointsInRegion(req, [&](const pb::PointChunk& chunk) {
      if (chunk.attributes_size() || chunk.total_points()) {
        total = chunk.total_points();
        attributes.assign(chunk.attributes().begin(), chunk.attributes().end());
      }
      points.xyz.insert(points.xyz.end(), chunk.xyz_m().begin(), chunk.xyz_m().end());
      points.intensity.insert(points.intensity.end(), chunk.intensity().begin(),
                              chunk.intensity().end());
      points.normal.insert(points.normal.end(), chunk.normal().begin(), chunk.normal().end());
      points.rgb.insert(points.rgb.end(), chunk.rgb().begin(), chunk.rgb().end());
      points.label.insert(points.label.end(), chunk.label().begin(), chunk.label().end());
      points.label_confidence.insert(points.label_confidence.end(),
                                     chunk.label_confidence().begin(),
                                     chunk.label_confidence().end());
      truncated = truncated || chunk.truncated();
    });
    if (!s.ok()) return Fail(s);
    if (Status w = client::WritePly(out_path, points); !w.ok()) return Fail(w);
    if (g_json) {
      std::cout << JsonLine({{"points", points.size()},
                             {"total_points", total},
                             {"truncated", truncated},
                             {"attributes", attributes},
                             {"out", out_path}})
                << "\n";
    } else {
      std::cout << "wrote " << points.size() << " points to " << out_path
                << (truncated
                        ? " (cut at --max-points; the box holds " + std::to_string(total) + ")"
                        : "")
                << "\n";
    }
    return 0;
  }
  if (std::optional<int> rc = RunLabelCommand(*label_commands, c)) return *rc;
  if (std::optional<int> rc = RunPlanCommand(*plan_commands, c)) return *rc;
  if (std::optional<int> rc = RunIhmCommand(*ihm_commands, c)) return *rc;
  if (*q_gas)
    return RunQueryGas(c, session_id, species, threshold_opt->count() > 0, gas_threshold,
                       min_volume_opt->count() > 0, gas_min_volume, sample_at);
  if (*q_visible) {
    if (pose_opt->count() == 0 && stamp_opt->count() == 0)
      return Fail(InvalidArgument("query visible: give --pose FRAME or --stamp SECONDS"));
    pb::VisiblePointsRequest req;
    req.set_session_id(session_id);
    if (pose_opt->count())
      req.set_frame_index(static_cast<uint32_t>(pose_index));
    else
      req.set_stamp_s(pose_stamp);
    req.set_max_range_m(max_range);
    client::PlyPoints points;
    pb::VisiblePointsChunk header;
    uint64_t tested = 0;
    const auto t0 = std::chrono::steady_clock::now();
    Status s = c.VisiblePoints(req, timeout_s, [&](const pb::VisiblePointsChunk& chunk) {
      if (chunk.t_world_lidar_size() == 16) header = chunk;
      if (chunk.points().last()) tested = chunk.tested_points();
      points.xyz.insert(points.xyz.end(), chunk.points().xyz_m().begin(),
                        chunk.points().xyz_m().end());
      points.intensity.insert(points.intensity.end(), chunk.points().intensity().begin(),
                              chunk.points().intensity().end());
      points.normal.insert(points.normal.end(), chunk.points().normal().begin(),
                           chunk.points().normal().end());
      const pb::PointChunk& pc = chunk.points();
      points.rgb.insert(points.rgb.end(), pc.rgb().begin(), pc.rgb().end());
      points.label.insert(points.label.end(), pc.label().begin(), pc.label().end());
      points.label_confidence.insert(points.label_confidence.end(), pc.label_confidence().begin(),
                                     pc.label_confidence().end());
    });
    if (!s.ok()) return Fail(s);
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (Status w = client::WritePly(out_path, points); !w.ok()) return Fail(w);
    std::vector<double> T(header.t_world_lidar().begin(), header.t_world_lidar().end());
    Say({{"points", points.size()},
         {"tested_points", tested},
         {"frame_index", header.frame_index()},
         {"frame_stamp_s", header.frame_stamp_s()},
         {"stamp_s", header.stamp_s()},
         {"T_world_lidar", T},
         {"refined_trajectory", header.refined_trajectory()},
         {"seconds", secs},
         {"out", out_path}},
        "wrote " + std::to_string(points.size()) + " visible points (of " + std::to_string(tested) +
            " tested) from frame " + std::to_string(header.frame_index()) + " to " + out_path);
    return 0;
  }
  return 0;
}
