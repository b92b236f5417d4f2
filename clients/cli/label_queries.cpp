#include "clients/cli/label_queries.h"

#include <cstdio>
#include <string>
#include <vector>

#include "clients/cli/output.h"
#include "clients/cli/proto_output.h"

namespace hazmap::cli {

namespace pb = hazmap::v1;

struct LabelCommands {
  CLI::App* labels = nullptr;
  CLI::App* classes = nullptr;
  CLI::App* evidence = nullptr;
  CLI::Option* at_opt = nullptr;
  CLI::Option* box_opt = nullptr;
  CLI::Option* instance_opt = nullptr;
  std::string session_id;
  std::vector<double> box;
  std::vector<std::string> classes_filter;
  std::string instance_class;
  bool instances = false;
  uint64_t max_voxels = 0;
  uint32_t instance = 0;
  std::string at;
  double radius_m = 0.1;
  uint32_t max_images = 8;
};

namespace {

pb::Region BoxRegion(const std::vector<double>& b) {
  pb::Region r;
  pb::AxisAlignedBox* a = r.mutable_aabb();
  a->mutable_min_m()->set_x(b[0]);
  a->mutable_min_m()->set_y(b[1]);
  a->mutable_min_m()->set_z(b[2]);
  a->mutable_max_m()->set_x(b[3]);
  a->mutable_max_m()->set_y(b[4]);
  a->mutable_max_m()->set_z(b[5]);
  return r;
}

std::string Box(const pb::AxisAlignedBox& b) { return Xyz(b.min_m()) + ".." + Xyz(b.max_m()); }

void PrintInstance(const pb::LabelInstance& i, bool in_region) {
  std::printf("  #%-5u %-18s %7u voxels", i.id(), i.name().c_str(), i.voxels());
  if (in_region) std::printf(" (%llu here)", static_cast<unsigned long long>(i.voxels_in_region()));
  std::printf("  centroid %s  box %s  confidence %.2f\n", Xyz(i.centroid_m()).c_str(),
              Box(i.bounds()).c_str(), i.mean_confidence());
}

int RunLabels(const LabelCommands& o, client::Client& c) {
  pb::LabelsInRegionRequest req;
  req.set_session_id(o.session_id);
  *req.mutable_region() = BoxRegion(o.box);
  for (const std::string& k : o.classes_filter) req.add_classes(k);
  req.set_instances(o.instances);
  req.set_max_voxels(o.max_voxels);
  Result<pb::LabelsInRegionResponse> r = c.LabelsInRegion(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  const double cell_m2 = r->voxel_m() * r->voxel_m();
  if (r->classes_size() == 0) std::printf("no labelled surfaces in the box\n");
  for (const pb::ClassCount& k : r->classes())
    std::printf("%-18s %9llu voxels (~%.2f m² of surface)  %10llu points  confidence %.2f\n",
                k.name().c_str(), static_cast<unsigned long long>(k.voxels()),
                double(k.voxels()) * cell_m2, static_cast<unsigned long long>(k.points()),
                k.mean_confidence());
  if (o.instances) {
    std::printf("%d instances in the box, %llu voxels in none:\n", r->instances_size(),
                static_cast<unsigned long long>(r->unassigned_voxels()));
    for (const pb::LabelInstance& i : r->instances()) PrintInstance(i, true);
  }
  if (r->voxels_size() > 0)
    std::printf("%d voxels listed%s (use --json to read them)\n", r->voxels_size(),
                r->voxels_truncated() ? ", cut at --voxels" : "");
  return 0;
}

int RunClasses(const LabelCommands& o, client::Client& c) {
  pb::ClassSummaryRequest req;
  req.set_session_id(o.session_id);
  req.set_instances(o.instances || !o.instance_class.empty());
  req.set_instance_class(o.instance_class);
  Result<pb::ClassSummaryResponse> r = c.ClassSummary(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  const double cell_m2 = r->voxel_m() * r->voxel_m();
  for (const pb::ClassTotals& t : r->classes())
    std::printf("%-18s %9llu voxels (~%.1f m²)  %5u instances  confidence %.2f  extent %s\n",
                t.name().c_str(), static_cast<unsigned long long>(t.voxels()),
                double(t.voxels()) * cell_m2, t.instances(), t.mean_confidence(),
                Box(t.bounds()).c_str());
  for (const pb::LabelInstance& i : r->instances()) PrintInstance(i, false);
  return 0;
}

int RunEvidence(const LabelCommands& o, client::Client& c) {
  pb::EvidenceRequest req;
  req.set_session_id(o.session_id);
  req.set_max_images(o.max_images);
  const int targets =
      int(o.instance_opt->count() > 0) + int(o.at_opt->count() > 0) + int(o.box_opt->count() > 0);
  if (targets != 1)
    return Fail(InvalidArgument("query evidence: give one of --instance N, --at x,y,z or --box"));
  if (o.instance_opt->count()) {
    req.set_instance(o.instance);
  } else if (o.at_opt->count()) {
    double x, y, z;
    char tail;
    if (std::sscanf(o.at.c_str(), "%lf,%lf,%lf%c", &x, &y, &z, &tail) != 3)
      return Fail(
          InvalidArgument("--at '" + o.at + "': expected x,y,z in metres, e.g. 3.5,-1,1.2"));
    req.mutable_point_m()->set_x(x);
    req.mutable_point_m()->set_y(y);
    req.mutable_point_m()->set_z(z);
    req.set_radius_m(o.radius_m);
  } else {
    *req.mutable_region() = BoxRegion(o.box);
  }
  Result<pb::EvidenceResponse> r = c.Evidence(req);
  if (!r.ok()) return Fail(r.status());
  if (g_json) {
    std::cout << Json(*r) << "\n";
    return 0;
  }
  std::printf("%llu labelled voxels in the target, %d instances:\n",
              static_cast<unsigned long long>(r->target_voxels()), r->instances_size());
  for (const pb::LabelInstance& i : r->instances()) PrintInstance(i, false);
  if (r->images_size() == 0) std::printf("no image saw it\n");
  for (const pb::ImageEvidence& e : r->images())
    std::printf(
        "  %s (t %.2f s): pixels (%u, %u)..(%u, %u), %u voxels; mask says %s (%.0f %%, "
        "confidence %.2f)\n",
        e.path().c_str(), e.stamp_s(), e.u_min(), e.v_min(), e.u_max(), e.v_max(), e.voxels(),
        e.mask_label() ? e.mask_name().c_str() : "nothing", 100.0 * e.mask_share(),
        e.mask_confidence());
  return 0;
}

}  // namespace

std::shared_ptr<LabelCommands> AddLabelCommands(CLI::App& query) {
  auto o = std::make_shared<LabelCommands>();
  o->labels = query.add_subcommand(
      "labels", "which classes are in a box: counts per class, instances, voxels");
  o->labels->add_option("--session", o->session_id)->required();
  o->labels->add_option("--box", o->box, "x0 y0 z0 x1 y1 z1 (world frame, m)")
      ->expected(6)
      ->required();
  o->labels->add_option("--class", o->classes_filter, "only these classes (names or ids; repeat)");
  o->labels->add_flag("--instances", o->instances, "also the instances in the box");
  o->labels->add_option("--voxels", o->max_voxels, "list up to N labelled voxels (--json)");

  o->classes = query.add_subcommand("classes", "per class: surface, instances, extent");
  o->classes->add_option("--session", o->session_id)->required();
  o->classes->add_flag("--instances", o->instances, "list every instance");
  o->classes->add_option("--class", o->instance_class, "list the instances of this class");

  o->evidence = query.add_subcommand(
      "evidence", "the images that show an instance, a point or a box, and what their masks said");
  o->evidence->add_option("--session", o->session_id)->required();
  o->instance_opt = o->evidence->add_option("--instance", o->instance, "instance id");
  o->at_opt = o->evidence->add_option("--at", o->at, "x,y,z (m, world)");
  o->evidence->add_option("--radius", o->radius_m, "m around --at")->capture_default_str();
  o->box_opt =
      o->evidence->add_option("--box", o->box, "x0 y0 z0 x1 y1 z1 (world frame, m)")->expected(6);
  o->evidence->add_option("--max-images", o->max_images, "images to list")->capture_default_str();
  return o;
}

std::optional<int> RunLabelCommand(const LabelCommands& o, client::Client& c) {
  if (*o.labels) return RunLabels(o, c);
  if (*o.classes) return RunClasses(o, c);
  if (*o.evidence) return RunEvidence(o, c);
  return std::nullopt;
}

}  // namespace hazmap::cli
