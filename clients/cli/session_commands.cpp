#include "clients/cli/session_commands.h"

#include <iostream>

#include "clients/cli/output.h"
#include "clients/cli/proto_output.h"
#include "clients/lib/progress.h"

namespace hazmap::cli {

namespace pb = hazmap::v1;

struct SessionCommands {
  CLI::App *health = nullptr, *upload = nullptr, *jobs_watch = nullptr, *jobs_show = nullptr,
           *jobs_cancel = nullptr, *s_list = nullptr, *s_show = nullptr, *s_delete = nullptr;
  std::string upload_dir, job_id, session_id, ship;
  bool wait = false;
};

namespace {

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

}  // namespace

std::shared_ptr<SessionCommands> AddSessionCommands(CLI::App& app) {
  auto c = std::make_shared<SessionCommands>();
  c->health = app.add_subcommand("health", "is the server serving?");

  auto* upload = c->upload = app.add_subcommand("upload", "upload a session directory (resumes)");
  upload->add_option("DIR", c->upload_dir, "session directory")->required();
  upload->add_flag("--wait", c->wait, "follow the processing job to its end");

  auto* jobs = app.add_subcommand("jobs", "processing jobs");
  jobs->require_subcommand(1);
  jobs->fallthrough();
  auto* jobs_watch = c->jobs_watch =
      jobs->add_subcommand("watch", "follow a job with a progress bar");
  jobs_watch->add_option("JOB", c->job_id)->required();
  auto* jobs_show = c->jobs_show = jobs->add_subcommand("show", "one job");
  jobs_show->add_option("JOB", c->job_id)->required();
  auto* jobs_cancel = c->jobs_cancel = jobs->add_subcommand("cancel", "cancel a job");
  jobs_cancel->add_option("JOB", c->job_id)->required();

  auto* sessions = app.add_subcommand("sessions", "stored sessions");
  sessions->require_subcommand(1);
  sessions->fallthrough();
  auto* s_list = c->s_list = sessions->add_subcommand("list", "all sessions");
  s_list->add_option("--ship", c->ship, "only this ship");
  auto* s_show = c->s_show = sessions->add_subcommand("show", "one session and its map");
  s_show->add_option("SESSION", c->session_id)->required();
  auto* s_delete = c->s_delete =
      sessions->add_subcommand("delete", "delete a session and its map (admin)");
  s_delete->add_option("SESSION", c->session_id)->required();
  return c;
}

std::optional<int> RunSessionCommand(const SessionCommands& o, client::Client& c,
                                     const std::string& server) {
  if (*o.health) {
    Result<bool> ok = c.Health();
    if (!ok.ok()) return Fail(ok.status());
    Say({{"serving", *ok}}, (*ok ? "SERVING " : "NOT_SERVING ") + server);
    return *ok ? 0 : 1;
  }
  if (*o.upload) {
    client::ProgressBar bar("upload");
    client::UploadOptions uopt;
    uopt.on_progress = [&](uint64_t done, uint64_t total, const std::string& file) {
      if (!g_json)
        bar.Update(total ? double(done) / double(total) : 1.0,
                   Bytes(done) + "/" + Bytes(total) + " " + file);
    };
    Result<client::UploadResult> r = c.Upload(o.upload_dir, uopt);
    bar.Done();
    if (!r.ok()) return Fail(r.status());
    if (!g_json) {
      std::cout << "uploaded " << Bytes(r->total_bytes)
                << (r->resumed_from_bytes ? " (resumed at " + Bytes(r->resumed_from_bytes) + ")"
                                          : "")
                << ": session " << r->commit.session_id() << ", job " << r->commit.job_id() << "\n";
    }
    if (!o.wait) {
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
  if (*o.jobs_watch) return Finished(Watch(c, o.job_id));
  if (*o.jobs_show || *o.jobs_cancel) {
    Result<pb::Job> j = *o.jobs_show ? c.GetJob(o.job_id) : c.CancelJob(o.job_id);
    if (!j.ok()) return Fail(j.status());
    if (g_json)
      std::cout << Json(*j) << "\n";
    else
      PrintJob(*j);
    return 0;
  }
  if (*o.s_list) {
    Result<pb::ListSessionsResponse> list = c.ListSessions(o.ship);
    if (!list.ok()) return Fail(list.status());
    if (g_json) {
      std::cout << Json(*list) << "\n";
    } else {
      if (list->sessions_size() == 0) std::cout << "no sessions\n";
      for (const auto& s : list->sessions()) PrintSession(s);
    }
    return 0;
  }
  if (*o.s_show) {
    Result<pb::Session> s = c.GetSession(o.session_id);
    if (!s.ok()) return Fail(s.status());
    if (g_json)
      std::cout << Json(*s) << "\n";
    else
      PrintSession(*s);
    return 0;
  }
  if (*o.s_delete) {
    Status deleted = c.DeleteSession(o.session_id);
    if (!deleted.ok()) return Fail(deleted);
    Say({{"deleted", o.session_id}}, "deleted session " + o.session_id);
    return 0;
  }
  return std::nullopt;
}

}  // namespace hazmap::cli
