#include "clients/cli/offline.h"

#include <tbb/task_arena.h>

#include <array>
#include <chrono>
#include <cmath>
#include <regex>

#include "clients/cli/output.h"
#include "clients/lib/progress.h"
#include "eval/evaluate.h"
#include "ingest/importers.h"
#include "ingest/session.h"
#include "pipeline/map_render.h"
#include "pipeline/process_session.h"
#include "sim/simulate.h"

namespace hazmap::cli {

struct OfflineCommands {
  const client::ClientOptions* connection = nullptr;
  CLI::App* simulate = nullptr;
  CLI::App* process = nullptr;
  CLI::App* eval = nullptr;
  CLI::App* import = nullptr;
  CLI::App* import_balm = nullptr;
  CLI::App* import_gicp = nullptr;
  CLI::App* import_pcd = nullptr;
  CLI::App* import_rgbd = nullptr;
  CLI::App* import_gas = nullptr;
  CLI::App* import_glim = nullptr;
  CLI::App* import_kitti = nullptr;
  std::vector<std::string> files;
  std::string poses;
  ingest::PcdFramesOptions pcd_opt;
  ingest::RgbdOptions rgbd_opt;
  CLI::App* sample = nullptr;
  CLI::App* validate = nullptr;
  CLI::App* render = nullptr;
  pipeline::RenderOptions render_opt;
  std::vector<double> path_ends;
  std::string render_view = "top";
  std::vector<double> slab;

