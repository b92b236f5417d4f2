#include "clients/cli/offline.h"

#include <chrono>

#include "clients/cli/output.h"
#include "clients/lib/progress.h"
#include "ingest/importers.h"
#include "ingest/session.h"
#include "sim/simulate.h"

namespace hazmap::cli {

struct OfflineCommands {
  CLI::App* simulate = nullptr;
  CLI::App* import = nullptr;
  CLI::App* import_balm = nullptr;
  CLI::App* sample = nullptr;
  CLI::App* validate = nullptr;

  std::string src, out_dir;
  std::string preset = "tiny";
  uint64_t seed = 1;
  uint32_t frames = 0;
  int threads = 0;
  bool no_camera = false, no_gas = false, no_imu = false;
  ingest::SampleSessionOptions sample_opt;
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

}  // namespace

std::shared_ptr<OfflineCommands> AddOfflineCommands(CLI::App& app) {
  auto c = std::make_shared<OfflineCommands>();
  c->simulate = app.add_subcommand("simulate", "write a simulated ship-interior session + truth");
  c->simulate->add_option("--preset", c->preset, "tiny | small | ship")->capture_default_str();
  c->simulate->add_option("--seed", c->seed)->capture_default_str();
  c->simulate->add_option("--out", c->out_dir, "new directory")->required();
  c->simulate->add_option("--frames", c->frames, "lidar frames (default: the preset's)");
  c->simulate->add_option("--threads", c->threads, "worker threads (0 = all cores)");
  c->simulate->add_flag("--no-camera", c->no_camera, "no images or label masks");
  c->simulate->add_flag("--no-gas", c->no_gas, "no gas sensor");
  c->simulate->add_flag("--no-imu", c->no_imu, "no IMU");

  c->import = app.add_subcommand("import", "convert a recording into a session directory");
  c->import->require_subcommand(1);
  c->import->fallthrough();
  c->import_balm =
      c->import->add_subcommand("balm", "BALM benchmark_realworld (fullN.pcd + alidarPose.csv)");
  c->import_balm->add_option("SRC", c->src)->required();
  c->import_balm->add_option("--out", c->out_dir)->required();

  c->sample = app.add_subcommand("sample", "write the hand-made sample session");
  c->sample->add_option("--out", c->out_dir)->required();
  c->sample->add_option("--seed", c->sample_opt.seed)->capture_default_str();
  c->sample->add_option("--frames", c->sample_opt.frames)->capture_default_str();

  c->validate = app.add_subcommand("validate", "check a session directory offline");
  c->validate->add_option("DIR", c->src)->required();
  return c;
}

std::optional<int> RunOfflineCommand(const OfflineCommands& c) {
  if (*c.simulate) return RunSimulate(c);
  if (*c.import || *c.sample) {
    client::ProgressBar bar("import");
    Status s = *c.sample ? ingest::WriteSampleSession(c.out_dir, c.sample_opt)
                         : ingest::ImportBalm(c.src, c.out_dir, WithBar(bar));
    bar.Done();
    if (!s.ok()) return Fail(s);
    Say({{"session_dir", c.out_dir}}, "wrote session " + c.out_dir);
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
