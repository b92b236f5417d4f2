#include "clients/lib/client.h"

#include <algorithm>
#include <chrono>
#include <fstream>

#include "grpc/health/v1/health.grpc.pb.h"
#include "ingest/session.h"
#include "ingest/sha256.h"

namespace hazmap::client {
namespace {

namespace fs = std::filesystem;
namespace pb = hazmap::v1;

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

}  // namespace

Status FromGrpc(const grpc::Status& status) {
  if (status.ok()) return Status::Ok();
  // Indexed by grpc::StatusCode; UNKNOWN and UNIMPLEMENTED become INTERNAL.
  static const StatusCode kCodes[] = {StatusCode::kOk,
                                      StatusCode::kCancelled,
                                      StatusCode::kInternal,
                                      StatusCode::kInvalidArgument,
                                      StatusCode::kDeadlineExceeded,
                                      StatusCode::kNotFound,
                                      StatusCode::kAlreadyExists,
                                      StatusCode::kPermissionDenied,
                                      StatusCode::kResourceExhausted,
                                      StatusCode::kFailedPrecondition,
                                      StatusCode::kAborted,
                                      StatusCode::kOutOfRange,
                                      StatusCode::kInternal,
                                      StatusCode::kInternal,
                                      StatusCode::kUnavailable,
                                      StatusCode::kDataLoss,
                                      StatusCode::kUnauthenticated};
  const int c = static_cast<int>(status.error_code());
  const StatusCode code = c >= 0 && c < 17 ? kCodes[c] : StatusCode::kInternal;
  return Status(code, status.error_message());
}

Client::Client(const ClientOptions& options) : options_(options) {
  std::shared_ptr<grpc::ChannelCredentials> creds;
  if (options.tls_ca.empty()) {
    creds = grpc::InsecureChannelCredentials();
  } else {
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = ReadFile(options.tls_ca);
    creds = grpc::SslCredentials(ssl);
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(static_cast<int>(options.max_message_bytes));
  args.SetMaxSendMessageSize(static_cast<int>(options.max_message_bytes));
  channel_ = grpc::CreateCustomChannel(options.server, creds, args);
  sessions_ = pb::SessionService::NewStub(channel_);
  jobs_ = pb::JobService::NewStub(channel_);
  maps_ = pb::MapService::NewStub(channel_);
  planning_ = pb::PlanningService::NewStub(channel_);
  hazards_ = pb::HazardService::NewStub(channel_);
}

void Client::Prepare(grpc::ClientContext& ctx) const {
  if (!options_.token.empty()) ctx.AddMetadata("authorization", "Bearer " + options_.token);
}

Result<bool> Client::Health() {
  auto stub = grpc::health::v1::Health::NewStub(channel_);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  grpc::health::v1::HealthCheckRequest req;
  grpc::health::v1::HealthCheckResponse resp;
  grpc::Status s = stub->Check(&ctx, req, &resp);
  if (!s.ok()) return FromGrpc(s);
  return resp.status() == grpc::health::v1::HealthCheckResponse::SERVING;
}

Result<UploadResult> Client::Upload(const fs::path& dir, const UploadOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFound(dir.string() + " is not a directory");
  pb::StartUploadRequest start;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       it != fs::recursive_directory_iterator(); it.increment(ec)) {
    const std::string rel = fs::relative(it->path(), dir).generic_string();
    if (it.depth() == 0 && ingest::IsBesideSession(rel)) {  // truth and documents stay local
      it.disable_recursion_pending();
      continue;
    }
    if (it->is_symlink()) return InvalidArgument(rel + ": symbolic links cannot be uploaded");
    if (!it->is_regular_file()) continue;
    HAZMAP_ASSIGN_OR_RETURN(std::string sha, ingest::Sha256File(it->path()));
    auto* f = start.add_files();
    f->set_path(rel);
    f->set_size_bytes(it->file_size());
    f->set_sha256(sha);
  }
  if (ec) return Internal("listing " + dir.string() + ": " + ec.message());

  pb::StartUploadResponse started;
  {
    grpc::ClientContext ctx;
    Prepare(ctx);
    grpc::Status s = sessions_->StartUpload(&ctx, start, &started);
    if (!s.ok()) return FromGrpc(s);
  }
  UploadResult result;
  result.upload_id = started.upload_id();
  result.total_bytes = started.status().total_bytes();
  result.resumed_from_bytes = started.status().received_bytes();
  uint64_t done = started.status().received_bytes();
  if (options.on_progress) options.on_progress(done, result.total_bytes, "");

  std::vector<pb::FileStatus> todo;
  for (const auto& f : started.status().files()) {
    if (!f.complete()) todo.push_back(f);
  }
  if (!todo.empty()) {
    grpc::ClientContext ctx;
    Prepare(ctx);
    pb::UploadStatus reply;
    auto writer = sessions_->UploadFiles(&ctx, &reply);
    bool first = true;
    uint64_t sent_this_call = 0;
    bool dropped = false;
    std::string buf(options.chunk_bytes, '\0');
    for (const auto& f : todo) {
      std::ifstream in(dir / f.path(), std::ios::binary);
      if (!in) return NotFound((dir / f.path()).string() + ": cannot open");
      uint64_t offset = f.received_bytes();
      in.seekg(static_cast<std::streamoff>(offset));
      while (offset < f.size_bytes() && !dropped) {
        const size_t n =
            static_cast<size_t>(std::min<uint64_t>(buf.size(), f.size_bytes() - offset));
        in.read(buf.data(), static_cast<std::streamsize>(n));
        if (static_cast<size_t>(in.gcount()) != n) {
          return DataLoss(f.path() + " changed while uploading; upload again");
        }
        pb::UploadChunk chunk;
        if (first) chunk.set_upload_id(result.upload_id);
        first = false;
        chunk.set_path(f.path());
        chunk.set_offset(offset);
        chunk.set_data(buf.data(), n);
        if (!writer->Write(chunk)) break;  // the server ended the stream: Finish says why
        offset += n;
        done += n;
        sent_this_call += n;
        if (options.on_progress) options.on_progress(done, result.total_bytes, f.path());
        if (options.drop_after_bytes && sent_this_call >= options.drop_after_bytes) {
          dropped = true;
        }
      }
      if (dropped) break;
    }
    if (dropped) {
      ctx.TryCancel();
      (void)writer->Finish();
      return Status(StatusCode::kAborted, "upload dropped after " + std::to_string(sent_this_call) +
                                              " bytes (drop_after_bytes)");
    }
    writer->WritesDone();
    grpc::Status s = writer->Finish();
    if (!s.ok()) return FromGrpc(s);
  }
  grpc::ClientContext ctx;
  Prepare(ctx);
  pb::CommitUploadRequest commit;
  commit.set_upload_id(result.upload_id);
  grpc::Status s = sessions_->CommitUpload(&ctx, commit, &result.commit);
  if (!s.ok()) return FromGrpc(s);
  return result;
}

Result<pb::Job> Client::GetJob(const std::string& job_id) {
  pb::GetJobRequest req;
  req.set_job_id(job_id);
  return Unary<pb::Job>([&](auto* ctx, auto* resp) { return jobs_->GetJob(ctx, req, resp); });
}

Result<pb::Job> Client::CancelJob(const std::string& job_id) {
  pb::CancelJobRequest req;
  req.set_job_id(job_id);
  return Unary<pb::Job>([&](auto* ctx, auto* resp) { return jobs_->CancelJob(ctx, req, resp); });
}

Result<pb::Job> Client::WatchJob(const std::string& job_id,
                                 const std::function<void(const pb::Job&)>& on_update) {
  grpc::ClientContext ctx;
  Prepare(ctx);
  pb::WatchJobRequest req;
  req.set_job_id(job_id);
  auto reader = jobs_->WatchJob(&ctx, req);
  pb::Job job, last;
  while (reader->Read(&job)) {
    last = job;
    if (on_update) on_update(job);
  }
  grpc::Status s = reader->Finish();
  if (!s.ok()) return FromGrpc(s);
  return last;
}

Result<pb::ListSessionsResponse> Client::ListSessions(const std::string& ship) {
  pb::ListSessionsRequest req;
  req.set_ship(ship);
  return Unary<pb::ListSessionsResponse>(
      [&](auto* ctx, auto* resp) { return sessions_->ListSessions(ctx, req, resp); });
}

Result<pb::Session> Client::GetSession(const std::string& session_id) {
  pb::GetSessionRequest req;
  req.set_session_id(session_id);
  return Unary<pb::Session>(
      [&](auto* ctx, auto* resp) { return sessions_->GetSession(ctx, req, resp); });
}

Status Client::DeleteSession(const std::string& session_id) {
  pb::DeleteSessionRequest req;
  req.set_session_id(session_id);
  return Unary<pb::DeleteSessionResponse>(
             [&](auto* ctx, auto* resp) { return sessions_->DeleteSession(ctx, req, resp); })
      .status();
}

Status Client::PointsInRegion(const pb::PointsInRegionRequest& request,
                              const std::function<void(const pb::PointChunk&)>& on_chunk) {
  grpc::ClientContext ctx;
  Prepare(ctx);
  auto reader = maps_->PointsInRegion(&ctx, request);
  pb::PointChunk chunk;
  while (reader->Read(&chunk)) on_chunk(chunk);
  return FromGrpc(reader->Finish());
}

Status Client::VisiblePoints(const pb::VisiblePointsRequest& request, double timeout_s,
                             const std::function<void(const pb::VisiblePointsChunk&)>& on_chunk) {
  grpc::ClientContext ctx;
  Prepare(ctx);
  if (timeout_s > 0)
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::microseconds(static_cast<int64_t>(timeout_s * 1e6)));
  auto reader = maps_->VisiblePoints(&ctx, request);
  pb::VisiblePointsChunk chunk;
  while (reader->Read(&chunk)) on_chunk(chunk);
  return FromGrpc(reader->Finish());
}

