// hazmap-cutplan: reads a cutting plan (JSON), asks hazmapd to check every cut
// against the session's map (hazards and gas within the margin, clearance
// for the tool) and prints a go/no-go report; --report writes it as Markdown.
// Exit status: 0 every cut may go, 2 some may not, 1 an error.
//
// Plan file:
//   {"session": "ID", "cuts": [{"name": "C1", "polyline_m": [[x, y, z], ...],
//     "margin_m": 0.3, "tool_side": [0, 0, 1], "tool_offset_m": 0.15,
//     "tool_radius_m": 0.1, "hazard_classes": ["insulation"], "gas_limit": 0}]}
// Every field but polyline_m is optional.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include <google/protobuf/util/json_util.h>

#include "clients/lib/client.h"

namespace {

namespace pb = hazmap::v1;
using hazmap::InvalidArgument;
using hazmap::Result;
using hazmap::Status;
using nlohmann::json;

Result<pb::Vec3> Vec(const json& j, const std::string& where) {
  if (!j.is_array() || j.size() != 3 || !j[0].is_number() || !j[1].is_number() || !j[2].is_number())
    return InvalidArgument(where + ": expected [x, y, z] in metres");
  pb::Vec3 v;
  v.set_x(j[0].get<double>());
  v.set_y(j[1].get<double>());
  v.set_z(j[2].get<double>());
  return v;
}

// The requests of the plan, one per cut, with their names.
Result<std::vector<std::pair<std::string, pb::CheckCutRequest>>> ReadPlan(const std::string& path,
                                                                          std::string session) {
  std::ifstream in(path);
  if (!in) return InvalidArgument("cannot read the plan " + path);
  json plan;
  try {
    plan = json::parse(in);
  } catch (const json::exception& e) {
    return InvalidArgument(path + ": not JSON (" + e.what() + ")");
  }
  if (session.empty()) session = plan.value("session", "");
  if (session.empty()) return InvalidArgument(path + ": no \"session\" (or give --session)");
  if (!plan.contains("cuts") || !plan["cuts"].is_array() || plan["cuts"].empty())
    return InvalidArgument(path + ": \"cuts\" must be a non-empty array");
  std::vector<std::pair<std::string, pb::CheckCutRequest>> out;
  for (size_t i = 0; i < plan["cuts"].size(); ++i) {
    const json& c = plan["cuts"][i];
    const std::string where = path + ": cut " + std::to_string(i + 1);
    pb::CheckCutRequest req;
    req.set_session_id(session);
    if (!c.contains("polyline_m") || !c["polyline_m"].is_array() || c["polyline_m"].size() < 2)
      return InvalidArgument(where + ": \"polyline_m\" needs two points or more");
    for (size_t k = 0; k < c["polyline_m"].size(); ++k) {
      HAZMAP_ASSIGN_OR_RETURN(pb::Vec3 v,
                              Vec(c["polyline_m"][k], where + " point " + std::to_string(k + 1)));
      *req.add_polyline_m() = v;
    }
    try {
      req.set_margin_m(c.value("margin_m", 0.0));
      req.set_tool_offset_m(c.value("tool_offset_m", 0.0));
      req.set_tool_radius_m(c.value("tool_radius_m", 0.0));
      req.set_gas_limit(c.value("gas_limit", 0.0));
      for (const auto& h : c.value("hazard_classes", json::array()))
        req.add_hazard_classes(h.get<std::string>());
    } catch (const json::exception& e) {
      return InvalidArgument(where + ": " + e.what());
    }
    if (c.contains("tool_side")) {
      HAZMAP_ASSIGN_OR_RETURN(pb::Vec3 v, Vec(c["tool_side"], where + " tool_side"));
      *req.mutable_tool_side() = v;
    }
    out.emplace_back(c.value("name", "cut " + std::to_string(i + 1)), req);
  }
  return out;
}

int Fail(const Status& s) {
  std::cerr << "hazmap-cutplan: " << hazmap::StatusCodeName(s.code()) << ": " << s.message()
            << "\n";
  if (s.code() == hazmap::StatusCode::kUnavailable)
    std::cerr << "  is hazmapd running? set --server or HAZMAP_SERVER (HOST:PORT)\n";
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hazmap-cutplan: go/no-go for every cut of a cutting plan"};
  std::string plan_path, session, report_path;
  bool as_json = false;
  hazmap::client::ClientOptions copt;
  if (const char* s = std::getenv("HAZMAP_SERVER")) copt.server = s;
  if (const char* t = std::getenv("HAZMAP_TOKEN")) copt.token = t;
  app.add_option("plan", plan_path, "the cutting plan (JSON)")->required();
  app.add_option("--session", session, "overrides the plan's session");
  app.add_option("--server", copt.server, "HOST:PORT of hazmapd")->capture_default_str();
  app.add_option("--token", copt.token, "bearer token (reader)");
  app.add_option("--report", report_path, "also write the report as Markdown");
  app.add_flag("--json", as_json, "machine-readable output");
  CLI11_PARSE(app, argc, argv);

  Result<std::vector<std::pair<std::string, pb::CheckCutRequest>>> cuts =
      ReadPlan(plan_path, session);
  if (!cuts.ok()) return Fail(cuts.status());
  hazmap::client::Client client(copt);
  std::ostringstream md;
  md << "# Cutting plan check: " << plan_path << "\n\nSession `"
     << cuts->front().second.session_id()
     << "`.\n\n| cut | verdict | length m | tool clearance m | reasons |\n|---|---|---|---|---|\n";
  std::ostringstream details;
  json out = json::array();
  bool all_go = true;
  for (const auto& [name, req] : *cuts) {
    Result<pb::CheckCutResponse> r = client.CheckCut(req);
    if (!r.ok()) return Fail(Status{r.status().code(), name + ": " + r.status().message()});
    all_go = all_go && r->go();
    std::string reasons;
    for (const std::string& why : r->reasons()) reasons += (reasons.empty() ? "" : "; ") + why;
    md << "| " << name << " | " << (r->go() ? "GO" : "**NO-GO**") << " | " << r->length_m() << " | "
       << r->min_tool_clearance_m() << " | " << (reasons.empty() ? "-" : reasons) << " |\n";
    details << "\n## " << name << "\n\n";
    for (const pb::ClassCount& k : r->classes())
      details << "- " << k.name() << ": " << k.voxels() << " voxels within the margin\n";
    for (const pb::LabelInstance& i : r->instances())
      details << "- instance #" << i.id() << " (" << i.name() << "), " << i.voxels_in_region()
              << " voxels within the margin\n";
    for (const pb::GasAlongCut& g : r->gas())
      details << "- " << g.species() << " along the cut: mean " << g.mean() << " " << g.unit()
              << ", highest " << g.max_mean() << "\n";
    if (as_json) {
      std::string s;
      google::protobuf::util::JsonPrintOptions po;
      po.preserve_proto_field_names = true;
      (void)google::protobuf::util::MessageToJsonString(*r, &s, po);
      out.push_back({{"name", name}, {"check", json::parse(s)}});
    } else {
      std::printf("%-20s %s  %.2f m, tool clearance %.3f m\n", name.c_str(),
                  r->go() ? "GO   " : "NO-GO", r->length_m(), r->min_tool_clearance_m());
      for (const std::string& why : r->reasons()) std::printf("    %s\n", why.c_str());
    }
  }
  if (as_json) std::cout << json{{"all_go", all_go}, {"cuts", out}}.dump() << "\n";
  if (!report_path.empty()) {
    std::ofstream f(report_path);
    f << md.str() << details.str();
    if (!f) return Fail(InvalidArgument("cannot write " + report_path));
  }
  return all_go ? 0 : 2;
}