  std::string src, out_dir;
  std::string preset = "tiny";
  uint64_t seed = 1;
  uint32_t frames = 0;
  int threads = 0;
  int gas_sources = -1;
  bool no_camera = false, no_gas = false, no_imu = false;
  ingest::SampleSessionOptions sample_opt;
  std::string truth_dir, map_dir, session_id;
  pipeline::ProcessOptions process_opt;
  std::string process_options_json;
  eval::EvalOptions eval_opt;
};

namespace {

Interrupter WithBar(client::ProgressBar& bar) {
  Interrupter intr;
  intr.on_progress = [&bar](double f, std::string_view m) {
    if (!g_json) bar.Update(f, std::string(m));
  };
  return intr;
}

int RunSimulate(const OfflineCommands& c) {
  Result<sim::SimulateOptions> opt = sim::PresetOptions(c.preset);
  if (!opt.ok()) return Fail(opt.status());
  opt->seed = c.seed;
  if (c.frames) opt->frames = c.frames;
  opt->threads = c.threads;
  opt->camera = !c.no_camera;
  opt->gas = !c.no_gas;
  if (c.gas_sources >= 0) opt->gas_sources = c.gas_sources;
  opt->imu = !c.no_imu;
  client::ProgressBar bar("simulate");
  const auto t0 = std::chrono::steady_clock::now();
  Result<sim::SimulateSummary> s = sim::Simulate(*opt, c.out_dir, WithBar(bar));
  bar.Done();
  if (!s.ok()) return Fail(s.status());
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  char text[512];
  std::snprintf(text, sizeof text,
                "wrote %s: %u frames, %llu points (%llu outliers, %llu mixed), %u images, "
                "%.1f m walked in %.0f s; truth in %s/truth (%.1f s)",
                c.out_dir.c_str(), s->frames, (unsigned long long)s->points,
                (unsigned long long)s->outliers, (unsigned long long)s->mixed, s->images,
                s->walk_length_m, s->duration_s, c.out_dir.c_str(), secs);
  Say({{"session_dir", c.out_dir},
       {"preset", c.preset},
       {"seed", c.seed},
       {"frames", s->frames},
       {"points", s->points},
       {"outliers", s->outliers},
       {"mixed_pixels", s->mixed},
       {"images", s->images},
       {"imu_samples", s->imu_samples},
       {"gas_readings", s->gas_readings},
       {"walk_length_m", s->walk_length_m},
       {"duration_s", s->duration_s},
       {"primitives", s->primitives},
       {"compartments", s->compartments},
       {"observed_surface_points", s->observed_surface_points},
       {"seconds", secs}},
      text);
  return 0;
}

int RunProcess(const OfflineCommands& c) {
  Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(c.src);
  if (!info.ok()) return Fail(info.status());
  std::error_code ec;
  if (std::filesystem::exists(std::filesystem::path(c.out_dir) / pipeline::kPointsGrid, ec))
    return Fail(FailedPrecondition(c.out_dir + " already holds a map; choose a new --out"));
  std::vector<storage::FrameRecord> frames;
  for (size_t i = 0; i < info->frame_paths.size(); ++i)
    frames.push_back({uint32_t(i), info->frame_paths[i], info->trajectory[i]});
  client::ProgressBar bar("process");
  pipeline::JobProgress progress;
  progress.report = [&](std::string_view stage, double f, std::string_view msg) {
    if (!g_json) bar.Update(f, std::string(stage) + ": " + std::string(msg));
  };
  const auto t0 = std::chrono::steady_clock::now();
  pipeline::ProcessOptions options = c.process_opt;
  if (!c.process_options_json.empty()) {
    Result<pipeline::ProcessOptions> parsed =
        pipeline::ProcessOptionsFromJson(c.process_options_json, options);
    if (!parsed.ok()) return Fail(parsed.status());
    options = *parsed;
  }
  tbb::task_arena arena(c.threads > 0 ? c.threads : tbb::task_arena::automatic);
  Result<storage::MapRecord> map = Internal("not run");
  arena.execute(
      [&] { map = pipeline::ProcessSession(c.src, frames, c.out_dir, options, progress); });
  bar.Done();
  if (!map.ok()) return Fail(map.status());
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  Say({{"map_dir", c.out_dir},
       {"frames", frames.size()},
       {"points_in", info->total_points},
       {"points", map->point_count},
       {"seconds", secs}},
      "wrote " + c.out_dir + ": " + std::to_string(map->point_count) + " points from " +
          std::to_string(info->total_points) + " in " + std::to_string(frames.size()) +
          " frames (" + std::to_string(secs) + " s)");
  return 0;
}

// The whole map of a stored session, fetched box by box within the server's
// per-query limit.
Result<eval::MapProducts> FetchMap(const OfflineCommands& c) {
  client::Client cl(*c.connection);
  HAZMAP_ASSIGN_OR_RETURN(v1::Session s, cl.GetSession(c.session_id));
  if (!s.map().available())
    return FailedPrecondition("session " + c.session_id + " has no map yet (state " + s.state() +
                              "); wait for its processing job");
  eval::MapProducts m;
  m.stages.assign(s.map().stages().begin(), s.map().stages().end());
  m.denoised = std::find(m.stages.begin(), m.stages.end(), "denoise") != m.stages.end();
  const auto& lo = s.map().bounds_min_m();
  const auto& hi = s.map().bounds_max_m();
  std::vector<std::array<double, 6>> boxes = {{lo.x() - 0.0137, lo.y() - 0.0137, lo.z() - 0.0137,
                                               hi.x() + 0.0137, hi.y() + 0.0137, hi.z() + 0.0137}};
  while (!boxes.empty()) {
    const std::array<double, 6> b = boxes.back();
    boxes.pop_back();
    v1::PointsInRegionRequest req;
    req.set_session_id(c.session_id);
    auto* aabb = req.mutable_region()->mutable_aabb();
    aabb->mutable_min_m()->set_x(b[0]);
    aabb->mutable_min_m()->set_y(b[1]);
    aabb->mutable_min_m()->set_z(b[2]);
    // Half-open boxes: a point on a shared face belongs to one box only.
    aabb->mutable_max_m()->set_x(std::nextafter(b[3], -1e300));
    aabb->mutable_max_m()->set_y(std::nextafter(b[4], -1e300));
    aabb->mutable_max_m()->set_z(std::nextafter(b[5], -1e300));
    eval::MapProducts got;
    Status st = cl.PointsInRegion(req, [&](const v1::PointChunk& chunk) {
      const int points = chunk.xyz_m_size() / 3;
      for (int i = 0; i < points; ++i)
        got.points_m.emplace_back(chunk.xyz_m(3 * i), chunk.xyz_m(3 * i + 1),
                                  chunk.xyz_m(3 * i + 2));
      if (chunk.normal_size() == 3 * points)
        for (int i = 0; i < points; ++i)
          got.normal.emplace_back(chunk.normal(3 * i), chunk.normal(3 * i + 1),
                                  chunk.normal(3 * i + 2));
      if (chunk.rgb_size() == points)
        for (uint32_t c : chunk.rgb())
          got.rgb.push_back({uint8_t(c >> 16), uint8_t(c >> 8), uint8_t(c)});
      if (chunk.label_size() == points)
        for (uint32_t l : chunk.label()) got.label.push_back(uint16_t(l));
    });
    if (st.code() == StatusCode::kResourceExhausted) {  // too many points: split in eight
      const double mx = 0.5 * (b[0] + b[3]), my = 0.5 * (b[1] + b[4]), mz = 0.5 * (b[2] + b[5]);
      for (int k = 0; k < 8; ++k)
        boxes.push_back({k & 1 ? mx : b[0], k & 2 ? my : b[1], k & 4 ? mz : b[2], k & 1 ? b[3] : mx,
                         k & 2 ? b[4] : my, k & 4 ? b[5] : mz});
      continue;
    }
    HAZMAP_RETURN_IF_ERROR(st);
    m.points_m.insert(m.points_m.end(), got.points_m.begin(), got.points_m.end());
    m.normal.insert(m.normal.end(), got.normal.begin(), got.normal.end());
    m.rgb.insert(m.rgb.end(), got.rgb.begin(), got.rgb.end());
    m.label.insert(m.label.end(), got.label.begin(), got.label.end());
  }
  // An attribute only some boxes carried is not the map's.
  if (m.normal.size() != m.points_m.size()) m.normal.clear();
  if (m.rgb.size() != m.points_m.size()) m.rgb.clear();
  if (m.label.size() != m.points_m.size()) m.label.clear();
  return m;
}

void PrintEval(const nlohmann::json& j, const std::string& prefix = "") {
  for (const auto& [key, value] : j.items()) {
    const std::string name = prefix.empty() ? key : prefix + "." + key;
    if (value.is_object() && name != "labels.iou_masks_per_class" &&
        name != "labels.iou_fused_per_class")
      PrintEval(value, name);
    else
      std::cout << "  " << name << ": "
                << (value.is_string() ? value.get<std::string>() : value.dump()) << "\n";
  }
}

int RunEval(const OfflineCommands& c) {
  if (c.map_dir.empty() == c.session_id.empty())
    return Fail(InvalidArgument("give either --map MAPDIR or --session ID (with --server)"));
  Result<eval::MapProducts> map = c.map_dir.empty() ? FetchMap(c) : eval::LoadMapDir(c.map_dir);
  if (!map.ok()) return Fail(map.status());
  Result<nlohmann::json> report = eval::Evaluate(c.truth_dir, *map, c.eval_opt);
  if (!report.ok()) return Fail(report.status());
  if (g_json) {
    std::cout << JsonLine(*report) << "\n";
    return 0;
  }
  std::cout << "eval of " << (c.map_dir.empty() ? "session " + c.session_id : c.map_dir)
            << " against " << c.truth_dir << "/truth\n";
  nlohmann::json shown = *report;
  const nlohmann::json why = shown.value("unavailable", nlohmann::json::object());
  for (const auto& [name, reason] : why.items()) {
    // Replace each null by its reason for the text listing.
    nlohmann::json::json_pointer ptr("/" + std::regex_replace(name, std::regex("\\."), "/"));
    shown[ptr] = "not available (" + reason.get<std::string>() + ")";
  }
  shown.erase("unavailable");
  PrintEval(shown);
  return 0;
}

}  // namespace

std::shared_ptr<OfflineCommands> AddOfflineCommands(CLI::App& app,
                                                    const client::ClientOptions* connection) {
  auto c = std::make_shared<OfflineCommands>();
  c->connection = connection;
  c->simulate = app.add_subcommand("simulate", "write a simulated ship-interior session + truth");
  c->simulate->add_option("--preset", c->preset, "tiny | small | ship")->capture_default_str();
  c->simulate->add_option("--seed", c->seed)->capture_default_str();
  c->simulate->add_option("--out", c->out_dir, "new directory")->required();
  c->simulate->add_option("--frames", c->frames, "lidar frames (default: the preset's)");
  c->simulate->add_option("--threads", c->threads, "worker threads (0 = all cores)")
      ->check(CLI::Range(0, 1024));
  c->simulate->add_flag("--no-camera", c->no_camera, "no images or label masks");
  c->simulate->add_flag("--no-gas", c->no_gas, "no gas sensor");
  c->simulate
      ->add_option("--gas-sources", c->gas_sources,
                   "gas sources placed in compartments (default: the preset's)")
      ->check(CLI::Range(0, 8));
  c->simulate->add_flag("--no-imu", c->no_imu, "no IMU");

  c->process = app.add_subcommand("process", "run the processing pipeline on a session, offline");
  c->process->add_option("SESSION_DIR", c->src)->required();
  c->process->add_option("--out", c->out_dir, "map directory to write")->required();
  c->process->add_option("--voxel-size-m", c->process_opt.accumulate.voxel_size_m)
      ->capture_default_str();
  c->process->add_option("--threads", c->threads, "worker threads (0 = all cores)")
      ->check(CLI::Range(0, 1024));
  c->process->add_flag("!--no-deskew", c->process_opt.deskew, "skip motion compensation");
  c->process->add_flag("!--no-denoise", c->process_opt.denoise, "skip density-gradient denoising");
  c->process->add_flag("!--no-outliers", c->process_opt.remove_outliers,
                       "skip statistical outlier removal");
  c->process->add_flag("!--no-gas", c->process_opt.gas, "skip gas mapping");
  c->process->add_flag("!--no-fusion", c->process_opt.fusion,
                       "skip fusing image colours and labels (no label layer)");
  c->process->add_flag("!--no-evidence", c->process_opt.evidence,
                       "skip finding the images that show each instance");
  c->process->add_option("--options", c->process_options_json,
                         "processing options as JSON, the keys a job records in the catalog, "
                         "e.g. '{\"refine_iterations\": 30}'; applied after the flags");

  c->eval = app.add_subcommand("eval", "score a map against the simulator's ground truth");
  c->eval->fallthrough();  // --server, --token from the top level
  c->eval->add_option("--truth", c->truth_dir, "the `hazmap simulate` directory")->required();
  c->eval->add_option("--map", c->map_dir, "map directory from `hazmap process`");
  c->eval->add_option("--session", c->session_id, "a session stored on --server");
  c->eval->add_option("--completeness-radius-m", c->eval_opt.completeness_radius_m)
      ->capture_default_str();

  c->import = app.add_subcommand("import", "convert a recording into a session directory");
  c->import->require_subcommand(1);
  c->import->fallthrough();
  c->import_balm =
      c->import->add_subcommand("balm", "BALM benchmark_realworld (fullN.pcd + alidarPose.csv)");
  c->import_balm->add_option("SRC", c->src)->required();
  c->import_balm->add_option("--out", c->out_dir)->required();
  c->import_gicp =
      c->import->add_subcommand("gicp-pair", "fast_gicp scan pair (2 PCDs + relative.txt)");
  c->import_gicp->add_option("SRC", c->src)->required();
  c->import_gicp->add_option("--out", c->out_dir)->required();
  c->import_pcd = c->import->add_subcommand(
      "pcd", "PCD frames of one static sensor (e.g. PCL's Kinect captures); RGB-D gives images");
  c->import_pcd->add_option("FILES", c->files, "in recording order")->required();
  c->import_pcd->add_option("--out", c->out_dir)->required();
  c->import_pcd->add_option("--fx", c->pcd_opt.fx)->capture_default_str();
  c->import_pcd->add_option("--fy", c->pcd_opt.fy)->capture_default_str();
  c->import_pcd->add_option("--cx", c->pcd_opt.cx)->capture_default_str();
  c->import_pcd->add_option("--cy", c->pcd_opt.cy)->capture_default_str();
  c->import_rgbd = c->import->add_subcommand(
      "rgbd", "RGB-D sequence: image/, depth/ (16-bit PNG), scene/key.log (fountain_rgbd)");
  c->import_rgbd->add_option("SRC", c->src)->required();
  c->import_rgbd->add_option("--out", c->out_dir)->required();
  c->import_rgbd->add_option("--stride", c->rgbd_opt.stride_px, "use every n-th depth pixel")
      ->capture_default_str();
  c->import_gas = c->import->add_subcommand("dronepilot", "DronePilot gas flight CSV");
  c->import_gas->add_option("SRC", c->src, "the flight's .csv")->required();
  c->import_gas->add_option("--out", c->out_dir)->required();
  c->import_glim = c->import->add_subcommand(
      "glim", "GLIM-style dump: traj_lidar.txt + one cloud per pose (frames/*.pcd|*.bin)");
  c->import_glim->add_option("SRC", c->src)->required();
  c->import_glim->add_option("--out", c->out_dir)->required();
  c->import_kitti = c->import->add_subcommand(
      "kitti", "KITTI odometry sequence (velodyne/*.bin, times.txt, calib.txt)");
  c->import_kitti->add_option("SRC", c->src, "sequences/NN directory")->required();
  c->import_kitti->add_option("--poses", c->poses, "poses/NN.txt")->required();
  c->import_kitti->add_option("--out", c->out_dir)->required();

  c->sample = app.add_subcommand("sample", "write the hand-made sample session");
  c->sample->add_option("--out", c->out_dir)->required();
  c->sample->add_option("--seed", c->sample_opt.seed)->capture_default_str();
  c->sample->add_option("--frames", c->sample_opt.frames)->capture_default_str();

  c->validate = app.add_subcommand("validate", "check a session directory offline");
  c->validate->add_option("DIR", c->src)->required();

  c->render = app.add_subcommand("render",
                                 "PNG of a map directory: structure in grey, a layer (gas heat "
                                 "map, true colour, labels, confidence) over it");
  c->render->add_option("MAPDIR", c->map_dir, "from hazmap process, or DATA_DIR/sessions/ID/map")
      ->required();
  c->render->add_option("--out", c->out_dir, "output .png")->required();
  c->render
      ->add_option("--layer", c->render_opt.layer,
                   "gas | structure | colour | labels | confidence | skeleton")
      ->capture_default_str();
  c->render->add_option("--species", c->render_opt.species,
                        "gas species (default: one with a hotspot)");
  c->render->add_option("--view", c->render_view, "top (z slab) | section (y slab)")
      ->capture_default_str();
  c->render->add_option("--slab", c->slab, "LO HI, m: z range (top) or y range (section)")
      ->expected(2);
  c->render->add_option("--px-per-m", c->render_opt.pixels_per_m)->capture_default_str();
  c->render->add_option("--floor", c->render_opt.floor_z_m,
                        "skeleton: the deck's floor height (world z, m)");
  c->render->add_option("--path", c->path_ends, "skeleton: draw a safe path X0 Y0 X1 Y1 (m)")
      ->expected(4);
  c->render->add_option("--clearance", c->render_opt.path_clearance_m, "skeleton: the path's (m)")
      ->capture_default_str();
  return c;
}

std::optional<int> RunOfflineCommand(const OfflineCommands& c) {
  if (*c.simulate) return RunSimulate(c);
  if (*c.process) return RunProcess(c);
  if (*c.eval) return RunEval(c);
  if (*c.import || *c.sample) {
    client::ProgressBar bar("import");
    const Interrupter intr = WithBar(bar);
    Status s;
    if (*c.sample) {
      s = ingest::WriteSampleSession(c.out_dir, c.sample_opt);
    } else if (*c.import_balm) {
      s = ingest::ImportBalm(c.src, c.out_dir, intr);
    } else if (*c.import_gicp) {
      s = ingest::ImportGicpPair(c.src, c.out_dir);
    } else if (*c.import_pcd) {
      s = ingest::ImportPcdFrames({c.files.begin(), c.files.end()}, c.out_dir, c.pcd_opt);
    } else if (*c.import_rgbd) {
      s = ingest::ImportRgbdSequence(c.src, c.out_dir, c.rgbd_opt, intr);
    } else if (*c.import_gas) {
      s = ingest::ImportDronePilotGas(c.src, c.out_dir);
    } else if (*c.import_glim) {
      s = ingest::ImportGlimDump(c.src, c.out_dir, intr);
    } else {
      s = ingest::ImportKitti(c.src, c.poses, c.out_dir, intr);
    }
    bar.Done();
    if (!s.ok()) return Fail(s);
    Say({{"session_dir", c.out_dir}}, "wrote session " + c.out_dir);
    return 0;
  }
  if (*c.render) {
    pipeline::RenderOptions o = c.render_opt;
    if (c.render_view != "top" && c.render_view != "section")
      return Fail(InvalidArgument("render: --view is top or section, not '" + c.render_view + "'"));
    o.view = c.render_view == "top" ? pipeline::RenderView::kTop : pipeline::RenderView::kSection;
    if (c.slab.size() == 2) o.slab_lo_m = c.slab[0], o.slab_hi_m = c.slab[1];
    if (c.path_ends.size() == 4)
      o.path_ends_m = {{c.path_ends[0], c.path_ends[1]}, {c.path_ends[2], c.path_ends[3]}};
    Result<pipeline::RenderResult> r = pipeline::RenderMap(c.map_dir, c.out_dir, o);
    if (!r.ok()) return Fail(r.status());
    Say({{"out", c.out_dir},
         {"width_px", r->width_px},
         {"height_px", r->height_px},
         {"pixels_per_m", r->pixels_per_m},
         {"points", r->points_drawn},
         {"species", r->species},
         {"value_range", {r->value_lo, r->value_hi}},
         {"hotspots", r->hotspots},
         {"voxels", r->voxels_drawn},
         {"classes", r->classes},
         {"compartments", r->compartments},
         {"openings", r->openings},
         {"path_length_m", r->path_length_m}},
        "wrote " + c.out_dir + " (" + std::to_string(r->width_px) + " x " +
            std::to_string(r->height_px) + " px, " + std::to_string(r->points_drawn) + " points" +
            (r->species.empty()
                 ? ""
                 : ", " + r->species + ", " + std::to_string(r->hotspots) + " hotspots") +
            ")");
    return 0;
  }
  if (*c.validate) {
    Result<ingest::SessionInfo> info = ingest::ValidateSessionDir(c.src);
    if (!info.ok()) return Fail(info.status());
    Say({{"ship", info->manifest.ship},
         {"session", info->manifest.session},
         {"frames", info->frame_paths.size()},
         {"points", info->total_points},
         {"bytes", info->raw_bytes}},
        c.src + ": valid " + ingest::kSessionFormat + ", " +
            std::to_string(info->frame_paths.size()) + " frames, " +
            std::to_string(info->total_points) + " points, " + Bytes(info->raw_bytes));
    return 0;
  }
  return std::nullopt;
}

}  // namespace hazmap::cli