Result<pb::GasHotspotsResponse> Client::GasHotspots(const pb::GasHotspotsRequest& req) {
  return Unary<pb::GasHotspotsResponse>(
      [&](auto* ctx, auto* resp) { return maps_->GasHotspots(ctx, req, resp); });
}

Result<pb::SampleGasResponse> Client::SampleGas(const pb::SampleGasRequest& req) {
  return Unary<pb::SampleGasResponse>(
      [&](auto* ctx, auto* resp) { return maps_->SampleGas(ctx, req, resp); });
}

Result<pb::LabelsInRegionResponse> Client::LabelsInRegion(const pb::LabelsInRegionRequest& req) {
  return Unary<pb::LabelsInRegionResponse>(
      [&](auto* ctx, auto* resp) { return maps_->LabelsInRegion(ctx, req, resp); });
}

Result<pb::ClassSummaryResponse> Client::ClassSummary(const pb::ClassSummaryRequest& req) {
  return Unary<pb::ClassSummaryResponse>(
      [&](auto* ctx, auto* resp) { return maps_->ClassSummary(ctx, req, resp); });
}

Result<pb::EvidenceResponse> Client::Evidence(const pb::EvidenceRequest& req) {
  return Unary<pb::EvidenceResponse>(
      [&](auto* ctx, auto* resp) { return maps_->Evidence(ctx, req, resp); });
}

