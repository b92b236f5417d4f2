// The C++ client library of hazmap: connection, auth metadata, resumable
// session upload, job watching and region queries.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "hazmap/v1/hazard.grpc.pb.h"
#include "hazmap/v1/job.grpc.pb.h"
#include "hazmap/v1/map.grpc.pb.h"
#include "hazmap/v1/planning.grpc.pb.h"
#include "hazmap/v1/session.grpc.pb.h"
#include "processing/core/status.h"

namespace hazmap::client {

struct ClientOptions {
  std::string server = "127.0.0.1:50051";  // HOST:PORT
  std::string token;                       // bearer token; empty = none
  std::string tls_ca;                      // PEM of the CA; empty = plaintext
  uint64_t max_message_bytes = 16u << 20;
};

struct UploadOptions {
  size_t chunk_bytes = 1u << 20;
  // Tests: cancel the stream after this many bytes, as a dropped connection would.
  uint64_t drop_after_bytes = 0;
  // Called as bytes are acknowledged: (bytes the server holds, total bytes, current file).
  std::function<void(uint64_t done, uint64_t total, const std::string& file)> on_progress;
};

struct UploadResult {
  std::string upload_id;
  uint64_t total_bytes = 0;
  uint64_t resumed_from_bytes = 0;  // bytes the server already held
  hazmap::v1::CommitUploadResponse commit;
};

// Converts a failed grpc::Status to a Status with the same code.
Status FromGrpc(const grpc::Status& status);

class Client {
 public:
  explicit Client(const ClientOptions& options);

  // grpc.health.v1 Check of the whole server: true when SERVING.
  Result<bool> Health();

  // Hashes every file of `dir`, starts or resumes the upload, sends what the
  // server lacks and commits.
  Result<UploadResult> Upload(const std::filesystem::path& dir, const UploadOptions& options);

  Result<hazmap::v1::Job> GetJob(const std::string& job_id);
  Result<hazmap::v1::Job> CancelJob(const std::string& job_id);
  // Calls `on_update` for each progress message; returns the terminal job.
  Result<hazmap::v1::Job> WatchJob(const std::string& job_id,
                                   const std::function<void(const hazmap::v1::Job&)>& on_update);

  Result<hazmap::v1::ListSessionsResponse> ListSessions(const std::string& ship);
  Result<hazmap::v1::Session> GetSession(const std::string& session_id);
  Status DeleteSession(const std::string& session_id);

  // Streams the points; `on_chunk` sees every chunk in order.
  Status PointsInRegion(const hazmap::v1::PointsInRegionRequest& request,
                        const std::function<void(const hazmap::v1::PointChunk&)>& on_chunk);
  // Streams a pose's visible points; `timeout_s` > 0 sets the call's deadline.
  Status VisiblePoints(const hazmap::v1::VisiblePointsRequest& request, double timeout_s,
                       const std::function<void(const hazmap::v1::VisiblePointsChunk&)>& on_chunk);

  Result<hazmap::v1::GasHotspotsResponse> GasHotspots(
      const hazmap::v1::GasHotspotsRequest& request);
  Result<hazmap::v1::SampleGasResponse> SampleGas(const hazmap::v1::SampleGasRequest& request);
  Result<hazmap::v1::LabelsInRegionResponse> LabelsInRegion(
      const hazmap::v1::LabelsInRegionRequest& request);
  Result<hazmap::v1::ClassSummaryResponse> ClassSummary(
      const hazmap::v1::ClassSummaryRequest& request);
  Result<hazmap::v1::EvidenceResponse> Evidence(const hazmap::v1::EvidenceRequest& request);

  // PlanningService.
  Result<hazmap::v1::SkeletonResponse> Skeleton(const hazmap::v1::SkeletonRequest& request);
  Result<hazmap::v1::CompartmentsResponse> Compartments(
      const hazmap::v1::CompartmentsRequest& request);
  Result<hazmap::v1::PlanPathResponse> PlanPath(const hazmap::v1::PlanPathRequest& request);
  Result<hazmap::v1::CheckTrajectoryResponse> CheckTrajectory(
      const hazmap::v1::CheckTrajectoryRequest& request);
  Result<hazmap::v1::CheckCutResponse> CheckCut(const hazmap::v1::CheckCutRequest& request);

  // HazardService.
  Result<hazmap::v1::Ship> PutShip(const hazmap::v1::Ship& ship);
  Result<hazmap::v1::Ship> GetShip(const std::string& name);
  Result<hazmap::v1::Registration> RegisterSession(
      const hazmap::v1::RegisterSessionRequest& request);
  Result<hazmap::v1::ShipCompartment> NameCompartment(
      const hazmap::v1::NameCompartmentRequest& request);
  Result<hazmap::v1::ImportIhmResponse> ImportIhm(const hazmap::v1::ImportIhmRequest& request);
  Result<hazmap::v1::LinkByRulesResponse> LinkByRules(const std::string& ship);
  Result<hazmap::v1::LinkResponse> Link(const hazmap::v1::LinkRequest& request);
  Status SetLinkState(int64_t link_id, bool rejected, const std::string& note);
  Result<hazmap::v1::QueryHazardsResponse> QueryHazards(
      const hazmap::v1::QueryHazardsRequest& request);

  std::shared_ptr<grpc::Channel> channel() const { return channel_; }

 private:
  void Prepare(grpc::ClientContext& ctx) const;
  // One unary call with auth metadata: `call(ctx, response)` returns the grpc::Status.
  template <typename Response, typename Call>
  Result<Response> Unary(Call&& call) const {
    grpc::ClientContext ctx;
    Prepare(ctx);
    Response response;
    const grpc::Status s = call(&ctx, &response);
    if (!s.ok()) return FromGrpc(s);
    return response;
  }

  ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<hazmap::v1::SessionService::Stub> sessions_;
  std::unique_ptr<hazmap::v1::JobService::Stub> jobs_;
  std::unique_ptr<hazmap::v1::MapService::Stub> maps_;
  std::unique_ptr<hazmap::v1::PlanningService::Stub> planning_;
  std::unique_ptr<hazmap::v1::HazardService::Stub> hazards_;
};

}  // namespace hazmap::client
