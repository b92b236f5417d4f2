// hazmap-bench: benchmark figures, ours and the reference libraries' side by
// side in the same run. Prints a summary, or everything with --json.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>
#include <thread>

#include "bench/fusion_bench.h"
#include "bench/gas_bench.h"
#include "bench/planes_bench.h"
#include "bench/planning_bench.h"
#include "bench/queries_bench.h"
#include "bench/reconstruction_bench.h"
#include "bench/visibility_bench.h"

namespace {

// The value after "key :" on the first line of a /proc file that starts with
// key, or "" when there is none.
std::string ProcField(const char* file, const std::string& key) {
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);) {
    if (line.compare(0, key.size(), key) != 0) continue;
    const size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    const size_t first = line.find_first_not_of(" \t", colon + 1);
    return first == std::string::npos ? "" : line.substr(first);
  }
  return "";
}

// The machine the figures were measured on, in every result: ratios to the
// baselines depend on it (Open3D ran 1.2-1.6x faster on a 2-vCPU Xeon than on
// a 2-vCPU EPYC, docs/BENCHMARKS.md).
nlohmann::json Machine() {
  const std::string flags = " " + ProcField("/proc/cpuinfo", "flags") + " ";
  const auto has = [&](const char* f) {
    return flags.find(std::string(" ") + f + " ") != std::string::npos;
  };
  const std::string mem_kb = ProcField("/proc/meminfo", "MemTotal");
  return {{"hardware_threads", std::thread::hardware_concurrency()},
          {"cpu_model", ProcField("/proc/cpuinfo", "model name")},
          {"memory_gib", mem_kb.empty() ? 0.0 : std::stod(mem_kb) / (1024.0 * 1024.0)},
          {"vector_isa", has("avx512f") ? "avx512"
                         : has("avx2")  ? "avx2"
                                        : "sse"}};
}

void PrintVisibility(const nlohmann::json& r) {
  for (const char* key : {"accuracy_truth_surface", "accuracy_map"}) {
    if (!r.contains(key)) continue;
    const auto& a = r[key];
    std::printf("accuracy on %zu poses, %s (median, %g m cube around each pose)\n",
                a["poses"].size(), a["cloud"].get<std::string>().c_str(), a["box_m"].get<double>());
    std::printf("  %-24s %10s %10s\n", "method", "precision", "recall");
    for (const auto& [name, m] : a["median"].items())
      std::printf("  %-24s %10.3f %10.3f\n", name.c_str(), m["precision"].get<double>(),
                  m["recall"].get<double>());
  }
  if (r.contains("latency")) {
    const auto& l = r["latency"];
    std::printf(
        "VisiblePoints through gRPC: p50 %.1f ms, p90 %.1f ms over %d calls (median %.0f points)\n",
        l["p50_ms"].get<double>(), l["p90_ms"].get<double>(), l["calls"].get<int>(),
        l["median_points"].get<double>());
  }
  if (r.contains("speed")) {
    const auto& s = r["speed"];
    const auto& o = s["ours"];
    std::printf("speed on %llu points around frame %d\n",
                static_cast<unsigned long long>(s["points_in"].get<uint64_t>()),
                s["frame"].get<int>());
    std::printf("  %-24s %10s %12s %14s\n", "method", "kept", "seconds", "points/s");
    std::printf("  %-24s %10llu %12.4f %14.3e\n", "ours, test, one core",
                static_cast<unsigned long long>(o["kept"].get<uint64_t>()),
                o["test_one_core_s"].get<double>(), o["test_one_core_points_per_s"].get<double>());
    std::printf("  %-24s %10s %12.4f %14.3e\n", "ours, build+test, 1 core", "",
                o["build_s"].get<double>() + o["test_one_core_s"].get<double>(),
                o["build_and_test_one_core_points_per_s"].get<double>());
    std::printf("  %-24s %10s %12.4f %14.3e\n", "ours, test, all threads", "",
                o["test_all_threads_s"].get<double>(),
                o["test_all_threads_points_per_s"].get<double>());
    for (const char* name : {"hpr_seed_radius", "hpr_recommended_radius"}) {
      if (!s.contains(name)) continue;
      const auto& h = s[name];
      std::printf("  %-24s %10llu %12.4f %14.3e  (ours %.0fx)\n", name,
                  static_cast<unsigned long long>(h["kept"].get<uint64_t>()),
                  h["seconds"].get<double>(), h["points_per_s"].get<double>(),
                  h["ours_one_core_build_and_test_ratio"].get<double>());
    }
  }
}