Result<pb::SkeletonResponse> Client::Skeleton(const pb::SkeletonRequest& req) {
  return Unary<pb::SkeletonResponse>(
      [&](auto* ctx, auto* resp) { return planning_->Skeleton(ctx, req, resp); });
}

Result<pb::Ship> Client::PutShip(const pb::Ship& ship) {
  return Unary<pb::Ship>([&](auto* ctx, auto* resp) { return hazards_->PutShip(ctx, ship, resp); });
}

Result<pb::Ship> Client::GetShip(const std::string& name) {
  pb::GetShipRequest req;
  req.set_name(name);
  return Unary<pb::Ship>([&](auto* ctx, auto* resp) { return hazards_->GetShip(ctx, req, resp); });
}

Result<pb::Registration> Client::RegisterSession(const pb::RegisterSessionRequest& req) {
  return Unary<pb::Registration>(
      [&](auto* ctx, auto* resp) { return hazards_->RegisterSession(ctx, req, resp); });
}

Result<pb::ShipCompartment> Client::NameCompartment(const pb::NameCompartmentRequest& req) {
  return Unary<pb::ShipCompartment>(
      [&](auto* ctx, auto* resp) { return hazards_->NameCompartment(ctx, req, resp); });
}

Result<pb::ImportIhmResponse> Client::ImportIhm(const pb::ImportIhmRequest& req) {
  return Unary<pb::ImportIhmResponse>(
      [&](auto* ctx, auto* resp) { return hazards_->ImportIhm(ctx, req, resp); });
}

Result<pb::LinkByRulesResponse> Client::LinkByRules(const std::string& ship) {
  pb::LinkByRulesRequest req;
  req.set_ship(ship);
  return Unary<pb::LinkByRulesResponse>(
      [&](auto* ctx, auto* resp) { return hazards_->LinkByRules(ctx, req, resp); });
}

Result<pb::LinkResponse> Client::Link(const pb::LinkRequest& req) {
  return Unary<pb::LinkResponse>(
      [&](auto* ctx, auto* resp) { return hazards_->Link(ctx, req, resp); });
}

Status Client::SetLinkState(int64_t link_id, bool rejected, const std::string& note) {
  pb::SetLinkStateRequest req;
  req.set_link_id(link_id);
  req.set_rejected(rejected);
  req.set_note(note);
  Result<pb::SetLinkStateResponse> r = Unary<pb::SetLinkStateResponse>(
      [&](auto* ctx, auto* resp) { return hazards_->SetLinkState(ctx, req, resp); });
  return r.status();
}

Result<pb::QueryHazardsResponse> Client::QueryHazards(const pb::QueryHazardsRequest& req) {
  return Unary<pb::QueryHazardsResponse>(
      [&](auto* ctx, auto* resp) { return hazards_->QueryHazards(ctx, req, resp); });
}

Result<pb::CompartmentsResponse> Client::Compartments(const pb::CompartmentsRequest& req) {
  return Unary<pb::CompartmentsResponse>(
      [&](auto* ctx, auto* resp) { return planning_->Compartments(ctx, req, resp); });
}

Result<pb::PlanPathResponse> Client::PlanPath(const pb::PlanPathRequest& req) {
  return Unary<pb::PlanPathResponse>(
      [&](auto* ctx, auto* resp) { return planning_->PlanPath(ctx, req, resp); });
}

Result<pb::CheckTrajectoryResponse> Client::CheckTrajectory(const pb::CheckTrajectoryRequest& req) {
  return Unary<pb::CheckTrajectoryResponse>(
      [&](auto* ctx, auto* resp) { return planning_->CheckTrajectory(ctx, req, resp); });
}

Result<pb::CheckCutResponse> Client::CheckCut(const pb::CheckCutRequest& req) {
  return Unary<pb::CheckCutResponse>(
      [&](auto* ctx, auto* resp) { return planning_->CheckCut(ctx, req, resp); });
}

}  // namespace hazmap::client
