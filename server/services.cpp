#include "server/services.h"

#include <set>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>

#include "hazmap/v1/job.grpc.pb.h"
#include "hazmap/v1/map.grpc.pb.h"
#include "hazmap/v1/session.grpc.pb.h"
#include "ingest/session.h"
#include "server/grpc_status.h"
#include "server/log.h"
#include "server/rpc_support.h"

namespace hazmap::server {
namespace {

// The shared overloads (rpc_support.h) beside this file's own.
using ::hazmap::server::FromProto;
using ::hazmap::server::ToProto;

void ToProto(const storage::JobRecord& j, pb::Job* out) {
  out->set_job_id(j.id);
  out->set_session_id(j.session_id);
  out->set_kind(j.kind);
  out->set_state(storage::StateName(j.state));
  out->set_stage(j.stage);
  out->set_fraction(j.fraction);
  out->set_message(j.message);
  out->set_error(j.error);
  out->set_attempts(j.attempts);
  out->set_created_at(j.created_at);
  out->set_updated_at(j.updated_at);
}

void ToProto(const UploadState& s, pb::UploadStatus* out) {
  out->Clear();
  out->set_upload_id(s.record.id);
  out->set_state(s.record.state);
  out->set_error(s.record.error);
  uint64_t total = 0, received = 0;
  for (size_t i = 0; i < s.record.files.size(); ++i) {
    const auto& f = s.record.files[i];
    auto* fs = out->add_files();
    fs->set_path(f.path);
    fs->set_size_bytes(f.size_bytes);
    fs->set_received_bytes(s.received_bytes[i]);
    fs->set_complete(f.complete);
    total += f.size_bytes;
    received += s.received_bytes[i];
  }
  out->set_total_bytes(total);
  out->set_received_bytes(received);
}

void ToProto(const SessionView& v, pb::Session* out) {
  out->set_session_id(v.session.id);
  out->set_ship(v.session.ship);
  out->set_name(v.session.name);
  out->set_rig(v.session.rig);
  out->set_started(v.session.started);
  out->set_state(storage::StateName(v.session.state));
  out->set_frame_count(v.session.frame_count);
  out->set_raw_bytes(v.session.raw_bytes);
  out->set_created_at(v.session.created_at);
  if (v.job) out->set_job_id(v.job->id);
  auto* map = out->mutable_map();
  map->set_available(v.map.has_value());
  if (v.map) {
    map->set_point_count(v.map->point_count);
    map->set_voxel_size_m(v.map->voxel_size_m);
    ToProto(v.map->bounds_min_m, map->mutable_bounds_min_m());
    ToProto(v.map->bounds_max_m, map->mutable_bounds_max_m());
    for (const auto& a : v.map->attributes) map->add_attributes(a);
    for (const auto& s : v.map_stages) map->add_stages(s);
  }
}

void ToProto(const GasQuery& q, pb::GasHotspotsResponse* resp) {
  const pipeline::GasLayer& layer = *q.layer;
  for (const pipeline::SpeciesLayer* s : q.species) {
    pb::GasSpecies* out = resp->add_species();
    out->set_name(s->name);
    out->set_unit(s->unit);
    out->set_background(s->map.background);
    out->set_noise(s->map.noise);
    out->set_cells(s->map.size());
    out->set_cell_m(s->map.cell_m);
    out->set_t90_s(layer.t90_s);
  }
  std::map<std::string, uint32_t> rank;
  for (const gas::GasHotspot& h : q.hotspots) {
    pb::GasHotspot* out = resp->add_hotspots();
    out->set_species(h.species);
    out->set_rank(rank[h.species]++);
    out->set_threshold(h.threshold);
    out->set_peak_value(h.peak_value);
    out->set_mean_value(h.mean_value);
    ToProto(h.peak_cell_m, out->mutable_peak_cell_m());
    ToProto(h.source_m, out->mutable_source_m());
    out->set_source_uncertainty_m(h.source_uncertainty_m);
    out->set_source_value(h.source_value);
    ToProto(h.centroid_m, out->mutable_centroid_m());
    ToProto(h.lo_m, out->mutable_bounds()->mutable_min_m());
    ToProto(h.hi_m, out->mutable_bounds()->mutable_max_m());
    out->set_volume_m3(h.volume_m3);
    out->set_confidence(h.confidence);
    const pipeline::SpeciesLayer* s = layer.Find(h.species);
    for (uint32_t i : h.readings) {
      if (!s || i >= layer.stamp_s.size()) continue;
      pb::GasReading* r = out->add_readings();
      r->set_stamp_s(layer.stamp_s[i]);
      ToProto(layer.inlet_world_m[i], r->mutable_inlet_m());
      r->set_value(s->value[i]);
      r->set_raw(s->raw[i]);
    }
  }
}

void ToProto(const pipeline::ClassTotals& t, const LabelLayerView& layer, pb::ClassTotals* out) {
  out->set_label(t.label);
  out->set_name(layer.ClassName(t.label));
  for (const ingest::SurfaceClass& c : layer.classes)
    if (c.id == t.label) out->set_rgb(PackRgb(c.colour));
  out->set_voxels(t.voxels);
  out->set_points(t.points);
  out->set_instances(t.instances);
  out->set_mean_confidence(t.mean_confidence);
  ToProto(t.bounds_m, out->mutable_bounds());
}

void ToProto(const LabelsAnswer& a, bool instances, pb::LabelsInRegionResponse* resp) {
  const LabelLayerView& layer = *a.layer;
  const fusion::LabelMap& map = layer.index->map();
  resp->set_voxel_m(map.voxel_m);
  for (const fusion::LabelCount& c : a.result.classes) {
    pb::ClassCount* out = resp->add_classes();
    out->set_label(c.label);
    out->set_name(layer.ClassName(c.label));
    out->set_voxels(c.voxels);
    out->set_points(c.points);
    out->set_mean_confidence(c.confidence);
  }
  if (instances)
    for (const fusion::LabelCount& c : a.result.instances) {
      if (c.instance == 0) {
        resp->set_unassigned_voxels(resp->unassigned_voxels() + c.voxels);
        continue;
      }
      pb::LabelInstance* out = resp->add_instances();
      ToProto(map.instances[c.instance - 1], layer, out);
      out->set_voxels_in_region(c.voxels);
    }
  for (uint32_t v : a.result.voxels) {
    const fusion::LabelVoxel& vox = map.voxels[v];
    pb::LabelVoxel* out = resp->add_voxels();
    ToProto(map.Center(vox), out->mutable_center_m());
    out->set_label(vox.label);
    out->set_confidence(vox.confidence);
    out->set_rgb(PackRgb(vox.rgb));
    out->set_instance(vox.instance);
    out->set_points(vox.points);
  }
  resp->set_voxels_truncated(a.result.voxels_truncated);
}

void ToProto(const EvidenceAnswer& a, pb::EvidenceResponse* resp) {
  const LabelLayerView& layer = *a.layer;
  const fusion::LabelMap& map = layer.index->map();
  for (uint32_t id : a.instances) ToProto(map.instances[id - 1], layer, resp->add_instances());
  for (const fusion::ImageEvidence& e : a.images)
    ToProto(e, e.mask_label ? layer.ClassName(e.mask_label) : "", resp->add_images());
  resp->set_target_voxels(a.target_voxels);
}

// --- SessionService ---------------------------------------------------------

class UploadReactor : public grpc::ServerReadReactor<pb::UploadChunk> {
 public:
  UploadReactor(Core& core, WorkPool& pool, pb::UploadStatus* reply, const Status& auth)
      : core_(core), pool_(pool), reply_(reply) {
    if (!auth.ok()) {
      End(auth);
      return;
    }
    StartRead(&chunk_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client closed its side (or went away)
      pool_.Submit([this] {
        if (upload_id_.empty()) return End(InvalidArgument("the upload stream carried no chunk"));
        End(StatusOfCall([this] {
          Result<UploadState> state = core_.uploads().GetUploadStatus(upload_id_);
          if (state.ok()) ToProto(*state, reply_);
          return state.status();
        }));
      });
      return;
    }
    if (upload_id_.empty()) {
      if (chunk_.upload_id().empty()) {
        return End(InvalidArgument("the first chunk must carry upload_id (from StartUpload)"));
      }
      upload_id_ = chunk_.upload_id();
    } else if (!chunk_.upload_id().empty() && chunk_.upload_id() != upload_id_) {
      return End(InvalidArgument("one stream carries one upload; got " + chunk_.upload_id() +
                                 " after " + upload_id_));
    }
    pool_.Submit([this] {
      const Status s = StatusOfCall([this] {
        return core_.uploads().WriteChunk(upload_id_, chunk_.path(), chunk_.offset(),
                                          chunk_.data());
      });
      bytes_ += chunk_.data().size();
      if (!s.ok()) return End(s);
      StartRead(&chunk_);
    });
  }