void PrintReconstruction(const nlohmann::json& r) {
  if (r.contains("gicp")) {
    const auto& g = r["gicp"];
    std::printf("GICP on %d frames from a guess off by %.3f m / %.2f deg (median)\n",
                g["frames"].get<int>(), g["guess"]["median_error_m"].get<double>(),
                g["guess"]["median_error_deg"].get<double>());
    std::printf("  %-10s %10s %10s %12s %12s\n", "method", "median ms", "p90 ms", "median m",
                "median deg");
    for (const char* name : {"ours", "pcl_gicp"}) {
      const auto& m = g[name];
      std::printf("  %-10s %10.1f %10.1f %12.4f %12.3f\n", name, m["median_ms"].get<double>(),
                  m["p90_ms"].get<double>(), m["median_error_m"].get<double>(),
                  m["median_error_deg"].get<double>());
    }
  }
  if (r.contains("sor")) {
    const auto& s = r["sor"];
    std::printf("outlier removal on %llu points (%llu injected outliers)\n",
                static_cast<unsigned long long>(s["points"].get<uint64_t>()),
                static_cast<unsigned long long>(s["injected_outliers"].get<uint64_t>()));
    std::printf("  %-12s %10s %14s %10s %10s\n", "method", "seconds", "points/s", "recall",
                "precision");
    for (const char* name : {"ours", "pcl_sor", "open3d_sor"}) {
      const auto& m = s[name];
      std::printf("  %-12s %10.2f %14.3e %10.3f %10.3f\n", name, m["seconds"].get<double>(),
                  m["points_per_s"].get<double>(), m["outlier_recall"].get<double>(),
                  m["outlier_precision"].get<double>());
    }
    std::printf("  ours / faster baseline: %.1fx\n", s["ours_over_faster_baseline"].get<double>());
  }
}

void PrintPlanes(const nlohmann::json& r) {
  std::printf("plane fits on %g m patches: RMS distance to the best-fit plane (median)\n",
              r["patch_m"].get<double>());
  std::printf("  %-40s %8s %10s %10s %8s\n", "map", "patches", "raw mm", "denoised", "ratio");
  for (const auto& m : r["maps"])
    std::printf("  %-40s %8d %10.2f %10.2f %8.3f\n", m["map"].get<std::string>().c_str(),
                m["patches"].get<int>(), 1e3 * m["median_rms_raw_m"].get<double>(),
                1e3 * m["median_rms_denoised_m"].get<double>(), m["median_ratio"].get<double>());
}

void PrintGas(const nlohmann::json& r) {
  std::printf("gas source localisation over %zu sessions\n", r["sessions"].size());
  std::printf("  %-18s %10s %10s %12s %14s %10s\n", "method", "median m", "p90 m", "compartment",
              "false/10 sess", "seconds");
  for (const auto& [name, m] : r["summary"].items()) {
    if (!m.contains("median_source_error_m")) {
      std::printf("  %-18s %59.2f\n", name.c_str(), m["median_seconds"].get<double>());
      continue;
    }
    std::printf("  %-18s %10.2f %10.2f %12.2f %14.1f %10.2f\n", name.c_str(),
                m["median_source_error_m"].get<double>(), m["p90_source_error_m"].get<double>(),
                m["right_compartment"].get<double>(),
                m["false_hotspots_per_10_sessions"].get<double>(),
                m["median_seconds"].get<double>());
  }
}

void PrintFusion(const nlohmann::json& r) {
  const auto& m = r["median"];
  std::printf("multi-view fusion over %zu sessions (median)\n", r["sessions"].size());
  std::printf("  label mIoU: masks %.3f, fused %.3f (%+.1f points)\n",
              m["miou_masks"].get<double>(), m["miou_fused"].get<double>(),
              100 * (m["miou_fused"].get<double>() - m["miou_masks"].get<double>()));
  std::printf(
      "  colour error (8-bit, mean abs per channel): mean %.2f, median %.2f, weighted %.2f\n",
      m["colour_error_mean"].get<double>(), m["colour_error_median"].get<double>(),
      m["colour_error_weighted"].get<double>());
  std::printf("  %.1f s per session\n", m["seconds"].get<double>());
}

void PrintPlanning(const nlohmann::json& r) {
  for (const auto& d : r["delaunay"]) {
    std::printf("Delaunay, %s: %llu points, %llu triangles (CGAL %llu)\n",
                d["name"].get<std::string>().c_str(),
                static_cast<unsigned long long>(d["points"].get<uint64_t>()),
                static_cast<unsigned long long>(d["triangles"].get<uint64_t>()),
                static_cast<unsigned long long>(d["cgal_triangles"].get<uint64_t>()));
    std::printf(
        "  empty-circle violations %llu (CGAL's by our predicates %llu), exact tests %llu\n",
        static_cast<unsigned long long>(d["empty_circle_violations"].get<uint64_t>()),
        static_cast<unsigned long long>(d["cgal_violations_by_our_predicates"].get<uint64_t>()),
        static_cast<unsigned long long>(d["exact_incircle_tests"].get<uint64_t>()));
    std::printf("  Bowyer-Watson %.3f s, CGAL %.3f s: %.2f x CGAL's time\n",
                d["ours_s"].get<double>(), d["cgal_s"].get<double>(),
                d["ours_to_cgal_time"].get<double>());
  }
  for (const auto& d : r["decks"])
    std::printf(
        "%s: %llu compartments (truth %llu), %llu/%llu doors and manholes found, %llu "
        "openings, %llu false; skeleton %.3f s (Delaunay %.3f s)\n",
        d["name"].get<std::string>().c_str(),
        static_cast<unsigned long long>(d["compartments"].get<uint64_t>()),
        static_cast<unsigned long long>(d["true_compartments"].get<uint64_t>()),
        static_cast<unsigned long long>(d["found"].get<uint64_t>()),
        static_cast<unsigned long long>(d["doors_and_manholes"].get<uint64_t>()),
        static_cast<unsigned long long>(d["openings_detected"].get<uint64_t>()),
        static_cast<unsigned long long>(d["false_openings"].get<uint64_t>()),
        d["skeleton_s"].get<double>(), d["delaunay_s"].get<double>());
  for (const auto& d : r["decks"])
    std::printf(
        "%s: %llu paths planned (%llu unreachable), %llu closer to the true scene than "
        "asked, worst margin %.3f m; %.1f ms median, %.1f ms max\n",
        d["name"].get<std::string>().c_str(),
        static_cast<unsigned long long>(d["paths_planned"].get<uint64_t>()),
        static_cast<unsigned long long>(d["paths_unreachable"].get<uint64_t>()),
        static_cast<unsigned long long>(d["paths_violating_clearance"].get<uint64_t>()),
        d["paths_worst_true_margin_m"].get<double>(), d["path_ms_median"].get<double>(),
        d["path_ms_max"].get<double>());
  if (const auto& c = r["collisions"]; c.is_object() && c["trajectories"].get<uint64_t>() > 0)
    std::printf(
        "collision warnings on %llu trajectories (%llu too close): accuracy %.3f, false alarms "
        "%.3f of the safe ones (%.3f of the warnings), lead before the breach min %.2f s / median "
        "%.2f s, before contact min %.2f s; CheckTrajectory of 100 samples p99 %.2f ms in "
        "process\n",
        static_cast<unsigned long long>(c["trajectories"].get<uint64_t>()),
        static_cast<unsigned long long>(c["too_close"].get<uint64_t>()),
        c["accuracy"].get<double>(), c["false_alarm_rate"].get<double>(),
        c["false_share_of_warnings"].get<double>(), c["lead_s_min"].get<double>(),
        c["lead_s_median"].get<double>(), c["contact_lead_s_min"].get<double>(),
        c["check_ms_per_100_samples_p99"].get<double>());
  if (const auto& t = r["check_trajectory_rpc"]; t.is_object())
    std::printf(
        "CheckTrajectory of 100 samples through gRPC (%llu map points): p50 %.2f ms, p99 "
        "%.2f ms over %d calls (first call %.1f s)\n",
        static_cast<unsigned long long>(t["map_points"].get<uint64_t>()), t["p50_ms"].get<double>(),
        t["p99_ms"].get<double>(), t["calls"].get<int>(), t["first_call_s"].get<double>());
  if (const auto& op = r["openings"];
      op.is_object() && op["doors_and_manholes"].get<uint64_t>() > 0)
    std::printf("openings: recall %.3f (%llu/%llu), false rate %.3f (%llu/%llu)\n",
                op["recall"].get<double>(),
                static_cast<unsigned long long>(op["found"].get<uint64_t>()),
                static_cast<unsigned long long>(op["doors_and_manholes"].get<uint64_t>()),
                op["false_rate"].get<double>(),
                static_cast<unsigned long long>(op["false"].get<uint64_t>()),
                static_cast<unsigned long long>(op["detected"].get<uint64_t>()));
}