  void OnDone() override { delete this; }

 private:
  void End(const Status& s) {
    Log(s.ok() ? LogLevel::kInfo : LogLevel::kWarn, "rpc",
        {{"method", "UploadFiles"},
         {"upload", upload_id_},
         {"bytes", std::to_string(bytes_)},
         {"code", StatusCodeName(s.code())},
         {"error", s.message()}});
    Finish(ToGrpcStatus(s));
  }

  Core& core_;
  WorkPool& pool_;
  pb::UploadStatus* reply_;
  pb::UploadChunk chunk_;
  std::string upload_id_;
  uint64_t bytes_ = 0;
};

class SessionServiceImpl final : public pb::SessionService::CallbackService {
 public:
  SessionServiceImpl(Core& core, const TokenStore& tokens, WorkPool& pool)
      : core_(core), tokens_(tokens), pool_(pool) {}

  grpc::ServerUnaryReactor* StartUpload(grpc::CallbackServerContext* ctx,
                                        const pb::StartUploadRequest* req,
                                        pb::StartUploadResponse* resp) override {
    return RunOnPool(ctx, "StartUpload", Role::kUploader, tokens_, pool_, [=, this]() -> Status {
      std::vector<storage::UploadFileRecord> manifest;
      for (const auto& f : req->files())
        manifest.push_back({f.path(), f.size_bytes(), f.sha256(), false});
      HAZMAP_ASSIGN_OR_RETURN(UploadState state, core_.uploads().StartUpload(manifest));
      resp->set_upload_id(state.record.id);
      resp->set_resumed(state.resumed);
      ToProto(state, resp->mutable_status());
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* GetUploadStatus(grpc::CallbackServerContext* ctx,
                                            const pb::GetUploadStatusRequest* req,
                                            pb::UploadStatus* resp) override {
    return RunHere(ctx, "GetUploadStatus", Role::kUploader, tokens_, [=, this]() -> Status {
      Result<UploadState> state = core_.uploads().GetUploadStatus(req->upload_id());
      if (state.ok()) ToProto(*state, resp);
      return state.status();
    });
  }

  grpc::ServerReadReactor<pb::UploadChunk>* UploadFiles(grpc::CallbackServerContext* ctx,
                                                        pb::UploadStatus* reply) override {
    return new UploadReactor(core_, pool_, reply,
                             Authorize(ctx, tokens_, Role::kUploader).status());
  }

  grpc::ServerUnaryReactor* CommitUpload(grpc::CallbackServerContext* ctx,
                                         const pb::CommitUploadRequest* req,
                                         pb::CommitUploadResponse* resp) override {
    return RunOnPool(ctx, "CommitUpload", Role::kUploader, tokens_, pool_, [=, this]() -> Status {
      HAZMAP_ASSIGN_OR_RETURN(CommitResult r, core_.uploads().CommitUpload(req->upload_id()));
      resp->set_session_id(r.session_id);
      resp->set_job_id(r.job_id);
      Log(LogLevel::kInfo, "session.committed", {{"session", r.session_id}, {"job", r.job_id}});
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* ListSessions(grpc::CallbackServerContext* ctx,
                                         const pb::ListSessionsRequest* req,
                                         pb::ListSessionsResponse* resp) override {
    return RunHere(ctx, "ListSessions", Role::kReader, tokens_, [=, this]() -> Status {
      Result<std::vector<SessionView>> list = core_.ListSessions(req->ship());
      if (list.ok())
        for (const auto& v : *list) ToProto(v, resp->add_sessions());
      return list.status();
    });
  }

  grpc::ServerUnaryReactor* GetSession(grpc::CallbackServerContext* ctx,
                                       const pb::GetSessionRequest* req,
                                       pb::Session* resp) override {
    return RunHere(ctx, "GetSession", Role::kReader, tokens_, [=, this]() -> Status {
      Result<SessionView> v = core_.GetSession(req->session_id());
      if (v.ok()) ToProto(*v, resp);
      return v.status();
    });
  }

  grpc::ServerUnaryReactor* DeleteSession(grpc::CallbackServerContext* ctx,
                                          const pb::DeleteSessionRequest* req,
                                          pb::DeleteSessionResponse*) override {
    return RunOnPool(ctx, "DeleteSession", Role::kAdmin, tokens_, pool_,
                     [=, this] { return core_.DeleteSession(req->session_id()); });
  }

 private:
  Core& core_;
  const TokenStore& tokens_;
  WorkPool& pool_;
};

// --- JobService -------------------------------------------------------------

class WatchReactor : public grpc::ServerWriteReactor<pb::Job> {
 public:
  WatchReactor(JobQueue& jobs, const std::string& job_id, const Status& auth) : jobs_(jobs) {
    if (!auth.ok()) {
      Finish(ToGrpcStatus(auth));
      return;
    }
    Result<storage::JobRecord> job = jobs_.Get(job_id);
    if (!job.ok()) {
      Finish(ToGrpcStatus(job.status()));
      return;
    }
    token_ = jobs_.Watch(job_id, [this](const storage::JobRecord& j) { OnJob(j); });
    // Read again after Watch so no change between Get and Watch is lost.
    Result<storage::JobRecord> now = jobs_.Get(job_id);
    OnJob(now.ok() ? *now : *job);
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock lock(mu_);
    writing_ = false;
    if (!ok) return FinishLocked(lock, grpc::Status(grpc::StatusCode::CANCELLED, "write failed"));
    WriteNextLocked(lock);
  }

  void OnCancel() override {
    std::unique_lock lock(mu_);
    FinishLocked(lock, grpc::Status(grpc::StatusCode::CANCELLED, "watch cancelled"));
  }

  void OnDone() override {
    if (token_) jobs_.Unwatch(token_);
    delete this;
  }

 private:
  void OnJob(const storage::JobRecord& j) {
    std::unique_lock lock(mu_);
    if (final_queued_ || finished_) return;
    pending_ = j;
    has_pending_ = true;
    final_queued_ = storage::IsTerminal(j.state);
    if (!writing_) WriteNextLocked(lock);
  }

  void WriteNextLocked(std::unique_lock<std::mutex>& lock) {
    if (finished_) return;
    if (!has_pending_) {
      if (final_queued_) FinishLocked(lock, grpc::Status::OK);
      return;
    }
    message_.Clear();
    ToProto(pending_, &message_);
    has_pending_ = false;
    writing_ = true;
    lock.unlock();
    StartWrite(&message_);
  }

  void FinishLocked(std::unique_lock<std::mutex>& lock, const grpc::Status& status) {
    if (finished_) return;
    finished_ = true;
    lock.unlock();
    Finish(status);
  }

  JobQueue& jobs_;
  uint64_t token_ = 0;
  std::mutex mu_;
  pb::Job message_;
  storage::JobRecord pending_;
  bool has_pending_ = false;
  bool writing_ = false;
  bool final_queued_ = false;
  bool finished_ = false;
};

class JobServiceImpl final : public pb::JobService::CallbackService {
 public:
  JobServiceImpl(Core& core, const TokenStore& tokens) : core_(core), tokens_(tokens) {}

  grpc::ServerUnaryReactor* GetJob(grpc::CallbackServerContext* ctx, const pb::GetJobRequest* req,
                                   pb::Job* resp) override {
    return RunHere(ctx, "GetJob", Role::kReader, tokens_, [=, this]() -> Status {
      Result<storage::JobRecord> job = core_.jobs().Get(req->job_id());
      if (job.ok()) ToProto(*job, resp);
      return job.status();
    });
  }

  grpc::ServerWriteReactor<pb::Job>* WatchJob(grpc::CallbackServerContext* ctx,
                                              const pb::WatchJobRequest* req) override {
    return new WatchReactor(core_.jobs(), req->job_id(),
                            Authorize(ctx, tokens_, Role::kReader).status());
  }

  grpc::ServerUnaryReactor* CancelJob(grpc::CallbackServerContext* ctx,
                                      const pb::CancelJobRequest* req, pb::Job* resp) override {
    return RunHere(ctx, "CancelJob", Role::kUploader, tokens_, [=, this]() -> Status {
      Result<storage::JobRecord> job = core_.jobs().Cancel(req->job_id());
      if (job.ok()) ToProto(*job, resp);
      return job.status();
    });
  }

 private:
  Core& core_;
  const TokenStore& tokens_;
};

// --- MapService -------------------------------------------------------------

// A server-streaming call whose messages are produced on a pool thread, one
// write in flight at a time: the producer waits for the network, so memory
// does not grow with the answer.
template <typename Message>
class StreamReactor : public grpc::ServerWriteReactor<Message> {
 public:
  StreamReactor(std::string method, std::string session)
      : method_(std::move(method)), session_(std::move(session)) {}
  void OnWriteDone(bool ok) override {
    std::lock_guard lock(mu_);
    writing_ = false;
    if (!ok) cancelled_ = true;
    cv_.notify_all();
  }
  void OnCancel() override {
    std::lock_guard lock(mu_);
    cancelled_ = true;
    cv_.notify_all();
  }
  void OnDone() override { delete this; }

 protected:
  // Called last by the derived constructor: refuses an unauthorised call, or
  // runs Produce on a pool thread (never inside a gRPC reaction). An exception
  // out of Produce ends the call as INTERNAL (StatusOfCall), not the server.
  void Start(WorkPool& pool, const Status& auth) {
    if (!auth.ok()) return End(auth);
    pool.Submit([this] {
      const Status s = StatusOfCall([this] {
        Produce();
        return Status::Ok();
      });
      if (!s.ok() && !ended_) End(s);
    });
  }
  virtual void Produce() = 0;

  // Waits for the previous write, then sends the message `fill` writes; false
  // when the client cancelled or the deadline passed.
  bool Send(const std::function<void(Message&)>& fill) {
    std::unique_lock lock(mu_);
    cv_.wait(lock, [&] { return !writing_ || cancelled_; });
    if (cancelled_) return false;
    message_.Clear();
    fill(message_);
    writing_ = true;
    lock.unlock();
    this->StartWrite(&message_);
    return true;
  }
  bool cancelled() {
    std::lock_guard lock(mu_);
    return cancelled_;
  }
  // Waits for the last write and finishes with `s`, or CANCELLED when the
  // client went away; logs the call.
  void End(Status s, uint64_t points = 0) {
    ended_ = true;  // End runs once: in Start, or later on the producer's thread
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return !writing_ || cancelled_; });
      if (s.ok() && cancelled_) s = Cancelled("client cancelled or deadline passed");
    }
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start_).count();
    Log(s.ok() ? LogLevel::kInfo : LogLevel::kWarn, "rpc",
        {{"method", method_},
         {"session", session_},
         {"points", std::to_string(points)},
         {"ms", std::to_string(ms)},
         {"code", StatusCodeName(s.code())},
         {"error", s.message()}});
    this->Finish(ToGrpcStatus(s));
  }

 private:
  const std::string method_, session_;
  const Clock::time_point start_ = Clock::now();
  std::mutex mu_;
  std::condition_variable cv_;
  Message message_;
  bool writing_ = false;
  bool cancelled_ = false;
  bool ended_ = false;
};

void AddPoints(const PointCloud& c, pb::PointChunk* out) {
  auto* xyz = out->mutable_xyz_m();
  xyz->Reserve(static_cast<int>(3 * c.size()));
  for (const auto& p : c.xyz_m) xyz->Add(p.x()), xyz->Add(p.y()), xyz->Add(p.z());
  out->mutable_intensity()->Add(c.intensity.begin(), c.intensity.end());
  auto* normal = out->mutable_normal();
  normal->Reserve(static_cast<int>(3 * c.normal.size()));
  for (const auto& n : c.normal) normal->Add(n.x()), normal->Add(n.y()), normal->Add(n.z());
  auto* rgb = out->mutable_rgb();
  rgb->Reserve(static_cast<int>(c.rgb.size()));
  for (const auto& v : c.rgb) rgb->Add(PackRgb(v));
  out->mutable_label()->Add(c.label.begin(), c.label.end());
  out->mutable_label_confidence()->Add(c.label_confidence.begin(), c.label_confidence.end());
}

class PointsReactor : public StreamReactor<pb::PointChunk> {
 public:
  PointsReactor(Core& core, WorkPool& pool, const pb::PointsInRegionRequest* req,
                const Status& auth, const ServiceOptions& options)
      : StreamReactor("PointsInRegion", req->session_id()),
        core_(core),
        req_(req),
        options_(options) {
    Start(pool, auth);
  }

 private:
  void Produce() override {
    Result<Region> region = RegionFromProto(req_->region());
    if (!region.ok()) return End(region.status());
    Result<PointsQuery> q =
        core_.maps().PreparePointsQuery(req_->session_id(), *region, req_->max_points());
    if (!q.ok()) return End(q.status());
    uint32_t chunk = req_->chunk_points() ? req_->chunk_points() : options_.default_chunk_points;
    chunk = std::min(chunk, options_.max_chunk_points);
    const std::vector<std::string> attributes = q->grid->attributes();
    uint64_t sent = 0;
    bool first = true;
    auto send = [&](const PointCloud& c) -> bool {
      return Send([&](pb::PointChunk& m) {
        if (first) {
          for (const auto& a : attributes) m.add_attributes(a);
          m.set_total_points(q->total_points);
          first = false;
        }
        AddPoints(c, &m);
        sent += c.size();
        if (sent >= q->send_points) {
          m.set_last(true);
          m.set_truncated(q->truncated);
        }
      });
    };
    if (q->send_points == 0) {
      send(PointCloud{});
    } else {
      q->grid->VisitRegion(*region, chunk, q->send_points, send);
    }
    End(Status::Ok(), sent);
  }

  Core& core_;
  const pb::PointsInRegionRequest* req_;
  ServiceOptions options_;
};

class VisibleReactor : public StreamReactor<pb::VisiblePointsChunk> {
 public:
  VisibleReactor(Core& core, WorkPool& pool, const pb::VisiblePointsRequest* req,
                 const Status& auth, const ServiceOptions& options)
      : StreamReactor("VisiblePoints", req->session_id()),
        core_(core),
        req_(req),
        options_(options) {
    Start(pool, auth);
  }

 private:
  void Produce() override {
    pipeline::PoseSelector selector;
    if (req_->pose_case() == pb::VisiblePointsRequest::kFrameIndex) {
      selector.frame_index = req_->frame_index();
    } else if (req_->pose_case() == pb::VisiblePointsRequest::kStampS) {
      selector.stamp_s = req_->stamp_s();
    } else {
      return End(InvalidArgument("VisiblePoints needs frame_index or stamp_s"));
    }
    Result<VisibleQuery> q =
        core_.maps().PrepareVisibleQuery(req_->session_id(), selector, req_->max_range_m());
    if (!q.ok()) return End(q.status());
    const std::vector<std::string> available = q->grid->attributes();
    std::set<std::string> wanted(req_->attributes().begin(), req_->attributes().end());
    for (const std::string& a : wanted) {
      if (std::find(available.begin(), available.end(), a) == available.end()) {
        std::string names;
        for (const auto& n : available) names += (names.empty() ? "" : ", ") + n;
        return End(InvalidArgument("attribute '" + a + "' is not in this map (it has: " +
                                   (names.empty() ? "none" : names) + ")"));
      }
    }
    if (wanted.empty()) wanted.insert(available.begin(), available.end());
    if (wanted.count("label")) wanted.insert("label_confidence");
    const pipeline::PoseVolume& pose = q->pose;
    const bool sent_header = Send([&](pb::VisiblePointsChunk& m) {
      m.set_frame_index(pose.frame_index);
      m.set_frame_stamp_s(pose.frame_stamp_s);
      m.set_stamp_s(pose.stamp_s);
      for (double v : ingest::RowMajor16(pose.T_world_lidar)) m.add_t_world_lidar(v);
      m.set_refined_trajectory(pose.refined_trajectory);
      for (const auto& a : available)
        if (wanted.count(a)) m.mutable_points()->add_attributes(a);
    });
    if (!sent_header) return End(Status::Ok());
    uint32_t chunk = req_->chunk_points() ? req_->chunk_points() : options_.default_chunk_points;
    chunk = std::min(chunk, options_.max_chunk_points);
    Interrupter interrupter;
    interrupter.is_cancelled = [this] { return cancelled(); };
    Result<pipeline::VisibleCounts> counts =
        pipeline::VisitVisiblePoints(*q->grid, pose, chunk, interrupter, [&](const PointCloud& c) {
          return Send([&](pb::VisiblePointsChunk& m) {
            pb::PointChunk* out = m.mutable_points();
            AddPoints(c, out);
            if (!wanted.count("intensity")) out->clear_intensity();
            if (!wanted.count("normal")) out->clear_normal();
            if (!wanted.count("rgb")) out->clear_rgb();
            if (!wanted.count("label")) out->clear_label(), out->clear_label_confidence();
          });
        });
    if (!counts.ok()) return End(counts.status());
    Send([&](pb::VisiblePointsChunk& m) {
      m.mutable_points()->set_last(true);
      m.mutable_points()->set_total_points(counts->visible);
      m.set_tested_points(counts->tested);
    });
    End(Status::Ok(), counts->visible);
  }

  Core& core_;
  const pb::VisiblePointsRequest* req_;
  ServiceOptions options_;
};

class MapServiceImpl final : public pb::MapService::CallbackService {
 public:
  MapServiceImpl(Core& core, const TokenStore& tokens, WorkPool& pool, const ServiceOptions& o)
      : core_(core), tokens_(tokens), pool_(pool), options_(o) {}

  grpc::ServerWriteReactor<pb::PointChunk>* PointsInRegion(
      grpc::CallbackServerContext* ctx, const pb::PointsInRegionRequest* req) override {
    return new PointsReactor(core_, pool_, req, Authorize(ctx, tokens_, Role::kReader).status(),
                             options_);
  }

  grpc::ServerWriteReactor<pb::VisiblePointsChunk>* VisiblePoints(
      grpc::CallbackServerContext* ctx, const pb::VisiblePointsRequest* req) override {
    return new VisibleReactor(core_, pool_, req, Authorize(ctx, tokens_, Role::kReader).status(),
                              options_);
  }

  grpc::ServerUnaryReactor* GasHotspots(grpc::CallbackServerContext* ctx,
                                        const pb::GasHotspotsRequest* req,
                                        pb::GasHotspotsResponse* resp) override {
    return RunOnPool(ctx, "GasHotspots", Role::kReader, tokens_, pool_, [=, this]() -> Status {
      Result<GasQuery> q = core_.maps().GasHotspots(
          req->session_id(), req->species(),
          req->has_threshold() ? std::optional(req->threshold()) : std::nullopt,
          req->has_min_volume_m3() ? std::optional(req->min_volume_m3()) : std::nullopt);
      if (q.ok()) ToProto(*q, resp);
      return q.status();
    });
  }

  grpc::ServerUnaryReactor* SampleGas(grpc::CallbackServerContext* ctx,
                                      const pb::SampleGasRequest* req,
                                      pb::SampleGasResponse* resp) override {
    return RunOnPool(ctx, "SampleGas", Role::kReader, tokens_, pool_, [=, this]() -> Status {
      std::vector<Eigen::Vector3d> points;
      points.reserve(size_t(req->points_m_size()));
      for (const pb::Vec3& p : req->points_m()) points.push_back(FromProto(p));
      HAZMAP_ASSIGN_OR_RETURN(
          std::vector<GasSamples> r,
          core_.maps().SampleGas(req->session_id(), {req->species().begin(), req->species().end()},
                                 points));
      for (const GasSamples& g : r) {
        pb::GasSamples* out = resp->add_samples();
        out->set_species(g.species);
        out->set_unit(g.unit);
        *out->mutable_mean() = {g.mean.begin(), g.mean.end()};
        *out->mutable_variance() = {g.variance.begin(), g.variance.end()};
        *out->mutable_confidence() = {g.confidence.begin(), g.confidence.end()};
      }
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* LabelsInRegion(grpc::CallbackServerContext* ctx,
                                           const pb::LabelsInRegionRequest* req,
                                           pb::LabelsInRegionResponse* resp) override {
    return RunOnPool(ctx, "LabelsInRegion", Role::kReader, tokens_, pool_, [=, this]() -> Status {
      HAZMAP_ASSIGN_OR_RETURN(Region region, RegionFromProto(req->region()));
      Result<LabelsAnswer> a = core_.maps().LabelsInRegion(
          req->session_id(), region, {req->classes().begin(), req->classes().end()},
          req->max_voxels());
      if (a.ok()) ToProto(*a, req->instances(), resp);
      return a.status();
    });
  }

  grpc::ServerUnaryReactor* ClassSummary(grpc::CallbackServerContext* ctx,
                                         const pb::ClassSummaryRequest* req,
                                         pb::ClassSummaryResponse* resp) override {
    return RunOnPool(ctx, "ClassSummary", Role::kReader, tokens_, pool_, [=, this]() -> Status {
      HAZMAP_ASSIGN_OR_RETURN(std::shared_ptr<const LabelLayerView> layer,
                              core_.maps().ClassSummary(req->session_id()));
      uint16_t only = 0;
      if (!req->instance_class().empty()) {
        HAZMAP_ASSIGN_OR_RETURN(uint16_t id,
                                core_.maps().ResolveClass(*layer, req->instance_class()));
        only = id;
      }
      const fusion::LabelMap& map = layer->index->map();
      resp->set_voxel_m(map.voxel_m);
      for (const pipeline::ClassTotals& t : layer->totals) ToProto(t, *layer, resp->add_classes());
      for (const ingest::SurfaceClass& c : layer->classes) {
        pipeline::ClassTotals empty;
        empty.label = c.id;
        empty.bounds_m = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
        ToProto(empty, *layer, resp->add_known());
      }
      if (req->instances())
        for (const fusion::LabelInstance& i : map.instances)
          if (only == 0 || i.label == only) ToProto(i, *layer, resp->add_instances());
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* Evidence(grpc::CallbackServerContext* ctx,
                                     const pb::EvidenceRequest* req,
                                     pb::EvidenceResponse* resp) override {
    return RunOnPool(ctx, "Evidence", Role::kReader, tokens_, pool_, [=, this]() -> Status {
      EvidenceTarget target;
      switch (req->target_case()) {
        case pb::EvidenceRequest::kInstance:
          target.instance = req->instance();
          break;
        case pb::EvidenceRequest::kPointM:
          target.point_m = FromProto(req->point_m());
          if (req->radius_m() != 0) target.radius_m = req->radius_m();
          break;
        case pb::EvidenceRequest::kRegion: {
          HAZMAP_ASSIGN_OR_RETURN(Region region, RegionFromProto(req->region()));
          target.region = region;
          break;
        }
        default:
          return InvalidArgument("evidence needs a target: instance, point_m or region");
      }
      Result<EvidenceAnswer> a = core_.maps().Evidence(req->session_id(), target,
                                                       req->max_images() ? req->max_images() : 8);
      if (a.ok()) ToProto(*a, resp);
      return a.status();
    });
  }

 private:
  Core& core_;
  const TokenStore& tokens_;
  WorkPool& pool_;
  ServiceOptions options_;
};

}  // namespace

std::vector<std::unique_ptr<grpc::Service>> MakeServices(Core& core, const TokenStore& tokens,
                                                         WorkPool& pool,
                                                         const ServiceOptions& options) {
  std::vector<std::unique_ptr<grpc::Service>> out;
  out.push_back(std::make_unique<SessionServiceImpl>(core, tokens, pool));
  out.push_back(std::make_unique<JobServiceImpl>(core, tokens));
  out.push_back(std::make_unique<MapServiceImpl>(core, tokens, pool, options));
  out.push_back(MakePlanningService(core, tokens, pool));
  out.push_back(MakeHazardService(core, tokens, pool));
  return out;
}

}  // namespace hazmap::server