void PrintQueries(const nlohmann::json& r) {
  std::printf("LabelsInRegion of %.0f m boxes on session %s (%llu points, %llu label voxels)\n",
              r["box_m"].get<double>(), r["session"].get<std::string>().c_str(),
              static_cast<unsigned long long>(r["map_points"].get<uint64_t>()),
              static_cast<unsigned long long>(r["label_voxels"].get<uint64_t>()));
  const auto& l = r["latency"];
  std::printf("  one client: p50 %.3f ms, p99 %.3f ms over %d calls (median %.0f voxels counted)\n",
              l["p50_ms"].get<double>(), l["p99_ms"].get<double>(), l["calls"].get<int>(),
              l["median_voxels_counted"].get<double>());
  for (const char* name : {"noop", "labels"}) {
    const auto& t = r[name];
    std::printf("  %d clients, %-22s %9.0f queries/s, p50 %.3f ms, p99 %.3f ms\n",
                t["clients"].get<int>(),
                std::string(name) == "noop" ? "no-op (health check):" : "LabelsInRegion:",
                t["qps"].get<double>(), t["p50_ms"].get<double>(), t["p99_ms"].get<double>());
  }
  std::printf("  LabelsInRegion / no-op queries/s: %.2f\n", r["labels_to_noop_qps"].get<double>());
  if (const auto& p = r["in_process"]; p.is_object()) {
    std::printf(
        "  in process, %d boxes: index p50 %.3f ms (p99 %.3f); plain scan of the points "
        "p50 %.2f ms (p99 %.2f, median %.0f points): %.0fx\n",
        p["boxes"].get<int>(), p["index_p50_ms"].get<double>(), p["index_p99_ms"].get<double>(),
        p["scan_p50_ms"].get<double>(), p["scan_p99_ms"].get<double>(),
        p["scan_median_points"].get<double>(), p["scan_to_index_p50"].get<double>());
  }
}

// Prints a benchmark's result (or its error): the summary, or all of it as JSON.
int Report(hazmap::Result<nlohmann::json> r, bool json, void (*summary)(const nlohmann::json&)) {
  if (!r.ok()) {
    std::cerr << "hazmap-bench: " << r.status().message() << "\n";
    return 1;
  }
  (*r)["machine"] = Machine();
  if (json) {
    std::cout << r->dump(2) << "\n";
    return 0;
  }
  const nlohmann::json& m = (*r)["machine"];
  std::printf("machine: %s, %u threads, %.1f GiB, %s\n", m["cpu_model"].get<std::string>().c_str(),
              m["hardware_threads"].get<unsigned>(), m["memory_gib"].get<double>(),
              m["vector_isa"].get<std::string>().c_str());
  summary(*r);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hazmap-bench - measured figures against reference libraries"};
  app.require_subcommand(1);
  bool json = false;
  app.add_flag("--json", json, "print the whole result as JSON");

  hazmap::bench::VisibilityBenchOptions vis;
  auto* visibility = app.add_subcommand(
      "visibility", "visible volume vs Open3D HiddenPointRemoval: accuracy and speed");
  visibility->add_option("--session", vis.session_dir, "simulated session (small preset)");
  visibility->add_option("--map", vis.map_dir, "its map (hazmap process)");
  visibility->add_option("--poses", vis.poses)->capture_default_str();
  visibility->add_option("--hpr-poses", vis.hpr_poses)->capture_default_str();
  visibility->add_option("--box-m", vis.box_m)->capture_default_str();
  visibility->add_option("--expansion-m", vis.volume.expansion_m)->capture_default_str();
  visibility->add_option("--smoothing-step-m", vis.volume.smoothing_step_m)->capture_default_str();
  visibility->add_option("--face-bins", vis.volume.face_bins)->capture_default_str();
  visibility->add_flag("!--no-truth-surface", vis.on_truth_surface,
                       "skip accuracy on the truth's surface points at the true poses");
  visibility->add_flag("!--no-map", vis.on_map, "skip accuracy on the processed map");
  visibility->add_option("--speed-session", vis.speed_session_dir, "large session (ship preset)");
  visibility->add_option("--speed-map", vis.speed_map_dir, "its map");
  visibility->add_option("--speed-frame", vis.speed_frame)->capture_default_str();
  visibility->add_option("--speed-points", vis.speed_points)->capture_default_str();
  visibility->add_flag("!--no-speed-hpr", vis.speed_hpr, "skip HPR in the speed run");
  visibility->add_option("--latency-server", vis.latency_server, "HOST:PORT of a hazmapd");
  visibility->add_option("--latency-token", vis.latency_token);
  visibility->add_option("--latency-session", vis.latency_session_id, "session id on it");
  visibility->add_option("--latency-calls", vis.latency_calls)->capture_default_str();
  visibility->add_option("--latency-server-pid", vis.latency_server_pid,
                         "hazmapd's pid: report its resident memory");
  visibility->fallthrough();

  hazmap::bench::ReconstructionBenchOptions rec;
  std::string part = "all";
  auto* reconstruction = app.add_subcommand(
      "reconstruction",
      "GICP vs PCL GICP; denoise + outlier removal vs PCL and Open3D statistical outlier removal");
  reconstruction->add_option("--session", rec.session_dir, "simulated session (small preset)")
      ->required();
  reconstruction->add_option("--part", part, "gicp | sor | all")->capture_default_str();
  reconstruction->add_option("--first-frame", rec.first_frame)->capture_default_str();
  reconstruction->add_option("--gicp-frames", rec.gicp_frames)->capture_default_str();
  reconstruction->add_option("--map-frames", rec.map_frames)->capture_default_str();
  reconstruction->add_option("--perturb-m", rec.perturb_m)->capture_default_str();
  reconstruction->add_option("--perturb-deg", rec.perturb_deg)->capture_default_str();
  reconstruction->add_option("--cloud-frames", rec.cloud_frames)->capture_default_str();
  reconstruction
      ->add_option("--sor-repeats", rec.sor_repeats,
                   "rounds of the outlier removals, each method's fastest kept")
      ->capture_default_str();
  reconstruction
      ->add_option("--voxel-m", rec.voxel_m, "accumulation voxel of the SOR cloud (0 = none)")
      ->capture_default_str();
  reconstruction->fallthrough();

  hazmap::bench::PlanesBenchOptions planes_opt;
  auto* planes = app.add_subcommand(
      "planes", "plane-fit residuals on planar patches before and after denoising (real maps)");
  planes->add_option("MAPDIR", planes_opt.map_dirs, "maps written by hazmap process")->required();
  planes->add_option("--patch-m", planes_opt.patch_m)->capture_default_str();
  planes->fallthrough();

  hazmap::bench::GasBenchOptions gas_opt;
  auto* gas = app.add_subcommand(
      "gas",
      "gas source localisation: Kernel DM+V with walls, lag compensation and a plume fit "
      "vs the ship-mapping paper's weight map");
  gas->add_option("--session", gas_opt.sessions, "simulated sessions (repeat)")->required();
  gas->add_option("--map", gas_opt.maps, "their maps, in the same order (repeat)")->required();
  gas->add_flag("!--no-score", gas_opt.score, "timing only (no truth/ needed)");
  gas->fallthrough();

  hazmap::bench::FusionBenchOptions fusion_opt;
  auto* fusion = app.add_subcommand(
      "fusion", "fused labels and colours vs the truth: mIoU vs the masks, three colour methods");
  fusion->add_option("--session", fusion_opt.sessions, "simulated sessions with camera (repeat)")
      ->required();
  fusion->add_option("--map", fusion_opt.maps, "their maps with normals (repeat)")->required();
  fusion->add_option("--distance-share", fusion_opt.fusion.fusion.distance_share)
      ->capture_default_str();
  std::string fusion_visibility = "lidar";
  fusion->add_option("--visibility", fusion_visibility, "camera (depth test) | lidar (volume)")
      ->capture_default_str();
  fusion->fallthrough();

  hazmap::bench::QueriesBenchOptions queries_opt;
  auto* queries = app.add_subcommand(
      "queries", "a load client: LabelsInRegion latency and throughput beside a no-op RPC");
  queries->add_option("--server", queries_opt.server, "HOST:PORT of hazmapd")->required();
  queries->add_option("--token", queries_opt.token, "bearer token (reader)");
  queries->add_option("--session", queries_opt.session_id, "a session with a label layer")
      ->required();
  queries->add_option("--box-m", queries_opt.box_m)->capture_default_str();
  queries->add_option("--calls", queries_opt.latency_calls, "sequential calls for latency")
      ->capture_default_str();
  queries->add_option("--clients", queries_opt.clients)->capture_default_str();
  queries->add_option("--seconds", queries_opt.seconds_per_phase, "per throughput phase")
      ->capture_default_str();
  queries->add_option("--map", queries_opt.map_dir,
                      "the session's map dir on this machine: index vs plain scan in process");
  queries->fallthrough();

  hazmap::bench::PlanningBenchOptions planning_opt;
  auto* planning = app.add_subcommand(
      "planning", "Bowyer-Watson Delaunay vs CGAL on random points and deck slices of maps");
  planning->add_option("--points", planning_opt.random_points, "random points")
      ->capture_default_str();
  planning->add_option("--repeats", planning_opt.repeats)->capture_default_str();
  planning->add_option("--session", planning_opt.sessions, "simulated sessions (repeat)");
  planning->add_option("--map", planning_opt.maps, "their maps, in the same order (repeat)");
  planning->add_option("--png-dir", planning_opt.png_dir, "write a picture of every deck's plan");
  planning->add_option("--paths", planning_opt.paths_per_deck, "random paths per deck")
      ->capture_default_str();
  planning->add_option("--path-clearance", planning_opt.path_clearance_m)->capture_default_str();
  planning->add_option("--trajectories", planning_opt.trajectories_per_deck, "per deck")
      ->capture_default_str();
  planning->add_option("--seed", planning_opt.seed, "random points, paths and trajectories");
  planning->add_option("--field-voxel-m", planning_opt.field.voxel_m,
                       "distance field voxel (default 0.05)");
  planning->add_option("--field-min-points", planning_opt.field.min_points_per_voxel,
                       "map points a field voxel needs (default 6)");
  planning->add_option("--field-min-share", planning_opt.field.min_share_of_densest_neighbour,
                       "structure voxels need this share of their densest neighbour's points");
  planning->add_option("--safe-distance", planning_opt.safe_distance_m)->capture_default_str();
  planning->add_option("--real-pcd", planning_opt.real_pcds,
                       "a real lidar frame (PCD): its horizontal band against CGAL (repeat)");
  planning->add_option("--server", planning_opt.server, "HOST:PORT: CheckTrajectory latency");
  planning->add_option("--server-session", planning_opt.session_id, "a served session with a map");
  planning->add_option("--token", planning_opt.token, "bearer token (reader)");
  planning->add_option("--rpc-calls", planning_opt.rpc_calls)->capture_default_str();
  planning->fallthrough();

  CLI11_PARSE(app, argc, argv);
  auto say = [&](const std::string& line) { std::cerr << line << "\n"; };
  if (*visibility) {
    if ((vis.session_dir.empty() != vis.map_dir.empty()) ||
        (vis.speed_session_dir.empty() != vis.speed_map_dir.empty()) ||
        (vis.latency_server.empty() != vis.latency_session_id.empty()) ||
        (vis.session_dir.empty() && vis.speed_session_dir.empty() && vis.latency_server.empty())) {
      std::cerr << "hazmap-bench visibility: give --session and --map (accuracy) and/or "
                   "--speed-session and --speed-map (speed)\n";
      return 2;
    }
    return Report(hazmap::bench::RunVisibilityBench(vis, say), json, PrintVisibility);
  }
  if (*fusion) {
    if (fusion_visibility != "lidar" && fusion_visibility != "camera") {
      std::cerr << "hazmap-bench fusion: --visibility is lidar or camera\n";
      return 2;
    }
    fusion_opt.fusion.visibility = fusion_visibility == "lidar"
                                       ? hazmap::pipeline::ImageVisibility::kLidarVolume
                                       : hazmap::pipeline::ImageVisibility::kCameraDepth;
  }
  if (*fusion) return Report(hazmap::bench::RunFusionBench(fusion_opt, say), json, PrintFusion);
  if (*gas) return Report(hazmap::bench::RunGasBench(gas_opt, say), json, PrintGas);
  if (*planning)
    return Report(hazmap::bench::RunPlanningBench(planning_opt, say), json, PrintPlanning);
  if (*queries) return Report(hazmap::bench::RunQueriesBench(queries_opt, say), json, PrintQueries);
  if (*reconstruction) {
    if (part != "all" && part != "gicp" && part != "sor") {
      std::cerr << "hazmap-bench reconstruction: --part is gicp, sor or all\n";
      return 2;
    }
    rec.gicp = part != "sor";
    rec.sor = part != "gicp";
    return Report(hazmap::bench::RunReconstructionBench(rec, say), json, PrintReconstruction);
  }
  if (*planes) return Report(hazmap::bench::RunPlanesBench(planes_opt, say), json, PrintPlanes);
  return 0;
}
